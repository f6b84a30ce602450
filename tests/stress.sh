#!/usr/bin/env bash
# The README's test command, RUNS times in a row (3 by default), on a machine kept busy: one CPU hog per
# core, and a process that keeps opening and closing pseudo-terminals and sockets (so that a test that
# counts on a pty name or a port staying free, or on an idle machine's timing, fails here).
#   tests/stress.sh            from the repository's root (it cds there itself)
#   RUNS=5 tests/stress.sh
# Exits non-zero at the first run that fails.
set -uo pipefail
cd "$(dirname "$0")/.."
RUNS=${RUNS:-3}
pids=()
cleanup() { kill "${pids[@]}" 2>/dev/null; wait 2>/dev/null; }
trap cleanup EXIT

for _ in $(seq 1 "$(nproc)"); do
    (while :; do :; done) &
    pids+=($!)
done
python3 - <<'CHURN' &
import os, pty, random, socket, time
rng = random.Random(1)
held = []
while True:
    kind = rng.random()
    try:
        if kind < 0.4:
            held.append(("pty", pty.openpty()))
        elif kind < 0.7:
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind(("127.0.0.1", 0))
            held.append(("sock", s))
        else:
            s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            s.bind(("127.0.0.1", 0))
            s.listen()
            held.append(("sock", s))
    except OSError:
        pass
    while len(held) > 20 or (held and rng.random() < 0.4):
        what, h = held.pop(rng.randrange(len(held)))
        if what == "pty":
            os.close(h[0]); os.close(h[1])
        else:
            h.close()
    time.sleep(rng.uniform(0.0, 0.02))
CHURN
pids+=($!)

for run in $(seq 1 "$RUNS"); do
    echo "== stress run $run of $RUNS (load: $(nproc) CPU hogs, pty and socket churn)"
    start=$(date +%s)
    python3 -m venv .venv && .venv/bin/pip install -q -e '.[test]' && .venv/bin/python -m pytest
    rc=$?
    echo "== stress run $run: exit $rc after $(( $(date +%s) - start )) s"
    [ $rc -eq 0 ] || exit $rc
done
echo "== all $RUNS stress runs passed"
