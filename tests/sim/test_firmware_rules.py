"""The simulated board's firmware rules (hpsctl.sim.firmware) against the shared board-rule vectors.

The firmware's host tests (firmware/test/test_core.cpp) run the same cases on the C++ CommandGate.
"""

from __future__ import annotations

from typing import Any

import pytest

from hpsctl.sim import kernel
from hpsctl.sim.firmware import FirmwareCore, Reply


@pytest.mark.parametrize("pure", [False, True])
def test_board_rule_vectors(vectors: dict[str, Any], pure: bool, monkeypatch: pytest.MonkeyPatch) -> None:
    """Both ways the firmware reads a COMMAND: the compiled kernel's (an unsigned, whole one) and protocol.decode."""
    if pure:
        monkeypatch.setattr(kernel, "compiled", None)
    elif kernel.compiled is None:
        pytest.skip("the simulator's C kernel is not built here")
    assert len(vectors["board_rules"]) >= 6
    seen_outcomes = set()
    for case in vectors["board_rules"]:
        key = bytes.fromhex(case["key_hex"]) if case["key_hex"] else None
        core = FirmwareCore(fin_limit_cdeg=case["fin_limit_cdeg"], failsafe_us=case["failsafe_ms"] * 1000, key=key,
                            session_nonce=case["session_nonce"], key_error=case.get("key_error", False))
        assert (core._plain_command is None) == pure
        timeout_us = case.get("session_timeout_ms", 0) * 1000
        for step in case["steps"]:
            now = step["t_ms"] * 1000
            where = f"{case['name']} @ {step['t_ms']} ms"
            if "override" in step:
                core.set_override(step["override"])
            ended = core.poll(now, session_timeout_us=timeout_us)
            reply, busy = Reply.NONE, False
            if step["hex"] is not None:
                r = core.on_frame(bytes.fromhex(step["hex"]), now, step.get("origin", 0))
                outcome, reply, busy = r.name, r.reply, r.busy
                if "max_frame_bytes" in step:
                    assert r.max_frame_bytes == step["max_frame_bytes"], where
            elif step.get("end_session"):
                core.end_session()
                outcome = "session ended"
            else:
                outcome = ("session ended" if ended else "failsafe" if core.failsafe
                           else "override" if core.override else "none")
            seen_outcomes.add(outcome)
            assert outcome == step["outcome"], where
            assert [core.port_cdeg, core.starboard_cdeg] == step["fins"], where
            assert reply.value == step.get("reply", "none"), where
            assert busy == step.get("busy", False), where
            checks = {"refusal": core.refusal.name.lower(), "rejected": core.rejected, "crc_errors": core.crc_errors,
                      "session": core.session, "failsafe": core.failsafe, "last_counter": core.last_counter,
                      "applied": core.applied_counter, "challenge": core.challenge}
            for name, value in checks.items():
                if name in step:
                    assert value == step[name], f"{where}: {name}"
    # every rule of docs/protocol.md's table has a vector
    assert {"applied", "closed", "opened", "hello only", "override", "crc", "truncated", "oversize",
            "unknown_type", "version", "not a host frame", "auth", "stale", "no_session", "range", "failsafe",
            "session ended"} <= seen_outcomes
