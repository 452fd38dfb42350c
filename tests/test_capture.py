"""CaptureSession on real demonstrator frames, real IK and real files."""

import numpy as np
import pytest

from ardemo.capture import REACHABLE_POS_TOL, CaptureSession
from ardemo.demonstrator import record_synthetic_episode, synthesize_dataset
from ardemo.dataset import Dataset
from ardemo.demonstrator import DemonstratorConfig, sample_and_synthesize
from ardemo.hands.calibration import Calibration
from ardemo.hands.frame import HandFrame
from ardemo.robot import FetchKinematics
from ardemo.robot.fetch import ARM_JOINTS, FIXED_JOINTS


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    ds = Dataset.create(tmp_path_factory.mktemp("cap") / "ds")
    ids = {task: synthesize_dataset(ds, task, 2, seed=3) for task in ("reach3", "push", "pick_place")}
    return ds, ids


def test_every_reachable_sample_satisfies_fk(recorded):
    ds, ids = recorded
    kin = FetchKinematics()
    n_reach = 0
    for task_ids in ids.values():
        for eid in task_ids:
            ep = ds.load(eid)
            pos, _ = kin.fk_many(ep.joints)
            err = np.linalg.norm(pos - ep.ee_pos, axis=1)
            reach = ep.ik_error <= REACHABLE_POS_TOL
            n_reach += reach.sum()
            assert np.all(err[reach] <= 2e-3), f"{eid}: FK(j) off p by {err[reach].max() * 1e3:.2f} mm"
            # the stored residual is the honest FK residual everywhere, reachable or not
            assert np.allclose(err, ep.ik_error, atol=1e-5)
            assert reach.mean() > 0.95
    assert n_reach > 1000


def test_recorded_attributes_follow_the_schema(recorded):
    ds, ids = recorded
    ep = ds.load(ids["pick_place"][0])
    assert ep.meta.source == "synthetic" and ep.meta.task == "pick_place"
    assert ep.meta.joint_names == list(ARM_JOINTS)
    assert ep.meta.fixed_joints == FIXED_JOINTS
    assert ep.meta.complete
    assert np.all(np.diff(ep.time) > 0)
    assert ep.hand is not None and ep.hand.shape == (len(ep), 25, 7)
    assert ep.truth_ee_pos.shape == ep.ee_pos.shape
    assert set(ep.truth_event_kind.tolist()) >= {2, 3}
    assert {"block_pos", "goal_pos"} <= set(ep.scene)
    assert ep.gripper.max() == 1 and ep.gripper.min() == 0
    # joints are continuous along the stream
    assert np.max(np.abs(np.diff(ep.joints, axis=0))) < 0.2


def test_untracked_frames_hold_and_are_marked():
    demo = sample_and_synthesize("reach3", 5, DemonstratorConfig())
    session = CaptureSession("reach3", calibration=Calibration(T_base_headset=np.asarray(demo.calibration), method="manual"))
    session.start_recording()
    frames = demo.frames[:60]
    for f in frames[:30]:
        session.step(f)
    held = session.last_feedback
    for f in frames[30:40]:
        fb = session.step(HandFrame.untracked(f.t))
        assert not fb.tracked and fb.reason == "untracked"
        assert np.allclose(fb.target_pos, held.target_pos)
    for f in frames[40:]:
        session.step(f)
    session.stop_recording()
    ep = session.last_episode
    assert len(ep) == 60
    assert not ep.tracked[30:40].any() and ep.tracked[:30].all()
    assert np.isnan(ep.pinch[30:40]).all()
    assert np.isnan(ep.hand[30:40]).all() and not np.isnan(ep.hand[:30]).any()


def test_in_memory_and_on_disk_recordings_agree(tmp_path):
    ep = record_synthetic_episode("push", 11)
    ds = Dataset.create(tmp_path / "d")
    eid = record_synthetic_episode("push", 11, dataset=ds)
    disk = ds.load(eid)
    assert len(disk) == len(ep)
    np.testing.assert_array_equal(disk.joints, ep.joints)
    np.testing.assert_array_equal(disk.gripper, ep.gripper)


def test_closing_mid_take_keeps_it_marked_incomplete(tmp_path):
    ds = Dataset.create(tmp_path / "d")
    demo = sample_and_synthesize("reach3", 2, DemonstratorConfig())
    session = CaptureSession("reach3", source="webxr", dataset=ds, calibration=Calibration(T_base_headset=np.asarray(demo.calibration), method="manual"))
    eid = session.start_recording()
    for f in demo.frames[:50]:
        session.step(f)
    session.close()
    ep = ds.load(eid)
    assert not ep.meta.complete and len(ep) == 50 and ep.meta.source == "webxr"
