"""Every benchmark runs, seconds long, so that an API change breaks it here and not in front of a reader.

No figure is asserted (speed is measured in benchmarks/, not here): only that each benchmark finishes with
exit 0 and prints its machine line and its figures; and that a failure in a benchmark, in any thread, exits
non-zero instead of printing numbers it did not measure.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from tests.conftest import ROOT

BENCH = ROOT / "benchmarks"

SMOKE = {
    "tick_compute.py": (["--ticks", "300"], "per tick: median"),
    "loop_lateness.py": (["--seconds", "0.3"], "dashboard, 0.1 ms switch: lateness p50"),
    "link_throughput.py": (["--mb", "0.05", "--blocks", "2", "--seconds", "0.5"], "round trip over loopback UDP"),
    "replay_speed.py": (["--minutes", "0.05", "--runs", "1"], "max_command_diff_deg 0"),
    "read_log_speed.py": (["--minutes", "0.05", "--runs", "1"], "read_log / pandas.read_csv"),
    "memory.py": (["--durations", "0.5,1"], "peak RSS"),
    "fast_speed.py": (["--seconds", "1", "--runs", "1"], "real time on CPU"),
    "fast_instructions.py": (["--seconds", "1", "--no-valgrind"], "the run without valgrind"),
    "sim_kernel.py": (["--calls", "200", "--rounds", "1"], "python: RollPlant.step (4.8 ms) CPU"),
    "startup.py": (["--runs", "1"], "imported: numpy"),
    "idle_cpu.py": (["--seconds", "0.5", "--runs", "1"], "log on: CPU"),
    "log_writer.py": (["--seconds", "0.3", "--kills", "1"], "kill -9: rows lost"),
    "foxglove_lateness.py": (["--rate", "100", "--seconds", "0.5", "--rounds", "1"], "client that never reads"),
    "study_speed.py": (["--", "--scenario", "list", "--speeds", "0.5", "--seeds", "1", "--duration", "5"],
                       "the same byte for byte"),
    "udp_flood.py": (["--seconds", "1.5", "--rounds", "1", "--kinds", "no flood,forged IMU"], "forged IMU: skipped"),
}


def test_every_benchmark_has_a_smoke_run() -> None:
    scripts = {p.name for p in BENCH.glob("*.py")} - {"machine.py", "harness.py", "proc_tree.py"}  # their helpers
    assert scripts == set(SMOKE)


@pytest.mark.parametrize("script", sorted(SMOKE))
def test_benchmark_smoke_run(script: str) -> None:
    args, needle = SMOKE[script]
    if script == "link_throughput.py":
        pytest.importorskip("pymavlink")  # the bench extra; the test extra installs it too
    if script == "udp_flood.py" and (sys.platform != "linux" or os.geteuid() != 0):
        pytest.skip("spoofs the board's address with a raw socket: root on Linux")
    if script == "sim_kernel.py":
        from hpsctl.sim import kernel

        if kernel.compiled is None:
            pytest.skip("the simulator's C kernel is not built here")
    if script == "study_speed.py" and sys.platform != "linux":
        pytest.skip("counts the pool's processes as their subreaper (prctl)")
    if script == "log_writer.py" and sys.platform != "linux":
        pytest.skip("counts the writer thread's wake-ups in /proc")
    r = subprocess.run([sys.executable, str(BENCH / script), *args], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    assert r.stdout.startswith("machine: ") and needle in r.stdout, r.stdout
    # an exception in another thread (a reader, a pool's) leaves the exit code 0: its traceback is the sign
    assert "Traceback" not in r.stdout + r.stderr, r.stdout + r.stderr


def test_a_benchmark_alternates_with_another_hpsctl_and_refuses_a_folder_without_one(tmp_path: Path) -> None:
    r = subprocess.run([sys.executable, str(BENCH / "startup.py"), "--runs", "1", "--against", str(ROOT)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "--json (this): CPU" in r.stdout and f"--json (against {ROOT}): CPU" in r.stdout, r.stdout
    r = subprocess.run([sys.executable, str(BENCH / "startup.py"), "--runs", "1", "--against", str(tmp_path)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode != 0 and "no hpsctl package" in r.stderr and ": CPU" not in r.stdout


def _snippet(code: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True, timeout=60,
                          cwd=BENCH)


def test_an_exception_in_a_benchmark_thread_exits_non_zero_before_any_figure() -> None:
    r = _snippet("""
        import threading, time
        from harness import start
        start()
        drawer = threading.Thread(target=lambda: 1 / 0, name="drawer")
        drawer.start()
        drawer.join()  # the thread's excepthook has run by now, however busy the machine
        print("figures")
    """)
    assert r.returncode != 0 and "figures" not in r.stdout
    assert "ZeroDivisionError" in r.stderr and "drawer" in r.stderr


def test_a_failed_child_process_fails_the_benchmark() -> None:
    r = _snippet("""
        import sys
        from harness import child, start
        start()
        child([sys.executable, "-c", "raise SystemExit(3)"])
        print("figures")
    """)
    assert r.returncode != 0 and "figures" not in r.stdout and "exited 3" in r.stderr


def test_a_control_loop_error_fails_the_lateness_benchmark(tmp_path: object) -> None:
    """The loop keeps its error for its caller: the benchmark must raise it, not report the ticks before it."""
    r = _snippet("""
        import sys
        sys.argv = ["loop_lateness.py"]
        import loop_lateness
        from hpsctl.core.station import Station
        def broken(self, t_s):
            raise RuntimeError("station broke")
        Station.tick = broken
        loop_lateness.run(100.0, 0.2, True)
        print("figures")
    """)
    assert r.returncode != 0 and "figures" not in r.stdout and "station broke" in r.stderr


def test_the_slowest_tests_are_collected_first(request: pytest.FixtureRequest) -> None:
    """conftest.SLOW_FIRST names tests that exist, and they come first in each worker's share of this session
    (what worksteal hands a worker first: n // workers of what is left, in order), dealt in turn."""
    from tests.conftest import SLOW_FIRST, _slow_rank

    for prefix in SLOW_FIRST:
        path, _, name = prefix.partition("::")
        assert (ROOT / path).exists() and f"def {name.partition('[')[0]}" in (ROOT / path).read_text(), prefix
    items = request.session.items
    workers = int(getattr(request.config, "workerinput", {}).get("workercount", 1))
    shares, left = [], list(items)
    for w in range(workers):
        shares.append(left[:len(left) // (workers - w)])
        del left[:len(shares[-1])]
    slow = [sum(_slow_rank(i) < len(SLOW_FIRST) for i in share) for share in shares]
    assert sum(slow) == sum(_slow_rank(i) < len(SLOW_FIRST) for i in items) and max(slow) - min(slow) <= 1, slow
    for share in shares:
        ranks = [_slow_rank(item) for item in share]
        assert ranks == sorted(ranks)
