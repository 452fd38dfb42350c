"""Regression tests of the live server's defects (issue 8 §3), against the real server on 127.0.0.1:
memory back to baseline after many clients, JSON without NaN and a console that keeps its updates
after a ROS-TCP goal, implausible calibrations refused, capture failures as typed error replies
(also across the worker-process boundary), bounded loss on SIGKILL, and an answer or a named
error for every ROS-TCP goal."""

from __future__ import annotations

import asyncio
import json
import multiprocessing as mp
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import httpx
import numpy as np
import pytest
import websockets

from ardemo.dataset import Dataset
from ardemo.hands.calibration import Calibration, default_headset_calibration
from ardemo.server.config import ServeConfig
from ardemo.server.errors import CaptureFailed
from ardemo.server.runner import LiveServer
from test_rostcp import GOALS, SOLUTIONS, TS, Client, T, cmd, frame, goal_bytes
from test_server_protocol import frame_msg, hello, recv_type

pytestmark = pytest.mark.timeout(180)


def rss_mib() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS"):
                return int(line.split()[1]) / 1024
    raise AssertionError("no VmRSS")


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    ds = tmp_path_factory.mktemp("defects") / "ds"
    srv = LiveServer(ServeConfig(dataset=ds, task="reach3", port=0, ros_tcp_port=0, operator="op"))
    srv.start()
    yield srv
    srv.stop()


def unity(port: int) -> Client:
    c = Client(port)
    c.unity_connect()
    return c


async def ws_session(url: str, frames: int = 1) -> None:
    async with websockets.connect(url) as ws:
        await hello(ws)
        for i in range(frames):
            await ws.send(json.dumps(frame_msg(i, i / 60)))
            await recv_type(ws, "feedback")


def test_memory_returns_to_baseline_after_many_connections(server):
    info = server.info
    # warm up: every code path once (a headset session, a ROS-TCP session with a goal)
    asyncio.run(ws_session(info.ws_url, 3))
    c = unity(info.ros_port)
    c.solve([0.6, 0.0, 0.4], [1, 0, 0, 0])
    c.close()
    time.sleep(1.5)
    base = rss_mib()
    for _ in range(150):  # read the handshake and leave
        s = Client(info.ros_port)
        s.handshake()
        s.close()
    for _ in range(15):  # a goal each: a session is built and closed
        c = unity(info.ros_port)
        c.solve([0.6, 0.0, 0.4], [1, 0, 0, 0])
        c.close()

    async def many():
        for _ in range(40):
            await ws_session(info.ws_url, 2)

    asyncio.run(many())
    time.sleep(2.5)  # sessions closed, memory trimmed
    grown = rss_mib() - base
    # before the fix: ~5 MiB per ROS-TCP handshake and ~18 MiB per closed headset session (>1 GiB here)
    assert grown < 80, f"RSS grew {grown:.0f} MiB after 205 clients left"
    assert server.state.factory.built <= 4, server.state.factory.built  # idle IK solvers were reused


def test_state_is_json_without_nan_and_the_console_keeps_its_updates_after_a_ros_goal(server):
    info = server.info

    async def main():
        async with websockets.connect(info.ws_url) as con:
            await hello(con, client="console")
            await recv_type(con, "state")
            c = unity(info.ros_port)
            try:
                c.solve([0.6, 0.0, 0.4], [1, 0, 0, 0])  # its feedback has pinch = NaN (ROS goals carry none)
                async with httpx.AsyncClient(base_url=f"http://127.0.0.1:{info.port}") as http:
                    r = await http.get("/api/state")
                assert r.status_code == 200, r.text
                body = json.loads(r.text)  # strict: json.loads would accept NaN, so check the text too
                assert "NaN" not in r.text and "Infinity" not in r.text
                ros = [x for x in body["ros_clients"] if x["last_feedback"] is not None]
                assert ros and ros[0]["last_feedback"]["pinch"] is None
                # one feedback encoding: x, y, z, w on the wire (identity orientation -> w last)
                q = ros[0]["last_feedback"]["target"]["orientation"]
                assert len(q) == 4 and abs(abs(q[3]) - 1.0) < 0.05, q
                # the console still gets state updates, listing the ROS client
                for _ in range(3):
                    st = await recv_type(con, "state")
                assert any(x["goals"] >= 1 for x in st["ros_clients"])
            finally:
                c.close()

    asyncio.run(main())


def test_implausible_calibration_is_refused_and_the_headset_goes_on(server):
    async def main():
        async with websockets.connect(server.info.ws_url) as ws:
            await hello(ws)
            T = np.array(default_headset_calibration().T_base_headset)
            T[0, 3] = 1e10
            await ws.send(json.dumps({"type": "calibration", "action": "set", "matrix": T.tolist()}))
            err = await recv_type(ws, "error")
            assert err["code"] == "calibration_error" and "100 m" in err["message"]
            await ws.send(json.dumps(frame_msg(0, 0.0)))
            fb = await recv_type(ws, "feedback")
            assert fb["seq"] == 0 and fb["pos_error"] < 0.05  # the old calibration is still in use

    asyncio.run(main())


def _bad_spec():
    from ardemo.server.sessions import SessionSpec

    T = np.array(default_headset_calibration().T_base_headset)
    T[0, 3] = 1e10  # rigid but absurd: the IK's QP finds no solution (mink NoSolutionFound)
    return SessionSpec(task="reach3", source="webxr", calibration=Calibration.from_matrix(T))


def test_a_solver_failure_is_a_typed_error_in_process_and_across_the_worker_boundary(tmp_path):
    from ardemo.server import protocol as P
    from ardemo.server.sessions import LocalSession, SessionFactory
    from ardemo.server.workers import worker_main

    frame0 = P.parse_frame(frame_msg(0, 0.0)).frame
    factory = SessionFactory(None)

    async def local():
        s = await LocalSession.open(factory, _bad_spec(), None)
        with pytest.raises(CaptureFailed, match="NoSolutionFound"):
            await s.step(frame0)
        await s.close()

    asyncio.run(local())
    # the worker loop, over a real pipe: the error arrives pickled, as the same class
    parent, child = mp.Pipe(duplex=True)
    th = threading.Thread(target=worker_main, args=(child, str(tmp_path / "ds")), daemon=True)
    th.start()
    assert parent.recv()[0] == -1  # READY
    parent.send((1, "s", "create", (_bad_spec(),)))
    assert parent.recv()[1] is True
    parent.send((2, "s", "step", (frame0,)))
    req, ok, exc = parent.recv()
    assert (req, ok) == (2, False) and type(exc) is CaptureFailed and "NoSolutionFound" in str(exc)
    parent.send((3, "s", "start", ()))
    parent.send((4, "s", "start", ()))  # a second start: the session's own ArdemoError, typed
    assert parent.recv()[1] is True
    req, ok, exc = parent.recv()
    assert not ok and type(exc).__name__ == "ArdemoError" and "already recording" in str(exc)
    parent.send(None)
    th.join(20)
    assert not th.is_alive()


SERVE = """
import sys
from pathlib import Path
from ardemo.server.config import ServeConfig
from ardemo.server.runner import LiveServer
srv = LiveServer(ServeConfig(dataset=Path(sys.argv[1]), task="reach3", port=0, ros_tcp_port=None))
srv.serve_forever(lambda info: print("PORT", info.port, flush=True))
"""


def test_sigkill_loses_less_than_half_a_second_of_acknowledged_samples(tmp_path):
    ds = tmp_path / "ds"
    proc = subprocess.Popen([sys.executable, "-c", SERVE, str(ds)], stdout=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()
        assert line.startswith("PORT"), line
        port = int(line.split()[1])
        acked: list[int] = []

        async def stream():
            async with websockets.connect(f"ws://127.0.0.1:{port}/ws") as ws:
                await hello(ws)
                await ws.send(json.dumps({"type": "record", "action": "start"}))
                await recv_type(ws, "record_state")
                t0 = time.monotonic()
                i = 0
                while time.monotonic() - t0 < 2.0:
                    await ws.send(json.dumps(frame_msg(i, i / 60)))
                    fb = await recv_type(ws, "feedback")
                    if fb["sample"] is not None:
                        acked.append(fb["sample"])
                    i += 1
                    await asyncio.sleep(max(0.0, t0 + i / 60 - time.monotonic()))
                os.kill(proc.pid, signal.SIGKILL)  # right after an acknowledgement

        asyncio.run(stream())
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert len(acked) > 30
    d = Dataset.open_or_create(ds)
    d.recover()
    eps = d.ids()
    assert len(eps) == 1
    ep = d.load(eps[0])
    lost = (acked[-1] + 1) - len(ep)
    assert 0 <= lost, (acked[-1], len(ep))
    lost_s = lost / 60.0  # frames were sent at 60 Hz
    assert lost_s < 0.5, f"SIGKILL lost {lost} acknowledged samples ({lost_s:.2f} s)"


def empty_goal() -> bytes:
    hdr = T["std_msgs/msg/Header"](seq=0, stamp=T["builtin_interfaces/msg/Time"](sec=0, nanosec=0), frame_id="")
    msg = T["relaxed_ik_ros1/msg/EEPoseGoals"](header=hdr, ee_poses=[], tolerances=[])
    return bytes(TS.serialize_ros1(msg, "relaxed_ik_ros1/msg/EEPoseGoals"))


def test_every_ros_goal_gets_an_answer_or_a_named_error(server):
    c = unity(server.info.ros_port)
    try:
        c.send(cmd("__handshake", {"version": "v0.7.0", "metadata": "{}"}))
        p, _ = c.recv_until("__handshake")
        assert json.loads(p)["version"].startswith("v0.7.")
        c.send(frame(GOALS, goal_bytes([1e10, 0, 0], [1, 0, 0, 0])))
        p, skipped = c.recv_until("__error")
        assert "goal" in json.loads(p)["text"] and "100 m" in json.loads(p)["text"] and SOLUTIONS not in skipped
        c.send(frame(GOALS, empty_goal()))
        p, _ = c.recv_until("__error")
        assert "no poses" in json.loads(p)["text"]
        for k in range(5):  # finite, reachable goals: one JointState each, in order
            j = c.solve([0.55 + 0.02 * k, 0.0, 0.35], [1, 0, 0, 0])
            assert j.shape == (7,) and np.all(np.isfinite(j))
    finally:
        c.close()
