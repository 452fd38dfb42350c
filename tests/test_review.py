"""Reviewing takes: quality flags at the end of every take (stored in the catalog and the file),
rules that pre-reject broken takes, verdicts from `ardemo review`, shown by `ardemo info`."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from ardemo.dataset import Dataset, EpisodeMeta
from ardemo.sim import replay_episode
from ardemo.review import (
    AUTO_BY,
    QualityAssessor,
    QualityRules,
    ReviewError,
    assess_take,
    quality_of,
    read_quality_attr,
    review_rows,
    set_verdicts,
    velocity_limited_fraction,
)


def ardemo(*args, cwd=None, env=None):
    env = {**os.environ, "COLUMNS": "250", **(env or {})}
    return subprocess.run([sys.executable, "-m", "ardemo", *map(str, args)], capture_output=True, text=True, cwd=cwd, env=env, timeout=600)


@pytest.fixture(scope="module")
def synth_ds(tmp_path_factory):
    """Two push takes recorded by `ardemo synth` (which assesses each take as it ends)."""
    out = tmp_path_factory.mktemp("review") / "ds"
    r = ardemo("synth", "--task", "push", "--n", "2", "--out", out, "--seed", "4")
    assert r.returncode == 0, r.stderr
    return out


def test_synth_stores_quality_flags_in_catalog_and_file(synth_ds):
    ds = Dataset.open(synth_ds)
    ids = ds.ids()
    assert len(ids) == 2
    for row in ds.catalog():
        q = row.metrics["quality"]
        assert q == read_quality_attr(ds, row.id)  # the file holds the same flags
        assert q["n_samples"] == row.n_samples and abs(q["duration_s"] - row.duration_s) < 1e-9
        assert 0.8 < q["tracked_fraction"] <= 1.0 and 0.5 < q["reachable_fraction"] <= 1.0
        assert 0 <= q["ik_error_p95_m"] < 0.01 and 0 <= q["velocity_limited_fraction"] < 0.5
        assert q["judge"] == "ardemo" and q["judge_error"] == ""
        assert row.verdict is None  # a well-tracked take is left to a person
        ep = ds.load(row.id)
        res = replay_episode(ep)  # the flag is ardemo's judge's verdict on the recorded joints
        assert q["success"] is res.success and abs(q["final_distance_m"] - res.final_distance) < 1e-9
        assert ep.meta.complete and len(ep) == row.n_samples  # the rewrite kept every sample


def test_catalog_rebuild_restores_quality_and_verdict(synth_ds, tmp_path):
    import shutil

    copy = tmp_path / "ds"
    shutil.copytree(synth_ds, copy)
    ds = Dataset.open(copy)
    eid = ds.ids()[0]
    set_verdicts(ds, [eid], "rejected", reason="block slid off", by="tester")
    before = {r.id: r.metrics["quality"] for r in ds.catalog()}
    ds.close()
    for suffix in ("", "-wal", "-shm"):
        (copy / f"catalog.sqlite{suffix}").unlink(missing_ok=True)
    ds = Dataset.open(copy)  # rebuilt from the files: no metrics
    assert all("quality" not in r.metrics for r in ds.catalog())
    rows = {r["id"]: r for r in review_rows(ds)}
    assert {k: v["quality"] for k, v in rows.items()} == before
    assert rows[eid]["verdict"] == "rejected" and rows[eid]["verdict_reason"] == "block slid off"
    assert all(r.metrics["quality"] == before[r.id] for r in ds.catalog())  # put back into the catalog


def _broken_copy(ds: Dataset, eid: str, untracked: float) -> str:
    """A copy of episode ``eid`` whose hand was lost for the first ``untracked`` share of samples."""
    ep = ds.load(eid)
    n = len(ep)
    ep.tracked = ep.tracked.copy()
    ep.tracked[: int(untracked * n)] = False
    ep.meta = EpisodeMeta(**{**ep.meta.__dict__, "id": f"{eid}-lost", "verdict": None, "verdict_reason": "", "verdict_by": ""})
    return ds.write_episode(ep)


def test_default_rule_rejects_a_badly_tracked_take_and_never_overrides_a_person(synth_ds, tmp_path):
    import shutil

    copy = tmp_path / "ds"
    shutil.copytree(synth_ds, copy)
    ds = Dataset.open(copy)
    good, other = ds.ids()
    bad = _broken_copy(ds, good, 0.4)
    with QualityAssessor(judge=False) as qa:  # the rules under test need no replay
        t = assess_take(ds, bad, qa)
        assert t.auto_rejected and t.verdict == "rejected"
        assert abs(t.quality.tracked_fraction - np.mean(ds.load(bad).tracked)) < 1e-9
        assert "min_tracked" in t.verdict_reason and "< 80%" in t.verdict_reason
        assert ds.load(bad).meta.verdict_by == AUTO_BY
        # a person's verdict stays, however strict the rules
        set_verdicts(ds, [good], "accepted", by="tester")
        t2 = assess_take(ds, good, qa, QualityRules(min_tracked=1.01, require_success=True))
        assert not t2.auto_rejected and t2.verdict == "accepted" and t2.quality.success is None
        assert QualityRules(require_success=True).violations(t2.quality) == ["the replay did not succeed (require_success)"]
        # the rules from DATASET/review.json; off = no pre-rejection
        (copy / "review.json").write_text(json.dumps({"auto_reject": None}))
        bad2 = _broken_copy(ds, other, 0.5)
        assert assess_take(ds, bad2, qa).verdict is None
        (copy / "review.json").write_text(json.dumps({"auto_reject": {"min_trackd": 0.5}}))
        with pytest.raises(ReviewError, match="unknown auto_reject rule"):
            assess_take(ds, bad2, qa)


def test_velocity_limited_fraction_counts_intervals_at_the_limit(synth_ds):
    ds = Dataset.open(synth_ds)
    ep = ds.load(ds.ids()[0])
    base = velocity_limited_fraction(ep)
    ep.joints = ep.joints.copy()
    dt = np.diff(ep.time)
    k = len(ep) // 2
    ep.joints[k:, 0] += 1.256 * dt[k - 1]  # one interval at exactly the shoulder pan's limit
    assert velocity_limited_fraction(ep) >= base + 1 / (len(ep) - 1) - 1e-12


def test_review_cli_accept_reject_filters_and_info(synth_ds, tmp_path):
    import shutil

    copy = tmp_path / "ds"
    shutil.copytree(synth_ds, copy)
    a, b = Dataset.open(copy).ids()
    r = ardemo("review", copy)
    assert r.returncode == 0, r.stderr
    assert a in r.stdout and b in r.stdout and "unreviewed" in r.stdout and "%" in r.stdout

    r = ardemo("review", copy, "--reject", b)
    assert r.returncode == 1 and "reason" in r.stderr and "Traceback" not in r.stderr
    r = ardemo("review", copy, "--accept", "nope")
    assert r.returncode == 1 and "unknown episode id" in r.stderr and "Traceback" not in r.stderr

    r = ardemo("review", copy, "--accept", a, env={"USER": "ana"})
    assert r.returncode == 0 and "accepted: 1 episode" in r.stdout
    r = ardemo("review", copy, "--reject", b, "--reason", "gripper opened early")
    assert r.returncode == 0 and "gripper opened early" in r.stdout
    ds = Dataset.open(copy)
    assert ds.load(a).meta.verdict == "accepted" and ds.load(a).meta.verdict_by == "ana"
    assert ds.load(b).meta.verdict_reason == "gripper opened early"
    assert ds.ids(verdict="rejected") == [b]

    r = ardemo("info", copy, "--verdict", "rejected")
    assert r.returncode == 0 and b in r.stdout and a not in r.stdout
    r = ardemo("info", copy, "--verdict", "maybe")
    assert r.returncode != 0 and "Traceback" not in r.stderr
    r = ardemo("review", copy, "--clear", b, "--verdict", "unreviewed")
    assert r.returncode == 0 and b in r.stdout and a not in r.stdout
    assert Dataset.open(copy).load(b).meta.verdict is None
