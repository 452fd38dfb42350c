"""`ardemo view` writes a Rerun recording that reads back with the expected entities and sample
counts, and leaves the user's ~/.config/rerun alone (no analytics)."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from ardemo.demonstrator import synthesize_dataset
from ardemo.dataset import Dataset

rr = pytest.importorskip("rerun", reason="the view extra (rerun-sdk) is not installed")


@pytest.fixture(scope="module")
def ds_path(tmp_path_factory):
    out = tmp_path_factory.mktemp("view") / "ds"
    ds = Dataset.open_or_create(out)
    synthesize_dataset(ds, "pick_place", 1, seed=2)
    synthesize_dataset(ds, "reach3", 1, seed=2)
    ds.close()
    return out


def _chunks(path):
    from rerun.chunk import RrdReader

    rows: dict[str, int] = {}
    static: set[str] = set()
    for c in RrdReader(path).stream():
        if c.is_static:
            static.add(c.entity_path)
        else:
            rows[c.entity_path] = rows.get(c.entity_path, 0) + c.num_rows
    return rows, static


def test_view_saves_an_rrd_that_reads_back(ds_path, tmp_path):
    home = tmp_path / "home"
    home.mkdir()
    out = tmp_path / "all.rrd"
    env = {**os.environ, "HOME": str(home), "COLUMNS": "200"}
    env.pop("DISPLAY", None)
    env.pop("XDG_CONFIG_HOME", None)
    r = subprocess.run([sys.executable, "-m", "ardemo", "view", ds_path, "--out", out], capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 0, r.stderr
    assert str(out) in r.stdout.replace("\n", "")
    assert not (home / ".config" / "rerun").exists()  # analytics went to a private, disabled config

    rows, static = _chunks(out)
    ds = Dataset.open(ds_path)
    for eid in ds.ids():
        ep = ds.load(eid)
        base = f"/episodes/{eid}"
        n = len(ep)
        assert rows[f"{base}/ee/position"] == n and rows[f"{base}/gripper"] == n and rows[f"{base}/ik_error"] == n
        for name in ep.meta.joint_names:
            assert rows[f"{base}/joints/{name}"] == n
            assert rows[f"{base}/robot/tf/{name}"] == n  # the twin's joints animated on the same timeline
        assert rows[f"{base}/hand"] == n  # one (possibly empty) batch of hand points per sample
        assert rows[f"{base}/pinch"] == int(np.isfinite(ep.pinch).sum())
        assert {f"{base}/ee/path", f"{base}/keys"} <= static
        assert any(p.startswith(f"{base}/robot/") and "visual_geometries" in p for p in static)  # meshes
        if ep.task == "pick_place":
            assert {f"{base}/scene/block", f"{base}/scene/goal"} <= static
        else:
            assert f"{base}/scene/waypoints" in static


def test_view_one_episode_file_with_the_sdk(ds_path, tmp_path):
    from rerun.chunk import RrdReader

    from ardemo.viz.rerun_log import episode_key_points, quiet_rerun_env, view_episodes, view_target

    quiet_rerun_env(tmp_path / "rr")
    ds, ids = view_target(ds_path, task="pick_place")
    ep = ds.load(ids[0])
    ds2, one = view_target(ds.episode_path(ep.id))
    assert one == [ep.id]
    out = tmp_path / "one.rrd"
    res = view_episodes([ep], out, robot=False)
    assert res["episodes"] == [ep.id] and out.stat().st_size > 0
    keys = [c for c in RrdReader(out).stream() if c.entity_path == f"/episodes/{ep.id}/keys"]
    assert len(keys) == 1
    n_keys = len(keys[0].to_record_batch().column("Points3D:positions")[0])
    ki, kk = episode_key_points(ep)
    assert n_keys == len(ki) and (kk == 2).sum() >= 1 and (kk == 3).sum() >= 1  # pick_place grasps and releases
    rows, _ = _chunks(out)
    assert not any("/robot/" in p for p in rows)
