"""The SWMR live view of a take may lag its journal (``live_view_interval_s``): the periodic
flushes write the journal every ``flush_interval_s`` (what a crash can lose) and the live view,
most of a flush's CPU, less often; an explicit flush brings it up to date."""

from __future__ import annotations

import time

import numpy as np

from ardemo.dataset import Dataset, EpisodeMeta, read_live_view
from ardemo.dataset.journal import read_journal
from ardemo.dataset.writer import journal_path, partial_path


def _samples_in_journal(path) -> int:
    records, _ = read_journal(path)
    return sum(int(r.info.get("n", 0)) for r in records if "n" in r.info)


def _append(w, n, t0):
    for i in range(n):
        w.append(t0 + i / 60, np.array([0.5, 0.0, 0.4 + 0.1 * t0 + i * 1e-3]), np.array([1.0, 0, 0, 0]), np.zeros(7), 0, 0.05, True, 0.001)


def _wait(cond, timeout=5.0):
    deadline = time.monotonic() + timeout
    while not cond() and time.monotonic() < deadline:
        time.sleep(0.02)
    return cond()


def test_live_view_lags_the_journal_until_its_interval_or_a_flush(tmp_path):
    ds = Dataset.open_or_create(tmp_path / "ds")
    meta = EpisodeMeta(id="reach3-live1", task="reach3", robot="fetch", joint_names=[f"j{i}" for i in range(7)], source="webxr")
    w = ds.begin_episode(meta, flush_interval_s=0.05, live_view_interval_s=3.0)
    jp, pp = journal_path(ds.episodes_dir, meta.id), partial_path(ds.episodes_dir, meta.id)
    _append(w, 30, 0.0)
    assert _wait(lambda: _samples_in_journal(jp) == 30)  # durable after the periodic flush
    _append(w, 30, 1.0)
    assert _wait(lambda: _samples_in_journal(jp) == 60)
    assert len(read_live_view(pp)) == 0  # the live view waits for its own interval
    _append(w, 30, 2.0)  # into the first chunk's buffer, reused
    w.flush()  # an explicit flush updates both at once
    live = read_live_view(pp)
    assert len(live) == 90 and _samples_in_journal(jp) == 90
    expect = np.concatenate([0.4 + 0.1 * t0 + np.arange(30) * 1e-3 for t0 in (0.0, 1.0, 2.0)])
    assert np.allclose(live.ee_pos[:, 2], expect)  # the deferred chunks kept their values
    time.sleep(3.1)
    _append(w, 10, 3.0)  # the next periodic flush is past the live view's interval: both
    assert _wait(lambda: len(read_live_view(pp)) == 100)
    eid = w.finalize()
    assert len(ds.load(eid)) == 100


def test_default_live_view_follows_every_flush(tmp_path):
    ds = Dataset.open_or_create(tmp_path / "ds")
    meta = EpisodeMeta(id="reach3-live2", task="reach3", robot="fetch", joint_names=[f"j{i}" for i in range(7)], source="webxr")
    w = ds.begin_episode(meta, flush_interval_s=0.05)
    _append(w, 20, 0.0)
    pp = partial_path(ds.episodes_dir, meta.id)
    deadline = time.monotonic() + 5.0
    while len(read_live_view(pp)) < 20 and time.monotonic() < deadline:
        time.sleep(0.02)
    assert len(read_live_view(pp)) == 20
    w.finalize()


def test_without_a_live_view_a_take_is_read_from_its_journal_while_recorded(tmp_path):
    """``live_view_interval_s=inf`` (the live server): no ``.h5.partial`` is ever written, and
    ``read_recording`` returns every flushed sample of the take while it is recorded."""
    import math

    import pytest

    from ardemo.errors import DatasetError

    ds = Dataset.open_or_create(tmp_path / "ds")
    meta = EpisodeMeta(id="reach3-live3", task="reach3", robot="fetch", joint_names=[f"j{i}" for i in range(7)], source="webxr")
    w = ds.begin_episode(meta, hand_joints=25, flush_interval_s=0.05, live_view_interval_s=math.inf)
    pp = partial_path(ds.episodes_dir, meta.id)
    for i in range(40):
        w.append(i / 60, np.array([0.5, 0.0, 0.4 + i * 1e-3]), np.array([1.0, 0, 0, 0]), np.zeros(7), 0, 0.05, True, 0.001, np.ones((25, 7)))
    assert _wait(lambda: len(Dataset.open(tmp_path / "ds").read_recording(meta.id)) == 40)  # another handle, as a dashboard
    live = ds.read_recording(meta.id)
    assert not live.meta.complete and np.allclose(live.ee_pos[:, 2], 0.4 + np.arange(40) * 1e-3) and live.hand.shape == (40, 25, 7)
    w.flush()
    assert not pp.exists()  # not even an explicit flush writes one
    eid = w.finalize()
    assert len(ds.load(eid)) == 40 and not pp.exists()
    with pytest.raises(DatasetError, match="finished"):
        ds.read_recording(eid)
    with pytest.raises(DatasetError, match="no episode"):
        ds.read_recording("reach3-nope")
