"""The per-sample and per-tick records whose __init__ is written out (mypyc compiles it, not the one @dataclass
would generate): each takes every field, by the field's name, with its default, and stores each where it belongs."""

from __future__ import annotations

import dataclasses
import inspect
from typing import Any

import pytest

from hpsctl.core.control.controller import ControlOutput
from hpsctl.core.station import Estimate, Received, Tick

RECORDS = (Tick, Estimate, Received, ControlOutput)


@pytest.mark.parametrize("record", RECORDS, ids=lambda r: r.__name__)
def test_a_written_out_init_takes_the_fields_with_their_defaults(record: type[Any]) -> None:
    params = list(inspect.signature(record.__init__).parameters.values())[1:]  # self
    fields = dataclasses.fields(record)
    assert [p.name for p in params] == [f.name for f in fields]
    assert [p.default for p in params] == [inspect.Parameter.empty if f.default is dataclasses.MISSING else f.default
                                           for f in fields]
    kind = inspect.Parameter.KEYWORD_ONLY if any(f.kw_only for f in fields) else inspect.Parameter.POSITIONAL_OR_KEYWORD
    assert {p.kind for p in params} == {kind}


@pytest.mark.parametrize("record", RECORDS, ids=lambda r: r.__name__)
def test_a_written_out_init_stores_each_field_as_its_own(record: type[Any]) -> None:
    values = {f.name: object() for f in dataclasses.fields(record)}  # each field a value of its own
    made = record(**values)
    assert {name: getattr(made, name) for name in values} == values
    assert made == record(**values) and repr(made).startswith(f"{record.__name__}(")  # @dataclass's, still
