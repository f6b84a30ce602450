"""Links carry bare frames between hpsctl and a board, whatever the medium."""

from hpsctl.links.base import Link, LinkEvent, LinkState

__all__ = ["Link", "LinkEvent", "LinkState"]
