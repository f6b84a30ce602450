"""typer's parameter coercion for the plain values hpsctl's options take, without importing pydantic.

typer (0.29) converts every parameter a command is given, its defaults included, through a pydantic
`TypeAdapter` it builds for that parameter: importing pydantic and building the adapters of `run`'s options
was about a third of a `run --fast --json` start (docs/benchmarks.md). hpsctl's options are all plain: a
number in a range, a string, an enum choice, a path, or a list of those. For a value whose result is
certain (a number written as plain digits inside its range, a string, a choice or a path, which typer's
own adapters hand to the same `coerce_cli_choice` and `coerce_cli_path` used here, a path as a `Path`),
this module gives that result directly. Anything else, an error above all, is decided by typer's own
adapter, built then: so every message and every edge case (`1e3`, `nan`, a number out of range, a bad
choice) stays typer's. `tests/test_perf.py` compares both on every parameter of every command.

`install` does nothing on a typer without these internals (older or newer than 0.29's layout).
"""

from __future__ import annotations

from collections.abc import Callable
from enum import Enum
from pathlib import Path
from typing import Any

try:
    from typer import _coercion, _param_types, core
except ImportError:  # pragma: no cover - another typer: its own coercion runs unchanged
    _coercion = None  # type: ignore[assignment]

Leaf = Callable[[Any, Any, Any], Any]
"""(value, param, ctx) -> the coerced value; raises `_Unsure` (or anything) to leave it to typer."""


class _Unsure(Exception):
    """The value is not one this module is certain about: typer's own adapter decides it."""


def _in_range(value: float, lo: float | None, hi: float | None) -> bool:
    return (lo is None or value >= lo) and (hi is None or value <= hi)


def _digits(text: str, most: int) -> bool:
    """Plain ASCII digits, 1 to `most` of them, no leading zero but for 0 itself."""
    return (0 < len(text) <= most and text.isascii() and text.isdigit()
            and (text[0] != "0" or len(text) == 1))


def plain_number(text: str, *, fraction: bool) -> bool:
    """`-12`, `0`, and with `fraction` `3.25`: numbers that int() or float() and pydantic read alike."""
    body = text[1:] if text.startswith("-") else text
    whole, dot, part = body.partition(".") if fraction else (body, "", "")
    if dot and not (0 < len(part) <= 15 and part.isascii() and part.isdigit()):
        return False
    return _digits(whole, 15 if fraction else 18)


def _number_leaf(kind: type, info: Any) -> Leaf | None:
    if info.clamp:
        return None
    lo, hi = info.min, info.max
    fraction = kind is float

    def leaf(value: Any, param: Any, ctx: Any) -> Any:
        if type(value) is str and plain_number(value, fraction=fraction):
            number = kind(value)
        elif type(value) is kind:
            number = value
        else:
            raise _Unsure
        if not _in_range(number, lo, hi):
            raise _Unsure
        return number

    return leaf


def _str_leaf(value: Any, param: Any, ctx: Any) -> Any:
    if type(value) is not str:
        raise _Unsure
    return value


def _bool_leaf(value: Any, param: Any, ctx: Any) -> Any:
    if type(value) is not bool:
        raise _Unsure
    return value


def _unsure(value: Any, param: Any, ctx: Any) -> Any:
    raise _Unsure


def _leaf(annotation: Any, info: Any) -> Leaf | None:
    if info.parser is not None or getattr(info, "click_type", None) is not None:
        return None
    if isinstance(annotation, type) and issubclass(annotation, Enum):
        choices = list(annotation)
        case_sensitive = info.case_sensitive

        def choice(value: Any, param: Any, ctx: Any) -> Any:
            return _param_types.coerce_cli_choice(value, choices=choices, case_sensitive=case_sensitive, ctx=ctx)

        return choice
    if annotation is int or annotation is float:
        return _number_leaf(annotation, info)
    if annotation is str:
        return _str_leaf
    if annotation is bool:
        return _bool_leaf
    if annotation is Path:

        def path(value: Any, param: Any, ctx: Any) -> Any:
            # typer's coerce_cli_path makes a Path of a str through a pydantic adapter: given the Path, it
            # goes on to its checks (exists, dir_okay and the rest) without one
            if type(value) is str and value and "\x00" not in value:
                value = Path(value)
            elif not isinstance(value, Path):
                raise _Unsure
            return _param_types.coerce_cli_path(value, info, path_type=Path, param=param, ctx=ctx)

        return path
    return None


def plain_coercion(annotation: Any, info: Any) -> Leaf | None:
    """The direct coercion of a parameter typed `annotation`, or None where typer's adapter must do it."""
    origin = getattr(annotation, "__origin__", None)
    if origin is list:
        (item,) = annotation.__args__
        one = _leaf(item, info)
        if one is None:
            return None

        def many(value: Any, param: Any, ctx: Any) -> Any:
            if not isinstance(value, (list, tuple)):
                raise _Unsure
            return [one(v, param, ctx) for v in value]

        return many
    if origin is not None:
        return None
    return _leaf(annotation, info)


if _coercion is not None:

    class PlainRuntimeParam(_coercion.RuntimeParam):
        """A parameter coerced by `plain_coercion`, typer's adapter built only for what it is unsure of.

        Not a dataclass itself: generating one's methods costs more of the start than all its uses."""

        direct: Leaf
        descriptor: Any

        def __init__(self, *, direct: Leaf, descriptor: Any) -> None:
            super().__init__(parameter_info=descriptor.parameter_info, annotation=descriptor.annotation)
            object.__setattr__(self, "direct", direct)  # frozen, as typer's own
            object.__setattr__(self, "descriptor", descriptor)

        def _coerce_value(self, value: Any, param: Any, ctx: Any) -> Any:
            try:
                return self.direct(value, param, ctx)
            except Exception:  # whatever it is, typer's adapter decides it and says why
                return _coercion.build_runtime_param(self.descriptor)._coerce_value(value, param=param, ctx=ctx)

    def _runtime_param(self: Any) -> Any:
        # typer asks for it before it looks at the value: a None (an option not given) is never coerced, so
        # even a parameter without a direct coercion builds its adapter only once a value needs it
        if self._runtime_param is None:
            descriptor = self.type_descriptor
            direct = None if descriptor.file_annotation is not None else plain_coercion(
                descriptor.validation_annotation, descriptor.parameter_info)
            self._runtime_param = PlainRuntimeParam(direct=_unsure if direct is None else direct,
                                                    descriptor=descriptor)
        return self._runtime_param


def install() -> None:
    """Make typer coerce hpsctl's plain parameters directly (see the module's docstring)."""
    if _coercion is None or not hasattr(core, "_TyperParameter"):
        return
    if not hasattr(core._TyperParameter, "get_runtime_param"):
        return
    core._TyperParameter.get_runtime_param = _runtime_param  # type: ignore[method-assign]
