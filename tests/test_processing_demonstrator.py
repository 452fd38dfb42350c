"""The paper method on synthetic-demonstrator data (all three tasks, default noise)."""

from __future__ import annotations

import numpy as np
import pytest

from ardemo.demonstrator import synthesize_dataset
from ardemo.dataset import Dataset
from ardemo.processing import process_dataset, summarize

N_PER_TASK = 10  # 30 episodes in all
TASKS = ("reach3", "push", "pick_place")


@pytest.fixture(scope="module")
def processed(tmp_path_factory):
    root = tmp_path_factory.mktemp("demo")
    raw = Dataset.create(root / "raw")
    for task in TASKS:
        synthesize_dataset(raw, task, N_PER_TASK, seed=7)
    out = Dataset.create(root / "out")
    return raw, out, process_dataset(raw, out, "paper")


@pytest.mark.slow
def test_paper_method_finds_key_events_and_smooths(processed):
    raw, out, results = processed
    assert len(results) == 3 * N_PER_TASK
    per_task = {s["task"]: s for s in summarize([r.metrics for r in results])}
    total = summarize([{**r.metrics, "task": "all"} for r in results])[0]
    # grasps and releases are gripper changes: always found; arrivals from Algorithm 1
    assert total["recall_grasp"] == 1.0 and total["recall_release"] == 1.0
    assert total["n_events_grasp"] == 2 * N_PER_TASK  # push and pick_place grasp once each
    assert total["recall_arrival"] >= 0.95
    for task in TASKS:
        s = per_task[task]
        assert s["recall_arrival"] >= 0.9, task
        # clearly smoother: log dimensionless jerk up by more than 3 (jerk cost / 20)
        assert s["ldlj"] > s["ldlj_raw"] + 3, task
        assert s["compression"] > 3, task
        # and no further from the true path than the recording was
        assert s["dev_path_mean_m"] < s["raw_dev_mean_m"] + 0.001, task
    # the processed episodes are in the store with their keys and parents
    ep = out.load(results[0].id)
    parent = raw.load(results[0].source_id)
    assert ep.meta.parent == parent.id and ep.keys is not None
    assert np.array_equal(ep.time[ep.keys[[0, -1]]], parent.time[[0, -1]])
