"""Review verdicts: kept in the episode file (the truth) and mirrored in the catalog; selections."""

from __future__ import annotations

import sqlite3

import h5py
import numpy as np
import pytest

from ardemo.dataset import Dataset, read_episode
from ardemo.errors import DatasetError

from test_dataset_store import make_episode


@pytest.fixture()
def ds(tmp_path):
    d = Dataset.create(tmp_path / "ds")
    for i in range(5):
        d.write_episode(make_episode(i, n=40, eid=f"push-{i}", created=f"2026-01-01T00:00:0{i}+00:00"))
    d.write_episode(make_episode(9, n=40, eid="reach3-0", task="reach3"))
    yield d
    d.close()


def test_verdict_is_written_into_the_file_and_samples_are_untouched(ds):
    before = read_episode(ds.episode_path("push-1"))
    meta = ds.set_verdict("push-1", "rejected", reason="hand lost for 3 s", by="ana")
    assert meta.verdict == "rejected" and meta.verdict_at
    with h5py.File(ds.episode_path("push-1"), "r") as f:
        assert f.attrs["verdict"] == "rejected"
        assert f.attrs["verdict_reason"] == "hand lost for 3 s"
        assert f.attrs["verdict_by"] == "ana"
    after = ds.load("push-1")
    for name in ("time", "ee_pos", "joints", "gripper", "hand", "keys"):
        np.testing.assert_array_equal(getattr(after, name), getattr(before, name))
    row = {r.id: r for r in ds.catalog()}["push-1"]
    assert row.verdict == "rejected" and row.verdict_reason == "hand lost for 3 s"


def test_ids_filter_by_verdict(ds):
    ds.set_verdict("push-0", "accepted")
    ds.set_verdict("push-2", "rejected", reason="bad")
    assert ds.ids(task="push", verdict="accepted") == ["push-0"]
    assert ds.ids(task="push", verdict="rejected") == ["push-2"]
    assert ds.ids(task="push", verdict="unreviewed") == ["push-1", "push-3", "push-4"]
    assert len(ds.ids(verdict=None)) == 6
    with pytest.raises(DatasetError, match="verdict must be one of"):
        ds.ids(verdict="maybe")


def test_clearing_a_verdict_makes_the_take_unreviewed_again(ds):
    ds.set_verdict("push-3", "rejected", reason="x")
    meta = ds.set_verdict("push-3", None)
    assert meta.verdict is None and meta.verdict_reason == ""
    with h5py.File(ds.episode_path("push-3"), "r") as f:
        assert "verdict" not in f.attrs and "verdict_reason" not in f.attrs
    assert "push-3" in ds.ids(verdict="unreviewed")


def test_catalog_rebuild_restores_verdicts_from_the_files(ds, tmp_path):
    ds.set_verdict("push-0", "accepted", by="bo")
    ds.set_verdict("push-4", "rejected", reason="drifted")
    ds.close()
    (tmp_path / "ds" / "catalog.sqlite").unlink()
    for extra in ("catalog.sqlite-wal", "catalog.sqlite-shm"):
        (tmp_path / "ds" / extra).unlink(missing_ok=True)
    again = Dataset.open(tmp_path / "ds")
    rows = {r.id: r for r in again.catalog()}
    assert rows["push-0"].verdict == "accepted"
    assert rows["push-4"].verdict == "rejected" and rows["push-4"].verdict_reason == "drifted"
    assert rows["push-1"].verdict is None
    again.close()


def test_select_skips_rejected_and_incomplete_and_unreviewed_on_request(ds):
    ds.set_verdict("push-0", "accepted")
    ds.set_verdict("push-1", "rejected", reason="r")
    ds.write_episode(make_episode(7, n=40, eid="push-crashed", complete=False))
    sel = ds.select("push")
    assert sel.ids == ["push-0", "push-2", "push-3", "push-4"]
    assert (sel.skipped_rejected, sel.skipped_unreviewed, sel.skipped_incomplete) == (1, 0, 1)
    assert sel.summary() == "skipped 1 rejected, 1 incomplete"
    strict = ds.select("push", accepted_only=True)
    assert strict.ids == ["push-0"]
    assert strict.summary() == "skipped 1 rejected, 3 unreviewed, 1 incomplete"
    assert ds.select("reach3").summary() == ""


def test_bad_verdicts_and_unknown_ids_are_one_sentence_errors(ds):
    with pytest.raises(DatasetError, match="verdict must be one of accepted, rejected"):
        ds.set_verdict("push-0", "ok")
    with pytest.raises(DatasetError, match="unknown episode id"):
        ds.set_verdict("nope", "accepted")
    with pytest.raises(DatasetError, match="unknown episode id"):
        ds.set_verdict("../etc/passwd", "accepted")


def test_a_take_still_recording_cannot_be_judged(ds):
    from test_dataset_store import make_meta

    w = ds.begin_episode(make_meta("push-live"))
    try:
        with pytest.raises(DatasetError, match="still being recorded"):
            ds.set_verdict("push-live", "accepted")
    finally:
        w.abandon()


def test_an_old_catalog_without_the_verdict_column_is_upgraded_in_place(tmp_path):
    d = Dataset.create(tmp_path / "old")
    d.write_episode(make_episode(1, n=30, eid="push-a"))
    d.close()
    db = sqlite3.connect(tmp_path / "old" / "catalog.sqlite")
    db.execute("ALTER TABLE episodes DROP COLUMN verdict_reason")
    db.execute("ALTER TABLE episodes DROP COLUMN verdict")
    db.commit()
    db.close()
    d = Dataset.open(tmp_path / "old")
    assert d.ids(verdict="unreviewed") == ["push-a"]
    d.set_verdict("push-a", "accepted")
    assert d.ids(verdict="accepted") == ["push-a"]
    d.close()
