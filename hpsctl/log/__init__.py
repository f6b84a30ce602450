"""Run logs: the CSV writer (the source of truth), the reader, and the formats other tools read."""

from __future__ import annotations

from typing import Any

__all__ = ["read_log"]


def read_log(path: Any) -> Any:
    """The log at `path` as a pandas DataFrame, the meta block as attrs (see hpsctl.log.reader.read_log)."""
    from hpsctl.log.reader import read_log as read

    return read(path)
