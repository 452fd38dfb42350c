"""Small real datasets for the export tests: synthetic push demos (live pipeline), processed by
Algorithm 1 (irregular sample times), with verdicts so the selection rules are exercised."""

from pathlib import Path

from ardemo.demonstrator.record import synthesize_dataset
from ardemo.dataset import Dataset
from ardemo.processing import process_dataset


def make_datasets(root: Path) -> dict:
    """raw: 4 push takes (accepted, rejected, unreviewed, unreviewed); processed: the
    Algorithm-1 versions of those processing uses, one of the unreviewed ones rejected. Paths and ids."""
    raw = Dataset.create(root / "raw")
    ids = synthesize_dataset(raw, "push", 4, seed=3)
    raw.set_verdict(ids[0], "accepted", by="test")
    raw.set_verdict(ids[1], "rejected", reason="operator dropped the block", by="test")
    proc = Dataset.create(root / "processed")
    process_dataset(raw, proc, "paper", {})
    pids = proc.ids()
    # a processed take is rejected too (processed versions may also inherit their parent's verdict)
    fresh = [r.id for r in proc.catalog() if r.verdict is None]
    proc.set_verdict(fresh[0], "rejected", reason="test", by="test")
    out = {"raw": raw.path, "raw_ids": ids, "processed": proc.path, "processed_ids": pids}
    raw.close()
    proc.close()
    return out
