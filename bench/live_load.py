"""Live-capture load: N WebSocket headset sessions streaming 60 Hz hand frames on loopback.

Starts the real server (``ardemo.server.runner.LiveServer``, the code ``ardemo serve`` runs) in a
subprocess with a fresh dataset, connects ``--sessions`` clients written from ``docs/protocol.md``
that each say hello, open a take (unless ``--no-record``) and offer one hand frame every 1/60 s for
``--seconds``: the hand of a synthetic demonstration of reach3, push or pick_place (``--hand demo``,
what a headset emits for the task) or, as before 2026-12-17, a blob of random joints circling in
front of the robot (``--hand blob``). Like the headset page,
a client skips a frame while its oldest unanswered frame is older than ``--window-ms`` (150) or
``--max-in-flight`` (32) are unanswered; the table also counts the frames due while 3 or more
were unanswered, which the page's rule until 2026-12-17 (at most 3 unanswered) skipped. Each
reply is matched to its frame by ``seq``. Prints frames offered / sent / skipped / unanswered,
the p50 / p99 / max frame -> reply latency, the CPU the server and the client used, and
the RSS of the server and its workers over the stream (sampled every 30 s; growth = end of the
stream - start, before the takes are finalized).

Where a skipped frame comes from: the slowest replies and the skipped frames by time and
session; for each skip, which sessions were slow just before it (one session: its connection;
those of one worker: that worker; all: the event loop, the client or the machine); the server's
own stall log (``ardemo.server.stalls``: every process holding its GIL or not running for more
than ``HOLD_MS`` with ``--stall-watch``, which sets ``ARDEMO_STALL_WATCH_MS``, off by default
because the watcher itself costs the server latency; slow garbage collections always); the load
client's own event-loop holds; major page faults of the server and of the client; and two
witnesses of the machine: a probe process that only sleeps and the CPU time the hypervisor stole.

``--servers K`` streams into K independent servers at once (session i into server i % K; their CPU,
RSS and page faults summed): with ``--processes 0`` each is one process owning its headsets'
sockets, an estimate of what a server whose worker processes answered their own connections
would cost (the live server does not do that: a headset in a capture worker crosses the server
process twice a frame).

``--baseline-src DIR`` runs the same sweep, in this process and the same conditions, against the
server of another source tree (e.g. an export of ``main``: ``git archive main | tar -x -C DIR``)
and prints the ratios (this tree / baseline): on a shared machine absolute figures drift, ratios
from one run hold better.

Goal on a 2-core machine: 16 sessions, 0 skipped, p99 <= 20 ms, memory flat.

    .venv/bin/python bench/live_load.py [--sessions 16] [--seconds 20] [--sweep 4,8,12,16,20,24] [--baseline-src DIR]
    .venv/bin/python bench/live_load.py --probe-only --seconds 600   # the machine's own stalls, nothing else running
"""

from __future__ import annotations

import argparse
import asyncio
import functools
import gc
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
from pathlib import Path
from typing import Any

import numpy as np
import websockets
from rich.console import Console
from rich.table import Table

HZ = 60.0
TARGET_P99_MS = 20.0
WINDOW_MS = 150.0  # the page's rule: a frame is skipped when the oldest unanswered one is older than this
MAX_IN_FLIGHT = 32  # the page's cap on unanswered frames (a guard; at 60 Hz the window binds first)
OLD_MAX_IN_FLIGHT = 3  # the page's rule before 2026-12-17: at most 3 frames unanswered (50 ms at 60 Hz)
RSS_EVERY_S = 30.0
SLOW_MS = 50.0  # replies slower than this are listed with their time and session (where stalls come from)
TICK = os.sysconf("SC_CLK_TCK")

SERVER_CODE = """
import sys
from pathlib import Path
if float(sys.argv[3]) > 0:
    sys.setswitchinterval(float(sys.argv[3]))
from ardemo.server.config import ServeConfig
from ardemo.server.runner import LiveServer
kw = {} if int(sys.argv[4]) < 0 else {"ik_processes": int(sys.argv[4])}  # < 0: the server's default
srv = LiveServer(ServeConfig(dataset=Path(sys.argv[1]), task="reach3", port=0, ros_tcp_port=None, ik_workers=int(sys.argv[2]), **kw))
srv.serve_forever(lambda info: print("PORT", info.port, flush=True))
"""


def _tree_sum(pid: int, value) -> float:
    """Sum of ``value(fields)`` over a process and all its descendants (the capture workers);
    ``fields`` = the /proc/PID/stat fields after the command name (state, ppid, ...)."""
    stats: dict[int, tuple[int, float]] = {}
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            fields = (d / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        stats[int(d.name)] = (int(fields[1]), value(fields))
    total, todo = 0.0, [pid]
    while todo:
        p = todo.pop()
        total += stats.get(p, (0, 0.0))[1]
        todo.extend(c for c, (ppid, _) in stats.items() if ppid == p)
    return total


def cpu_seconds(pid: int) -> float:
    """utime + stime (s) of a process and all its descendants (the capture workers), from /proc."""
    return _tree_sum(pid, lambda f: (int(f[11]) + int(f[12])) / TICK)


def major_faults(pid: int) -> int:
    """Major page faults (pages read back from disk: with no swap, evicted code and file pages)
    of a process and all its descendants, from /proc. A process that takes one stalls for the
    disk read, milliseconds to tens of milliseconds."""
    return int(_tree_sum(pid, lambda f: int(f[9])))


def cpu_pressure_us() -> int | None:
    """Total µs some task waited for a CPU (Linux PSI), None where the kernel has no PSI."""
    try:
        line = Path("/proc/pressure/cpu").read_text().splitlines()[0]
        return int(line.rsplit("total=", 1)[1])
    except (OSError, IndexError, ValueError):
        return None


HANDS = ("demo", "blob")
DEMO_TASKS = ("reach3", "push", "pick_place")


@functools.lru_cache(maxsize=None)
def frame_payloads(session: int, hand: str = "demo") -> tuple[str, ...]:
    """One cycle of frame messages for a session, with a ``{seq}``/``{t}`` to fill in.

    ``demo``: the hand frames of a synthetic demonstration (``ardemo.demonstrator``: what a
    headset emits for a task, tracking dropouts included; session i plays task i % 3 from seed
    500 + i), moved into the headset frame of the server's default calibration, played forwards
    and back. ``blob``: the bench's hand before 2026-12-17, 25 random joints circling 0.6 m in
    front of the robot (reached: 0.01 mm median error; ~25 % more IK time per frame than the
    demonstrations), not a person's hand."""
    if hand == "blob":
        return tuple(_blob_payloads(session, int(HZ * 8)))
    from ardemo.demonstrator import DemonstratorConfig, sample_and_synthesize
    from ardemo.hands.calibration import default_headset_calibration
    from ardemo.transforms import mat_to_quat, quat_mul

    demo = sample_and_synthesize(DEMO_TASKS[session % len(DEMO_TASKS)], 500 + session, DemonstratorConfig())
    T = np.linalg.inv(default_headset_calibration().T_base_headset) @ np.asarray(demo.calibration)  # demo headset -> default headset
    q_T = mat_to_quat(T[:3, :3])
    order = list(range(len(demo.frames))) + list(range(len(demo.frames) - 2, 0, -1))
    cache: dict[int, str] = {}
    for k in set(order):
        f = demo.frames[k]
        if not f.tracked:
            cache[k] = '{"type":"frame","seq":%d,"t":%.6f,"hand":{"handedness":"right","tracked":false}}'
            continue
        pos = f.positions @ T[:3, :3].T + T[:3, 3]
        quat = quat_mul(np.broadcast_to(q_T, (len(pos), 4)), f.orientations)  # w, x, y, z
        rows = [[round(float(v), 5) for v in p] + [round(float(v), 6) for v in (q[1], q[2], q[3], q[0])] for p, q in zip(pos, quat)]
        hand_json = json.dumps({"handedness": "right", "tracked": True, "joints": rows}, separators=(",", ":"))
        cache[k] = '{"type":"frame","seq":%d,"t":%.6f,"hand":' + hand_json + "}"
    return tuple(cache[k] for k in order)


def _blob_payloads(session: int, n: int) -> list[str]:
    """The ``blob`` hand (see :func:`frame_payloads`)."""
    rng = np.random.default_rng(session)
    base = rng.normal(0.0, 0.025, (25, 3)) + [0.0, 0.0, 0.08]
    out = []
    for i in range(n):
        a = 2 * np.pi * i / (HZ * 4.0) + session
        c = np.array([0.08 * np.cos(a), 0.70 + 0.06 * np.sin(2 * a), -0.40 + 0.05 * np.sin(a)])
        pos = c + base
        pinch = 0.05 if (i // 120) % 2 == 0 else 0.005
        pos[4] = c + [pinch / 2, 0, 0]
        pos[9] = c - [pinch / 2, 0, 0]
        rows = [[round(float(v), 5) for v in p] + [0.0, 0.0, 0.0, 1.0] for p in pos]
        hand = json.dumps({"handedness": "right", "tracked": True, "joints": rows}, separators=(",", ":"))
        out.append('{"type":"frame","seq":%d,"t":%.6f,"hand":' + hand + "}")
    return out


FEEDBACK_PREFIX = '{"type":"feedback","seq":'


def feedback_seq(raw: str) -> int | None:
    """The ``seq`` of a feedback reply read off its first bytes (the server writes ``type`` and
    ``seq`` first), None for any other message (then the client parses it as JSON): the client
    reads ~1,000 replies a second and should cost what a headset's page costs, not the server's
    cores (json.loads of a whole reply is most of a naive client's CPU)."""
    if not raw.startswith(FEEDBACK_PREFIX):
        return None
    end = raw.find(",", len(FEEDBACK_PREFIX))
    try:
        return int(raw[len(FEEDBACK_PREFIX):end])
    except ValueError:
        return None


def reply_server_ms(raw: str) -> float:
    """The reply's ``server_ms`` (the server's own time for the frame), NaN when absent."""
    i = raw.rfind('"server_ms":')
    if i < 0:
        return float("nan")
    j = i + len('"server_ms":')
    end = min((k for k in (raw.find(",", j), raw.find("}", j)) if k >= 0), default=len(raw))
    try:
        return float(raw[j:end])
    except ValueError:
        return float("nan")


def run_client(main) -> Any:
    """Run the load client on uvloop when installed (a cheaper event loop, as a real headset's
    would be: the server should get the cores), else on asyncio's."""
    try:
        import uvloop
    except ImportError:
        return asyncio.run(main)
    with asyncio.Runner(loop_factory=uvloop.new_event_loop) as runner:
        return runner.run(main)


def rss_mib(pid: int) -> float:
    """Resident memory (MiB) of a process and its descendants (the capture workers)."""
    total = 0.0
    kids: dict[int, list[int]] = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                ppid = int((d / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except OSError:
                continue
            kids.setdefault(ppid, []).append(int(d.name))
    todo = [pid]
    while todo:
        p = todo.pop()
        try:
            for line in Path(f"/proc/{p}/status").read_text().splitlines():
                if line.startswith("VmRSS"):
                    total += int(line.split()[1]) / 1024
        except OSError:
            pass
        todo.extend(kids.get(p, []))
    return total


async def run_session(url: str, idx: int, seconds: float, record: bool, start: "Start", result: dict, max_in_flight: int, window_ms: float,
                      hand: str = "demo") -> None:
    payloads = frame_payloads(idx, hand)
    sent: dict[int, float] = {}
    lat: list[float] = []
    sent_at: list[float] = []  # s into the stream each answered frame was sent (same order as lat)
    server_ms: list[float] = []
    errors = 0
    skipped = 0
    lost = 0  # answered out of order: a later frame's reply came first
    slow: list[tuple[float, int, float, float]] = []  # (s into the stream, session, latency ms, server ms) over SLOW_MS
    skip_at: list[float] = []  # s into the stream of each skipped frame
    skips: list[tuple[float, int]] = []  # (s into the stream, session) of each skipped frame
    n_frames = int(seconds * HZ)
    # per frame due: frames unanswered, ms since the oldest of them was sent (arrays: no objects
    # for the client's garbage collector to walk; a list of 576,000 tuples held its loop ~0.1 s)
    ahead_n = np.zeros(n_frames, dtype=np.int16)
    ahead_ms = np.zeros(n_frames, dtype=np.float32)
    stream_t0 = 0.0
    async with websockets.connect(url, max_size=None, ping_interval=None, open_timeout=120) as ws:
        await ws.send(json.dumps({"type": "hello", "protocol": 1, "client": "headset", "device": f"bench-{idx}"}))
        welcome = json.loads(await ws.recv())
        assert welcome["type"] == "welcome", welcome
        # Warm-up (not measured): the session's first, cold IK solve and a second of stream.
        for i in range(60):
            await ws.send(payloads[i] % (i, i / HZ))
            while json.loads(await ws.recv())["type"] != "feedback":
                pass
        if record:
            await ws.send(json.dumps({"type": "record", "action": "start"}))
            while json.loads(await ws.recv())["type"] != "record_state":
                pass
        done_sending = asyncio.Event()

        async def receiver() -> None:
            nonlocal errors, lost
            while True:
                try:
                    raw = await asyncio.wait_for(ws.recv(), timeout=3.0 if done_sending.is_set() else 30.0)
                except asyncio.TimeoutError:
                    return
                now = time.perf_counter()
                seq = feedback_seq(raw)
                if seq is None:
                    m = json.loads(raw)
                    if m["type"] == "error":
                        errors += 1
                    if m["type"] != "feedback":
                        continue
                    seq = m["seq"]
                t0 = sent.pop(seq - 60, None)
                if t0 is not None:
                    lat.append(now - t0)
                    sent_at.append(t0 - stream_t0)
                    server_ms.append(reply_server_ms(raw))
                    if now - t0 > SLOW_MS / 1000.0:
                        slow.append((t0 - stream_t0, idx, 1000.0 * (now - t0), server_ms[-1]))
                if sent and min(sent) < seq - 60:  # answered out of order = lost
                    for k in [k for k in sent if k < seq - 60]:
                        sent.pop(k)
                        lost += 1
                if done_sending.is_set() and not sent:
                    return

        rx = asyncio.create_task(receiver())
        start_at = await start.ready()
        stream_t0 = start_at
        # Headsets are not phase-locked: each session starts at its own phase of the 60 Hz grid.
        t_start = time.perf_counter() + (idx * 0.381966 % 1.0) / HZ
        for i in range(n_frames):
            due = t_start + i / HZ
            delay = due - time.perf_counter()
            if delay > 0:
                await asyncio.sleep(delay)
            now = time.perf_counter()
            oldest_ms = 1e3 * (now - next(iter(sent.values()))) if sent else 0.0
            ahead_n[i], ahead_ms[i] = len(sent), oldest_ms
            if len(sent) >= max_in_flight or (window_ms > 0 and oldest_ms > window_ms):  # the page's rule
                skipped += 1
                skip_at.append(time.perf_counter() - stream_t0)
                skips.append((skip_at[-1], idx))
                continue
            msg = payloads[(i + 60) % len(payloads)] % (i + 60, 1.0 + i / HZ)
            sent[i] = time.perf_counter()
            await ws.send(msg)
        done_sending.set()
        start.streamed()
        await rx
        if record:
            await ws.send(json.dumps({"type": "record", "action": "stop"}))
            try:
                while json.loads(await asyncio.wait_for(ws.recv(), 10))["type"] != "record_state":
                    pass
            except asyncio.TimeoutError:
                pass
    result.update(offered=n_frames, sent=n_frames - skipped, skipped=skipped, answered=len(lat), dropped=len(sent) + lost, latencies=lat, sent_at=sent_at, server_ms=server_ms,
                  errors=errors, slow=slow, skip_at=skip_at, skips=skips, ahead_n=ahead_n, ahead_ms=ahead_ms)


class Start:
    """Every session streams from one moment, once all have connected and warmed up (session
    construction, worker processes starting, the first IK solves are not measured)."""

    def __init__(self, n: int, on_start=None, on_streamed=None) -> None:
        self.n, self.waiting, self.on_start, self.on_streamed = n, 0, on_start, on_streamed
        self.event = asyncio.Event()
        self.at = 0.0

    async def ready(self) -> float:
        self.waiting += 1
        if self.waiting == self.n:
            await asyncio.sleep(1.0)  # let the server settle (flushes, GC) after the warm-up
            gc.collect()
            gc.freeze()  # the client's set-up heap stays out of its collections during the stream
            self.at = time.perf_counter() + 0.2
            if self.on_start is not None:
                self.on_start(self.at)
            self.event.set()
        await self.event.wait()
        return self.at

    def streamed(self) -> None:
        """The first session has sent its last frame (all stream for the same time from one
        start): the end of the measured stream, before any take is stopped and finalized."""
        if self.on_streamed is not None:
            self.on_streamed()
            self.on_streamed = None


async def load(urls: list[str], sessions: int, seconds: float, record: bool, max_in_flight: int, window_ms: float, hand: str = "demo",
               on_start=None, on_streamed=None) -> list[dict]:
    """Session i streams to ``urls[i % len(urls)]`` (one server, or ``--servers K`` of them)."""
    results = [dict() for _ in range(sessions)]
    start = Start(sessions, on_start, on_streamed)
    holds: list[tuple[float, float]] = []
    watch = asyncio.create_task(watch_client_loop(holds))
    await asyncio.gather(*(run_session(urls[i % len(urls)], i, seconds, record, start, results[i], max_in_flight, window_ms, hand) for i in range(sessions)))
    watch.cancel()
    results[0]["holds"] = [(t - start.at, ms) for t, ms in holds if start.at and t >= start.at]
    return results


async def watch_client_loop(holds: list[tuple[float, float]]) -> None:
    """(perf_counter time, ms) of every wake-up of a 5-ms sleeper on the client's own event loop
    more than HOLD_MS late: a stalled load client delays its sends and its reading of replies, and
    then skips frames that the server answered in time."""
    last = time.perf_counter()
    while True:
        await asyncio.sleep(0.005)
        now = time.perf_counter()
        if now - last - 0.005 > HOLD_MS / 1e3:
            holds.append((last, 1e3 * (now - last - 0.005)))
        last = now


PROBE_CODE = """
import sys, time
limit = float(sys.argv[1]) / 1000.0
last = time.perf_counter()
while True:
    time.sleep(0.002)
    now = time.perf_counter()
    if now - last > limit:
        print(f"{time.time() - (now - last):.3f} {1000.0 * (now - last):.1f}", flush=True)
    last = now
"""
HOLD_MS = 20.0
"""A server process (event loop or capture worker) held this long is listed (its own log)."""
PROBE_MS = 20.0
"""A wake-up of the probe process later than this counts as a machine stall."""


def start_probe() -> subprocess.Popen:
    """A process that only sleeps 2 ms at a time and reports every wake-up more than PROBE_MS
    late: on a 2-core machine that is ~35 % busy, a sleeper is woken within a millisecond or two
    unless the whole machine stalls (the hypervisor, the kernel), so its stalls tell skipped
    frames the server caused from those the machine did."""
    return subprocess.Popen([sys.executable, "-c", PROBE_CODE, str(PROBE_MS)], stdout=subprocess.PIPE, text=True)


def stop_probe(probe: subprocess.Popen, t0: float, t1: float) -> list[tuple[float, float]]:
    """(s into the stream, ms late) of the probe's stalls between unix times t0 and t1."""
    probe.kill()
    out, _ = probe.communicate()
    stalls = []
    for line in out.splitlines():
        try:
            at, ms = (float(x) for x in line.split())
        except ValueError:
            continue
        if t0 <= at <= t1:
            stalls.append((at - t0, ms))
    return stalls


def steal_ms() -> list[float]:
    """Per CPU, the time (ms) the hypervisor has run something else while this VM's CPU wanted
    to run (/proc/stat ``steal``): a process that stalls with no visible cause on this machine
    often sat on a stolen CPU."""
    out = []
    with open("/proc/stat") as f:
        for line in f:
            if line.startswith("cpu") and line[3].isdigit():
                out.append(float(line.split()[8]) * 1000.0 / TICK)
    return out


class StealSampler(threading.Thread):
    """Samples :func:`steal_ms` every 0.1 s; ``events`` = (unix time, CPU, ms stolen since the
    previous sample) for every increase."""

    def __init__(self) -> None:
        super().__init__(daemon=True)
        self.events: list[tuple[float, int, float]] = []
        self._done = threading.Event()

    def run(self) -> None:
        prev = steal_ms()
        while not self._done.wait(0.1):
            now = steal_ms()
            t = time.time()
            self.events += [(t, cpu, b - a) for cpu, (a, b) in enumerate(zip(prev, now)) if b > a]
            prev = now

    def stop(self) -> list[tuple[float, int, float]]:
        self._done.set()
        self.join()
        return self.events


class FaultSampler(threading.Thread):
    """Samples :func:`major_faults` of the server (and its workers) and of this load client every
    0.5 s; ``events`` = (unix time, "server" or "client", faults since the previous sample)."""

    def __init__(self, server_pids: list[int]) -> None:
        super().__init__(daemon=True)
        self.pids = {"server": list(server_pids), "client": [os.getpid()]}
        self.events: list[tuple[float, str, int]] = []
        self._done = threading.Event()

    def run(self) -> None:
        prev = {k: sum(map(major_faults, p)) for k, p in self.pids.items()}
        while not self._done.wait(0.5):
            t = time.time()
            for k, p in self.pids.items():
                n = sum(map(major_faults, p))
                if n > prev[k]:
                    self.events.append((t, k, n - prev[k]))
                prev[k] = n

    def stop(self) -> list[tuple[float, str, int]]:
        self._done.set()
        self.join()
        return self.events


STALL_RE = re.compile(r"stall at unix ([0-9.]+): pid (\d+)(?: \(([^)]*)\))?: (.*?)([0-9.]+) ms")


def server_stalls(ds: str, t0: float, t1: float) -> list[tuple[float, str, float]]:
    """(s into the stream, what, ms) of every stall the server's processes logged between unix
    times t0 and t1 (``ardemo.server.stalls``: holds and slow garbage collections)."""
    out = []
    try:
        text = Path(ds[: -len("/ds")] + "/server.log").read_text(errors="replace")
    except OSError:
        return out
    for m in STALL_RE.finditer(text):
        at = float(m.group(1))
        if t0 <= at <= t1:
            what = (m.group(3) or f"pid {m.group(2)}") + (" gc" if "garbage" in m.group(4) else "")
            out.append((at - t0, what, float(m.group(5))))
    return out


def start_server(workers: int, switch: float, processes: int, src: str | None = None, stall_watch: bool = False) -> tuple[subprocess.Popen, int, str]:
    ds = tempfile.mkdtemp(prefix="ardemo-bench-") + "/ds"
    env = dict(os.environ)
    if src:
        env["PYTHONPATH"] = str(Path(src) / "src") + os.pathsep + env.get("PYTHONPATH", "")
    env.pop("ARDEMO_STALL_WATCH_MS", None)
    if stall_watch:
        env["ARDEMO_STALL_WATCH_MS"] = str(HOLD_MS)  # the server's processes log their own holds (ardemo.server.stalls)
    log = open(ds[: -len("/ds")] + "/server.log", "w")
    proc = subprocess.Popen([sys.executable, "-c", SERVER_CODE, ds, str(workers), str(switch), str(processes)], stdout=subprocess.PIPE, stderr=log, text=True, env=env)
    log.close()
    line = proc.stdout.readline()
    if not line.startswith("PORT"):
        proc.kill()
        raise SystemExit(f"the server did not start: {line!r}")
    return proc, int(line.split()[1]), ds


def one_run(sessions: int, seconds: float, record: bool, workers: int, switch: float = 0.0, processes: int = -1, src: str | None = None,
            max_in_flight: int = MAX_IN_FLIGHT, window_ms: float = WINDOW_MS, hand: str = "demo", stall_watch: bool = False,
            keep: bool = False, servers: int = 1) -> dict:
    """One stream of ``sessions`` headsets into ``servers`` independent servers (session i into
    server i % servers; CPU, RSS and page faults are summed over them and their workers)."""
    started: list[tuple[subprocess.Popen, int, str]] = []
    try:
        for _ in range(servers):
            started.append(start_server(workers, switch, processes, src, stall_watch))
    except BaseException:
        for proc, _, _ in started:
            proc.kill()
        raise
    pids = [proc.pid for proc, _, _ in started]
    ports = [port for _, port, _ in started]
    datasets = [ds for _, _, ds in started]

    def cpu_all() -> float:
        return sum(map(cpu_seconds, pids))

    def rss_all() -> float:
        return sum(map(rss_mib, pids))

    try:
        urls = [f"ws://127.0.0.1:{port}/ws" for port in ports]
        marks: dict[str, float] = {}

        rss_samples: list[float] = []
        measuring = threading.Event()

        def sample_rss() -> None:  # RSS of the server and its workers, every RSS_EVERY_S while streaming
            if not measuring.wait(600.0):  # set when every session streams (on_start)
                return
            while measuring.is_set():
                rss_samples.append(rss_all())
                stop_at = time.monotonic() + RSS_EVERY_S
                while measuring.is_set() and time.monotonic() < stop_at:
                    time.sleep(0.2)

        sampler = threading.Thread(target=sample_rss, daemon=True)
        sampler.start()

        def on_start(at: float) -> None:  # at: perf_counter time the stream starts
            marks["placement"] = {i: (f"server {k} " if servers > 1 else "") + where for k, port in enumerate(ports) for i, where in placement(port).items()}
            marks.update(unix0=time.time() + at - time.perf_counter(), cpu0=cpu_all(), wall0=time.perf_counter(), mine0=time.process_time(), psi0=cpu_pressure_us() or 0, rss0=rss_all())
            measuring.set()

        def on_streamed() -> None:  # RSS while every take is still open (finalizing takes reads them)
            marks["rss_streamed"] = rss_all()

        probe = start_probe()
        stealer = StealSampler()
        stealer.start()
        faulter = FaultSampler(pids)
        faulter.start()
        try:
            res = run_client(load(urls, sessions, seconds, record, max_in_flight, window_ms, hand, on_start, on_streamed))
        finally:
            t0 = marks.get("unix0", 0.0)
            stalls = stop_probe(probe, t0, t0 + seconds)
            stolen = [(t - t0, cpu, ms) for t, cpu, ms in stealer.stop() if t0 <= t <= t0 + seconds]
            faults = [(t - t0, who, n) for t, who, n in faulter.stop() if t0 <= t <= t0 + seconds + 0.5]
        measuring.clear()
        cpu1, wall1, mine1, psi1 = cpu_all(), time.perf_counter(), time.process_time(), cpu_pressure_us()
        rss1 = rss_all()
        cpu0, wall0, mine0, psi0 = marks["cpu0"], marks["wall0"], marks["mine0"], marks["psi0"]
    finally:
        for proc, _, _ in started:
            proc.send_signal(signal.SIGINT)
        for proc, _, _ in started:
            try:
                proc.wait(30)
            except subprocess.TimeoutExpired:
                proc.kill()
    lat = np.concatenate([np.asarray(r["latencies"]) for r in res]) * 1000.0 if res else np.zeros(0)
    ahead_n = np.concatenate([r["ahead_n"] for r in res]) if res else np.zeros(0)
    ahead_ms = np.concatenate([r["ahead_ms"] for r in res]) if res else np.zeros(0)
    result = {
        "sessions": sessions,
        "seconds": seconds,
        "offered": sum(r["offered"] for r in res),
        "sent": sum(r["sent"] for r in res),
        "skipped": sum(r["skipped"] for r in res),
        "rss_growth": marks["rss_streamed"] - marks["rss0"],
        "rss": [marks["rss0"], *rss_samples[1:], marks["rss_streamed"]],
        "rss_after_stop": rss1,
        "answered": sum(r["answered"] for r in res),
        "dropped": sum(r["dropped"] for r in res),
        "errors": sum(r["errors"] for r in res),
        "p50": float(np.percentile(lat, 50)) if len(lat) else float("nan"),
        "p99": float(np.percentile(lat, 99)) if len(lat) else float("nan"),
        "max": float(lat.max()) if len(lat) else float("nan"),
        "server_p99": float(np.nanpercentile(np.concatenate([np.asarray(r["server_ms"]) for r in res]), 99)) if len(lat) else float("nan"),
        "server_cpu": 100.0 * (cpu1 - cpu0) / (wall1 - wall0),
        "client_cpu": 100.0 * (mine1 - mine0) / (wall1 - wall0),
        "cpu_ms_per_frame": 1000.0 * (cpu1 - cpu0) / max(1, sum(r["answered"] for r in res)),
        "cpu_stall": float("nan") if psi0 is None or psi1 is None else 100.0 * (psi1 - psi0) / 1e6 / (wall1 - wall0),
        "dataset": datasets[0],
        "datasets": datasets,
        "servers": servers,
        "started_unix": marks["unix0"],
        "machine_stalls": stalls,
        "stolen": stolen,
        "faults": faults,
        "server_stalls": sorted(x for ds in datasets for x in server_stalls(ds, marks["unix0"], marks["unix0"] + seconds)),
        "client_holds": sorted(x for r in res for x in r.get("holds", [])),
        "per_session": [(r["sent_at"], r["latencies"]) for r in res],
        "placement": marks.get("placement", {}),
        "slow": sorted(x for r in res for x in r["slow"]),
        "skip_at": sorted(x for r in res for x in r["skip_at"]),
        "skips": sorted(x for r in res for x in r["skips"]),
        # frames due while OLD_MAX_IN_FLIGHT or more were unanswered: what the old 3-frame rule would
        # have skipped (an estimate when the window is wider: frames it skips are not sent, so fewer
        # are in flight after them), and those due with the oldest unanswered older than 50/100/150 ms
        "old_rule_skips": int(np.sum(ahead_n >= OLD_MAX_IN_FLIGHT)),
        "older_than": {ms: int(np.sum(ahead_ms > ms)) for ms in (50.0, 100.0, 150.0)},
        "window_ms": window_ms,
        "max_in_flight": max_in_flight,
    }
    if not keep:  # a 10-minute run at 16 headsets leaves ~0.5 GB of takes
        for ds in datasets:
            shutil.rmtree(ds[: -len("/ds")], ignore_errors=True)
        result["dataset"] = None
    return result


def outliers(r: dict, top: int = 8) -> str:
    """The slowest replies (when into the stream, which session, latency, the server's own share)
    and when frames were skipped, in 1-s windows: a stall that hits every session at once is the
    machine or a shared process; one session alone is its worker or its take."""
    lines = [f"  stream started at unix time {r['started_unix']:.1f} (times below are seconds after it)"]
    worst = sorted(r["slow"], key=lambda x: -x[2])[:top]
    if worst:
        lines.append(f"  slowest replies (over {SLOW_MS:g} ms: {len(r['slow'])}): " + "; ".join(
            f"t={t:.1f} s session {i} {lat:.0f} ms (server {sm:.1f} ms)" for t, i, lat, sm in worst))
    if r["skip_at"]:
        windows: dict[int, int] = {}
        for t in r["skip_at"]:
            windows[int(t)] = windows.get(int(t), 0) + 1
        busiest = sorted(windows.items(), key=lambda kv: -kv[1])[:top]
        lines.append("  skipped frames by second into the stream: " + ", ".join(f"{w} s: {n}" for w, n in sorted(busiest)))
        near = sum(1 for t in r["skip_at"] if any(abs(t - st) < 0.5 for st, _ in r["machine_stalls"]))
        lines.append(f"  of the {len(r['skip_at'])} skipped frames, {near} fall within 0.5 s of a machine stall")
    if r["stolen"]:
        total = sum(ms for _, _, ms in r["stolen"])
        if r["skip_at"]:
            near = sum(1 for t in r["skip_at"] if any(abs(t - st) < 0.5 for st, _, _ in r["stolen"]))
            lines.append(f"  of the {len(r['skip_at'])} skipped frames, {near} fall within 0.5 s of CPU time stolen by the hypervisor")
        lines.append(f"  CPU time stolen by the hypervisor during the stream: {total:.0f} ms in {len(r['stolen'])} samples; largest: "
                     + ", ".join(f"t={t:.1f} s cpu{c} {ms:.0f} ms" for t, c, ms in sorted(sorted(r["stolen"], key=lambda x: -x[2])[:top])))
    if r.get("faults"):
        for who in ("server", "client"):
            ev = [(t, n) for t, w, n in r["faults"] if w == who]
            if ev:
                line = f"  major page faults of the {who}{' and its workers' if who == 'server' else ''}: {sum(n for _, n in ev)} in {len(ev)} half-seconds: " + ", ".join(f"t={t:.1f} s {n}" for t, n in ev[:top])
                if r["skip_at"]:
                    near = sum(1 for t in r["skip_at"] if any(-0.6 < ft - t < 1.1 for ft, _ in ev))
                    line += f"; {near} of the skipped frames fall within a second of one"
                lines.append(line)
    for key, name in (("server_stalls", "server processes held (their own log)"), ("client_holds", "load client's event loop held")):
        ev = r.get(key) or []
        if not ev:
            continue
        ms_of = (lambda e: e[-1])
        worst_ev = sorted(ev, key=lambda e: -ms_of(e))[:top]
        line = f"  {name} over {HOLD_MS:g} ms: {len(ev)}; worst: " + ", ".join(
            f"t={e[0]:.1f} s {e[1] + ' ' if len(e) == 3 else ''}{ms_of(e):.0f} ms" for e in sorted(worst_ev))
        if r["skip_at"]:
            near = sum(1 for t in r["skip_at"] if any(e[0] - 0.05 <= t <= e[0] + ms_of(e) / 1e3 + 0.1 for e in ev))
            line += f"; {near} of the {len(r['skip_at'])} skipped frames follow one"
        lines.append(line)
    for t, idx in skip_events(r.get("skips") or [])[:top]:
        lines.append(f"  skip at t={t:.2f} s (session {idx}): " + skip_context(r, t))
    if r["machine_stalls"]:
        worst_stalls = sorted(r["machine_stalls"], key=lambda x: -x[1])[:top]
        lines.append(f"  machine stalls (a sleeping probe process woken over {PROBE_MS:g} ms late): {len(r['machine_stalls'])}; worst: "
                     + ", ".join(f"t={t:.1f} s {ms:.0f} ms" for t, ms in sorted(worst_stalls)))
    return "\n".join(lines) if len(lines) > 1 else ""


def placement(port: int) -> dict[int, str]:
    """Session index -> where the server runs its IK (``server`` / ``worker N``), from
    ``GET /api/state`` (each bench headset says hello as device ``bench-<index>``)."""
    try:
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/state", timeout=10) as r:
            state = json.loads(r.read())
    except (OSError, ValueError):
        return {}
    return {int(h["device"].split("-")[1]): h.get("process", "?") for h in state.get("headsets", []) if str(h.get("device", "")).startswith("bench-")}


def skip_events(skips: list[tuple[float, int]]) -> list[tuple[float, int]]:
    """The first skip of each burst (skips less than 0.2 s apart are one event)."""
    out: list[tuple[float, int]] = []
    for t, idx in skips:
        if not out or t - out[-1][0] > 0.2:
            out.append((t, idx))
    return out


def skip_context(r: dict, t: float) -> str:
    """How slow each process's sessions were just before a skip at ``t``: per process (``server``
    or ``worker N``), the worst and median of each session's worst latency of the frames it sent
    in the 0.12 s before (one session alone: its connection or its take; one worker's: that
    worker; all: the event loop, the client or the machine)."""
    worst = []
    for idx, (sent_at, lat) in enumerate(r["per_session"]):
        a = np.asarray(sent_at)
        m = (a >= t - 0.12) & (a <= t)
        if m.any():
            worst.append((1e3 * float(np.max(np.asarray(lat)[m])), idx))
    where = r.get("placement") or {}
    groups: dict[str, list[tuple[float, int]]] = {}
    for ms, i in worst:
        groups.setdefault(where.get(i, "sessions"), []).append((ms, i))
    return "; ".join(f"{name} (sessions {','.join(str(i) for _, i in sorted(g, key=lambda x: x[1]))}): "
                     f"worst {max(g)[0]:.0f} ms, median {float(np.median([ms for ms, _ in g])):.0f} ms"
                     for name, g in sorted(groups.items()))


def _row(r: dict) -> list[str]:
    return [
        str(r["sessions"]), str(r["offered"]), str(r["skipped"]), str(r["old_rule_skips"]), str(r["dropped"]), f"{r['p50']:.2f}", f"{r['p99']:.2f}", f"{r['max']:.1f}",
        f"{r['server_cpu']:.0f}", f"{r['cpu_ms_per_frame']:.2f}", f"{r['client_cpu']:.0f}", f"{r['rss_growth']:+.0f}", f"{r['cpu_stall']:.0f}",
    ]


def holds(r: dict) -> bool:
    return r["skipped"] == 0 and r["dropped"] == 0 and r["errors"] == 0 and r["p99"] <= TARGET_P99_MS


def probe_only(seconds: float) -> None:
    """The machine's own stalls, with nothing of ardemo running: the probe alone for ``seconds``.
    A stall longer than the page's window (``WINDOW_MS``; before 2026-12-17 ``OLD_MAX_IN_FLIGHT``
    frames at 60 Hz) skips a frame of any server, so this is the floor under the 10-minute goal on
    this machine."""
    probe = start_probe()
    t0 = time.time()
    time.sleep(seconds)
    stalls = stop_probe(probe, t0, t0 + seconds)
    old_ms = 1e3 * OLD_MAX_IN_FLIGHT / HZ
    worst = ", ".join(f"t={at:.1f} s {ms:.0f} ms" for at, ms in sorted(stalls, key=lambda x: -x[1])[:8])
    print(f"probe alone for {seconds:g} s: {len(stalls)} stalls over {PROBE_MS:g} ms, {sum(ms > old_ms for _, ms in stalls)} over {old_ms:.0f} ms "
          f"(the old rule: {OLD_MAX_IN_FLIGHT} unanswered frames at 60 Hz), {sum(ms > WINDOW_MS for _, ms in stalls)} over the page's {WINDOW_MS:g} ms window; "
          f"worst: {worst or 'none'}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sessions", type=int, default=16)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--sweep", type=str, default="", help="comma-separated session counts to run one after another (e.g. 4,8,12,16,20,24)")
    ap.add_argument("--no-record", action="store_true", help="stream without recording takes")
    ap.add_argument("--workers", type=int, default=0, help="server IK threads (ServeConfig.ik_workers; 0 = on the event loop)")
    ap.add_argument("--processes", type=int, default=-1, help="capture worker processes (ServeConfig.ik_processes); -1 = the server's default")
    ap.add_argument("--servers", type=int, default=1,
                    help="independent servers, session i streaming to server i %% K (with --processes 0: one process per server, each owning its sockets; "
                         "what a server whose workers answer their own connections would cost)")
    ap.add_argument("--max-in-flight", type=int, default=MAX_IN_FLIGHT, help=f"frames a client leaves unanswered before it skips one (the page: {MAX_IN_FLIGHT}; before 2026-12-17: {OLD_MAX_IN_FLIGHT})")
    ap.add_argument("--window-ms", type=float, default=WINDOW_MS, help=f"a client skips a frame while its oldest unanswered one is older than this (the page: {WINDOW_MS:g}; 0 = no time rule, the old page)")
    ap.add_argument("--hand", choices=HANDS, default="demo",
                    help="the frames: a synthetic demonstration's hand (default) or the blob of random joints the bench used before 2026-12-17")
    ap.add_argument("--keep", action="store_true", help="keep each run's dataset and server log (a temporary folder, printed); deleted by default")
    ap.add_argument("--stall-watch", action="store_true",
                    help="turn on the server's hold watcher (ARDEMO_STALL_WATCH_MS: a thread per process waking every 5 ms) to name the process of each stall; "
                         "it costs the server latency (16 headsets, 60 s: p99 21-82 ms with it, 12-13 ms without), so it is off by default")
    ap.add_argument("--switch-interval", type=float, default=0.0, help="sys.setswitchinterval of the server process (s); 0 = Python's default")
    ap.add_argument("--baseline-src", type=str, default="", help="source tree of a baseline server (its src/ goes first on PYTHONPATH); ratios are printed")
    ap.add_argument("--probe-only", action="store_true", help="run only the sleeping probe for --seconds (no server, no load): how often this machine stalls by itself")
    args = ap.parse_args()
    if args.probe_only:
        probe_only(args.seconds)
        return
    counts = [int(x) for x in args.sweep.split(",") if x.strip()] or [args.sessions]
    if args.servers < 1 or any(n < args.servers for n in counts):
        raise SystemExit(f"--servers must be from 1 to the number of sessions, not {args.servers}.")
    console = Console(width=200)
    cols = ("sessions", "offered", "skipped", f"old rule ({OLD_MAX_IN_FLIGHT})", "unanswered", "p50 ms", "p99 ms", "max ms", "server CPU %", "CPU ms/frame", "client CPU %", "RSS growth MiB", "CPU stall %")
    trees = [("this tree", None)] + ([("baseline", args.baseline_src)] if args.baseline_src else [])
    results: dict[str, list[dict]] = {name: [] for name, _ in trees}
    for n in counts:
        for name, src in trees:  # interleaved, so both see the same machine load
            results[name].append(one_run(n, args.seconds, not args.no_record, args.workers, args.switch_interval, args.processes, src, args.max_in_flight, args.window_ms, args.hand, args.stall_watch, args.keep, args.servers))
            r = results[name][-1]
            console.print(f"[dim]{name}: N={n} skipped {r['skipped']} p99 {r['p99']:.1f} ms CPU {r['cpu_ms_per_frame']:.2f} ms/frame stall {r['cpu_stall']:.0f} %; "
                          f"frames due with {OLD_MAX_IN_FLIGHT}+ unanswered (the old rule's skips) {r['old_rule_skips']}, with the oldest unanswered older than "
                          + ", ".join(f"{ms:g} ms: {k}" for ms, k in r["older_than"].items()) + "[/dim]")
            rss = r["rss"]
            console.print(f"[dim]{name}: N={n} RSS of server + workers: {rss[0]:.0f} MiB at the start, {rss[-1]:.0f} MiB at the end of the stream, "
                          f"{r['rss_after_stop']:.0f} MiB after the takes were finalized "
                          f"(min {min(rss):.0f}, max {max(rss):.0f}; {len(rss)} samples, every {RSS_EVERY_S:g} s: {' '.join(f'{x:.0f}' for x in rss)})[/dim]")
            if r["dataset"]:
                kept = ", ".join(str(Path(ds).parent) for ds in r["datasets"])
                console.print(f"[dim]{name}: N={n} dataset and server log kept in {kept}[/dim]")
            if outliers(r):
                console.print(f"[dim]{name}: N={n}\n{outliers(r)}[/dim]")
    split = f" {args.servers} servers," if args.servers > 1 else ""
    for name, _ in trees:
        rule = f"skip beyond {args.max_in_flight} unanswered" + (f" or the oldest older than {args.window_ms:g} ms" if args.window_ms > 0 else "")
        table = Table(title=f"{name}: 60 Hz hand frames on loopback, {args.seconds:g} s per run, record={'no' if args.no_record else 'yes'}, hand={args.hand},{split} {os.cpu_count()} CPUs, {rule}")
        for col in (*cols, "holds"):
            table.add_column(col, justify="right")
        for r in results[name]:
            table.add_row(*_row(r), "yes" if holds(r) else "no")
        console.print(table)
        largest = max([r["sessions"] for r in results[name] if holds(r)], default=0)
        console.print(f"{name}: largest N that held (0 skipped, p99 <= {TARGET_P99_MS:g} ms): {largest or 'none'}")
    if args.baseline_src:
        table = Table(title="ratios, this tree / baseline (same machine, interleaved runs)")
        for col in ("sessions", "skipped", "p99", "CPU ms/frame", "server CPU"):
            table.add_column(col, justify="right")
        for a, b in zip(results["this tree"], results["baseline"]):
            def ratio(k: str) -> str:
                return f"{a[k] / b[k]:.2f}" if b[k] else ("1.00" if not a[k] else "inf")
            table.add_row(str(a["sessions"]), f"{a['skipped']} / {b['skipped']}", ratio("p99"), ratio("cpu_ms_per_frame"), ratio("server_cpu"))
        console.print(table)
    console.print("CPU stall % = share of the time some task on this machine waited for a CPU (Linux PSI); "
                  "well above 0, other work competed with the server and latencies say more about the machine than the server.")


if __name__ == "__main__":
    main()
