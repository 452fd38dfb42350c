"""Learning: the observation/action spec, learning data by replay, BC training, closed-loop eval.

Real MuJoCo replays, real torch training on a tiny synthetic dataset, real files; nothing mocked.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from ardemo.demonstrator.record import synthesize_dataset
from ardemo.dataset import Dataset
from ardemo.learn import LearnError, build_learning_data, resample, spec_for
from ardemo.learn.spec import SPEC_VERSION
from ardemo.processing import process_dataset
from ardemo.sim import replay_episode
from ardemo.sim.env import FetchJointEnv

torch = pytest.importorskip("torch")

from ardemo.learn.evaluate import evaluate, load_policy  # noqa: E402
from ardemo.learn.policy import PolicyConfig  # noqa: E402
from ardemo.learn.train import TrainConfig, train_from_config, train_run  # noqa: E402


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    """Two synthetic reach3 demonstrations, raw and processed (paper)."""
    root = tmp_path_factory.mktemp("learn")
    raw = Dataset.create(root / "raw")
    synthesize_dataset(raw, "reach3", 2, seed=3)
    proc = Dataset.create(root / "proc")
    process_dataset(raw, proc, method="paper")
    return root, raw, proc


@pytest.fixture(scope="module")
def learning(demos):
    _, _, proc = demos
    return build_learning_data(proc)


def test_spec_names_slices_and_observation_agree_with_the_simulator():
    for task in ("reach3", "push", "pick_place"):
        spec = spec_for(task)
        names = spec.obs_names()
        assert len(names) == spec.obs_dim == sum(s.stop - s.start for s in spec.obs_slices().values())
        assert len(spec.action_names()) == spec.action_dim == 8
        env = FetchJointEnv(task)
        obs, _ = env.reset(seed=5)
        o = spec.observe(env.sim, env.tracker.n_reached)
        assert o.shape == (spec.obs_dim,)
        np.testing.assert_allclose(spec.obs_field(o, "joints"), obs["joints"])
        np.testing.assert_allclose(spec.obs_field(o, "ee_pos"), obs["grip_pos"])
        np.testing.assert_allclose(spec.obs_field(o, "goal_from_ee"), obs["goal"] - obs["grip_pos"])
        assert spec.obs_field(o, "ee_quat")[0] >= 0 and abs(np.linalg.norm(spec.obs_field(o, "ee_quat")) - 1) < 1e-9
        if task != "reach3":
            np.testing.assert_allclose(spec.obs_field(o, "block_pos"), obs["block_pos"])
        assert spec.to_dict()["version"] == SPEC_VERSION
        env.close()


def test_learning_data_steps_reproduce_the_replay_in_the_env(learning):
    eps, drops = learning
    assert len(eps) == 2 and drops == []
    e = eps[0]
    assert e.processed and e.parent and np.allclose(np.diff(e.time), e.spec.control_dt)
    np.testing.assert_allclose(e.actions[:, :7], np.diff(e.targets, axis=0))
    env = FetchJointEnv("reach3")
    env.reset(options={"scene": e.scene, "joints": e.targets[0]})
    worst = 0.0
    for k in range(len(e)):
        o = e.spec.observe(env.sim, env.tracker.n_reached)
        worst = max(worst, float(np.max(np.abs(e.spec.obs_field(o, "ee_pos") - e.spec.obs_field(e.obs[k], "ee_pos")))))
        env.step(e.actions[k])
    assert env.tracker.episode_success()
    assert worst < 0.005  # m: stepping the env at 25 Hz with the actions retraces the observed path
    env.close()


def test_failed_and_incomplete_episodes_are_dropped_with_a_reason(demos, tmp_path):
    _, raw, _ = demos
    ep = raw.load(raw.ids()[0])
    ep.scene = {"waypoints": ep.scene["waypoints"] + np.array([0.0, 0.0, 0.08])}  # the path now misses them
    bad = Dataset.create(tmp_path / "bad")
    bad.write_episode(ep)
    eps, drops = build_learning_data(bad)
    assert eps == [] and len(drops) == 1 and "missed waypoint 1" in drops[0].reason
    with pytest.raises(LearnError, match="none of the 1 episodes .* replays successfully"):
        train_run(bad.path, tmp_path / "run", train=TrainConfig(epochs=1))
    with pytest.raises(LearnError, match="no complete episodes"):
        train_run(Dataset.create(tmp_path / "empty").path, tmp_path / "run2", train=TrainConfig(epochs=1))


def test_resample_keeps_the_span_the_target_path_and_unit_quaternions(learning):
    e = learning[0][0]
    r = resample(e, 1 / 30)
    assert r.spec.control_dt == pytest.approx(1 / 30) and r.time[-1] <= e.time[-1] + 1e-9
    np.testing.assert_allclose(r.targets[0], e.targets[0])
    np.testing.assert_allclose(r.actions[:, :7].sum(axis=0), r.targets[-1] - r.targets[0], atol=1e-12)
    q = r.spec.obs_field(r.obs, "ee_quat")
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0)
    assert set(np.unique(r.spec.obs_field(r.obs, "progress"))) <= {0.0, 1.0}


def test_training_lowers_the_loss_and_is_deterministic_for_a_seed(demos, tmp_path):
    _, _, proc = demos
    cfg = TrainConfig(epochs=40, seed=4)
    a = train_run(proc.path, tmp_path / "a", PolicyConfig.for_kind("bc-chunk"), cfg)
    losses = a.tasks[0].losses
    assert losses[-1] < 0.7 * losses[0]
    b = train_from_config(a.run / "config.json", tmp_path / "b")  # the config file repeats the run
    c = train_run(proc.path, tmp_path / "c", PolicyConfig.for_kind("bc-chunk"), TrainConfig(epochs=40, seed=5))
    sa, sb, sc = (torch.load(p / "reach3.pt", weights_only=True)["state_dict"] for p in (a.run, b.run, c.run))
    assert all(torch.equal(sa[k], sb[k]) for k in sa)
    assert not all(torch.equal(sa[k], sc[k]) for k in sa)
    cfg_file = json.loads((a.run / "config.json").read_text())
    assert cfg_file["train"]["seed"] == 4 and len(cfg_file["ids"]) == 2 and cfg_file["spec_version"] == SPEC_VERSION


@pytest.fixture(scope="module")
def run(demos, tmp_path_factory):
    _, _, proc = demos
    out = tmp_path_factory.mktemp("run") / "bc"
    train_run(proc.path, out, PolicyConfig.for_kind("bc"), TrainConfig(epochs=3))
    return out


def test_saved_rollouts_read_back_as_episodes_and_replay_to_the_same_verdict(run, tmp_path):
    rows = evaluate(run, "reach3", episodes=2, seed=0, save_rollouts=tmp_path / "rollouts", max_steps=60)
    assert [r.episode for r in rows] == [0, 1] and all(r.steps <= 60 for r in rows)
    ds = Dataset.open(tmp_path / "rollouts")
    assert sorted(ds.ids()) == sorted(r.rollout for r in rows)
    pol = load_policy(run, "reach3")
    train_keys = [np.asarray(s["waypoints"]) for s in pol.train_scenes]
    for r in rows:
        ep = ds.load(r.rollout)
        assert ep.meta.source == "policy" and ep.task == "reach3" and len(ep) == r.steps + 1
        assert not any(np.allclose(ep.scene["waypoints"], k) for k in train_keys)
        again = replay_episode(ep, settle=0.0)
        assert again.success == r.success
        assert again.final_distance == pytest.approx(r.final_distance, abs=0.01)


def test_run_errors_are_one_sentence(run, tmp_path):
    with pytest.raises(LearnError, match="trained on reach3, not on push"):
        load_policy(run, "push")
    cfg = json.loads((run / "config.json").read_text())
    other = tmp_path / "old"
    other.mkdir()
    (other / "config.json").write_text(json.dumps({**cfg, "spec_version": "ardemo.learn.spec/0"}))
    with pytest.raises(LearnError, match="spec 'ardemo.learn.spec/0'.*retrain"):
        load_policy(other, "reach3")
    (other / "config.json").write_text(json.dumps({**cfg, "format": "ardemo.learn.run/0"}))
    with pytest.raises(LearnError, match="format 'ardemo.learn.run/0'"):
        load_policy(other, "reach3")


def test_cli_train_eval_and_missing_torch(demos, tmp_path):
    _, _, proc = demos
    env = {**os.environ, "MUJOCO_GL": "egl", "COLUMNS": "400"}
    ardemo = [sys.executable, "-m", "ardemo"]
    r = subprocess.run([*ardemo, "train", str(proc.path), "--out", str(tmp_path / "run"), "--epochs", "2", "--policy", "bc-chunk"], capture_output=True, text=True, env=env)
    assert r.returncode == 0, r.stderr
    assert "reach3" in r.stdout and "config.json" in r.stdout
    r = subprocess.run([*ardemo, "eval", str(tmp_path / "run"), "--task", "pick_place"], capture_output=True, text=True, env=env)
    assert r.returncode == 1 and r.stderr.strip().count("\n") == 0 and "not on pick_place" in r.stderr
    # review verdicts decide what trains: rejected never, unreviewed unless --accepted-only
    ds = Dataset.open(proc.path)
    first = ds.ids()[0]
    ds.set_verdict(first, "rejected", reason="test")
    try:
        r = subprocess.run([*ardemo, "train", str(proc.path), "--out", str(tmp_path / "acc"), "--accepted-only"], capture_output=True, text=True, env=env)
        assert r.returncode == 1 and "no complete episodes to train on; skipped 1 rejected, 1 unreviewed" in r.stderr, r.stderr
    finally:
        ds.set_verdict(first, None)
    # without torch (an interpreter that cannot import it): one sentence naming the extra
    no_torch = "import sys; sys.modules['torch'] = None; from ardemo.cli import main; sys.argv = ['ardemo'] + sys.argv[1:]; main()"
    r = subprocess.run([sys.executable, "-c", no_torch, "train", str(proc.path), "--out", str(tmp_path / "nt")], capture_output=True, text=True, env=env)
    assert r.returncode == 1 and "pip install -e '.[learn]'" in r.stderr and r.stderr.strip().count("\n") == 0
