"""Links carry bare frames between hpsctl and a board, whatever the medium."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from hpsctl.links.base import Link, LinkEvent, LinkState

__all__ = ["Link", "LinkEvent", "LinkState"]


def __getattr__(name: str) -> Any:
    """The interface, imported when asked for: `--link`'s choices (hpsctl.links.registry) cost the CLI's start
    nothing more."""
    if name in __all__:
        from hpsctl.links import base

        return getattr(base, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
