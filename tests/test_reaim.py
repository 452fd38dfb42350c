"""The closed-loop (re-aiming) push demonstrator with DART-style perturbations (issue 10's push goal).

Real synthesis, the live CaptureSession and the judge's MuJoCo replay; nothing mocked.
"""

from __future__ import annotations

import numpy as np
import pytest

from ardemo.demonstrator import (
    DemonstratorError,
    Perturbation,
    ReaimConfig,
    episode_seed,
    record_demo,
    record_synthetic_episode,
    synthesize,
)
from ardemo.demonstrator.reaim import block_yaw, face_legs, initial_legs, leg_keyframes
from ardemo.demonstrator.synth import scene_stream
from ardemo.sim.observe import BlockObserver
from ardemo.sim.replay import replay_episode
from ardemo.tasks import PushTask, get_task

SEED = episode_seed("push", 0, 0)
"""The bench's first push demonstration: with its perturbation drawn at fraction 1 (the first leg
2.2 cm to the side and 4.5 cm short) the open-loop plan ends the block 13 cm from the goal."""


@pytest.fixture(scope="module")
def observer():
    with BlockObserver() as obs:
        yield obs


def test_reaiming_corrects_a_perturbed_first_leg_that_open_loop_does_not(observer):
    perturbed = Perturbation(fraction=1.0)
    lateral, stop = perturbed.draw(SEED)
    assert abs(lateral) >= 0.01 and stop < -0.02  # the drawn error is the one described above

    open_loop = []
    ep_open = record_synthetic_episode("push", SEED, reaim=ReaimConfig(max_rounds=1, perturbation=perturbed), observe=observer, on_reaim=open_loop.append)
    closed = []
    ep_closed = record_synthetic_episode("push", SEED, reaim=ReaimConfig(perturbation=perturbed), observe=observer, on_reaim=closed.append)

    r_open, r_closed = replay_episode(ep_open), replay_episode(ep_closed)
    assert not r_open.success and r_open.final_distance > 0.05
    assert r_closed.success and r_closed.final_distance < 0.05
    res = closed[0]
    # the legs after the first were re-aimed at the block as seen (with the IK of 2026-12-16 a
    # third, corrective leg was needed; with that of 2026-12-17, whose grip point tracks the
    # push a little differently, the re-aimed second leg sufficed)
    assert res.perturbed and len(res.legs) >= 2
    assert len(open_loop[0].legs) == res.open_loop_legs == 2
    assert all(leg.observed for leg in res.legs[1:])  # every later leg aimed at the block it saw
    assert res.converged and max(res.residuals) <= ReaimConfig().replan_tol_m
    # the episode holds every leg: 1 pinch + 4 events per leg (3 arrivals, a lift or the release)
    assert len(ep_closed.truth_event_kind) == 1 + 4 * len(res.legs)
    assert res.final_distance < ReaimConfig().tolerance_m


def test_default_path_unchanged():
    """Without ``reaim`` the frames are the open-loop demonstrator's (values measured on main
    before the re-aiming demonstrator existed), and the explicit plan reproduces them."""
    seed = episode_seed("push", 0, 3)
    ep = record_synthetic_episode("push", seed)
    assert len(ep) == 842
    np.testing.assert_allclose(ep.joints[-1], [0.089329, -0.436238, -0.006948, 0.765558, 0.006656, 1.241481, 0.08424], atol=1e-5)
    task = get_task("push")
    scene = task.sample_scene(scene_stream(seed))
    again = record_demo(synthesize(task, scene, seed=seed, plan=task.plan(scene)))
    np.testing.assert_array_equal(again.joints, ep.joints)
    # the re-aiming planner's first legs are the open-loop plan's, keyframe for keyframe
    legs = initial_legs(task, scene)
    ours = leg_keyframes(task, legs, float(scene["block_pos"][2]))
    theirs = task.plan(scene)
    assert [k.kind for k in ours] == [k.kind for k in theirs]
    np.testing.assert_allclose([k.pos for k in ours], [k.pos for k in theirs], atol=1e-12)


def test_face_legs_follow_a_turned_block_and_perturbation_is_seeded():
    turned = np.array([np.cos(np.deg2rad(15)), 0.0, 0.0, np.sin(np.deg2rad(15))])  # 30° about z
    assert block_yaw(turned) == pytest.approx(np.deg2rad(30))
    assert block_yaw(np.array([np.cos(np.deg2rad(30)), 0, 0, np.sin(np.deg2rad(30))])) == pytest.approx(np.deg2rad(-30))  # 60° ≡ -30°
    b, g = np.array([0.70, 0.0, 0.425]), np.array([0.60, 0.05, 0.425])
    legs = face_legs(b, turned, g, 0.01)
    assert len(legs) == 2
    normals = [np.array([np.cos(np.deg2rad(30)), np.sin(np.deg2rad(30)), 0.0]), np.array([-np.sin(np.deg2rad(30)), np.cos(np.deg2rad(30)), 0.0])]
    for leg in legs:
        assert max(abs(leg.direction @ n) for n in normals) == pytest.approx(1.0)  # along one of the block's faces
    np.testing.assert_allclose(legs[-1].target[:2], g[:2], atol=1e-12)
    p = Perturbation(fraction=0.5)
    draws = [p.draw(episode_seed("push", 0, i)) for i in range(40)]
    assert draws == [p.draw(episode_seed("push", 0, i)) for i in range(40)]
    hit = [d for d in draws if d != (0.0, 0.0)]
    assert 10 <= len(hit) <= 30
    assert all(0.01 <= abs(lat) <= 0.025 and -0.05 <= stop <= 0.03 for lat, stop in hit)
    assert Perturbation(fraction=0.0).draw(SEED) == (0.0, 0.0)
    three = Perturbation(fraction=0.5, legs=3).draws(SEED)
    assert len(three) == 3 and three[0] == p.draw(SEED)  # more perturbed legs leave the first one's draw as it was


def test_reaim_refuses_what_it_cannot_do(observer):
    with pytest.raises(DemonstratorError, match="push task with face-on legs"):
        record_synthetic_episode("reach3", 1, reaim=ReaimConfig(), observe=observer)
    with pytest.raises(DemonstratorError, match="push task with face-on legs"):
        record_synthetic_episode(PushTask(push_style="line"), 1, reaim=ReaimConfig(), observe=observer)
    with pytest.raises(DemonstratorError, match="observer"):
        record_synthetic_episode("push", 1, reaim=ReaimConfig())
    with pytest.raises(DemonstratorError, match=r"\[0, 1\]"):
        Perturbation(fraction=1.5)


def test_cli_synth_re_aim(tmp_path):
    import os
    import subprocess
    import sys

    def run(*args):
        env = {**os.environ, "COLUMNS": "250"}  # the error box must not wrap the sentence
        return subprocess.run([sys.executable, "-m", "ardemo", "synth", *map(str, args)], capture_output=True, text=True, timeout=600, env=env)

    out = tmp_path / "ds"
    r = run("--task", "push", "--n", 1, "--out", out, "--re-aim", "--perturb", 1)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "recorded 1 push episodes" in r.stdout and "re-aiming push demonstrator" in r.stdout
    assert len(list((out / "episodes").glob("*.h5"))) == 1
    bad = run("--task", "reach3", "--n", 1, "--out", tmp_path / "r", "--re-aim")
    assert bad.returncode != 0 and "face-on legs only" in bad.stdout + bad.stderr
    bad = run("--task", "push", "--n", 1, "--out", tmp_path / "p", "--perturb", 0.5)
    assert bad.returncode != 0 and "needs --re-aim" in bad.stdout + bad.stderr
    assert not (tmp_path / "r").exists() and not (tmp_path / "p").exists()
