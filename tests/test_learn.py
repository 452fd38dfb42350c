"""Learning: the observation/action spec, learning data by replay, BC training, closed-loop eval.

Real MuJoCo replays, real torch training on a tiny synthetic dataset, real files; nothing mocked.
"""

from __future__ import annotations

import dataclasses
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
    r = subprocess.run([*ardemo, "train", str(proc.path), "--out", str(tmp_path / "run"), "--epochs", "2", "--policy", "bc-chunk",
                        "--action-space", "ee", "--inputs", "relative"], capture_output=True, text=True, env=env)
    assert r.returncode == 0, r.stderr
    assert "reach3" in r.stdout and "config.json" in r.stdout
    saved = json.loads((tmp_path / "run" / "config.json").read_text())
    assert saved["policy"]["action_space"] == "ee" and saved["policy"]["inputs"] == "relative" and "--action-space ee" in saved["command"]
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


# --- bc-gmm: the mixture head over the chunk, phase inputs, approach labels ---

from ardemo.learn import gmm  # noqa: E402
from ardemo.learn.phase import PhaseTracker, phase_features  # noqa: E402
from ardemo.learn.train import approach_targets, key_steps  # noqa: E402


def test_gmm_head_keeps_two_branches_apart_where_l2_averages_them():
    """Half the labels say +1, half -1 for the same input: the mixture's committed mode is one
    of the branches, the L2 fit is their mean (the push failure of bc-chunk)."""
    torch.manual_seed(0)
    x = torch.zeros(256, 3)
    y = torch.where(torch.arange(256)[:, None, None] % 2 == 0, 1.0, -1.0).expand(256, 2, 7).contiguous()
    g = torch.zeros(256, 2)
    heads = {"nll": torch.nn.Linear(3, gmm.output_dim(2, 2)), "wta": torch.nn.Linear(3, gmm.output_dim(2, 2)), "l2": torch.nn.Linear(3, 2 * 7)}
    for name, net in heads.items():
        opt = torch.optim.Adam(net.parameters(), lr=0.05)
        for _ in range(300):
            out = net(x)
            loss = torch.mean((out.reshape(-1, 2, 7) - y) ** 2) if name == "l2" else getattr(gmm, name)(out, y, g, 2, 2)
            opt.zero_grad()
            loss.backward()
            opt.step()
    with torch.no_grad():
        for name in ("nll", "wta"):
            mu, grip, k = gmm.decode(heads[name](x[:1]).numpy()[0], 2, 2)
            assert mu.shape == (2, 7) and grip.shape == (2,) and k in (0, 1)
            assert np.all(np.abs(np.abs(mu) - 1.0) < 0.15), name  # a branch (wta: 0.9 with its 5 % relaxation), not the mean
        l2 = heads["l2"](x[:1]).numpy().reshape(2, 7)
    assert np.all(np.abs(l2) < 0.1)


def test_phase_tracker_matches_the_training_flags():
    spec = spec_for("pick_place")
    rng = np.random.default_rng(0)
    n = 40
    obs = rng.normal(size=(n, spec.obs_dim)) * 1e-3
    sl = spec.obs_slices()["block_pos"]
    obs[:, sl] = [0.6, 0.0, 0.42]
    obs[15:, sl.start] += 0.02  # pushed 2 cm at step 15
    obs[25:, sl.start + 2] += 0.05  # lifted at step 25
    cmd = -np.ones(n)
    cmd[10:30] = 1.0  # closed 10..29, opened at 30
    feats = phase_features(spec, obs, cmd)
    tr = PhaseTracker(spec)
    live = []
    for k in range(n):
        live.append(tr.features(obs[k]))
        tr.commanded(cmd[k])
    np.testing.assert_array_equal(feats, np.array(live))
    assert feats[10].tolist() == [0, 0, 0, 0] and feats[11].tolist() == [1, 0, 0, 0]
    assert feats[15, 2] == 1 and feats[25, 3] == 1 and feats[30, 1] == 0 and feats[31, 1] == 1 and feats[-1].tolist() == [1, 1, 1, 1]
    assert phase_features(spec_for("reach3"), np.zeros((5, spec_for("reach3").obs_dim)), -np.ones(5)).shape == (5, 0)
    high = phase_features(spec, obs, cmd, lifted_m=0.06)  # bc-gmm's lift flag height is a setting: 5 cm is not 6
    tr = PhaseTracker(spec, lifted_m=0.06)
    live = []
    for k in range(n):
        live.append(tr.features(obs[k]))
        tr.commanded(cmd[k])
    np.testing.assert_array_equal(high, np.array(live))
    assert not high[:, 3].any() and np.array_equal(high[:, :3], feats[:, :3])


def test_shared_gripper_is_one_logit_per_step_trained_on_every_sample():
    """With ``shared_gripper`` every component decodes the same gripper logits, and the
    winner-takes-all loss trains them at full weight whichever component wins (per-component
    logits get the 5 % relaxation weight where their component loses: pick_place opened
    mid-carry when such a component was committed)."""
    k, h = 3, 4
    assert gmm.output_dim(k, h, shared_gripper=True) == gmm.output_dim(k, h) - (k - 1) * h
    torch.manual_seed(0)
    out = torch.randn(16, gmm.output_dim(k, h, shared_gripper=True), requires_grad=True)
    y, g = torch.randn(16, h, 7), (torch.rand(16, h) > 0.5).float()
    gmm.wta(out, y, g, k, h, shared_gripper=True).backward()
    logits = out[:, -h:]
    expect = torch.autograd.grad(torch.nn.functional.binary_cross_entropy_with_logits(logits, g, reduction="none").mean(dim=1).mean(), out)[0]
    np.testing.assert_allclose(out.grad[:, -h:].numpy(), expect[:, -h:].numpy(), rtol=1e-5, atol=1e-7)
    for i in range(3):
        grips = gmm.split(out.detach().numpy()[i:i + 1], k, h, shared_gripper=True)[3]
        assert np.all(grips[0] == grips[0, :1])
        _, grip, _ = gmm.decode(out.detach().numpy()[i], k, h, shared_gripper=True)
        np.testing.assert_array_equal(grip, out.detach().numpy()[i, -h:])


def test_approach_labels_reach_the_key_pose_at_a_minimum_speed(learning):
    """A target path that decelerates into every key pose (minimum jerk, as the demonstrator
    moves): before a key the labels advance by max(demonstrated step, speed), stop at the key
    pose, and past the key step are the demonstrated targets."""
    e = learning[0][0]
    keys = key_steps(e)
    assert len(keys) == 3  # reach3: the three waypoint arrivals
    n = len(e)
    path, prev, val = np.zeros(n + 1), 0, 0.0
    for c in [*keys.tolist(), n]:
        tau = np.linspace(0.0, 1.0, c - prev + 1)
        path[prev:c + 1] = val + 0.2 * (10 * tau**3 - 15 * tau**4 + 6 * tau**5)
        prev, val = c, val + 0.2
    targets = np.repeat(e.targets[:1], n + 1, axis=0)
    targets[:, 0] += path
    le = dataclasses.replace(e, targets=targets)
    speed = 0.01
    lab = approach_targets(le, 8, speed)
    base = targets[np.minimum(np.arange(n)[:, None] + np.arange(8)[None, :] + 1, n)]
    np.testing.assert_allclose(lab[:, :, 1:], base[:, :, 1:])  # the path moves joint 0 only
    c = int(keys[1])
    for k in range(int(keys[0]), c):
        m = min(8, c - k)
        demo = np.diff(targets[k:k + m + 1, 0])
        expect = np.minimum(targets[k, 0] + np.cumsum(np.maximum(demo, speed)), targets[c, 0])
        np.testing.assert_allclose(lab[k, :m, 0], expect, atol=1e-12)
        np.testing.assert_allclose(lab[k, m:], base[k, m:])
    # three steps before the key the demonstration crawls on for three steps; the label arrives in one
    assert lab[c - 3, 0, 0] == pytest.approx(targets[c, 0]) and base[c - 3, 0, 0] < targets[c, 0] - 1e-4


def test_bc_gmm_trains_deterministically_acts_and_reloads(demos, tmp_path):
    _, _, proc = demos
    pol = PolicyConfig.for_kind("bc-gmm", modes=3, hidden=(64, 64))
    assert pol.execution == "ensemble" and pol.phase and pol.loss == "wta" and pol.chunk >= 8
    a = train_run(proc.path, tmp_path / "a", pol, TrainConfig(epochs=15, seed=2))
    assert a.tasks[0].losses[-1] < a.tasks[0].losses[0]
    b = train_from_config(a.run / "config.json", tmp_path / "b")
    sa, sb = (torch.load(p / "reach3.pt", weights_only=True)["state_dict"] for p in (a.run, b.run))
    assert all(torch.equal(sa[k], sb[k]) for k in sa)
    loaded = load_policy(a.run, "reach3")
    assert loaded.runner.cfg == pol
    obs = np.zeros(loaded.spec.obs_dim)
    chunk = loaded.runner.predict_chunk(obs)
    assert chunk.shape == (pol.chunk, 4) and np.all(np.isfinite(chunk))  # grip-point targets (the default) and the gripper
    rows = evaluate(a.run, "reach3", episodes=2, seed=0, max_steps=40)
    assert len(rows) == 2 and all(1 <= r.steps <= 40 for r in rows)
    again = evaluate(b.run, "reach3", episodes=2, seed=0, max_steps=40)
    assert [(r.final_distance, r.steps) for r in rows] == [(r.final_distance, r.steps) for r in again]
    with pytest.raises(LearnError, match="belong to bc-gmm"):
        PolicyConfig(kind="bc-chunk", chunk=8, modes=3)
    with pytest.raises(LearnError, match="belong to bc-gmm"):
        PolicyConfig(kind="bc-chunk", chunk=8, shared_gripper=True)
    first_round = PolicyConfig.from_dict({k: v for k, v in pol.to_dict().items() if k not in ("shared_gripper", "lift_flag_m")})
    assert pol.shared_gripper and pol.lift_flag_m == 0.05  # the defaults since the second round
    assert not first_round.shared_gripper and first_round.lift_flag_m == 0.02  # a run saved before them acts as trained


def test_relative_inputs_leave_out_every_absolute_position():
    from ardemo.learn.policy import input_columns

    spec = spec_for("push")
    cfg = PolicyConfig.for_kind("bc-gmm", inputs="relative")
    names = spec.obs_names() + ["phase"] * 4
    seen = [names[i] for i in input_columns(cfg, spec)]
    assert "ee_pos.z" in seen and "block_from_ee.x" in seen and "goal_from_block.y" in seen and seen.count("phase") == 4
    assert not any(n.startswith(("joints.", "block_pos.", "goal.")) or n in ("ee_pos.x", "ee_pos.y") for n in seen)
    assert PolicyConfig.for_kind("bc-gmm").inputs == "relative"  # bc-gmm's default since the third round
    assert list(input_columns(PolicyConfig.for_kind("bc-gmm", inputs="all"), spec)) == list(range(spec.obs_dim + 4))


def test_ee_targets_label_from_the_perturbed_grip_point_act_through_ik_and_reload(demos, learning, tmp_path):
    from ardemo.learn.train import _relative_targets, _training_arrays
    from ardemo.robot.kinematics import FetchKinematics

    eps, _ = learning
    pol = PolicyConfig.for_kind("bc-gmm", modes=2, hidden=(64, 64), inputs="relative", action_space="ee")
    train = TrainConfig(epochs=12, seed=1)
    obs_c, targets, _, joints_c = _training_arrays(eps, pol, train)
    rel = _relative_targets(eps[0].spec, pol, obs_c, targets, joints_c)
    kin = FetchKinematics()
    aim = kin.fk_many(targets[:, 3])[0]  # the grip point at the 4th target of each chunk
    ee = eps[0].spec.obs_field(obs_c, "ee_pos")
    assert rel.shape == (len(obs_c),) + targets.shape[:2] + (3,) and not np.allclose(ee[0], ee[1])  # copies' grip points differ
    for c in range(len(obs_c)):  # every copy's label leads from its own grip point to the same place
        np.testing.assert_allclose(ee[c] + rel[c, :, 3], aim, atol=1e-12)

    _, _, proc = demos
    run = train_run(proc.path, tmp_path / "ee", pol, train).run
    loaded = load_policy(run, "reach3")
    assert loaded.runner.cfg == pol
    env = FetchJointEnv("reach3")
    try:
        env.reset(seed=0)
        runner = loaded.runner
        runner.reset()
        errors = []
        for _ in range(15):
            a = runner.act(loaded.spec.observe(env.sim, env.tracker.n_reached), env.sim.target)
            assert a.shape == (8,) and np.all(np.isfinite(a)) and a[7] in (-1.0, 1.0)
            env.step(a)
            # the commanded joint target is the IK's answer for the predicted grip point
            np.testing.assert_allclose(env.sim.target, runner.last_ik.joints, atol=1e-9)
            errors.append(np.linalg.norm(kin.fk(env.sim.target).pos - runner.last_ee_target))
    finally:
        env.close()
    assert np.median(errors) < 2e-3
    chunk = PolicyConfig.for_kind("bc-chunk", action_space="ee")
    assert chunk.chunk == 8 and chunk.action_space == "ee" and PolicyConfig.for_kind("bc-chunk").action_space == "joints"
    with pytest.raises(LearnError, match="action space"):
        PolicyConfig(action_space="cartesian")
    old = PolicyConfig.from_dict({k: v for k, v in pol.to_dict().items() if k not in ("inputs", "action_space")})
    assert old.inputs == "all" and old.action_space == "joints"  # a run saved before the options acts as trained


def test_mirror_image_observations_are_fk_consistent_and_training_uses_them(demos, learning, tmp_path):
    from ardemo.robot.kinematics import FetchKinematics

    eps, _ = learning
    spec = eps[0].spec
    obs = eps[0].obs[::10]
    m = spec.mirror_y(obs)
    kin = FetchKinematics()
    pos, quat = kin.fk_many(spec.obs_field(obs, "joints"))
    fk = spec.with_arm(obs, spec.obs_field(obs, "joints"), pos, quat)  # the FK pose of the measured joints
    mpos, mquat = kin.fk_many(spec.obs_field(m, "joints"))
    mfk = spec.mirror_y(fk)  # the mirrored arm is where the mirrored grip pose is
    np.testing.assert_allclose(spec.obs_field(mfk, "ee_pos"), mpos, atol=1e-9)
    np.testing.assert_allclose(spec.obs_field(mfk, "ee_quat"), np.where(mquat[:, :1] < 0, -mquat, mquat), atol=1e-9)
    np.testing.assert_allclose(spec.obs_field(m, "goal_from_ee"), spec.obs_field(m, "goal") - spec.obs_field(m, "ee_pos"), atol=1e-12)
    assert np.allclose(spec.obs_field(m, "ee_pos")[:, 1], -spec.obs_field(obs, "ee_pos")[:, 1])
    np.testing.assert_allclose(spec.mirror_y(m), obs, atol=1e-15)
    _, _, proc = demos
    pol = PolicyConfig.for_kind("bc-chunk", hidden=(32,), action_space="ee", inputs="relative")
    a = train_run(proc.path, tmp_path / "m", pol, TrainConfig(epochs=3, seed=0, mirror=True))
    b = train_run(proc.path, tmp_path / "n", pol, TrainConfig(epochs=3, seed=0))
    ca, cb = (torch.load(r.run / "reach3.pt", weights_only=True) for r in (a, b))
    assert ca["train"]["mirror"] and not cb["train"]["mirror"]
    # the mirror copies are in the data: the grip point's y is centred on the mirror plane
    assert abs(ca["norm"]["obs_mean"][spec.obs_slices()["ee_pos"].start + 1]) < 1e-9 < abs(cb["norm"]["obs_mean"][spec.obs_slices()["ee_pos"].start + 1])
