"""ardemo.generate: segmentation, object-centric transfer, validation, the dataset job and the CLI.

Sources are synthetic human demonstrations (the AR demonstrator through the live capture path,
with tracking noise and tremor), one per task.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ardemo.dataset import Dataset
from ardemo.generate import GenerationError, generate_dataset, generate_episode, new_scene, segment_episode
from ardemo.tasks import get_task

ARDEMO = str(Path(sys.executable).with_name("ardemo"))


@pytest.fixture(scope="module")
def source(tmp_path_factory):
    from ardemo.demonstrator.record import synthesize_dataset

    path = tmp_path_factory.mktemp("gen") / "human"
    with Dataset.create(path) as ds:
        for task in ("reach3", "pick_place", "push"):
            synthesize_dataset(ds, task, 1, seed=5)
    return path


def load(path: Path, task: str):
    with Dataset.open(path) as ds:
        return ds.load(ds.ids(task=task)[0])


def test_segmentation_puts_keys_at_the_gripper_events_and_the_planned_poses(source):
    ep = load(source, "pick_place")
    seg = segment_episode(ep)
    assert seg.names == ("start", "above_block", "grasp", "lift", "above_goal", "release", "retreat")
    assert np.all(np.diff(seg.keys) > 0) and seg.keys[0] == 0
    g = ep.gripper.astype(int)
    assert g[seg.keys[2] - 1] == 0 and g[seg.keys[2]] == 1  # grasp: where the gripper closes
    assert g[seg.keys[5] - 1] == 1 and g[seg.keys[5]] == 0  # release: where it opens
    for k, kf in enumerate(seg.plan):
        assert np.linalg.norm(ep.ee_pos[seg.keys[k]] - kf.pos) < 0.04, kf.name


def test_a_source_that_never_grasps_is_one_sentence(source):
    ep = load(source, "pick_place")
    ep.gripper[:] = 0
    with pytest.raises(GenerationError, match="closes the gripper 0x"):
        segment_episode(ep)


def test_object_centric_segments_move_with_the_block_and_keep_the_human_offset(source):
    ep = load(source, "pick_place")
    seg = segment_episode(ep)
    task = get_task("pick_place")
    scene = new_scene(task, seg.structure, np.random.default_rng(7))
    assert np.linalg.norm(scene["block_pos"] - ep.scene["block_pos"]) > 0.01
    gen, path, _ = generate_episode(ep, seg, scene)
    assert path.kinds[1:3] == ("object", "object") and path.kinds[0] == "free"  # approach+grasp ride on the block
    assert gen.meta.source == "generated" and gen.meta.parent == ep.id
    grasp_src = ep.ee_pos[seg.keys[2]] - ep.scene["block_pos"]
    grasp_new = gen.ee_pos[gen.keys[gen.key_kind == 2][0]] - scene["block_pos"]
    assert np.linalg.norm(grasp_new - grasp_src) < 0.005  # the human's grasp offset, on the new block
    release_src = ep.ee_pos[seg.keys[5]] - ep.scene["goal_pos"]
    release_new = gen.ee_pos[gen.keys[gen.key_kind == 3][0]] - scene["goal_pos"]
    assert np.linalg.norm(release_new - release_src) < 0.005
    assert np.all(np.diff(gen.time) > 0) and abs(np.median(np.diff(gen.time)) - np.median(np.diff(ep.time))) < 1e-9
    assert float(np.max(gen.ik_error)) < 0.01  # retimed where the arm could not keep up


def test_generate_dataset_validates_everything_and_keeps_the_rejected(source, tmp_path):
    with Dataset.open(source) as src, Dataset.create(tmp_path / "gen") as out:
        rep = generate_dataset(src, out, 2, seed=1)
        assert rep.failures == [] and len(rep.results) == 6 and len(rep.sources) == 3
        assert sum(r.valid for r in rep.results) >= 5
        rows = {r.id: r for r in out.catalog()}
        for r in rep.results:
            row = rows[r.id]
            assert row.source == "generated" and row.parent == r.source_id
            assert row.verdict == ("accepted" if r.valid else "rejected")
            m = row.metrics["generation"]
            assert m["ardemo_success"] == r.validation["ardemo_success"] and m["dtw_rms"] >= 0
            ep = out.load(r.id)
            assert ep.meta.generation["method"] and ep.meta.generation["validation"]["valid"] == r.valid
            assert ep.meta.generation["segments"] == list(r.segments)
        # an impossible DTW bound rejects them, and they are kept with the reason
        strict = generate_dataset(src, out, 1, task="reach3", seed=9, max_dtw=1e-9)
        (r,) = strict.results
        assert not r.valid and "DTW" in r.reason
        # by id: catalog order is (created, id), and created has one-second resolution
        assert {row.id: row for row in out.catalog()}[r.id].verdict == "rejected"
        assert "DTW" in out.load(r.id).meta.verdict_reason
        assert len(out) == 7


def test_generate_cli_on_two_workers_and_its_bad_arguments(source, tmp_path):
    out = tmp_path / "gen"
    r = subprocess.run([ARDEMO, "generate", str(source), "--n", "2", "--out", str(out), "--task", "reach3", "--workers", "2"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "2 generated from 1 source" in r.stdout and "on 2 local worker processes" in r.stdout
    with Dataset.open(out) as ds:
        assert len(ds) == 2 and {row.parent for row in ds.catalog()} == {load(source, "reach3").id}
    r = subprocess.run([ARDEMO, "generate", str(source), "--out", str(tmp_path / "bad"), "--n", "1", "--episodes", "nope"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 1 and "Traceback" not in r.stderr and "no finished episode 'nope'" in r.stderr, r.stderr
