"""Symmetry augmentation (``TrainConfig.symmetry``): the square's group acting on training samples.

Real push plans, a real synthetic demonstration replayed in MuJoCo, real torch training; nothing
of ardemo mocked.
"""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest

from ardemo.demonstrator.record import synthesize_dataset
from ardemo.dataset import Dataset
from ardemo.learn import build_learning_data, spec_for
from ardemo.learn.errors import LearnError, SymmetryError
from ardemo.learn.symmetry import D4, augment, check_symmetry, group, rotate_quat, transform_obs
from ardemo.robot.fetch import TOP_DOWN_QUAT
from ardemo.tasks import PushTask
from ardemo.transforms import mat_to_quat, quat_to_mat

torch = pytest.importorskip("torch")

from ardemo.learn.policy import PolicyConfig, input_columns  # noqa: E402
from ardemo.learn.train import TrainConfig, _relative_targets, _training_arrays, read_config, train_from_config, train_run  # noqa: E402

EE_REL = {"action_space": "ee", "inputs": "relative"}


@pytest.fixture(scope="module")
def push(tmp_path_factory):
    """One synthetic push demonstration and its learning data."""
    ds = Dataset.create(tmp_path_factory.mktemp("sym") / "raw")
    synthesize_dataset(ds, "push", 1, seed=4)
    eps, drops = build_learning_data(ds)
    assert len(eps) == 1 and not drops
    return ds, eps


def _close(a, b) -> bool:
    return bool(np.allclose(a, b, atol=1e-12))


def test_the_eight_elements_form_the_square_group():
    assert len(D4) == 8 and len({g.round(12).tobytes() for g in D4}) == 8
    for a, b in itertools.product(D4, D4):  # closed under composition
        assert any(_close(a @ b, g) for g in D4)
    r90 = D4[1]
    assert _close(np.linalg.matrix_power(r90, 4), np.eye(2)) and not _close(r90 @ r90, np.eye(2))
    for m in D4[4:]:
        assert _close(m @ m, np.eye(2)) and np.linalg.det(m) < 0
    assert len(group("c4")) == 4 and all(np.linalg.det(g) > 0 for g in group("c4"))
    assert len(group("mirror")) == 2 and len(group("none")) == 1
    with pytest.raises(SymmetryError, match="unknown symmetry"):
        group("d6")


def test_observation_transforms_compose_like_the_group(push):
    _, eps = push
    spec = eps[0].spec
    obs = eps[0].obs[::7]
    pivot = np.array([0.6, 0.02])
    cols = input_columns(PolicyConfig.for_kind("bc-gmm"), spec)
    cols = cols[cols < spec.obs_dim]
    images = [transform_obs(spec, obs, g, pivot) for g in D4]
    assert len({np.round(im[:, cols], 9).tobytes() for im in images}) == 8  # 8 distinct inputs per sample
    x = obs
    for _ in range(4):
        x = transform_obs(spec, x, D4[1], pivot)
    np.testing.assert_allclose(x, obs, atol=1e-12)  # a quarter turn 4 times is the identity
    for m in D4[4:]:
        np.testing.assert_allclose(transform_obs(spec, transform_obs(spec, obs, m, pivot), m, pivot), obs, atol=1e-12)
    a, b = D4[1], D4[6]
    np.testing.assert_allclose(transform_obs(spec, transform_obs(spec, obs, b, pivot), a, pivot),
                               transform_obs(spec, obs, a @ b, pivot), atol=1e-12)  # a homomorphism
    sl = spec.obs_slices()
    rot = images[1]
    np.testing.assert_allclose(rot[:, sl["block_from_ee"]], rot[:, sl["block_pos"]] - rot[:, sl["ee_pos"]], atol=1e-12)
    np.testing.assert_allclose(rot[:, sl["block_from_ee"]][:, :2], obs[:, sl["block_from_ee"]][:, :2] @ a.T, atol=1e-12)
    np.testing.assert_allclose(rot[:, sl["ee_pos"]][:, 2], obs[:, sl["ee_pos"]][:, 2])  # heights are invariant
    # the y -> -y element is the mirror image on every column the relative network reads
    np.testing.assert_allclose(images[5][:, cols], spec.mirror_y(obs)[:, cols], atol=1e-12)


def test_quaternions_are_conjugated_and_top_down_stays_top_down():
    rng = np.random.default_rng(0)
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    R = quat_to_mat(q)
    spec = spec_for("push")
    for g in D4:
        G = np.eye(3)
        G[:2, :2] = g
        want = mat_to_quat(G @ R @ G.T)
        got = rotate_quat(q, g)
        assert min(np.abs(got - want).max(), np.abs(got + want).max()) < 1e-9
        obs = np.zeros(spec.obs_dim)
        obs[spec.obs_slices()["ee_quat"]] = TOP_DOWN_QUAT
        obs[spec.obs_slices()["block_quat"]] = [1.0, 0.0, 0.0, 0.0]
        out = transform_obs(spec, obs, g, np.zeros(2))
        np.testing.assert_allclose(spec.obs_field(out, "ee_quat"), TOP_DOWN_QUAT, atol=1e-12)  # the gripper's yaw is fixed
        np.testing.assert_allclose(spec.obs_field(out, "block_quat"), [1.0, 0.0, 0.0, 0.0], atol=1e-12)


def test_the_faces_push_plan_is_equivariant_up_to_the_paddle():
    """The premise: the plan of a transformed scene is the transformed plan (legs along the
    faces, the longer first), up to the paddle's 1.4 mm difference between its x and y half widths."""
    task = PushTask()
    rng = np.random.default_rng(1)
    start = task.plan(task.sample_scene(rng))[0].pos
    for _ in range(15):
        sc = task.sample_scene(rng)
        p0 = np.array([k.pos for k in task.plan(sc)])
        for g in D4[1:]:
            s2 = {k: np.array(v, dtype=float) for k, v in sc.items()}
            for key in ("block_pos", "goal_pos"):
                s2[key][:2] = (sc[key][:2] - start[:2]) @ g.T + start[:2]
            p1 = np.array([k.pos for k in task.plan(s2)])
            want = p0.copy()
            want[:, :2] = (p0[:, :2] - start[:2]) @ g.T + start[:2]
            assert p1.shape == want.shape and np.abs(p1 - want).max() < 1.5e-3


def test_labels_rotate_with_the_inputs(push):
    _, eps = push
    spec = eps[0].spec
    pol = PolicyConfig.for_kind("bc-gmm", chunk=4, receding_steps=4)
    obs_c, targets, _, joints_c = _training_arrays(eps, pol, TrainConfig(noise_copies=1))
    rel = _relative_targets(spec, pol, obs_c, targets, joints_c)
    obs_a, rel_a = augment(spec, obs_c, rel, "d4")
    c = obs_c.shape[0]
    assert obs_a.shape[0] == rel_a.shape[0] == 8 * c
    pivot = spec.obs_field(obs_c[0], "ee_pos")[:, :2].mean(axis=0)
    sl = spec.obs_slices()["ee_pos"]
    target_abs = obs_c[..., None, sl] + rel  # the grip-point targets (m, base frame)
    for k, g in enumerate(D4):
        np.testing.assert_allclose(rel_a[k * c:(k + 1) * c, ..., :2], rel[..., :2] @ g.T, atol=1e-12)
        np.testing.assert_allclose(rel_a[k * c:(k + 1) * c, ..., 2], rel[..., 2])
        moved = obs_a[k * c:(k + 1) * c, :, None, sl] + rel_a[k * c:(k + 1) * c]
        np.testing.assert_allclose(moved[..., :2], (target_abs[..., :2] - pivot) @ g.T + pivot, atol=1e-12)
        np.testing.assert_allclose(obs_a[k * c:(k + 1) * c, :, spec.obs_dim:], obs_c[:, :, spec.obs_dim:])  # phase flags kept


def test_a_d4_run_trains_and_round_trips_its_config(push, tmp_path):
    ds, _ = push
    spec = spec_for("push")
    pol = PolicyConfig.for_kind("bc-gmm", hidden=(32,), chunk=4, receding_steps=4, modes=2)
    train = TrainConfig(epochs=2, seed=0, noise_copies=1, symmetry="d4")
    rep = train_run(ds.path, tmp_path / "d4", pol, train)
    assert rep.tasks[0].final_loss < rep.tasks[0].first_loss * 10 and np.isfinite(rep.tasks[0].final_loss)
    cfg = read_config(rep.run)
    assert TrainConfig(**cfg["train"]) == train and cfg["train"]["symmetry"] == "d4"
    again = train_from_config(rep.run / "config.json", tmp_path / "again")
    a, b = (torch.load(r.run / "push.pt", weights_only=True) for r in (rep, again))
    assert all(torch.equal(a["state_dict"][k], b["state_dict"][k]) for k in a["state_dict"])
    mean = np.asarray(a["norm"]["obs_mean"])
    std = np.asarray(a["norm"]["obs_std"])
    for name in ("block_from_ee", "goal_from_block"):
        assert np.abs(mean[spec.obs_slices()[name]][:2]).max() < 1e-12  # statistics of the augmented set
    assert np.abs(np.asarray(a["norm"]["act_mean"])[:2]).max() < 1e-12
    data_norm = train_run(ds.path, tmp_path / "dn", pol, TrainConfig(epochs=1, noise_copies=1, symmetry="d4", symmetry_norm="data"))
    dn = torch.load(data_norm.run / "push.pt", weights_only=True)["norm"]
    assert np.abs(np.asarray(dn["obs_mean"])[spec.obs_slices()["goal_from_block"]][:2]).max() > 1e-3
    assert std.shape == np.asarray(dn["obs_std"]).shape


def test_rotations_refuse_joint_targets_and_absolute_inputs(push, tmp_path):
    ds, _ = push
    with pytest.raises(SymmetryError, match="relative inputs and grip-point targets"):
        train_run(ds.path, tmp_path / "j", PolicyConfig.for_kind("bc-gmm", action_space="joints"), TrainConfig(symmetry="d4"))
    assert not (tmp_path / "j").exists()  # refused before any replay or output
    with pytest.raises(SymmetryError):
        check_symmetry("c4", "all", "ee")
    check_symmetry("mirror", "all", "joints")  # the mirror has a joint-space image
    assert issubclass(SymmetryError, LearnError)
    with pytest.raises(SymmetryError, match="exclude"):
        TrainConfig(mirror=True, symmetry="d4")
    with pytest.raises(SymmetryError, match="normalisation"):
        TrainConfig(symmetry="d4", symmetry_norm="median")
    # mirror=True (runs saved before `symmetry`) and symmetry="mirror" are one setting
    assert TrainConfig(mirror=True) == TrainConfig(symmetry="mirror") and TrainConfig(mirror=True).symmetry == "mirror"
    old = {k: v for k, v in TrainConfig(mirror=True).__dict__.items() if k not in ("symmetry", "symmetry_norm")}
    assert TrainConfig(**old).symmetry == "mirror"


def test_cli_train_defaults_bc_gmm_to_d4_and_refuses_rotated_joint_targets(push, tmp_path):
    import json
    import os
    import subprocess
    import sys

    ds, _ = push
    env = {**os.environ, "MUJOCO_GL": "egl", "COLUMNS": "400"}
    ardemo = [sys.executable, "-m", "ardemo", "train", str(ds.path)]
    r = subprocess.run([*ardemo, "--out", str(tmp_path / "j"), "--policy", "bc-gmm", "--action-space", "joints", "--symmetry", "d4"],
                       capture_output=True, text=True, env=env)
    assert r.returncode == 1 and r.stderr.strip().count("\n") == 0 and "relative inputs and grip-point targets" in r.stderr, r.stderr
    r = subprocess.run([*ardemo, "--out", str(tmp_path / "g"), "--policy", "bc-gmm", "--epochs", "1"], capture_output=True, text=True, env=env)
    assert r.returncode == 0, r.stderr
    saved = json.loads((tmp_path / "g" / "config.json").read_text())
    assert saved["train"]["symmetry"] == "d4" and saved["train"]["epochs"] == 1 and "--epochs 1" in saved["command"]
    assert saved["train"]["task_overrides"] == {"reach3": {"symmetry": "none"}} and "--symmetry" not in saved["command"]
    default = TrainConfig.for_policy(PolicyConfig.for_kind("bc-gmm"), seed=3)
    push, reach3, pick = (default.for_task(t) for t in ("push", "reach3", "pick_place"))
    assert (push.symmetry, push.epochs, reach3.symmetry, reach3.epochs, pick.symmetry, pick.epochs) == ("d4", 200, "none", 100, "d4", 100)
    assert push.seed == reach3.seed == 3 and push.task_overrides == {}
    assert TrainConfig(**json.loads(json.dumps(dataclasses.asdict(default)))) == default  # as config.json stores it
    given = TrainConfig.for_policy(PolicyConfig.for_kind("bc-gmm"), epochs=7, symmetry="c4")  # explicit settings hold for every task
    assert {(given.for_task(t).epochs, given.for_task(t).symmetry) for t in ("push", "reach3", "pick_place")} == {(7, "c4")}
    with pytest.raises(LearnError, match="not a training setting"):
        TrainConfig(task_overrides={"push": {"epoch": 3}})
    with pytest.raises(SymmetryError):
        TrainConfig(task_overrides={"push": {"symmetry": "d6"}})
    assert TrainConfig.for_policy(PolicyConfig.for_kind("bc-chunk")).symmetry == "none"
    assert TrainConfig.for_policy(PolicyConfig.for_kind("bc-gmm", action_space="joints", inputs="all")) == TrainConfig()
