"""The control loop's lateness p99 with `run --foxglove` serving a client that never reads, and with the logs.

    python benchmarks/foxglove_lateness.py [--rate HZ] [--seconds S] [--rounds N] [--fifo]

Each round runs `hpsctl run --link sim` on the wall clock six times,
interleaved: without --foxglove, with --foxglove and no client, with a
client that subscribes to every channel and reads everything, with a
client that connects, subscribes to every channel and never reads (its
receive buffer kept small, so that at 1 kHz it stalls the server within
seconds), and (without a server) with the CSV log, then with the CSV log and
`--mcap`. `--fifo` runs them at real-time priority (chrt -f 10), which takes
other processes' load out of the tails. Lateness p99 is the run's own
(`loop_lateness_p99_ms` of --json); each configuration's runs are given as
min / median / max, with the ticks skipped, and for the stalled client how
many runs ended saying the server could not close it (its socket was full).
"""

from __future__ import annotations

import argparse
import json
import re
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from harness import BenchmarkFailed, check, hpsctl, spread, start  # benchmarks/harness.py: run these as scripts
from websockets.client import ClientProtocol
from websockets.frames import Frame, Opcode
from websockets.typing import Subprotocol
from websockets.uri import parse_uri

from hpsctl.log.topics import TOPICS

SUBPROTOCOL = Subprotocol("foxglove.sdk.v1")  # what foxglove-sdk 0.30's server accepts


def subscribe(url: str, *, reads: bool) -> socket.socket:
    """Connect, read serverInfo and advertise, subscribe to every channel; a client that `reads` not, never again."""
    uri = parse_uri(url)
    sock = socket.socket()
    if not reads:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)  # before connect: the window it advertises
    sock.settimeout(30)
    sock.connect((uri.host, uri.port))
    protocol = ClientProtocol(uri, subprotocols=[SUBPROTOCOL])
    protocol.send_request(protocol.connect())
    sock.sendall(b"".join(protocol.data_to_send()))
    texts: list[dict[str, object]] = []
    while len(texts) < 2:
        data = sock.recv(1 << 16)
        check(bool(data), "the server closed the connection before its advertise")
        protocol.receive_data(data)
        texts += [json.loads(bytes(e.data)) for e in protocol.events_received()
                  if isinstance(e, Frame) and e.opcode is Opcode.TEXT]
    channels = texts[1]["channels"]
    check(isinstance(channels, list) and len(channels) == len(TOPICS) - 1, f"advertised: {texts[1]}")
    assert isinstance(channels, list)
    protocol.send_text(json.dumps({"op": "subscribe", "subscriptions": [
        {"id": c["id"], "channelId": c["id"]} for c in channels]}).encode())
    sock.sendall(b"".join(protocol.data_to_send()))
    if reads:  # raw bytes until the server closes: the frames are not decoded, as a viewer's would not cost us
        threading.Thread(target=_read_all, args=(sock,), name="reading-client", daemon=True).start()
    return sock


def _read_all(sock: socket.socket) -> None:
    try:
        while sock.recv(1 << 16):
            pass
    except OSError:  # closed by the run's end
        pass


def one_run(kind: str, argv: list[str], folder: Path) -> dict[str, float]:
    serve = kind in ("server, no client", "client that reads", "client that never reads")
    cmd = [*argv, *(["--foxglove", "127.0.0.1:0"] if serve else [])]
    if kind.startswith("CSV log"):  # a fresh file each run: an existing one would be kept and written beside
        for old in folder.iterdir():
            old.unlink()
        cmd[cmd.index("--no-log"):cmd.index("--no-log") + 1] = ["--log", str(folder / "run.csv")]
        if "MCAP" in kind:
            cmd += ["--mcap", str(folder / "run.mcap")]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert p.stderr is not None
    sock = None
    said = ""
    if serve:
        while (found := re.search(r"serving (ws://\S+) ", said)) is None:
            line = p.stderr.readline()
            check(bool(line), f"the run ended before it served: {said}")
            said += line
        if kind != "server, no client":
            sock = subscribe(found.group(1), reads=kind == "client that reads")
    out, err = p.communicate(timeout=600)
    if sock is not None:
        sock.close()
    if p.returncode != 0:
        raise BenchmarkFailed(f"{' '.join(cmd)} exited {p.returncode}:\n{(said + err)[-3000:]}")
    s = json.loads(out)
    check(s.get("foxglove_error") is None, f"the server failed: {s.get('foxglove_error')}")
    if kind.startswith("client"):
        check(s["foxglove_published"] > 0, "nothing was published to the client")
    return {"p99": s["loop_lateness_p99_ms"], "skipped": s["skipped_ticks"],
            "published": s.get("foxglove_published", 0), "stalled": float("not closed" in err)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rate", type=float, default=1000.0)
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--fifo", action="store_true")
    args = ap.parse_args()
    start()
    prefix = ["chrt", "-f", "10"] if args.fifo else []
    argv = [*prefix, *hpsctl("run", "--link", "sim", "--no-log", "--no-dashboard", "--json", "--rate", f"{args.rate:g}",
                             "--set", "sim.sensor.odr_hz=416", "--duration", f"{args.seconds:g}")]
    kinds = ("no server", "server, no client", "client that reads", "client that never reads", "CSV log",
             "CSV log and MCAP")
    results: dict[str, list[dict[str, float]]] = {k: [] for k in kinds}
    t0 = time.monotonic()
    with tempfile.TemporaryDirectory() as folder:
        for _ in range(args.rounds):
            for kind in kinds:
                results[kind].append(one_run(kind, argv, Path(folder)))
    print(f"{args.rate:g} Hz, {args.seconds:g} s runs, {args.rounds} rounds interleaved"
          f"{', SCHED_FIFO' if args.fifo else ''} ({time.monotonic() - t0:.0f} s)")
    for kind in kinds:
        r = results[kind]
        stalled = sum(int(x["stalled"]) for x in r)
        print(f"  {kind:24s}: lateness p99 {spread([x['p99'] for x in r], '.3f', ' ms')}; skipped ticks "
              f"{spread([x['skipped'] for x in r], '.0f')}" +
              (f"; published {spread([x['published'] for x in r], '.0f')}, stalled the server in {stalled}"
               if kind == "client that never reads" else ""))
    sys.stdout.flush()


if __name__ == "__main__":
    main()
