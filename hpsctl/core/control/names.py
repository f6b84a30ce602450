"""The controllers by name, with what each is: data only, so that the command line and the config offer them
without importing the controllers (each command's start, docs/benchmarks.md "Start-up"). `registry` builds each
of these and adds a controller registered later here too."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from typing import overload

ABOUT = {
    "cascade": "hpsctl's",
    "thesis": "the thesis's PID as published",
    "px4-uuv-pd": "PX4's UUV PD",
}


class _Names(Sequence[str]):
    """The names in ABOUT, read when used: a choice made from it sees a controller registered after it was made."""

    @overload
    def __getitem__(self, i: int) -> str: ...

    @overload
    def __getitem__(self, i: slice) -> Sequence[str]: ...

    def __getitem__(self, i: int | slice) -> str | Sequence[str]:
        return list(ABOUT)[i]

    def __len__(self) -> int:
        return len(ABOUT)

    def __iter__(self) -> Iterator[str]:
        return iter(list(ABOUT))

    def __contains__(self, name: object) -> bool:
        return name in ABOUT

    def __repr__(self) -> str:
        return repr(tuple(ABOUT))


CONTROLLER_NAMES: Sequence[str] = _Names()
