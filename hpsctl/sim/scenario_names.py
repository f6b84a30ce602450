"""The simulator's scenarios by name, with what each plays: data only, so that the command line lists them
without importing the config and the simulator (each command's start, docs/benchmarks.md "Start-up")."""

__all__ = ["BENCH_SCENARIO_NAMES", "DESCRIPTIONS"]

DESCRIPTIONS = {
    "calm": "cruising at vehicle.speed_m_s on the power that holds it: its small steady propeller torque, "
            "random moments and sensor noise",
    "cruise": "gliding at vehicle.speed_m_s, the pilot starts pedalling at the power that holds it "
              "(sim.prop_torque_at_s): the propeller's torque from the power actually needed",
    "prop-torque": "as cruise (the name the bench and earlier logs use)",
    "sprint": "cruising at vehicle.speed_m_s, the pilot steps up to sim.pilot_power_w: the torque steps and "
              "the hull speeds up",
    "push-off": "from rest, the pilot pedals at sim.pilot_power_w: full torque before the fins have any speed",
    "initial-roll": "released from a rolled attitude, cruising",
    "list": "a centre of gravity off the centreline (the thesis's, before ballast): a steady heel, cruising",
    "course": "a 25 m pool's course, cruising: 20 s straight, a 180 deg turn to starboard in 25 s, back",
    "coast": "coast-down test: gliding from vehicle.speed_m_s with the pilot still (no power, no torque)",
    "decay": "roll decay test: held at initial_roll_deg in still water, released (fins neutral)",
    "incline": "inclining test: in still water, a known weight moved across the hull (a steady heel)",
}

# `hpsctl bench control --scenario`'s choices: hpsctl/commands/bench.py's SCENARIOS, by name (a test checks).
BENCH_SCENARIO_NAMES = ("push-off", "cruise", "sprint", "turn", "initial-roll", "initial-roll-no-ramp", "noise", "list",
                        "sprint-degraded", "initial-roll-degraded", "noise-degraded")
