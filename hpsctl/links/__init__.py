"""Links carry bare frames between hpsctl and a board, whatever the medium."""

from .base import Link, LinkEvent, LinkState

__all__ = ["Link", "LinkEvent", "LinkState"]
