"""Replay of episodes in our joint-driven env and in the stock gymnasium-robotics envs."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ardemo.dataset import Dataset
from ardemo.errors import ArdemoError
from ardemo.sim import judge_episode, replay_dataset, replay_episode, summarize, waypoint_arrivals
from ardemo.sim.scripted import default_scene, scripted_episode

TASKS = ("reach3", "push", "pick_place")


@pytest.fixture(scope="module")
def good():
    return {t: scripted_episode(t) for t in TASKS}


@pytest.fixture(scope="module")
def missed():
    # the plan aims 12 cm to the side of the block / waypoints
    return {t: scripted_episode(t, default_scene(t), miss=0.12) for t in TASKS}


@pytest.mark.parametrize("task", TASKS)
def test_scripted_attempt_succeeds_in_both_judges(good, task):
    ep = good[task]
    ours = replay_episode(ep)
    stock = judge_episode(ep)
    assert ours.judge == "ardemo" and stock.judge == "gymnasium"
    assert ours.success, ours
    assert stock.success, stock
    limit = 0.02 if task == "reach3" else 0.05
    assert ours.final_distance < limit and stock.final_distance < limit
    assert ours.max_grip_error < 0.01  # tracking within the stated 1 cm
    assert ours.max_joint_error < 0.01
    assert np.isnan(stock.max_joint_error) and stock.max_grip_error < 0.02
    assert ours.duration == pytest.approx(ep.duration) and ours.n_samples == len(ep)
    assert ours.clipped_samples == 0  # the recording respects the velocity limits: replayed as is
    if task == "reach3":
        assert ours.waypoint_success == [True, True, True] == stock.waypoint_success
        assert np.allclose(ours.goal, ep.scene["waypoints"]) and np.allclose(stock.goal, ep.scene["waypoints"])
    else:  # both sims started from the episode's /scene
        for r in (ours, stock):
            assert np.allclose(r.block_start, ep.scene["block_pos"], atol=2e-4), (r.judge, r.block_start)
            assert np.allclose(r.goal, ep.scene["goal_pos"], atol=1e-9), r.judge


@pytest.mark.parametrize("task", TASKS)
def test_missed_attempt_fails_in_both_judges(missed, task):
    ep = missed[task]
    ours = replay_episode(ep)
    stock = judge_episode(ep)
    assert not ours.success, ours
    assert not stock.success, stock
    assert ours.final_distance > 0.05 and stock.final_distance > 0.05


def test_pick_place_needs_a_real_grasp(good):
    """The block must travel with the gripper: with the fingers never closing it stays put."""
    ep = good["pick_place"]
    open_ep = ep.select(np.arange(len(ep)))
    open_ep.gripper[:] = 0
    assert not replay_episode(open_ep).success
    assert not judge_episode(open_ep).success


@pytest.mark.parametrize("task", ["reach3", "pick_place"])
def test_downsampled_episode_replays(good, task):
    """Every 12th sample plus the gripper changes and the ends (what key-preserving downsampling
    keeps): the joint target is interpolated within each interval and the task still succeeds."""
    ep = good[task]
    change = np.flatnonzero(np.diff(ep.gripper.astype(int)) != 0)
    idx = np.unique(np.concatenate([np.arange(0, len(ep), 12), change, change + 1, [len(ep) - 1]]))
    sparse = ep.select(idx)
    sparse.meta.processing = {"method": "test-every-12"}
    sparse.meta.parent = ep.id
    assert len(sparse) < len(ep) / 8
    ours = replay_episode(sparse)
    stock = judge_episode(sparse)
    assert ours.processed and ours.success and stock.success and ours.clipped_samples == 0
    assert ours.duration == pytest.approx(ep.duration)


def test_replay_dataset_and_summary(tmp_path, good):
    ds = Dataset.create(tmp_path / "ds")
    for task in ("reach3", "push"):
        ds.write_episode(good[task])
    done = []
    results = replay_dataset(ds, judge="both", progress=done.append)
    assert done == [1, 1]
    assert [(r.task, r.judge) for r in sorted(results, key=lambda r: (r.task, r.judge))] == [
        ("push", "ardemo"), ("push", "gymnasium"), ("reach3", "ardemo"), ("reach3", "gymnasium")]
    rows = json.loads(json.dumps([r.to_dict() for r in results]))  # JSON-clean (NaN -> null)
    for row in rows:
        assert {"episode", "task", "judge", "success", "final_distance"} <= row.keys()
    assert all(r["success"] for r in rows)
    summary = summarize(results)
    assert {(s["task"], s["judge"]) for s in summary} == {("push", "ardemo"), ("push", "gymnasium"), ("reach3", "ardemo"), ("reach3", "gymnasium")}
    assert all(s["success_rate"] == 1.0 and s["episodes"] == 1 for s in summary)
    only = replay_dataset(tmp_path / "ds", judge="ardemo", task="push")
    assert len(only) == 1 and only[0].judge == "ardemo" and only[0].task == "push"


def test_bad_input_is_one_clear_error(good):
    ep = good["push"]
    with pytest.raises(ArdemoError, match="fewer than two samples"):
        replay_episode(ep.select(np.array([0])))
    with pytest.raises(ArdemoError, match="unknown judge"):
        replay_dataset([], judge="robot")


def test_waypoint_arrivals_are_ordered():
    path = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [1, 0, 0], [0, 0, 0], [1, 0, 0.0]])
    wps = np.array([[2, 0, 0], [0, 0, 0.0], [1, 0, 0]])
    idx, d = waypoint_arrivals(path, wps)
    # w0 at index 2; w1 must come later (4, not 0); w2 after that (5, not 1 or 3)
    assert idx.tolist() == [2, 4, 5] and d.tolist() == [0.0, 0.0, 0.0]
    idx, d = waypoint_arrivals(path[:5], wps)  # w2 never comes after w1: the closest in order
    assert idx.tolist()[:2] == [2, 3] or idx.tolist()[:2] == [2, 4]
    assert d.sum() == pytest.approx(1.0)


def test_recorded_demonstration_reproduces_its_scene_and_succeeds():
    """A demonstration recorded through the live pipeline (synthetic demonstrator -> CaptureSession)."""
    from ardemo.demonstrator import record_synthetic_episode

    ep = record_synthetic_episode("pick_place", seed=1)
    assert ep.meta.source == "synthetic" and ep.truth_ee_pos is not None
    ours = replay_episode(ep)
    stock = judge_episode(ep)
    for r in (ours, stock):
        assert np.allclose(r.block_start, ep.scene["block_pos"], atol=2e-4), r.judge
        assert np.allclose(r.goal, ep.scene["goal_pos"], atol=1e-9), r.judge
    assert ours.success and stock.success
