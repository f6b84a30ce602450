"""hpsctl: ground station for an autonomous submarine roll controller."""

__all__ = []

__version__ = "0.2.0"
