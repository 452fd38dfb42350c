"""ROS-TCP endpoint against a Unity-like client on real sockets (127.0.0.1, ephemeral ports).

The client below is written from the documented wire protocol (docs/ros-tcp.md, Unity's
ROS-TCP-Endpoint 0.7): framing with ``struct`` and ROS1 messages with its own ``rosbags``
typestore, sharing no code with ``ardemo.server.rostcp`` / ``ros_msgs``. The server runs the real
CaptureSession (mink IK on the MuJoCo Fetch); correctness of every answer is judged with
FetchKinematics FK of the returned joints.
"""

from __future__ import annotations

import asyncio
import json
import socket
import struct
import threading
import time
from concurrent.futures import Future

import numpy as np
import pytest
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

EEPOSEGOALS_TEXT = "std_msgs/Header header\ngeometry_msgs/Pose[] ee_poses\ngeometry_msgs/Twist[] tolerances\n"
TS = get_typestore(Stores.ROS1_NOETIC)
TS.register(get_types_from_msg(EEPOSEGOALS_TEXT, "relaxed_ik_ros1/msg/EEPoseGoals"))
T = TS.types

from ardemo.robot.fetch import ARM_JOINTS, GRIPPER_LINK, HOME_JOINTS, TORSO_LIFT_LINK  # noqa: E402
from ardemo.robot.kinematics import FetchKinematics  # noqa: E402
from ardemo.transforms import mat_to_quat, quat_angle  # noqa: E402

GOALS = "/relaxed_ik/ee_pose_goals"
SOLUTIONS = "/relaxed_ik/joint_angle_solutions"


def goal_bytes(pos, quat_wxyz) -> bytes:
    """EEPoseGoals as the HoloLens app sends it: default header, one pose, no tolerances."""
    w, x, y, z = (float(v) for v in quat_wxyz)
    pose = T["geometry_msgs/msg/Pose"](
        position=T["geometry_msgs/msg/Point"](x=float(pos[0]), y=float(pos[1]), z=float(pos[2])),
        orientation=T["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w),  # ROS order x, y, z, w
    )
    hdr = T["std_msgs/msg/Header"](seq=0, stamp=T["builtin_interfaces/msg/Time"](sec=0, nanosec=0), frame_id="")
    msg = T["relaxed_ik_ros1/msg/EEPoseGoals"](header=hdr, ee_poses=[pose], tolerances=[])
    return bytes(TS.serialize_ros1(msg, "relaxed_ik_ros1/msg/EEPoseGoals"))


def bool_bytes(v: bool) -> bytes:
    return bytes(TS.serialize_ros1(T["std_msgs/msg/Bool"](data=bool(v)), "std_msgs/msg/Bool"))


def joint_state(raw: bytes):
    return TS.deserialize_ros1(raw, "sensor_msgs/msg/JointState")


def frame(dest: str, payload: bytes = b"") -> bytes:
    d = dest.encode()
    return struct.pack("<I", len(d)) + d + struct.pack("<I", len(payload)) + payload


def cmd(name: str, body: dict) -> bytes:
    return frame(name, json.dumps(body).encode())


class Client:
    """One Unity-like connection."""

    def __init__(self, port: int, host: str = "127.0.0.1", source: str | None = None, timeout: float = 5.0) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        if source is not None:
            self.sock.bind((source, 0))
        self.sock.settimeout(timeout)
        self.sock.connect((host, port))
        self.buf = b""

    def close(self) -> None:
        self.sock.close()

    def send(self, data: bytes) -> None:
        self.sock.sendall(data)

    def _read(self, n: int) -> bytes:
        while len(self.buf) < n:
            chunk = self.sock.recv(65536)
            if not chunk:
                raise EOFError("server closed the connection")
            self.buf += chunk
        out, self.buf = self.buf[:n], self.buf[n:]
        return out

    def recv(self, timeout: float | None = None) -> tuple[str, bytes]:
        """Next frame (dest, payload); socket.timeout when none comes in time."""
        if timeout is not None:
            self.sock.settimeout(timeout)
        (n,) = struct.unpack("<I", self._read(4))
        dest = self._read(n).decode()
        (m,) = struct.unpack("<I", self._read(4))
        return dest, self._read(m)

    def recv_until(self, dest: str, timeout: float = 5.0) -> tuple[bytes, list[str]]:
        """Payload of the next frame to ``dest``; also the dests skipped on the way."""
        skipped = []
        end = time.monotonic() + timeout
        while True:
            left = end - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"no {dest} frame within {timeout} s (skipped {skipped})")
            d, p = self.recv(timeout=left)
            if d == dest:
                return p, skipped
            skipped.append(d)

    def handshake(self) -> dict:
        d, p = self.recv()
        assert d == "__handshake", d
        return json.loads(p)

    def unity_connect(self, queue_size: int = 10) -> None:
        """What the paper's app does on connect: keepalive, subscribe, publish (the goal
        publisher's ``queue_size``: older goals beyond it are dropped), topic list."""
        self.handshake()
        self.send(frame(""))
        self.send(cmd("__subscribe", {"topic": SOLUTIONS, "message_name": "sensor_msgs/JointState"}))
        self.send(cmd("__subscribe", {"topic": "/tf", "message_name": "tf2_msgs/TFMessage"}))
        self.send(cmd("__publish", {"topic": GOALS, "message_name": "relaxed_ik_ros1/EEPoseGoals", "queue_size": queue_size, "latch": False}))
        self.send(cmd("__topic_list", {}))
        self.recv_until("__topic_list")

    def solve(self, pos, quat, timeout: float = 5.0) -> np.ndarray:
        """Send one goal and return the joints of the next JointState."""
        self.send(frame(GOALS, goal_bytes(pos, quat)))
        p, _ = self.recv_until(SOLUTIONS, timeout)
        return np.asarray(joint_state(p).position, dtype=float)


class LoopThread:
    """An asyncio loop in a background thread, to host the server under test."""

    def __init__(self) -> None:
        self.loop = asyncio.new_event_loop()
        self.thread = threading.Thread(target=self.loop.run_forever, daemon=True)
        self.thread.start()

    def run(self, coro, timeout: float = 30.0):
        fut: Future = asyncio.run_coroutine_threadsafe(coro, self.loop)
        return fut.result(timeout)

    def call(self, fn, *args):
        async def _c():
            return fn(*args)

        return self.run(_c())

    def close(self) -> None:
        self.loop.call_soon_threadsafe(self.loop.stop)
        self.thread.join(5)
        self.loop.close()


# ---------------------------------------------------------------------------------------------
# fixtures and helpers
# ---------------------------------------------------------------------------------------------
POS_TOL = 0.002
ROT_TOL = np.deg2rad(2.0)


@pytest.fixture(scope="module")
def loop():
    lt = LoopThread()
    yield lt
    lt.close()


@pytest.fixture(scope="module")
def kin():
    return FetchKinematics()


def make_server(loop, factory=None, **kw):
    from ardemo.server.rostcp import RosTcpServer, capture_session_factory

    srv = RosTcpServer("127.0.0.1", 0, factory or capture_session_factory("reach3"), **kw)
    loop.run(srv.start())
    return srv


@pytest.fixture(scope="module")
def server(loop):
    srv = make_server(loop)
    yield srv
    loop.run(srv.stop())


def clients_of(loop, srv):
    return loop.call(lambda: srv.clients)


def wait_for(pred, timeout=5.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.02)
    return False


def goal_of(kin, q):
    """The RelaxedIK-convention goal for configuration q: gripper_link in torso_lift_link."""
    Tg = kin.relative_pose(TORSO_LIFT_LINK, GRIPPER_LINK, q)
    return Tg[:3, 3].copy(), mat_to_quat(Tg[:3, :3]), Tg


def goal_error(kin, joints, Tg):
    """(position m, angle rad) between gripper_link at ``joints`` and the goal, in torso_lift_link."""
    Ta = kin.relative_pose(TORSO_LIFT_LINK, GRIPPER_LINK, joints)
    return float(np.linalg.norm(Ta[:3, 3] - Tg[:3, 3])), float(quat_angle(mat_to_quat(Ta[:3, :3]), mat_to_quat(Tg[:3, :3])))


def random_walk(kin, n, step=0.25, seed=0):
    """n reachable configurations, each a random step from the previous one (start: HOME)."""
    rng = np.random.default_rng(seed)
    lo = np.where(np.isfinite(kin.lower), kin.lower + 0.15, -np.pi)
    hi = np.where(np.isfinite(kin.upper), kin.upper - 0.15, np.pi)
    q = HOME_JOINTS.copy()
    out = []
    for _ in range(n):
        q = np.clip(q + rng.uniform(-step, step, 7), lo, hi)
        out.append(q.copy())
    return out


def hold(client, kin, q, timeout=3.0):
    """Stream the goal of q at ~100 Hz until the answer reaches it; (joints, pos err, rot err, n)."""
    pos, quat, Tg = goal_of(kin, q)
    end = time.monotonic() + timeout
    n = 0
    while True:
        j = client.solve(pos, quat)
        n += 1
        pe, re = goal_error(kin, j, Tg)
        if (pe <= POS_TOL and re <= ROT_TOL) or time.monotonic() > end:
            return j, pe, re, n
        time.sleep(0.01)


def expect_closed(c: Client, timeout=3.0):
    """The server closed the connection: EOF or reset, no more frames."""
    c.sock.settimeout(timeout)
    with pytest.raises((EOFError, ConnectionResetError)):
        while True:
            c.recv(timeout)


# ---------------------------------------------------------------------------------------------
# protocol
# ---------------------------------------------------------------------------------------------
def test_handshake_is_the_first_frame(server):
    c = Client(server.port)
    try:
        d, p = c.recv()
        assert d == "__handshake"
        body = json.loads(p)
        assert body["version"] == "v0.7.0"
        assert isinstance(body["metadata"], str)  # a JSON string inside the JSON
        assert json.loads(body["metadata"]) == {"protocol": "ROS1"}
    finally:
        c.close()


def test_topic_list_lists_the_topics(server):
    c = Client(server.port)
    try:
        c.handshake()
        c.send(cmd("__topic_list", {}))
        p, skipped = c.recv_until("__topic_list")
        assert skipped == []
        body = json.loads(p)
        table = dict(zip(body["topics"], body["types"]))
        assert len(body["topics"]) == len(body["types"])
        assert table[GOALS] == "relaxed_ik_ros1/EEPoseGoals"
        assert table[SOLUTIONS] == "sensor_msgs/JointState"
        assert table["/ardemo/gripper"] == "std_msgs/Bool"
        assert table["/ardemo/record"] == "std_msgs/Bool"
    finally:
        c.close()


def test_goals_answered_with_joint_states_reaching_the_pose(loop, server, kin):
    c = Client(server.port)
    try:
        c.unity_connect()
        seqs, worst = [], 0.0
        for q in random_walk(kin, 6, seed=1):
            pos, quat, Tg = goal_of(kin, q)
            c.send(frame(GOALS, goal_bytes(pos, quat)))
            p, _ = c.recv_until(SOLUTIONS)
            js = joint_state(p)
            assert list(js.name) == list(ARM_JOINTS)
            assert len(js.position) == 7 and len(js.velocity) == 0
            stamp = js.header.stamp.sec + js.header.stamp.nanosec * 1e-9
            assert abs(stamp - time.time()) < 5.0  # header stamp = now
            seqs.append(js.header.seq)
            j, pe, re, n = hold(c, kin, q)
            worst = max(worst, pe)
            assert pe <= POS_TOL and re <= ROT_TOL, f"goal not reached after {n} frames: {pe * 1000:.2f} mm, {np.rad2deg(re):.2f} deg"
        assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
        info = next(i for i in clients_of(loop, server) if i.port == c.sock.getsockname()[1])
        assert info.goals >= 6 and info.messages_out >= info.goals
        assert SOLUTIONS in info.subscriptions and GOALS in info.publications
    finally:
        c.close()


def test_first_goal_of_a_connection_is_solved_to_convergence(server, kin):
    """Like relaxed_ik, one goal far from home gets a full solution at once (no warm start yet)."""
    q = random_walk(kin, 3, step=0.4, seed=7)[-1]
    pos, quat, Tg = goal_of(kin, q)
    c = Client(server.port)
    try:
        c.unity_connect()
        pe, re = goal_error(kin, c.solve(pos, quat), Tg)
        assert pe <= POS_TOL and re <= ROT_TOL
    finally:
        c.close()


def test_remove_subscriber_keeps_the_connection_and_stops_joint_states(server, kin):
    pos, quat, _ = goal_of(kin, HOME_JOINTS)
    c = Client(server.port)
    try:
        c.unity_connect()
        c.solve(pos, quat)
        c.send(cmd("__remove_subscriber", {"topic": SOLUTIONS}))
        for _ in range(5):
            c.send(frame(GOALS, goal_bytes(pos, quat)))
            c.send(frame(""))  # keepalive
        time.sleep(0.3)
        c.send(cmd("__topic_list", {}))
        p, skipped = c.recv_until("__topic_list")
        assert skipped == []  # no JointState after the removal
        assert GOALS in json.loads(p)["topics"]
        with pytest.raises(socket.timeout):
            c.recv(timeout=0.3)
        # subscribing again brings the answers back on the same connection
        c.send(cmd("__subscribe", {"topic": SOLUTIONS, "message_name": "sensor_msgs/JointState"}))
        assert len(c.solve(pos, quat)) == 7
    finally:
        c.close()


def test_keepalives_are_ignored(loop, server):
    c = Client(server.port)
    try:
        c.handshake()
        for _ in range(5):
            c.send(frame(""))
        c.send(cmd("__topic_list", {}))
        _, skipped = c.recv_until("__topic_list")
        assert skipped == []  # no reply to keepalives
        with pytest.raises(socket.timeout):
            c.recv(timeout=0.2)
        info = next(i for i in clients_of(loop, server) if i.port == c.sock.getsockname()[1])
        assert info.keepalives == 5 and info.messages_in == 1
    finally:
        c.close()


def test_unknown_topic_and_command_get_an_error_but_keep_the_connection(server, kin):
    pos, quat, _ = goal_of(kin, HOME_JOINTS)
    c = Client(server.port)
    try:
        c.handshake()
        c.send(frame("/some/unregistered", b"\x01\x02"))
        p, _ = c.recv_until("__error")
        assert "/some/unregistered" in json.loads(p)["text"]
        c.send(frame(GOALS, goal_bytes(pos, quat)))  # goals before __publish: not registered either
        p, _ = c.recv_until("__error")
        assert GOALS in json.loads(p)["text"]
        c.send(cmd("__bogus", {}))
        p, _ = c.recv_until("__error")
        assert "__bogus" in json.loads(p)["text"]
        c.send(cmd("__topic_list", {}))
        c.recv_until("__topic_list")
    finally:
        c.close()


def test_remove_publisher_and_services(loop, server, kin):
    pos, quat, _ = goal_of(kin, HOME_JOINTS)
    c = Client(server.port)
    try:
        c.unity_connect()
        c.send(cmd("__ros_service", {"topic": "/svc/a", "message_name": "std_srvs/Trigger"}))
        c.send(cmd("__unity_service", {"topic": "/svc/b", "message_name": "std_srvs/Trigger"}))
        c.send(cmd("__topic_list", {}))
        c.recv_until("__topic_list")
        port = c.sock.getsockname()[1]
        info = next(i for i in clients_of(loop, server) if i.port == port)
        assert info.services == {"/svc/a": "ros", "/svc/b": "unity"}
        c.send(cmd("__remove_ros_service", {"topic": "/svc/a"}))
        c.send(cmd("__remove_unity_service", {"topic": "/svc/b"}))
        c.send(cmd("__remove_publisher", {"topic": GOALS}))
        c.send(frame(GOALS, goal_bytes(pos, quat)))
        p, skipped = c.recv_until("__error")
        assert "Not registered" in json.loads(p)["text"] and SOLUTIONS not in skipped
        c.send(cmd("__request", {"srv_id": 7}))  # a service request we cannot answer: error, stay in step
        c.send(frame("/svc/none", b""))
        p, _ = c.recv_until("__error")
        assert "/svc/none" in json.loads(p)["text"]
        c.send(cmd("__topic_list", {}))
        c.recv_until("__topic_list")
        info = next(i for i in clients_of(loop, server) if i.port == port)
        assert info.services == {} and GOALS not in info.publications
    finally:
        c.close()


def test_subscribing_the_solutions_with_a_wrong_type_is_refused(server, kin):
    c = Client(server.port)
    try:
        c.handshake()
        c.send(cmd("__subscribe", {"topic": SOLUTIONS, "message_name": "std_msgs/String"}))
        p, _ = c.recv_until("__error")
        assert "sensor_msgs/JointState" in json.loads(p)["text"]
    finally:
        c.close()


MALFORMED = {
    "destination length": struct.pack("<I", 2000) + b"x" * 16,
    "payload length": struct.pack("<I", len(GOALS)) + GOALS.encode() + struct.pack("<I", 32 * 1024 * 1024) + b"\0" * 16,
    "JSON": frame("__subscribe", b"{not json"),
    "deserialize": None,  # a truncated EEPoseGoals, after __publish
}


@pytest.mark.parametrize("kind", list(MALFORMED))
def test_malformed_frame_closes_only_that_connection(loop, server, kin, kind):
    pos, quat, Tg = goal_of(kin, HOME_JOINTS)
    good = Client(server.port)
    bad = Client(server.port)
    try:
        good.unity_connect()
        bad.handshake()
        if kind == "deserialize":
            bad.send(cmd("__publish", {"topic": GOALS, "message_name": "relaxed_ik_ros1/EEPoseGoals", "queue_size": 10, "latch": False}))
            bad.send(frame(GOALS, goal_bytes(pos, quat)[:50]))
        else:
            bad.send(MALFORMED[kind])
        p, _ = bad.recv_until("__error")
        assert kind in json.loads(p)["text"]
        expect_closed(bad)
        # the other client, connected all along, is still served
        pe, _ = goal_error(kin, good.solve(pos, quat), Tg)
        assert pe <= POS_TOL
        good.send(cmd("__topic_list", {}))
        good.recv_until("__topic_list")
        assert wait_for(lambda: len(clients_of(loop, server)) == 1)
    finally:
        good.close()
        bad.close()


def test_two_clients_each_get_answers_for_their_own_goals(loop, server, kin):
    qa, qb = HOME_JOINTS + np.array([0.5, 0, 0, 0, 0, 0, 0]), HOME_JOINTS + np.array([-0.5, 0.2, 0, -0.3, 0, 0, 0])
    (pa, oa, Ta), (pb, ob, Tb) = goal_of(kin, qa), goal_of(kin, qb)
    assert np.linalg.norm(pa - pb) > 0.2
    a, b = Client(server.port), Client(server.port)
    try:
        a.unity_connect()
        b.unity_connect()
        ans_a, ans_b = [], []
        for _ in range(30):  # both goals in flight at the server at once
            a.send(frame(GOALS, goal_bytes(pa, oa)))
            b.send(frame(GOALS, goal_bytes(pb, ob)))
            ans_a.append(np.asarray(joint_state(a.recv_until(SOLUTIONS)[0]).position))
            ans_b.append(np.asarray(joint_state(b.recv_until(SOLUTIONS)[0]).position))
            time.sleep(0.005)
        for ja, jb in zip(ans_a, ans_b):
            assert goal_error(kin, ja, Ta)[0] <= POS_TOL and goal_error(kin, ja, Tb)[0] > 0.1
            assert goal_error(kin, jb, Tb)[0] <= POS_TOL and goal_error(kin, jb, Ta)[0] > 0.1
        with pytest.raises(socket.timeout):
            a.recv(timeout=0.2)  # exactly one answer per goal
        infos = clients_of(loop, server)
        sessions = {id(i.session) for i in infos}
        assert len(infos) == 2 and len(sessions) == 2  # a session per connection
    finally:
        a.close()
        b.close()


def test_address_not_in_the_allow_list_is_refused(loop):
    srv = make_server(loop, allow=["127.0.0.2"])
    try:
        c = Client(srv.port)  # from 127.0.0.1
        try:
            expect_closed(c)  # closed at once, not even the handshake
        finally:
            c.close()
        assert wait_for(lambda: len(loop.call(lambda: list(srv.refused))) == 1)
        assert loop.call(lambda: srv.refused[0][1]).startswith("127.0.0.1:")
        assert clients_of(loop, srv) == []
        ok = Client(srv.port, source="127.0.0.2")  # an allowed address gets in
        try:
            assert ok.handshake()["version"] == "v0.7.0"
        finally:
            ok.close()
    finally:
        loop.run(srv.stop())


def test_a_burst_of_goals_drops_the_oldest_and_answers_the_newest(loop, server, kin):
    """Goals arriving faster than the IK answers are dropped oldest first, like a ROS publisher
    queue (queue_size from __publish); every goal is either answered once or counted dropped."""
    qs = random_walk(kin, 300, step=0.002, seed=5)
    c = Client(server.port)
    try:
        c.unity_connect()
        c.send(b"".join(frame(GOALS, goal_bytes(*goal_of(kin, q)[:2])) for q in qs))
        answers = []
        while True:
            try:
                p, _ = c.recv_until(SOLUTIONS, timeout=1.0)
            except TimeoutError:
                break
            answers.append(np.asarray(joint_state(p).position))
        info = next(i for i in clients_of(loop, server) if i.port == c.sock.getsockname()[1])
        assert info.goals == 300
        assert len(answers) + info.goals_dropped == 300
        assert info.goals_dropped > 0  # the burst outran the IK
        last = hold(c, kin, qs[-1])  # the newest goal was kept; holding it converges
        assert last[1] <= POS_TOL
    finally:
        c.close()


def test_a_silent_connection_is_closed_after_the_idle_timeout(loop):
    srv = make_server(loop, idle_timeout=0.4)
    try:
        c = Client(srv.port)
        try:
            c.handshake()
            p, _ = c.recv_until("__error", timeout=3.0)
            assert "keepalive" in json.loads(p)["text"]
            expect_closed(c)
        finally:
            c.close()
        assert wait_for(lambda: clients_of(loop, srv) == [])
    finally:
        loop.run(srv.stop())


# ---------------------------------------------------------------------------------------------
# recording
# ---------------------------------------------------------------------------------------------
def _dataset(tmp_path):
    try:
        from ardemo.dataset import Dataset
    except ImportError as exc:  # pragma: no cover - the store is written by another engineer
        pytest.skip(f"the dataset store (ardemo.dataset.Dataset) is not available yet: {exc}")
    return Dataset.create(tmp_path / "ds")


def _register_extras(c):
    for t in ("/ardemo/record", "/ardemo/gripper"):
        c.send(cmd("__publish", {"topic": t, "message_name": "std_msgs/Bool", "queue_size": 10, "latch": False}))


def test_recording_through_a_dataset_gives_a_ros_tcp_episode(loop, kin, tmp_path):
    from ardemo.server.rostcp import capture_session_factory

    ds = _dataset(tmp_path)
    srv = make_server(loop, capture_session_factory("reach3", dataset=ds, operator="tester"))
    qs = [HOME_JOINTS + np.array([0.004 * i, -0.003 * i, 0, 0.003 * i, 0, 0, 0]) for i in range(20)]
    c = Client(srv.port)
    try:
        c.unity_connect()
        _register_extras(c)
        c.send(frame("/ardemo/record", bool_bytes(True)))
        text = json.loads(c.recv_until("__log")[0])["text"]
        assert "recording episode" in text
        eid = text.split()[-1]
        answers = []
        for i, q in enumerate(qs):
            if i == 10:
                c.send(frame("/ardemo/gripper", bool_bytes(True)))
            pos, quat, _ = goal_of(kin, q)
            answers.append(c.solve(pos, quat))
            time.sleep(0.01)
        c.send(frame("/ardemo/record", bool_bytes(False)))
        text = json.loads(c.recv_until("__log")[0])["text"]
        assert text.endswith(eid) and "saved" in text
    finally:
        c.close()
        loop.run(srv.stop())
    ep = ds.load(eid)
    assert ep.meta.source == "ros-tcp" and ep.meta.complete and ep.meta.operator == "tester"
    assert len(ep) == 20 and list(ep.meta.joint_names) == list(ARM_JOINTS)
    assert list(ep.gripper) == [0] * 10 + [1] * 10
    # the boundary conversion: recorded EE = grip site in base_link of the configuration sent
    grip = np.array([kin.fk(q).pos for q in qs])
    np.testing.assert_allclose(ep.ee_pos, grip, atol=1e-6)
    np.testing.assert_allclose(ep.joints, np.array(answers), atol=1e-9)
    assert np.all(np.diff(ep.time) > 0)


def test_disconnect_mid_take_keeps_the_take_marked_incomplete(loop, kin, tmp_path):
    from ardemo.server.rostcp import capture_session_factory

    ds = _dataset(tmp_path)
    srv = make_server(loop, capture_session_factory("reach3", dataset=ds))
    try:
        c = Client(srv.port)
        c.unity_connect()
        _register_extras(c)
        c.send(frame("/ardemo/record", bool_bytes(True)))
        eid = json.loads(c.recv_until("__log")[0])["text"].split()[-1]
        pos, quat, _ = goal_of(kin, HOME_JOINTS)
        for _ in range(5):
            c.solve(pos, quat)
            time.sleep(0.01)
        c.close()  # the headset drops off mid-take
        assert wait_for(lambda: clients_of(loop, srv) == [])
    finally:
        loop.run(srv.stop())
    ep = ds.load(eid)
    assert ep.meta.complete is False and len(ep) == 5 and ep.meta.source == "ros-tcp"


# ---------------------------------------------------------------------------------------------
# library pieces
# ---------------------------------------------------------------------------------------------
def test_goal_converter_maps_gripper_link_in_torso_to_grip_site_in_base(kin):
    from ardemo.server.rostcp import GoalConverter

    conv = GoalConverter()
    for q in random_walk(kin, 5, step=0.5, seed=3):
        pos, quat, _ = goal_of(kin, q)
        bp, bq = conv.to_base(pos, quat)
        want = kin.fk(q)
        np.testing.assert_allclose(bp, want.pos, atol=1e-9)
        assert quat_angle(bq, want.quat) < 1e-6
        rp, rq = conv.from_base(bp, bq)
        np.testing.assert_allclose(rp, pos, atol=1e-9)
    same = GoalConverter("base_link", "grip")
    np.testing.assert_allclose(same.to_base([0.6, 0.1, 0.5], [1, 0, 0, 0])[0], [0.6, 0.1, 0.5], atol=1e-12)


def test_goal_converter_rejects_moving_or_unknown_frames():
    from ardemo.errors import ArdemoError
    from ardemo.server.rostcp import GoalConverter

    with pytest.raises(ArdemoError, match="moves with the arm"):
        GoalConverter("shoulder_pan_link", "gripper_link")
    with pytest.raises(ArdemoError, match="not rigidly attached"):
        GoalConverter("torso_lift_link", "elbow_flex_link")
    with pytest.raises(ArdemoError, match="not a body"):
        GoalConverter("no_such_link", "gripper_link")


def test_exposure_warning_and_allow_list():
    from ardemo.errors import ArdemoError
    from ardemo.server.rostcp import exposure_warning, is_allowed, parse_allow

    assert exposure_warning("127.0.0.1", 10000) is None
    w = exposure_warning("0.0.0.0", 10000, ["192.168.1.0/24"])
    assert w is not None and "no authentication" in w and "192.168.1.0/24" in w
    assert "refused" in exposure_warning("0.0.0.0", 10000)  # loopback-only allow-list on a LAN bind
    nets = parse_allow(None)
    assert is_allowed("127.0.0.1", nets) and is_allowed("::1", nets) and is_allowed("::ffff:127.0.0.1", nets)
    assert not is_allowed("192.168.1.5", nets)
    assert is_allowed("192.168.1.5", parse_allow(["192.168.1.0/24"]))
    with pytest.raises(ArdemoError):
        parse_allow(["not-an-address"])


# ---------------------------------------------------------------------------------------------
# latency (measured, not a timing goal: printed for the report)
# ---------------------------------------------------------------------------------------------
@pytest.mark.slow
def test_latency_at_100_hz_for_5_s(server, kin, capsys):
    """Goal -> JointState round trip on loopback, goals streamed at 100 Hz along a smooth path."""
    c = Client(server.port)
    recv_t: list[float] = []
    errs: list[float] = []
    sent: list[tuple[float, np.ndarray]] = []
    n = 500
    try:
        # a queue for every goal: on a busy machine the IK may fall behind 100 Hz, and then a
        # queue of 10 drops the oldest goals (ROS semantics, tested above); here every goal's
        # answer is timed
        c.unity_connect(queue_size=n)
        path = [HOME_JOINTS + 0.3 * np.sin(2 * np.pi * 0.2 * k / 100.0) * np.array([1, 0.5, 0.5, -0.5, 0.5, 0.5, 0.5]) for k in range(n)]
        stop = threading.Event()

        def reader():
            while len(recv_t) < n and not stop.is_set():
                p, _ = c.recv_until(SOLUTIONS, timeout=30.0)
                recv_t.append(time.perf_counter())
                k = len(recv_t) - 1
                errs.append(goal_error(kin_reader, np.asarray(joint_state(p).position), sent[k][1])[0])

        kin_reader = FetchKinematics()  # one model per thread
        goals = [goal_of(kin, q) for q in path]
        th = threading.Thread(target=reader, daemon=True)
        th.start()
        t0 = time.perf_counter()
        for k, (pos, quat, Tg) in enumerate(goals):
            target = t0 + k / 100.0
            while time.perf_counter() < target:
                time.sleep(max(0.0, min(0.001, target - time.perf_counter())))
            sent.append((time.perf_counter(), Tg))
            c.send(frame(GOALS, goal_bytes(pos, quat)))
        th.join(60)
        stop.set()
    finally:
        c.close()
    assert len(recv_t) == n, f"{len(recv_t)} of {n} goals answered"
    lat = np.array([r - s for r, (s, _) in zip(recv_t, sent)]) * 1000
    p50, p99 = np.percentile(lat, [50, 99])
    within = float(np.mean(np.array(errs) <= POS_TOL))
    with capsys.disabled():
        print(f"\nROS-TCP goal->solution latency at 100 Hz, {n} goals: p50 {p50:.2f} ms, p99 {p99:.2f} ms, max {lat.max():.2f} ms; "
              f"{within * 100:.1f}% of answers within 2 mm of their goal")
    assert within >= 0.95
