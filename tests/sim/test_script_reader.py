"""The simulated board reads its scenario's scripts through ScriptReader: the scenario's own values, always."""

from __future__ import annotations

import math
import random

from hpsctl.runtime.config_file import load_config
from hpsctl.sim.scenario_names import DESCRIPTIONS
from hpsctl.sim.scenarios import Scenario, ScriptReader, make_scenario


def test_a_script_read_by_spans_gives_the_scenario_s_value_at_every_time() -> None:
    """Mutation: a span closed at its end (`<=` for `<`), or its start left open."""
    cfg = load_config()
    rng = random.Random(3)
    scripts = [make_scenario(name, cfg).power_w_from_s for name in DESCRIPTIONS]
    scripts += [make_scenario("course", cfg).rudder_deg_from_s,
                ((2.0, 1.0), (2.0, 3.0), (5.0, -1.0)),  # two changes at one time: the later one holds
                ((5.0, 1.0), (2.0, 7.0)), ((0.0, 4.0),), (), ((-1.0, 2.0), (math.inf, 9.0))]  # out of order too
    for script in scripts:
        reader = ScriptReader(script)
        scenario = Scenario("x", "", power_w_from_s=script)
        times = sorted({t for t, _ in script} | {math.nextafter(t, -math.inf) for t, _ in script if math.isfinite(t)})
        walk = [*times, *(rng.uniform(-3.0, 60.0) for _ in range(300)), *reversed(times), 0.0, -0.0, 1e9]
        for t in walk:  # forwards, at random, backwards: each a lookup where the span may change
            assert reader.at(t) == scenario.power_w(t), (script, t)
