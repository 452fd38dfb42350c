"""The opt-in ``line`` push plan: one leg along the block->goal line (PushTask(push_style="line")).

Its geometry, that its scenes are the default (``faces``) scenes, that its synthesized
demonstrations replay successfully in the judge's sim, and ``ardemo synth --push-style``.
"""

import numpy as np
import pytest

from ardemo.dataset import Dataset
from ardemo.demonstrator import DemonstratorConfig
from ardemo.demonstrator.record import synthesize_dataset
from ardemo.errors import TaskError
from ardemo.sim import FetchJointEnv
from ardemo.sim.replay import replay_episode
from ardemo.tasks import KIND_ARRIVAL, KIND_GRASP, KIND_RELEASE, KIND_START, PushTask, get_task
from ardemo.tasks import table

from test_cli import ardemo, assert_one_sentence_error

B = np.array([0.62, 0.08, table.BLOCK_Z])
G = np.array([0.70, -0.05, table.BLOCK_Z])
SCENE = {"block_pos": B, "block_quat": [1, 0, 0, 0], "goal_pos": G}


def test_line_plan_is_one_push_along_the_block_goal_line_through_the_centre():
    task = PushTask(push_style="line")
    plan = task.plan(SCENE)
    assert [k.name for k in plan] == ["start", "pinch", "above_pre_push", "pre_push", "push_end", "lift_release"]
    assert [k.kind for k in plan] == [KIND_START, KIND_GRASP, KIND_ARRIVAL, KIND_ARRIVAL, KIND_ARRIVAL, KIND_RELEASE]
    assert [k.gripper for k in plan] == [0, 1, 1, 1, 1, 0]
    u = (G - B) / np.linalg.norm(G - B)
    above, pre, end, lift = (k.pos for k in plan[2:])
    # pre-push and push end lie on the line through the block's centre and the goal, at block height
    for p in (pre, end):
        assert np.linalg.norm(np.cross(p - B, u)) < 1e-12 and p[2] == pytest.approx(table.BLOCK_Z)
    u_, contact = task.push_geometry(SCENE)
    np.testing.assert_allclose(u_, u)
    # the paddle (axis-aligned box) first touches the axis-aligned block at this offset
    assert contact == pytest.approx(min((table.BLOCK_HALF + table.PADDLE_HALF_X) / abs(u[0]), (table.BLOCK_HALF + table.PADDLE_HALF_Y) / abs(u[1])))
    assert (B - pre) @ u == pytest.approx(contact + 0.05)  # behind the block by the approach gap
    np.testing.assert_allclose(end + contact * u, G)  # stops with the block's centre on the goal
    assert plan[4].straight and np.allclose(above[:2], pre[:2]) and np.allclose(lift[:2], end[:2])
    # the default plan of the same scene is two face-on legs: the style really changes the plan
    assert len(get_task("push").push_legs(SCENE)) == 2
    over = PushTask(push_style="line", line_overshoot=0.01).plan(SCENE)[4].pos
    np.testing.assert_allclose(over, end + 0.01 * u)


def test_an_unknown_push_style_is_a_task_error():
    with pytest.raises(TaskError, match="push style"):
        PushTask(push_style="diagonal")


def test_line_scenes_are_the_default_scenes():
    line, faces = PushTask(push_style="line"), get_task("push")
    for seed in range(3):
        a = line.sample_scene(np.random.default_rng(seed))
        b = faces.sample_scene(np.random.default_rng(seed))
        for k in b:
            np.testing.assert_array_equal(a[k], b[k])


@pytest.fixture(scope="module")
def line_demos(tmp_path_factory):
    ds = Dataset.create(tmp_path_factory.mktemp("line") / "ds")
    ids = synthesize_dataset(ds, PushTask(push_style="line"), 3, seed=0, config=DemonstratorConfig.noise_free())
    return ds, ids


def test_synthesized_line_demonstrations_replay_successfully(line_demos):
    ds, ids = line_demos
    env = FetchJointEnv("push")
    for eid in ids:
        ep = ds.load(eid)
        assert ep.task == "push"
        r = replay_episode(ep, env)
        assert r.success, f"{eid}: block {100 * r.final_distance:.1f} cm from the goal"
        # and the block really travelled: the goal is at least 8 cm from its start
        assert np.linalg.norm(np.asarray(r.goal) - np.asarray(r.block_start)) >= 0.08


def test_cli_synth_push_style_line(tmp_path):
    out = tmp_path / "ds"
    r = ardemo("synth", "--task", "push", "--push-style", "line", "--n", "1", "--out", out, "--seed", "3")
    assert r.returncode == 0, r.stderr
    ds = Dataset.open(out)
    (eid,) = ds.ids(task="push")
    ep = ds.load(eid)
    line = PushTask(push_style="line").plan(ep.scene)
    faces = get_task("push").plan(ep.scene)
    # the demonstrator followed the line plan: one event per keyframe after the start, and the
    # noise-free path passes through the line's pre-push pose
    assert len(ep.truth_event_kind) == len(line) - 1 != len(faces) - 1
    assert np.min(np.linalg.norm(ep.truth_ee_pos - line[3].pos, axis=1)) < 0.01
    for bad, words in ((("--task", "reach3", "--push-style", "line"), "push task only"), (("--task", "push", "--push-style", "zigzag"), "unknown push style")):
        text = assert_one_sentence_error(ardemo("synth", *bad, "--n", "1", "--out", tmp_path / "x"))
        assert words in text
