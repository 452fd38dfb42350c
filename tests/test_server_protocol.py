"""The session protocol over a real WebSocket: validation, policy closes, isolation of sessions,
takes that survive a disconnect, two headsets at once, calibration, console control, tokens."""

from __future__ import annotations

import asyncio
import json
import socket
import ssl

import httpx
import numpy as np
import pytest
import websockets

from ardemo.dataset import Dataset
from ardemo.hands.calibration import default_headset_calibration
from ardemo.server import protocol as P
from ardemo.server.config import ServeConfig
from ardemo.server.runner import LiveServer
from ardemo.transforms import quat_from_axis_angle, quat_to_mat, transform_points

pytestmark = pytest.mark.timeout(120)

HOME_HEADSET = np.array([0.005, 0.60, -0.35])  # pinch point near the Fetch's reachable home (default calibration)


def hand_rows(pinch_point, spread: float = 0.03, pinch: float = 0.06, rng=None) -> list[list[float]]:
    """25 joints (x, y, z, qx, qy, qz, qw) with the thumb and index tips ``pinch`` m apart around
    ``pinch_point`` (headset frame)."""
    rng = np.random.default_rng(0) if rng is None else rng
    c = np.asarray(pinch_point, dtype=np.float64)
    pos = c + rng.normal(0.0, spread, (25, 3)) + [0.0, 0.0, 0.08]
    pos[4] = c + [pinch / 2, 0.0, 0.0]
    pos[9] = c - [pinch / 2, 0.0, 0.0]
    q = [0.0, 0.0, 0.0, 1.0]  # x, y, z, w
    return [[*p, *q] for p in pos.tolist()]


def frame_msg(seq: int, t: float, pinch_point=HOME_HEADSET, pinch: float = 0.06, tracked: bool = True) -> dict:
    hand = {"handedness": "right", "tracked": tracked}
    if tracked:
        hand["joints"] = hand_rows(pinch_point, pinch=pinch)
    return {"type": "frame", "seq": seq, "t": t, "hand": hand}


async def hello(ws, client="headset", device="test-device") -> dict:
    await ws.send(json.dumps({"type": "hello", "protocol": 1, "client": client, "device": device}))
    msg = json.loads(await ws.recv())
    assert msg["type"] == "welcome", msg
    return msg


async def recv_type(ws, kind: str, timeout: float = 10.0) -> dict:
    async def go():
        while True:
            m = json.loads(await ws.recv())
            if m["type"] == kind:
                return m

    return await asyncio.wait_for(go(), timeout)


async def expect_close(ws, code: int) -> list[dict]:
    """Read until the server closes; returns the messages before the close."""
    got = []
    with pytest.raises(websockets.ConnectionClosed) as exc:
        while True:
            got.append(json.loads(await asyncio.wait_for(ws.recv(), 10)))
    assert exc.value.rcvd is not None and exc.value.rcvd.code == code, exc.value
    return got


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    ds = tmp_path_factory.mktemp("proto") / "ds"
    srv = LiveServer(ServeConfig(dataset=ds, task="reach3", port=0, ros_tcp_port=0, operator="op"))
    srv.start()
    yield srv
    srv.stop()


def run(coro):
    return asyncio.run(coro)


# -- parsing, without a server ------------------------------------------------------------------
def test_decode_and_parse_reject_bad_messages():
    with pytest.raises(P.ProtocolError) as e:
        P.decode("{not json")
    assert e.value.close == 1008 and e.value.code == "bad_json"
    with pytest.raises(P.ProtocolError) as e:
        P.decode("x" * (P.MAX_MESSAGE_BYTES + 1))
    assert e.value.close == 1009 and "64 KiB" in str(e.value)
    with pytest.raises(P.ProtocolError) as e:
        P.parse_hello({"type": "hello", "protocol": 2, "client": "headset"})
    assert e.value.code == "bad_version" and "version 2" in str(e.value)
    msg = frame_msg(0, 0.0)
    msg["hand"]["joints"][3][1] = float("nan")
    with pytest.raises(P.ProtocolError) as e:
        P.parse_frame(msg)
    assert e.value.field == "frame.hand.joints[3][1]" and e.value.close == 1008
    msg = frame_msg(0, 0.0)
    msg["hand"]["joints"][7][2] = "1.0"
    with pytest.raises(P.ProtocolError) as e:
        P.parse_frame(msg)
    assert "frame.hand.joints[7][2] must be a number, not str" in str(e.value)
    msg = frame_msg(0, 0.0)
    msg["hand"]["joints"][0][3:] = [0.0, 0.0, 0.0, 0.0]
    with pytest.raises(P.ProtocolError, match="not a unit quaternion"):
        P.parse_frame(msg)
    with pytest.raises(P.ProtocolError, match="seq"):
        P.parse_frame({**frame_msg(0, 0.0), "seq": True})
    with pytest.raises(P.ProtocolError, match="frame.t is missing"):
        P.parse_frame({k: v for k, v in frame_msg(0, 0.0).items() if k != "t"})
    # an unknown type or a bad record action is answered, not closed
    with pytest.raises(P.ProtocolError) as e:
        P.parse_message({"type": "dance"})
    assert e.value.close is None and e.value.code == "unknown_type"
    with pytest.raises(P.ProtocolError) as e:
        P.parse_message({"type": "record", "action": "pause"})
    assert e.value.close is None


def test_frame_quaternions_are_converted_to_w_first():
    msg = frame_msg(3, 1.5)
    q_xyzw = [0.0, float(np.sin(0.3)), 0.0, float(np.cos(0.3))]
    msg["hand"]["joints"][5][3:] = q_xyzw
    f = P.parse_frame(msg).frame
    assert f.orientations[5] == pytest.approx([np.cos(0.3), 0.0, np.sin(0.3), 0.0])
    assert f.t == 1.5 and f.tracked
    untracked = P.parse_frame(frame_msg(4, 2.0, tracked=False)).frame
    assert not untracked.tracked and np.isnan(untracked.pinch_distance)


# -- a live server -------------------------------------------------------------------------------
def test_malformed_messages_close_only_their_own_session(server):
    url = server.info.ws_url

    async def healthy(stop: asyncio.Event) -> int:
        n = 0
        async with websockets.connect(url) as ws:
            await hello(ws, device="healthy")
            t = 0.0
            while not stop.is_set():
                await ws.send(json.dumps(frame_msg(n, t)))
                reply = await recv_type(ws, "feedback")
                assert reply["seq"] == n
                n += 1
                t += 1 / 60
        return n

    async def bad(payload, code: int, first_hello: bool = True):
        async with websockets.connect(url, max_size=None) as ws:
            if first_hello:
                await hello(ws)
            await ws.send(payload)
            return await expect_close(ws, code)

    async def main():
        stop = asyncio.Event()
        task = asyncio.create_task(healthy(stop))
        await asyncio.sleep(0.3)
        nan_frame = frame_msg(0, 0.0)
        nan_frame["hand"]["joints"][2][0] = float("nan")
        cases = [
            (json.dumps({"type": "hello", "protocol": 99, "client": "headset"}), 1008, False, "bad_version"),
            (json.dumps({"type": "frame", "seq": 0}), 1008, False, "not_hello"),
            ("{this is not json", 1008, True, "bad_json"),
            (json.dumps(nan_frame), 1008, True, "bad_frame"),
            (json.dumps({**frame_msg(0, 0.0), "seq": "zero"}), 1008, True, "bad_frame"),
            (json.dumps({"type": "frame", "seq": 1, "t": 0.1}), 1008, True, "bad_frame"),
            (json.dumps({"type": "frame", "seq": 1, "t": float("inf"), "hand": {"tracked": False}}), 1008, True, "bad_frame"),
            (json.dumps({"type": "pad", "data": "x" * (70 * 1024)}), 1009, True, "too_large"),
            (b"\x00\x01binary", 1008, True, "bad_json"),
        ]
        for payload, code, with_hello, err in cases:
            got = await bad(payload, code, with_hello)
            errors = [m for m in got if m["type"] == "error"]
            assert errors and errors[-1]["code"] == err, (payload[:60], got)
            assert errors[-1]["message"].endswith(".")
        # NaN arrives as the JSON literal NaN (json.dumps writes it): the reply names the field
        got = await bad(json.dumps(nan_frame), 1008)
        assert got[-1]["field"] == "frame.hand.joints[2][0]" and "not a finite number" in got[-1]["message"]
        stop.set()
        n = await task
        return n

    n = run(main())
    assert n > 10  # the healthy session kept streaming throughout, every frame answered in order


def test_unknown_types_are_answered_and_the_session_goes_on(server):
    async def main():
        async with websockets.connect(server.info.ws_url) as ws:
            await hello(ws)
            await ws.send(json.dumps({"type": "teleport"}))
            err = await recv_type(ws, "error")
            assert err["code"] == "unknown_type" and "teleport" in err["message"]
            await ws.send(json.dumps({"type": "record", "action": "stop"}))
            err = await recv_type(ws, "error")
            assert err["code"] == "record_error" and "no take" in err["message"]
            await ws.send(json.dumps(frame_msg(0, 0.0)))
            fb = await recv_type(ws, "feedback")
            assert fb["seq"] == 0 and len(fb["joints"]) == 7
            # quaternions on the wire are x, y, z, w: the default top-down grip
            assert fb["target"]["orientation"] == pytest.approx([0.0, np.sqrt(0.5), 0.0, np.sqrt(0.5)], abs=1e-6)
            # the target is the pinch point through the default calibration
            cal = default_headset_calibration().T_base_headset
            assert fb["target"]["position"] == pytest.approx(transform_points(cal, HOME_HEADSET), abs=1e-5)
            await ws.send(json.dumps({"type": "ping", "t": 1.0}))
            assert (await recv_type(ws, "pong"))["t"] == 1.0

    run(main())


def test_disconnect_mid_take_keeps_the_take_and_reconnect_continues(server):
    ds: Dataset = server.state.dataset

    async def first() -> str:
        ws = await websockets.connect(server.info.ws_url)
        await hello(ws, device="flaky")
        await ws.send(json.dumps({"type": "record", "action": "start"}))
        eid = (await recv_type(ws, "record_state"))["episode"]
        for i in range(30):
            await ws.send(json.dumps(frame_msg(i, i / 60, HOME_HEADSET + [0.002 * i, 0, 0])))
            await recv_type(ws, "feedback")
        ws.transport.abort()  # the headset vanishes: no close handshake
        return eid

    async def second() -> str:
        async with websockets.connect(server.info.ws_url) as ws:
            w = await hello(ws, device="flaky")
            assert w["recording"] is False  # a new session, a new take
            await ws.send(json.dumps({"type": "record", "action": "start"}))
            eid = (await recv_type(ws, "record_state"))["episode"]
            for i in range(12):
                await ws.send(json.dumps(frame_msg(i, 100 + i / 60)))
                await recv_type(ws, "feedback")
            await ws.send(json.dumps({"type": "record", "action": "stop"}))
            st = await recv_type(ws, "record_state")
            assert st["last_episode"] == eid and st["saved"]
            return eid

    eid1 = run(first())
    # the server notices the dead socket and finalizes the take, marked incomplete
    for _ in range(100):
        if eid1 in ds.ids():
            break
        run(asyncio.sleep(0.05))
    ep1 = ds.load(eid1)
    assert len(ep1) == 30 and not ep1.meta.complete and ep1.meta.device == "flaky"
    assert ep1.hand.shape == (30, 25, 7)
    eid2 = run(second())
    ep2 = ds.load(eid2)
    assert ep2.meta.complete and len(ep2) == 12
    again = ds.load(eid1)  # nothing recorded before was lost
    assert len(again) == 30 and np.array_equal(again.ee_pos, ep1.ee_pos)
    rows = {r.id: r for r in ds.catalog()}
    assert rows[eid1].complete is False and rows[eid2].complete is True


def test_two_headsets_record_at_once_into_one_dataset(server):
    ds: Dataset = server.state.dataset
    cal = default_headset_calibration().T_base_headset

    async def headset(name: str, offset: float, n: int) -> str:
        async with websockets.connect(server.info.ws_url) as ws:
            await hello(ws, device=name)
            await ws.send(json.dumps({"type": "record", "action": "start"}))
            eid = (await recv_type(ws, "record_state"))["episode"]
            for i in range(n):
                await ws.send(json.dumps(frame_msg(i, i / 60, HOME_HEADSET + [offset, 0.001 * i, 0])))
                fb = await recv_type(ws, "feedback")
                assert fb["episode"] == eid and fb["sample"] == i
            await ws.send(json.dumps({"type": "record", "action": "stop"}))
            await recv_type(ws, "record_state")
            return eid

    async def main():
        return await asyncio.gather(headset("left-headset", -0.05, 40), headset("right-headset", 0.05, 55))

    a, b = run(main())
    ea, eb = ds.load(a), ds.load(b)
    assert (ea.meta.device, len(ea)) == ("left-headset", 40)
    assert (eb.meta.device, len(eb)) == ("right-headset", 55)
    # each take holds only its own headset's hand path
    assert ea.ee_pos[:, 1] == pytest.approx(np.full(40, transform_points(cal, HOME_HEADSET + [-0.05, 0, 0])[1]), abs=1e-9)
    assert eb.ee_pos[:, 1] == pytest.approx(np.full(55, transform_points(cal, HOME_HEADSET + [0.05, 0, 0])[1]), abs=1e-9)
    assert np.all(np.diff(ea.ee_pos[:, 2]) > 0) and np.all(np.diff(eb.ee_pos[:, 2]) > 0)


def test_calibration_walkthrough_solves_the_pinched_points(server):
    # The true headset->base transform differs from the default by a turn and a shift; the user
    # pinches the markers where they really are.
    default = default_headset_calibration().T_base_headset
    delta = np.eye(4)
    delta[:3, :3] = quat_to_mat(quat_from_axis_angle([0, 0, 1], np.deg2rad(8.0)))
    delta[:3, 3] = [0.03, -0.02, 0.01]
    true_T = delta @ default
    inv_true = np.linalg.inv(true_T)

    async def main():
        async with websockets.connect(server.info.ws_url) as ws:
            await hello(ws)
            await ws.send(json.dumps({"type": "calibration", "action": "begin"}))
            pts = await recv_type(ws, "calibration")
            assert pts["state"] == "points" and len(pts["points"]) >= 3
            # predicted headset positions are the base points through the current calibration
            p0 = pts["points"][0]
            assert p0["headset"] == pytest.approx(transform_points(np.linalg.inv(default), p0["base"]), abs=1e-9)
            await ws.send(json.dumps({"type": "calibration", "action": "capture", "index": 0}))
            err = await recv_type(ws, "error")
            assert err["code"] == "calibration_error" and "not tracked" in err["message"]
            await ws.send(json.dumps({"type": "calibration", "action": "solve"}))
            assert "at least 3" in (await recv_type(ws, "error"))["message"]
            seq = 0
            for p in pts["points"]:
                where = transform_points(inv_true, p["base"])
                await ws.send(json.dumps(frame_msg(seq, seq / 60, where, pinch=0.005)))
                await recv_type(ws, "feedback")
                seq += 1
                await ws.send(json.dumps({"type": "calibration", "action": "capture", "index": p["index"]}))
                cap = await recv_type(ws, "calibration")
                assert cap["state"] == "captured" and cap["headset"] == pytest.approx(where, abs=1e-9)
            await ws.send(json.dumps({"type": "calibration", "action": "solve"}))
            solved = await recv_type(ws, "calibration")
            assert solved["state"] == "solved" and solved["n_points"] == len(pts["points"])
            assert solved["residual_rms"] < 1e-6
            assert np.allclose(solved["matrix"], true_T, atol=1e-6)
            # the session now maps the hand through the new calibration
            await ws.send(json.dumps(frame_msg(seq, seq / 60, HOME_HEADSET)))
            fb = await recv_type(ws, "feedback")
            assert fb["target"]["position"] == pytest.approx(transform_points(true_T, HOME_HEADSET), abs=1e-5)
            # a page that reconnects re-applies its calibration with 'set'; a non-rigid matrix is refused
            bad = np.diag([2.0, 1.0, 1.0, 1.0]).tolist()
            await ws.send(json.dumps({"type": "calibration", "action": "set", "matrix": bad}))
            err = await recv_type(ws, "error")
            assert err["code"] == "calibration_error" and "rigid" in err["message"]
            await ws.send(json.dumps({"type": "calibration", "action": "set", "matrix": default.tolist()}))
            assert np.allclose((await recv_type(ws, "calibration"))["matrix"], default)
            await ws.send(json.dumps(frame_msg(seq + 1, (seq + 1) / 60, HOME_HEADSET)))
            fb = await recv_type(ws, "feedback")
            assert fb["target"]["position"] == pytest.approx(transform_points(default, HOME_HEADSET), abs=1e-5)

    run(main())


def test_console_sees_sessions_and_controls_recording(server):
    ds: Dataset = server.state.dataset
    base = f"http://127.0.0.1:{server.port}"

    async def main():
        async with websockets.connect(server.info.ws_url) as head, websockets.connect(server.info.ws_url) as console:
            w = await hello(head, device="console-driven")
            sid = w["session"]
            await hello(console, client="console")
            for i in range(5):
                await head.send(json.dumps(frame_msg(i, i / 60)))
                await recv_type(head, "feedback")
            st = await recv_type(console, "state")
            while not any(h["id"] == sid and h["frames"] >= 5 for h in st["headsets"]):
                st = await recv_type(console, "state")
            mine = next(h for h in st["headsets"] if h["id"] == sid)
            assert mine["device"] == "console-driven" and mine["live"]["hand"] is not None
            assert len(mine["live"]["joints"]) == 7 and mine["server_ms"] > 0
            assert st["ros_port"] == server.info.ros_port
            # record from the console; the headset is told
            await console.send(json.dumps({"type": "record", "action": "start", "session": sid}))
            started = await recv_type(console, "record_state")
            assert started["recording"] and started["by"] == "console"
            told = await recv_type(head, "record_state")
            assert told["episode"] == started["episode"]
            for i in range(5, 25):
                await head.send(json.dumps(frame_msg(i, i / 60)))
                await recv_type(head, "feedback")
            # a console may not stream frames
            await console.send(json.dumps(frame_msg(0, 0.0)))
            assert (await recv_type(console, "error"))["code"] == "not_allowed"
            async with httpx.AsyncClient(base_url=base) as http:
                r = await http.post("/api/record", json={"action": "stop", "session": sid})
                assert r.status_code == 200 and r.json()["last_episode"] == started["episode"]
                r = await http.post("/api/record", json={"action": "stop", "session": sid})
                assert r.status_code == 400 and "no take" in r.json()["error"]
                r = await http.post("/api/record", json={"action": "start", "session": "nobody"})
                assert r.status_code == 400
                eps = (await http.get("/api/episodes")).json()["episodes"]
            return started["episode"], eps

    eid, eps = run(main())
    row = next(e for e in eps if e["id"] == eid)
    assert row["source"] == "webxr" and row["n_samples"] == 20 and row["complete"] and row["duration_s"] > 0.3
    assert eid in ds.ids()


def test_ros_tcp_endpoint_runs_in_the_same_process(server):
    port = server.info.ros_port
    assert port and port != server.port
    with socket.create_connection(("127.0.0.1", port), timeout=5) as s:
        head = s.recv(4)  # the endpoint speaks first: the __handshake frame
        n = int.from_bytes(head, "little")
        dest = s.recv(n)
        assert dest == b"__handshake"
        with httpx.Client(base_url=f"http://127.0.0.1:{server.port}") as http:
            for _ in range(50):
                st = http.get("/api/state").json()
                if st["ros_clients"]:
                    break
                run(asyncio.sleep(0.05))
        assert len(st["ros_clients"]) == 1


def test_pairing_token_and_tls(tmp_path):
    cfg = ServeConfig(dataset=tmp_path / "ds", task="push", port=0, ros_tcp_port=None, tls=True, token="s3cret-token", cert_dir=tmp_path / "tls")
    srv = LiveServer(cfg)
    info = srv.start()
    try:
        assert info.scheme == "https" and info.ws_url.startswith("wss://") and "token=s3cret-token" in info.headset_url
        cert = info.certificate
        assert cert is not None and cert.created and "127.0.0.1" in cert.addresses
        assert oct(cert.key_path.stat().st_mode & 0o777) == "0o600"
        from cryptography import x509
        from cryptography.hazmat.primitives import hashes

        c = x509.load_pem_x509_certificate(cert.cert_path.read_bytes())
        assert ":".join(f"{b:02X}" for b in c.fingerprint(hashes.SHA256())) == cert.fingerprint_sha256
        ctx = ssl.create_default_context(cafile=str(cert.cert_path))
        no_token = info.ws_url.split("?")[0]

        async def main():
            with pytest.raises(websockets.InvalidStatus) as exc:
                async with websockets.connect(no_token, ssl=ctx):
                    pass
            assert exc.value.response.status_code == 403
            with pytest.raises(websockets.InvalidStatus):
                async with websockets.connect(no_token + "?token=wrong", ssl=ctx):
                    pass
            async with websockets.connect(info.ws_url, ssl=ctx) as ws:
                w = await hello(ws)
                assert w["task"] == "push"

        run(main())
        with httpx.Client(base_url=info.base_url, verify=ctx) as http:
            assert http.get("/api/state").status_code == 403
            assert http.get("/api/state", params={"token": "s3cret-token"}).status_code == 200
            assert http.get("/api/state", headers={"X-Ardemo-Token": "s3cret-token"}).status_code == 200
            assert http.get("/api/health").json()["ok"] is True
    finally:
        srv.stop()
    # the certificate is reused on the next run (the headset trusts it once)
    srv2 = LiveServer(cfg)
    try:
        assert srv2.certificate is not None and not srv2.certificate.created
        assert srv2.certificate.fingerprint_sha256 == cert.fingerprint_sha256
    finally:
        srv2.sock.close()
        srv2.state.shutdown_executor()
        srv2.state.dataset.close()


def test_non_loopback_hosts_get_tls_and_a_token(tmp_path):
    from ardemo.server.host import ServerState

    cfg = ServeConfig(dataset=tmp_path / "ds", task="reach3", host="192.0.2.10", ros_tcp_port=None)
    assert cfg.use_tls and not cfg.loopback
    st = ServerState(cfg)
    try:
        assert st.token and len(st.token) >= 16 and not st.authorized(None) and st.authorized(st.token)
    finally:
        st.shutdown_executor()
    local = ServerState(ServeConfig(dataset=tmp_path / "ds2", task="reach3"))
    try:
        assert local.token is None and local.authorized(None)
    finally:
        local.shutdown_executor()
    from ardemo.server.tls import certificate_addresses, ensure_certificate

    assert certificate_addresses("192.0.2.10")[0] == "192.0.2.10"
    cert = ensure_certificate("192.0.2.10", tmp_path / "tls")
    assert "192.0.2.10" in cert.addresses


def test_pages_vendor_modules_urdf_and_meshes_are_served(server):
    with httpx.Client(base_url=f"http://127.0.0.1:{server.port}") as http:
        page = http.get("/headset")
        assert page.status_code == 200 and "importmap" in page.text and "/vendor/three/build/three.module.js" in page.text
        js = http.get("/js/headset.js").text
        # IWER is only ever imported dynamically, behind the ?emulate= flag
        assert "await import('iwer')" in js and "from 'iwer'" not in js and "iwer" not in page.text.replace('"iwer": "/vendor/iwer/build/iwer.module.js"', "")
        assert http.get("/console").status_code == 200
        assert http.get("/vendor/three/build/three.module.js").status_code == 200
        assert http.get("/vendor/urdf-loader/src/URDFLoader.js").status_code == 200
        assert http.get("/vendor/iwer/build/iwer.module.js").status_code == 200
        urdf = http.get("/robot/fetch.urdf")
        assert urdf.status_code == 200 and "<robot" in urdf.text and 'filename="meshes/' in urdf.text
        mesh = http.get("/robot/meshes/gripper_link.stl")
        assert mesh.status_code == 200 and len(mesh.content) > 1000
        assert http.get("/robot/meshes/..%2F..%2Frobot.xml").status_code == 404
        assert http.get("/robot/meshes/nothing.stl").status_code == 404
        assert http.get("/", follow_redirects=False).headers["location"] == "/headset"
