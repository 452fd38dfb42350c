"""``ardemo robot check``: the safety check of a trajectory before a real Fetch gets it (no ROS needed)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from ardemo.dataset import Dataset, Episode
from ardemo.ros import limits as L
from ardemo.ros.plan import CheckOptions, hermite_peaks, plan_episode
from ardemo.sim.scripted import scripted_episode

ARDEMO = str(Path(sys.executable).with_name("ardemo"))
TWO_PI = 2 * np.pi
WRIST = L.JOINT_NAMES.index("wrist_roll_joint")


@pytest.fixture(scope="module")
def base() -> Episode:
    return scripted_episode("pick_place")


def variant(ep: Episode, suffix: str, joints=None, time=None) -> Episode:
    out = ep.select(np.arange(len(ep)))
    out.meta = replace(out.meta, id=f"{ep.id}-{suffix}")
    if joints is not None:
        out.joints = np.asarray(joints, dtype=np.float64)
    if time is not None:
        out.time = np.asarray(time, dtype=np.float64)
    return out


def test_a_wrist_wound_four_turns_is_refused(base, tmp_path):
    q = base.joints.copy()
    q[:, WRIST] += np.linspace(0.0, 4 * TWO_PI, len(q))  # 4 turns over the episode, each step small
    ep = variant(base, "wound", joints=q)
    plan = plan_episode(ep)
    assert not plan.ok and any("wrist_roll_joint travels" in r for r in plan.reasons)
    ds = Dataset.create(tmp_path / "ds")
    ds.write_episode(ep)
    proc = subprocess.run([ARDEMO, "robot", "check", str(ds.episode_path(ep.id))], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1, proc.stdout + proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert lines and all(ln.startswith("refused:") for ln in lines) and "Traceback" not in proc.stderr
    assert any("wrist_roll_joint travels" in ln and "4.0 turns" in ln for ln in lines)


def test_a_roll_offset_by_two_pi_is_unwrapped_to_the_measured_start(base):
    q = base.joints.copy()
    q[:, list(np.flatnonzero(L.CONTINUOUS_MASK))] += TWO_PI
    plan = plan_episode(variant(base, "offset", joints=q), start=base.joints[0])
    assert plan.ok, plan.reasons
    assert list(plan.turns_shifted[L.CONTINUOUS_MASK]) == [-1, -1, -1] and not plan.turns_shifted[~L.CONTINUOUS_MASK].any()
    np.testing.assert_allclose(plan.trajectory.positions[0], base.joints[0], atol=1e-9)
    # a recording that jumps by a whole turn (a logger that wrapped to [-pi, pi]) is unwrapped too
    q2 = base.joints.copy()
    q2[len(q2) // 2:, WRIST] += TWO_PI
    plan2 = plan_episode(variant(base, "jump", joints=q2), start=base.joints[0])
    assert plan2.ok, plan2.reasons
    assert np.max(np.abs(np.diff(plan2.trajectory.positions[:, WRIST]))) < 0.5


def test_steps_over_pi_and_joints_at_their_limits_are_refused(base):
    q = base.joints.copy()
    k = len(q) // 2
    q[:k, 3], q[k:, 3] = 1.6, -1.6  # elbow_flex jumps 3.2 rad (> pi) within its limits
    q[k:, 5] = 2.155  # wrist_flex within 0.01 rad of 2.16
    reasons = plan_episode(variant(base, "bad", joints=q)).reasons
    assert any(r.startswith("elbow_flex_joint steps 3.20 rad") for r in reasons), reasons
    assert any(r.startswith("wrist_flex_joint reaches") for r in reasons), reasons
    assert plan_episode(base).ok  # the clean episode passes


@pytest.mark.parametrize("speed", [0.25, 0.5, 1.0])
def test_timing_stays_within_speed_times_the_moveit_limits(base, speed):
    fast = variant(base, "fast", time=base.time / 8.0)  # 8x faster than recorded
    plan = plan_episode(fast, options=CheckOptions(speed=speed))
    assert plan.ok, plan.reasons
    assert plan.duration > fast.duration * 2  # it had to be stretched
    # recompute the peaks on the timed cubic independently of the plan's own numbers
    tr = plan.trajectory
    v, a = hermite_peaks(tr.positions, tr.velocities, np.diff(tr.times), n=33)
    assert np.all(v.max(axis=0) <= speed * L.moveit_velocity() * 1.01)
    assert np.all(a.max(axis=0) <= speed * L.moveit_acceleration() * 1.01)
    assert plan.peak_velocity.max() <= speed * 1.001 and plan.peak_acceleration.max() <= speed * 1.001


def test_a_slow_episode_keeps_its_own_timing(base):
    slow = variant(base, "slow", time=base.time * 20.0)
    plan = plan_episode(slow)
    assert plan.ok
    assert plan.duration == pytest.approx(slow.duration + 0.1, rel=1e-6)  # + the lead time of the first point


def test_the_move_to_start_is_slow_and_its_own_segment(base):
    start = base.joints[0] + np.array([0.6, -0.3, 0.5, 0.4, -0.5, 0.3, 1.0])
    plan = plan_episode(base, start=start)
    assert plan.ok
    assert plan.start_peak_velocity.max() <= 0.25 + 1e-9 and plan.start_peak_acceleration.max() <= 0.25 + 1e-9
    assert plan.move_to_start.times[0] > 0 and np.allclose(plan.move_to_start.velocities, 0)
    np.testing.assert_allclose(plan.move_to_start.positions[-1], plan.trajectory.positions[0])


def test_check_json_has_the_table_numbers(base, tmp_path):
    ds = Dataset.create(tmp_path / "ds")
    ds.write_episode(base)
    out = tmp_path / "check.json"
    proc = subprocess.run([ARDEMO, "robot", "check", str(tmp_path / "ds"), "--speed", "0.4", "--json", str(out)],
                          capture_output=True, text=True, timeout=120, env={**os.environ, "COLUMNS": "200"})
    assert proc.returncode == 0, proc.stderr
    d = json.loads(out.read_text())
    plan = plan_episode(base, options=CheckOptions(speed=0.4))
    assert d["ok"] and d["speed"] == 0.4 and d["duration"] == pytest.approx(plan.duration)
    assert [j["peak_acceleration_fraction"] for j in d["joints"]] == pytest.approx(list(plan.peak_acceleration))
    assert f"{d['duration']:.1f} s planned" in proc.stdout
    for j in d["joints"]:
        assert f"{j['peak_velocity_fraction']:.2f}" in proc.stdout
    assert [e["command"] for e in d["gripper_events"]] == ["open", "close", "open"]


def test_bad_start_argument_is_one_sentence(base, tmp_path):
    ds = Dataset.create(tmp_path / "ds")
    ds.write_episode(base)
    proc = subprocess.run([ARDEMO, "robot", "check", str(tmp_path / "ds"), "--start", "1,2,x"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 1 and proc.stderr.startswith("error:") and "Traceback" not in proc.stderr


NO_ROS = "import sys; sys.modules.update(rospy=None, actionlib=None, genpy=None, genmsg=None); from ardemo.cli import main; main()"


def test_without_ros_check_runs_and_robot_commands_say_what_to_install(base, tmp_path):
    ds = Dataset.create(tmp_path / "ds")
    ds.write_episode(base)
    check = subprocess.run([sys.executable, "-c", NO_ROS, "robot", "check", str(tmp_path / "ds")], capture_output=True, text=True, timeout=120)
    assert check.returncode == 0, check.stderr
    for cmd in (["robot", "replay", str(tmp_path / "ds")], ["robot", "sim-fetch"]):
        proc = subprocess.run([sys.executable, "-c", NO_ROS, *cmd], capture_output=True, text=True, timeout=120,
                              env={**os.environ, "COLUMNS": "200"})
        lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
        assert proc.returncode == 1 and len(lines) == 1 and "install_ros.sh" in lines[0] and "Traceback" not in proc.stderr, proc.stderr
