"""The functional core: frames and time in, estimates, commands and frames out. No I/O, threads or clock."""

__all__ = []
