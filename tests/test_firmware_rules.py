"""The simulated board's firmware rules against the shared board-rule vectors."""

from __future__ import annotations

from typing import Any

from hpsctl.sim.firmware import FirmwareCore, seq_newer


def test_board_rule_vectors(vectors: dict[str, Any]) -> None:
    for case in vectors["board_rules"]:
        key = bytes.fromhex(case["key_hex"]) if case["key_hex"] else None
        core = FirmwareCore(case["fin_limit_cdeg"], case["failsafe_ms"] * 1000, key,
                            case.get("session_nonce", 0))
        for step in case["steps"]:
            now = step["t_ms"] * 1000
            if "override" in step:
                core.set_override(step["override"])
            core.poll(now)
            outcome = "override" if step.get("override") else None
            if step["hex"] is not None:
                r = core.on_frame(bytes.fromhex(step["hex"]), now)
                outcome = "applied" if r.applied else r.reason
                if "max_frame_bytes" in step:
                    assert r.max_frame_bytes == step["max_frame_bytes"]
            elif outcome is None:
                outcome = "failsafe" if core.failsafe else "none"
            where = f"{case['name']} @ {step['t_ms']} ms"
            assert outcome == step["outcome"], where
            assert [core.port_cdeg, core.starboard_cdeg] == step["fins"], where


def test_serial_number_arithmetic() -> None:
    assert seq_newer(1, 0) and seq_newer(0, 0xFFFF) and seq_newer(0x7FFF, 0)
    assert not seq_newer(0, 0) and not seq_newer(0x8000, 0) and not seq_newer(0xFFFF, 0)
