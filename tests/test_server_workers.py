"""Capture sessions in worker processes (``ik_processes``): same protocol, same episodes, frames
in order, and a worker that dies loses only its own sessions (their takes are recovered)."""

from __future__ import annotations

import asyncio
import json
import os
import signal

import numpy as np
import pytest
import websockets

from ardemo.hands.calibration import default_headset_calibration
from ardemo.server.config import ServeConfig
from ardemo.server.runner import LiveServer
from ardemo.transforms import transform_points

pytestmark = pytest.mark.timeout(180)

HOME = np.array([0.005, 0.60, -0.35])


def rows(p, pinch=0.06):
    rng = np.random.default_rng(1)
    pos = np.asarray(p) + rng.normal(0, 0.03, (25, 3)) + [0, 0, 0.08]
    pos[4] = np.asarray(p) + [pinch / 2, 0, 0]
    pos[9] = np.asarray(p) - [pinch / 2, 0, 0]
    return [[*q, 0.0, 0.0, 0.0, 1.0] for q in pos.tolist()]


async def hello(ws, device):
    await ws.send(json.dumps({"type": "hello", "protocol": 1, "client": "headset", "device": device}))
    return json.loads(await ws.recv())


async def recv_type(ws, kind):
    while True:
        m = json.loads(await asyncio.wait_for(ws.recv(), 20))
        if m["type"] == kind:
            return m


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    srv = LiveServer(ServeConfig(dataset=tmp_path_factory.mktemp("workers") / "ds", task="reach3", port=0, ros_tcp_port=None, ik_processes=2))
    srv.start(timeout=120)
    yield srv
    srv.stop()


def test_sessions_in_worker_processes_record_in_order(server):
    ds = server.state.dataset
    cal = default_headset_calibration().T_base_headset

    async def headset(name, dx, n):
        async with websockets.connect(server.info.ws_url) as ws:
            w = await hello(ws, name)
            assert w["type"] == "welcome"
            await ws.send(json.dumps({"type": "record", "action": "start"}))
            eid = (await recv_type(ws, "record_state"))["episode"]
            # pipelined: frames sent without waiting, answered in order
            for i in range(n):
                await ws.send(json.dumps({"type": "frame", "seq": i, "t": i / 60, "hand": {"tracked": True, "joints": rows(HOME + [dx, 0.001 * i, 0])}}))
            seqs = [(await recv_type(ws, "feedback"))["seq"] for _ in range(n)]
            assert seqs == list(range(n))
            await ws.send(json.dumps({"type": "record", "action": "stop"}))
            st = await recv_type(ws, "record_state")
            assert st["saved"] and st["last_episode"] == eid
            return eid

    async def main():
        return await asyncio.gather(headset("w-a", -0.04, 50), headset("w-b", 0.04, 70), headset("w-c", 0.0, 30))

    ids = asyncio.run(main())
    workers = server.state.workers
    assert workers is not None and len(workers.workers) == 2 and all(w.proc.is_alive() for w in workers.workers)
    for eid, (name, dx, n) in zip(ids, [("w-a", -0.04, 50), ("w-b", 0.04, 70), ("w-c", 0.0, 30)]):
        ep = ds.load(eid)
        assert ep.meta.device == name and ep.meta.complete and len(ep) == n and ep.meta.source == "webxr"
        assert ep.ee_pos[0] == pytest.approx(transform_points(cal, HOME + [dx, 0, 0]), abs=1e-9)
        assert np.all(np.diff(ep.ee_pos[:, 2]) > 0)
        assert ep.hand.shape == (n, 25, 7)


def test_a_dead_worker_loses_only_its_sessions(server):
    ds = server.state.dataset

    async def main():
        a = await websockets.connect(server.info.ws_url)
        b = await websockets.connect(server.info.ws_url)
        wa, wb = await hello(a, "victim"), await hello(b, "survivor")
        ca, cb = server.state.headsets[wa["session"]], server.state.headsets[wb["session"]]
        assert ca.session.worker_index != cb.session.worker_index  # spread over the workers
        for ws in (a, b):
            await ws.send(json.dumps({"type": "record", "action": "start"}))
        ea = (await recv_type(a, "record_state"))["episode"]
        eb = (await recv_type(b, "record_state"))["episode"]
        for i in range(40):
            for ws in (a, b):
                await ws.send(json.dumps({"type": "frame", "seq": i, "t": i / 60, "hand": {"tracked": True, "joints": rows(HOME)}}))
                await recv_type(ws, "feedback")
        # the store flushes (fsyncs) at least once a second: let a flush happen before the crash
        await asyncio.sleep(1.2)
        for i in range(40, 45):
            for ws in (a, b):
                await ws.send(json.dumps({"type": "frame", "seq": i, "t": i / 60, "hand": {"tracked": True, "joints": rows(HOME)}}))
                await recv_type(ws, "feedback")
        victim = server.state.workers.workers[ca.session.worker_index]
        os.kill(victim.proc.pid, signal.SIGKILL)
        # the victim's connection is closed (1011); the survivor streams on
        with pytest.raises(websockets.ConnectionClosed) as exc:
            for i in range(45, 400):
                await a.send(json.dumps({"type": "frame", "seq": i, "t": i / 60, "hand": {"tracked": True, "joints": rows(HOME)}}))
                await recv_type(a, "feedback")
        assert exc.value.rcvd is not None and exc.value.rcvd.code == 1011
        for i in range(45, 80):
            await b.send(json.dumps({"type": "frame", "seq": i, "t": i / 60, "hand": {"tracked": True, "joints": rows(HOME)}}))
            assert (await recv_type(b, "feedback"))["seq"] == i
        await b.send(json.dumps({"type": "record", "action": "stop"}))
        assert (await recv_type(b, "record_state"))["saved"]
        await b.close()
        return ea, eb

    ea, eb = asyncio.run(main())
    for _ in range(200):  # the server recovers the lost take once the dead process is reaped
        if ea in ds.ids():
            break
        asyncio.run(asyncio.sleep(0.05))
    lost = ds.load(ea)  # recovered from its journal: what reached it is kept, marked incomplete
    assert not lost.meta.complete and 40 <= len(lost) <= 45 and lost.meta.device == "victim"
    kept = ds.load(eb)
    assert kept.meta.complete and len(kept) == 80
    # a new headset still gets a session (on the surviving worker)
    async def again():
        async with websockets.connect(server.info.ws_url) as ws:
            assert (await hello(ws, "late"))["type"] == "welcome"
            await ws.send(json.dumps({"type": "frame", "seq": 0, "t": 0.0, "hand": {"tracked": True, "joints": rows(HOME)}}))
            assert len((await recv_type(ws, "feedback"))["joints"]) == 7

    asyncio.run(again())


@pytest.mark.slow
def test_automatic_mode_moves_sessions_beyond_inline_sessions_into_worker_processes(tmp_path):
    from ardemo.server.host import INLINE_SESSIONS
    from ardemo.server.sessions import LocalSession
    from ardemo.server.workers import RemoteSession

    srv = LiveServer(ServeConfig(dataset=tmp_path / "ds", task="reach3", port=0, ros_tcp_port=None))  # ik_processes=None
    srv.start()
    st = srv.state
    try:

        async def main():
            socks = []
            for i in range(INLINE_SESSIONS):
                ws = await websockets.connect(srv.info.ws_url)
                assert (await hello(ws, f"h{i}"))["type"] == "welcome"
                socks.append(ws)
            assert st.workers is None  # nothing spawned while one process is enough
            ws = await websockets.connect(srv.info.ws_url, open_timeout=120)  # waits for the workers to start
            assert (await hello(ws, "one more"))["type"] == "welcome"
            socks.append(ws)
            assert st.workers is not None and st.workers.alive
            kinds = sorted(type(c.session).__name__ for c in st.headsets.values())
            assert kinds.count("LocalSession") == INLINE_SESSIONS and kinds.count("RemoteSession") == 1, kinds
            for k, w in enumerate(socks):  # every session answers, in process or not
                await w.send(json.dumps({"type": "frame", "seq": 0, "t": 0.0, "hand": {"tracked": True, "joints": rows(HOME)}}))
                fb = await recv_type(w, "feedback")
                assert fb["seq"] == 0 and len(fb["joints"]) == 7
            for w in socks:
                await w.close()

        asyncio.run(main())
        assert LocalSession is not None
    finally:
        srv.stop(timeout=60)


@pytest.mark.slow
def test_a_burst_of_headsets_spreads_over_this_process_and_the_workers(tmp_path):
    """Headsets that connect at the same moment (a lab starting a session) must not all land in
    the event loop's process: each open counts the sessions still being opened, and the workers
    share the rest evenly. Before, every one of a burst saw 0 local sessions and all stayed in one
    process (the server used one core of two)."""
    from ardemo.server.host import INLINE_SESSIONS

    srv = LiveServer(ServeConfig(dataset=tmp_path / "ds", task="reach3", port=0, ros_tcp_port=None))  # automatic mode
    srv.start()
    st = srv.state
    n = INLINE_SESSIONS + 4
    try:

        async def one(i):
            ws = await websockets.connect(srv.info.ws_url, open_timeout=120)
            assert (await hello(ws, f"burst{i}"))["type"] == "welcome"
            return ws

        async def main():
            socks = await asyncio.gather(*(one(i) for i in range(n)))  # all at once
            kinds = [type(c.session).__name__ for c in st.headsets.values()]
            assert kinds.count("LocalSession") == INLINE_SESSIONS and kinds.count("RemoteSession") == n - INLINE_SESSIONS, kinds
            per_worker = sorted(len(w.sessions) for w in st.workers.workers)
            assert per_worker[-1] - per_worker[0] <= 1, per_worker  # balanced
            for w in socks:
                await w.send(json.dumps({"type": "frame", "seq": 0, "t": 0.0, "hand": {"tracked": True, "joints": rows(HOME)}}))
                assert (await recv_type(w, "feedback"))["seq"] == 0
            for w in socks:
                await w.close()

        asyncio.run(main())
    finally:
        srv.stop(timeout=60)


def test_a_take_finalizing_in_a_worker_does_not_hold_its_other_sessions(tmp_path):
    """A take's stop (finalize: journal read, episode file written and fsynced, catalog row) runs
    on a lane of its own. Here the catalog is held by another writer (as ``ardemo review`` setting
    a verdict would), so the stop waits on it: frames of another session in the same worker are
    answered meanwhile, and the stopped session's own later request still runs after its stop."""
    import sqlite3

    from ardemo.dataset import Dataset
    from ardemo.server.sessions import SessionSpec
    from ardemo.server.workers import RemoteSession, SessionWorkers

    ds_path = tmp_path / "ds"
    Dataset.open_or_create(ds_path).close()
    quat = np.array([0.0, 0.0, 0.7071068, 0.7071068])

    async def main():
        workers = SessionWorkers(1, ds_path)
        await workers.start()
        try:
            a = await RemoteSession.open(workers, "a", SessionSpec(task="reach3", source="webxr", device="a"))
            b = await RemoteSession.open(workers, "b", SessionSpec(task="reach3", source="webxr", device="b"))
            await a.start_recording()
            for i in range(120):
                await a.step_ee(i / 60, np.array([0.6, 0.0, 0.9 + 1e-4 * i]), quat)
            done: list[str] = []
            other = sqlite3.connect(ds_path / "catalog.sqlite", isolation_level=None)
            other.execute("BEGIN IMMEDIATE")  # holds the catalog's write lock
            try:
                stop = asyncio.ensure_future(a.stop_recording())
                stop.add_done_callback(lambda _: done.append("stop a"))
                after = asyncio.ensure_future(a.step_ee(5.0, np.array([0.6, 0.0, 0.95]), quat))  # queued behind the stop
                after.add_done_callback(lambda _: done.append("a after stop"))
                for k in range(3):
                    await asyncio.wait_for(b.step_ee(k / 60, np.array([0.6, 0.1, 0.9]), quat), 10)
                    done.append(f"b {k}")
                await asyncio.sleep(0.3)
                assert not stop.done() and not after.done(), done  # a's stop waits for the catalog
            finally:
                other.execute("ROLLBACK")
                other.close()
            await asyncio.wait_for(asyncio.gather(stop, after), 30)
            return stop.result(), after.result(), done
        finally:
            await workers.close()

    eid, fb_after, done = asyncio.run(main())
    assert done == ["b 0", "b 1", "b 2", "stop a", "a after stop"]
    assert not fb_after.recording and fb_after.sample_index is None
    ep = Dataset.open(ds_path).load(eid)
    assert ep.meta.complete and len(ep) == 120
