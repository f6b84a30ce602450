"""Tables as every command prints them: on a terminal rich's own, caption and all; piped, the table and then
its caption as plain lines, each whole and from the first column (rich centres a caption under its table and
wraps it to the table's width, which breaks a sentence in two for a script or a file)."""

from __future__ import annotations

from typing import Any

from rich.console import Console
from rich.table import Table

__all__ = ["show_table"]


def show_table(console: Console, table: Table) -> None:
    caption: Any = table.caption
    if console.is_terminal or not caption:
        console.print(table)
        return
    table.caption = None
    console.print(table)
    for line in str(caption).splitlines():
        console.print(line, soft_wrap=True)
