"""The catalog at 10^5 episodes: ``Dataset.ids``/``select`` and what ``ardemo info`` asks answer in
under a second (rows built synthetically, each file a hard link to one small real episode file,
see ardemo.dataset.scale), and a change to the folder is still noticed."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest

from ardemo.dataset import Dataset
from ardemo.dataset.scale import build_scale_dataset

N = 100_000
ARDEMO = str(Path(sys.executable).with_name("ardemo"))


def best_of(k: int, fn) -> tuple[float, object]:
    """The shortest of ``k`` timed runs of ``fn`` (this machine is shared: noise only adds)."""
    best, out = float("inf"), None
    for _ in range(k):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return best, out


@pytest.mark.slow
def test_a_100k_episode_catalog_answers_in_under_a_second(tmp_path):
    path = build_scale_dataset(tmp_path / "big", N)
    with Dataset.open(path) as ds:  # the first open after the build checks every file
        assert len(ds) == N and ds.problems == []
    time.sleep(2.1)  # older than the racy window: the next clean check is trusted

    def ids_query():
        with Dataset.open(path) as ds:
            return ds.ids(), ds.ids(task="push", verdict="rejected"), ds.select("pick_place", accepted_only=True)

    def info_queries():  # what `ardemo info` reads: count, the first rows, the summary
        with Dataset.open(path) as ds:
            return len(ds), ds.catalog(limit=50), ds.summary()

    ids_query()
    t_ids, (ids, rejected_push, sel) = best_of(5, ids_query)
    t_info, (n, rows, summary) = best_of(5, info_queries)
    print(f"\n10^5 catalog: open+ids+select {t_ids:.3f} s, open+info queries {t_info:.3f} s")
    assert len(ids) == N == len(set(ids))
    assert len(rejected_push) == sum(1 for i in range(1, N, 3) if (i // 3) % 4 and i % 4 == 3)
    assert len(sel.ids) + sel.skipped_rejected + sel.skipped_unreviewed == N // 3 + (N % 3 > 2)
    assert n == N and len(rows) == 50
    gen = [r for r in summary if r["source"] == "generated"]
    assert sum(r["episodes"] for r in summary) == N and sum(r["validated"] for r in gen) == sum(r["episodes"] for r in gen)
    assert t_ids < 1.0 and t_info < 1.0
    # the folder changes (a real episode is added): the next open checks every file again and sees it
    from ardemo.sim.scripted import scripted_episode

    with Dataset.open(path) as ds:
        new = ds.write_episode(scripted_episode("reach3"))
    with Dataset.open(path) as ds:
        assert len(ds) == N + 1 and new in ds.ids(task="reach3")
    r = subprocess.run([ARDEMO, "info", str(path), "--limit", "5"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert f"the first 5 episodes of {N + 1}" in r.stdout and "generated" in r.stdout
