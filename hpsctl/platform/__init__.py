"""What the operating system gives the shell: the wall clock, files written whole, threads kept off deadlines.

The shell's lowest layer: links, logs and the runtime use it, and it imports only the core.
"""

__all__ = []
