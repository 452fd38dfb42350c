"""End to end over ROS1 with a real rosmaster on loopback: sim-fetch + ``ardemo robot replay``.

Each module-level stack is Debian's ``rosmaster`` on 127.0.0.1 at a free port with a private
ROS_HOME (:class:`ardemo.ros.local.LocalRos`), and ``ardemo robot sim-fetch`` as a separate
process; both are stopped by PID. Episodes come from ``ardemo synth`` + ``ardemo process``.
The success test replays 20 processed episodes per task (the issue's figure; sim-fetch runs
faster than real time). ``bench/ros_replay_success.py`` compares it with the in-process replay.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
import xmlrpc.client
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from ardemo.dataset import Dataset
from ardemo.ros import limits as L
from ardemo.ros.figure import read_trace as trace_columns
from ardemo.ros.local import LocalRos

ARDEMO = str(Path(sys.executable).with_name("ardemo"))
TASKS = ("reach3", "push", "pick_place")
N_PER_TASK = 20
TIME_SCALE = "10"  # robot time is the sim's /clock: 10x the wall clock

pytestmark = pytest.mark.timeout(1800)


@pytest.fixture(scope="module")
def processed(tmp_path_factory) -> Path:
    """N_PER_TASK synthetic demonstrations per task (the three syntheses run side by side), processed."""
    root = tmp_path_factory.mktemp("ros_episodes")
    logs = {task: (root / f"synth-{task}.log").open("w") for task in TASKS}
    procs = {task: subprocess.Popen([ARDEMO, "synth", "--task", task, "--n", str(N_PER_TASK), "--out", str(root / f"raw-{task}"), "--seed", "11"],
                                    stdout=logs[task], stderr=subprocess.STDOUT) for task in TASKS}
    for task, p in procs.items():
        assert p.wait(timeout=900) == 0, (root / f"synth-{task}.log").read_text()
        logs[task].close()
    for task in TASKS:  # one processed dataset holding every task
        subprocess.run([ARDEMO, "process", str(root / f"raw-{task}"), "--out", str(root / "proc")], check=True, capture_output=True, timeout=600)
    return root / "proc"


@pytest.fixture(scope="module")
def ros(tmp_path_factory):
    stack = LocalRos(tmp_path_factory.mktemp("ros_stack")).start()
    try:
        stack.start_sim_fetch("--time-scale", TIME_SCALE, "--trace", str(stack.dir / "trace.csv"))
        yield stack
    finally:
        stack.stop()


def run(args: list[str], env: dict, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run(args, env={**env, "COLUMNS": "200"}, capture_output=True, text=True, timeout=timeout)


def read_trace(path: Path) -> dict[str, np.ndarray]:
    return trace_columns(path)[0]


def test_action_types_have_the_real_ros1_md5_sums():
    from ardemo.ros.msgs import control_msgs

    m = control_msgs()
    # the sums real ROS1 (control_msgs 1.5, Noetic) gives these types
    real = {
        "FollowJointTrajectoryAction": "bc4f9b743838566551c0390c65f1a248",
        "FollowJointTrajectoryGoal": "69636787b6ecbde4d61d711979bc7ecb",
        "FollowJointTrajectoryResult": "493383b18409bfb604b4e26c676401d2",
        "FollowJointTrajectoryFeedback": "10817c60c2486ef6b33e97dcd87f4474",
        "GripperCommandAction": "950b2a6ebe831f5d4f4ceaba3d8be01e",
        "GripperCommandGoal": "86fd82f4ddc48a4cb6856cfa69217e43",
        "GripperCommand": "680acaff79486f017132a7f198d40f08",
    }
    for name, md5 in real.items():
        assert getattr(m, name)._md5sum == md5, name
        assert getattr(m, name)._type == f"control_msgs/{name}"
    # the generated classes serialize and read back (what goes over the wire)
    from io import BytesIO

    g = m.FollowJointTrajectoryGoal()
    g.trajectory.joint_names = list(L.JOINT_NAMES)
    g.trajectory.points = [m.JointTrajectoryPoint(positions=[0.1] * 7, velocities=[0.0] * 7)]
    buf = BytesIO()
    g.serialize(buf)
    back = m.FollowJointTrajectoryGoal().deserialize(buf.getvalue())
    assert list(back.trajectory.joint_names) == list(L.JOINT_NAMES) and list(back.trajectory.points[0].positions) == [0.1] * 7


def test_processed_episodes_succeed_in_sim_fetch(processed, ros, tmp_path, capsys):
    """20 processed episodes per task: every one passes the safety check and its trajectory
    SUCCEEDS in the controllers; task success in sim-fetch >= 95 % per task (the issue's figure)."""
    out = tmp_path / "replay.json"
    proc = run([ARDEMO, "robot", "replay", str(processed), "--sim-scene", "--json", str(out)], ros.env, timeout=1500)
    rows = json.loads(out.read_text())
    assert len(rows) == N_PER_TASK * len(TASKS)
    errors = [f"{r['episode']}: {r['error']}" for r in rows if "error" in r]
    assert errors == [] and proc.returncode == 0, errors or proc.stdout + proc.stderr  # no refusal, no failed goal
    rates = {}
    for task in TASKS:
        rs = [r for r in rows if r["task"] == task]
        rates[task] = sum(bool(r["success"]) for r in rs) / len(rs)
    with capsys.disabled():
        print("\ntask success in sim-fetch over ROS: " + ", ".join(f"{t} {r:.0%} of {N_PER_TASK}" for t, r in rates.items()))
    for task, rate in rates.items():
        assert rate >= 0.95, (task, [r for r in rows if r["task"] == task and not r["success"]])
    for r in rows:
        assert r["arm_state"] == "SUCCEEDED" and r["error_code"] == 0 and r["final_error"] < L.GOAL_TOLERANCE
        if r["task"] == "pick_place":  # the grasp ends stalled on the block or reaches 0; the release opens fully
            close = [g for g in r["gripper"] if g["command"] == "close"]
            assert close and all(g["state"] == "SUCCEEDED" for g in close)
            assert r["gripper"][-1]["command"] == "open" and r["gripper"][-1]["reached_goal"] is True
    n_ok = sum(bool(r["success"]) for r in rows)
    assert f"task success in sim-fetch: {n_ok}/{len(rows)}" in proc.stdout


CLIENT = textwrap.dedent("""
    import json, sys
    import numpy as np
    from ardemo.ros.client import FetchClient
    from ardemo.ros.plan import Segment
    c = FetchClient(name="ardemo_test_client")
    from ardemo.ros.limits import position_limits
    q = c.wait_for_joints()
    lo, hi = position_limits()
    mid = np.where(np.isfinite(lo) & np.isfinite(hi), (lo + hi) / 2, 0.0)
    # 0.05 rad towards the middle of each joint's range: earlier tests may leave the arm near a limit
    seg = Segment(np.array([0.5]), (q + np.where(q > mid, -0.05, 0.05))[None, :], np.zeros((1, 7)))
    out = []
    for names in (sys.argv[1].split(","), None):
        goal = c.trajectory_goal(seg)
        if names is not None:
            goal.trajectory.joint_names = names
            goal.trajectory.points[0].positions = list(goal.trajectory.points[0].positions)[:len(names)]
            goal.trajectory.points[0].velocities = [0.0] * len(names)
        c.send_arm(goal)
        c.arm.wait_for_result(c.rospy.Duration(10))
        r = c.arm_result()
        out.append({"state": int(c.arm_state()), "code": int(r.error_code), "text": r.error_string})
    print(json.dumps(out))
""")


@pytest.mark.parametrize("names", [
    ["shoulder_pan_joint", "shoulder_lift_joint", "upperarm_roll_joint", "elbow_joint", "forearm_roll_joint", "wrist_flex_joint", "wrist_roll_joint"],
    list(L.JOINT_NAMES[:6]),
], ids=["wrong-name", "missing-joint"])
def test_a_goal_with_wrong_joint_names_gets_invalid_joints(ros, names):
    proc = run([sys.executable, "-c", CLIENT, ",".join(names)], ros.env, timeout=120)
    assert proc.returncode == 0, proc.stderr
    bad, good = json.loads(proc.stdout.strip().splitlines()[-1])
    assert bad["state"] == 4 and bad["code"] == -2  # ABORTED, INVALID_JOINTS
    assert good["state"] == 3 and good["code"] == 0, good  # the same goal with the right names succeeds


def test_an_episode_offset_by_two_pi_is_unwrapped_and_replays(processed, ros, tmp_path):
    src = Dataset.open(processed)
    ep = src.load(src.ids(task="reach3")[0])
    ep = ep.select(np.arange(len(ep)))
    ep.meta = replace(ep.meta, id=ep.id + "-offset")
    ep.joints[:, L.CONTINUOUS_MASK] += 2 * np.pi
    ds = Dataset.create(tmp_path / "offset")
    ds.write_episode(ep)
    check = run([ARDEMO, "robot", "check", str(tmp_path / "offset"), "--from-robot", "--json", str(tmp_path / "c.json")], ros.env)
    assert check.returncode == 0, check.stderr
    d = json.loads((tmp_path / "c.json").read_text())
    assert [j["turns_shifted"] for j in d["joints"] if j["continuous"]] == [-1, -1, -1]
    proc = run([ARDEMO, "robot", "replay", str(tmp_path / "offset"), "--sim-scene", "--json", str(tmp_path / "r.json")], ros.env)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    (r,) = json.loads((tmp_path / "r.json").read_text())
    assert r["success"] is True and r["final_error"] < L.GOAL_TOLERANCE


def test_without_real_a_robot_that_is_not_simulated_is_refused(processed, ros):
    master = xmlrpc.client.ServerProxy(ros.uri)
    reach = str(next((processed / "episodes").glob("reach3-*.h5")))
    trace = ros.dir / "trace.csv"
    master.deleteParam("/ardemo_test", L.SIMULATED_PARAM)
    try:
        n0 = len(read_trace(trace)["t"])
        proc = run([ARDEMO, "robot", "replay", reach], ros.env, timeout=120)
        time.sleep(0.5)
        tr = read_trace(trace)
    finally:
        master.setParam("/ardemo_test", L.SIMULATED_PARAM, True)
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "does not declare itself simulated" in lines[0] and "--real" in lines[0]
    assert len(tr["t"]) > n0 and not tr["goal_active"][n0:].any()  # no goal ran meanwhile
    # the same robot with --real moves
    proc = run([ARDEMO, "robot", "replay", reach, "--real"], ros.env, timeout=300)
    assert proc.returncode == 0, proc.stderr


def test_ctrl_c_mid_trajectory_stops_the_arm_within_0_2_s(processed, tmp_path):
    ep_file = str(next((processed / "episodes").glob("push-*.h5")))
    with LocalRos(tmp_path) as stack:  # its own robot, in real time, so wall-clock delays are the robot's
        trace = tmp_path / "trace.csv"
        stack.start_sim_fetch("--time-scale", "1", "--trace", str(trace))
        replay = stack.spawn([ARDEMO, "robot", "replay", ep_file], "replay.log")
        deadline = time.monotonic() + 120
        active_since = None
        while True:
            assert replay.poll() is None and time.monotonic() < deadline, (tmp_path / "replay.log").read_text()
            tr = read_trace(trace) if trace.exists() and trace.stat().st_size > 400 else None
            if tr is not None and len(tr["t"]) and tr["goal_active"][-1] and active_since is None:
                active_since = tr["wall"][np.argmax(tr["goal_active"] > 0)]
            if active_since is not None and time.time() - active_since > 2.0 and len(tr["t"]) > 6:  # into the main goal
                qn = np.stack([tr[f"measured_{n}"][-6:] for n in L.JOINT_NAMES], axis=1)
                if np.max(np.abs(qn[-1] - qn[0])) / (tr["t"][-1] - tr["t"][-6]) > 0.12:  # and moving briskly
                    break
            time.sleep(0.05)
        t_sigint = time.time()
        os.kill(replay.pid, signal.SIGINT)
        rc = replay.wait(30)
        time.sleep(1.5)
        tr = read_trace(trace)
    log = (tmp_path / "replay.log").read_text()
    assert rc != 0 and "stop" in log, log
    wall, q = tr["wall"], np.stack([tr[f"measured_{n}"] for n in L.JOINT_NAMES], axis=1)
    speed = np.max(np.abs(np.diff(q, axis=0)) / np.diff(tr["t"])[:, None], axis=1)
    before = (wall[1:] > t_sigint - 0.3) & (wall[1:] <= t_sigint)
    assert before.any() and speed[before].max() > 0.05  # the arm was moving when Ctrl-C came
    after = wall >= t_sigint + 0.2
    assert after.sum() > 50
    assert np.max(np.abs(q[after] - q[-1])) < 0.005  # and has stood still from 0.2 s after it
    # latency: SIGINT -> the stop goal ends the trajectory (wall clock); settling: then until every joint
    # moves slower than 0.02 rad/s for good (robot time, immune to the simulation's catch-up bursts)
    active = tr["goal_active"] > 0
    ended = np.flatnonzero(~active & (wall >= t_sigint - 0.02))
    assert ended.size, "the trajectory goal never ended"
    k = ended[0]
    moving = np.flatnonzero(speed > 0.02)
    rest = max(k, moving[-1] + 1) if moving.size else k
    latency, settle = wall[k] - t_sigint, tr["t"][rest] - tr["t"][k]
    print(f"Ctrl-C: stop goal took effect {latency:.3f} s after SIGINT, arm at rest {settle:.3f} s later")
    assert latency + settle <= 0.2
    ep = Dataset.open(processed).load(Path(ep_file).stem)
    assert np.max(np.abs(L.wrap_to_pi(q[-1] - ep.joints[-1]))) > 0.05  # it stopped short of the end
