"""The cascade controller's C update (hpsctl/core/_kernel.c's Cascade) against its Python (`_update` and the parts'
own methods): the same bits, tick by tick, and the same state left in the parts.

Each case drives a compiled cascade and a Python one (the kernel taken away) with the same random ticks: rolls and
rates from calm to far past every limit, NaN, infinities and signed zeros, the mixer's cuts, re-engages, gain and
setpoint changes and reads of the parts between ticks (which hand the state back to Python and load it again)."""

from __future__ import annotations

import math
import random
from collections.abc import Callable
from dataclasses import astuple
from typing import Any

import pytest

from hpsctl.core import kernel
from hpsctl.core.control import CascadeController, Deadband, RatePid
from hpsctl.core.control.controller import ControlOutput
from hpsctl.core.control.lift_lag import LiftLagInverse
from hpsctl.core.control.pid import Notch
from hpsctl.core.control.schedule import GainScale
from hpsctl.core.fin_lift import WagnerLag

pytestmark = pytest.mark.skipif(kernel.compiled is None, reason="the station's C kernel is not built here")

DT = 0.02
ODD = (math.nan, math.inf, -math.inf, 0.0, -0.0, 1e308, -1e308, 5e-324)


def _bits(x: object) -> object:
    """A float's bits (float.hex: a zero's sign too), anything else as it is. Any NaN is a NaN: which of two NaNs an
    addition keeps is the compiler's choice (x86 keeps the first operand's sign, and C may swap the operands), and
    the station never sends one (Station._shape)."""
    return x.hex() if isinstance(x, float) else x


def _state(c: CascadeController) -> dict[str, object]:
    """Every number of the cascade's parts, as bits."""
    parts: dict[str, Any] = {"inner": c.inner, "deadband": c.deadband, "reference": c.reference}
    if c.inner.notch is not None:
        parts["notch"] = c.inner.notch
    if c.lift_lag is not None:
        parts["lag"] = c.lift_lag
    out: dict[str, object] = {}
    for name, part in parts.items():
        for key, value in vars(part).items():
            if isinstance(value, (list, tuple)):
                value = tuple(_bits(v) for v in value)
            elif isinstance(value, (Notch, WagnerLag)) or value is None:
                continue
            out[f"{name}.{key}"] = _bits(value)
    return out


def _build(case: dict[str, Any]) -> CascadeController:
    limit = case["kp"] * 30.0 + case["ff"] * 30.0 if case["limit"] is None else case["limit"]
    notch = Notch.design(2.0, 1.0, DT) if case["notch"] else None
    pid = RatePid(kp=case["kp"], ki=case["ki"], kd=0.01, ff=case["ff"], i_limit_deg=6.0, d_cutoff_hz=8.0, dt_s=DT,
                  output_limit_deg=limit, rate_cutoff_hz=case["rate_cutoff"], notch=notch,
                  handover_s=case["handover"])
    band = Deadband(2.0, 0.5, settle_ticks=case["settle"], allowance_deg=case["allowance"],
                    inside_gain=case["inside"])
    lag = None
    if case["lag"] is not None:
        lag = LiftLagInverse((WagnerLag(0.165, 0.091), WagnerLag(0.335, 0.6)), speed_m_s=0.5, dt_s=DT,
                             limit_deg=limit, damping_arm_m=1.12, bandwidth_hz=case["lag"])
    return CascadeController(2.0, 30.0, pid, band, roll_setpoint_deg=0.0, reengage_ramp_dps=case["ramp"],
                             deadband_lead_s=case["lead"], lift_lag=lag, large_error_gain=case["grow"],
                             large_error_deg=8.0)


CASES: list[dict[str, Any]] = [
    {"notch": False, "kp": 0.2, "ff": 0.05, "ki": 0.5, "limit": None, "rate_cutoff": 0.0, "handover": 0.0, "settle": 0,
     "allowance": 0.0, "inside": 0.0, "lag": None, "ramp": 5.0, "lead": 0.0, "grow": 1.0},
    {"notch": True, "kp": 0.3, "ff": 0.05, "ki": 0.8, "limit": None, "rate_cutoff": 6.0, "handover": 0.3, "settle": 10,
     "allowance": 0.5, "inside": 0.25, "lag": None, "ramp": 3.0, "lead": 0.3, "grow": 1.5},
    {"notch": False, "kp": 0.25, "ff": 0.05, "ki": 0.0, "limit": 8.0, "rate_cutoff": 4.0, "handover": 0.5, "settle": 5,
     "allowance": 0.2, "inside": 0.0, "lag": 0.0, "ramp": 10.0, "lead": 0.2, "grow": 2.0},
    {"notch": True, "kp": 0.4, "ff": 0.1, "ki": 1.2, "limit": 12.0, "rate_cutoff": 10.0, "handover": 0.0, "settle": 25,
     "allowance": 0.0, "inside": 0.4, "lag": 1.5, "ramp": 2.0, "lead": 0.0, "grow": 1.2},
]


def _value(rng: random.Random) -> float:
    """A roll or rate: mostly a hull's, sometimes far beyond any limit, now and then not a number at all."""
    pick = rng.random()
    if pick < 0.6:
        return rng.gauss(0.0, 3.0)
    if pick < 0.9:
        return rng.uniform(-200.0, 200.0)
    return rng.choice(ODD)


Call = Callable[[CascadeController], object]


def _between(rng: random.Random, script: dict[str, float]) -> list[Call]:
    """Now and then a call between ticks: a re-engage, new gains, a new setpoint, a read of a part."""
    pick = rng.random()
    if pick < 0.01:
        delta, roll, rate = _value(rng), _value(rng), _value(rng)
        return [lambda c: c.reset(delta, roll, rate)]
    if pick < 0.02:
        scale = GainScale(rng.uniform(0.5, 2.0), rng.uniform(0.5, 2.0), rng.choice((None, rng.uniform(0.2, 2.0))))
        return [lambda c: c.set_gain_scale(scale)]
    if pick < 0.03:
        setpoint = script["setpoint"] = rng.uniform(-10.0, 10.0)
        return [lambda c: c.set_roll_setpoint(setpoint)]
    if pick < 0.04:
        return [lambda c: c.inner.integral_deg]  # a read: the state handed back to Python, loaded again
    return []


def _tick(roll: float, rate: float, cut: tuple[bool, bool] | None) -> list[Call]:
    """An update, and the mixer's cuts after it (None: none told)."""
    calls: list[Call] = [lambda c: c.update(roll, rate)]
    if cut is not None:
        calls.append(lambda c: c.set_saturation(*cut))
    return calls


def _episode(rng: random.Random, script: dict[str, float]) -> list[list[Call]]:
    """A run of ticks: wild values, a calm hull (the band settles and lets go), a decaying step, or a hold on the
    output limit exactly (a large error from rest: the raw output is -(kp + ff) 30, the limit of CASES 0 and 1)."""
    mode, sp = rng.random(), script["setpoint"]
    if mode < 0.1:
        side = rng.choice((1.0, -1.0))
        hold = [[lambda c: c.set_gain_scale(GainScale(1.0, 1.0)), lambda c: c.reset(0.0, 0.0, 0.0)]]
        return hold + [_tick(side * 100.0, 0.0, None) for _ in range(5)]
    ticks = []
    length, amplitude = rng.randint(20, 80), rng.uniform(-6.0, 6.0)
    for i in range(length):
        if mode < 0.35:
            roll, rate = _value(rng), _value(rng)
        elif mode < 0.7:
            roll, rate = sp + rng.gauss(0.0, 0.3), rng.gauss(0.0, 0.5)
        else:
            roll, rate = sp + amplitude * (1.0 - i / length), -amplitude / (length * DT) + rng.gauss(0.0, 0.2)
        cut = (rng.random() < 0.2, rng.random() < 0.2) if rng.random() < 0.8 else None
        ticks.append(_between(rng, script) + _tick(roll, rate, cut))
    return ticks


def _outcome(c: CascadeController, call: Callable[[CascadeController], object]) -> object:
    try:
        out = call(c)
    except (ZeroDivisionError, ValueError) as e:
        return type(e)
    return tuple(_bits(v) for v in astuple(out)) if isinstance(out, ControlOutput) else _bits(out)


@pytest.mark.parametrize("case", range(len(CASES)))
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_the_compiled_cascade_gives_the_python_s_bits_tick_by_tick(case: int, seed: int) -> None:
    compiled, python = _build(CASES[case]), _build(CASES[case])
    python._k = None
    assert compiled._k is not None
    rng = random.Random(seed * 100 + case)
    start = _value(rng)
    for c in (compiled, python):
        c.reset(0.0, start, 0.0)
    script = {"setpoint": 0.0}
    tick = 0
    while tick < 4000:
        for calls in _episode(rng, script):
            tick += 1
            for call in calls:
                assert _outcome(compiled, call) == _outcome(python, call), f"tick {tick}"
        assert _state(compiled) == _state(python), f"tick {tick}"
    assert _state(compiled) == _state(python)


def test_a_zero_large_error_span_and_a_zero_tick_raise_as_the_python_does() -> None:
    for broken in ("large_error_deg", "dt_s"):
        pair = [_build(CASES[1]), _build(CASES[1])]
        pair[1]._k = None
        for c in pair:
            if broken == "dt_s":
                c.inner.dt_s = 0.0
            else:
                c.large_error_deg = 0.0
            with pytest.raises(ZeroDivisionError):
                c.update(5.0, 1.0)
