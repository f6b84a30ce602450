"""The simulated board: a 1-DOF roll plant, an LSM6DS3 model and the firmware's rules."""

__all__ = []
