"""A synthetic large dataset for catalog-scale tests and benchmarks (not for data).

``build_scale_dataset(path, n)`` makes a dataset folder with ``n`` catalog rows (tasks, sources,
verdicts and validation checks mixed as a generated dataset would have them) and, for every
row, a real episode file: a hard link to one small real episode file (2 samples, a few KB) per
block of 50,000 (ext4 allows 65,000 links per inode). Writing 10^5 distinct HDF5 files would
take minutes; hard links give the folder 10^5 real entries with real sizes and mtimes, which is
what opening, recovery and the catalog queries see. The rows' stamps match their files, so
``recover()`` keeps them; ``load()`` of such an id raises (the file holds the seed episode).
"""

from __future__ import annotations

import os
import sqlite3
from pathlib import Path

import numpy as np

from .schema import N_ARM_JOINTS, Episode, EpisodeMeta
from .store import CATALOG_FILE, EPISODES_DIR, Dataset

TASKS = ("reach3", "push", "pick_place")
LINKS_PER_FILE = 50_000


def _seed_episode(eid: str) -> Episode:
    n = 2
    meta = EpisodeMeta(id=eid, task="reach3", joint_names=[f"joint_{i}" for i in range(N_ARM_JOINTS)], source="synthetic")
    return Episode(
        meta=meta, time=np.array([0.0, 0.1]), ee_pos=np.zeros((n, 3)), ee_quat=np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)),
        joints=np.zeros((n, N_ARM_JOINTS)), gripper=np.zeros(n, np.uint8), pinch=np.zeros(n, np.float32),
        tracked=np.ones(n, bool), ik_error=np.zeros(n, np.float32), scene={"waypoints": np.zeros((3, 3))},
    )


def build_scale_dataset(path: str | os.PathLike[str], n: int) -> Path:
    """A dataset at ``path`` (new) with ``n`` synthetic rows and files (see the module docstring)."""
    path = Path(path)
    Dataset.create(path).close()
    episodes = path / EPISODES_DIR
    bases = []
    with Dataset.open(path) as ds:  # the seed files first: later opens would index the links
        for b in range(n // LINKS_PER_FILE + 1):
            ds.write_episode(_seed_episode(f"seed-{b}"))
            base = episodes / f".scale-base-{b}"
            os.replace(episodes / f"seed-{b}.h5", base)
            st = base.stat()
            bases.append((base, (st.st_size, st.st_mtime_ns)))
    rows = []
    for i in range(n):
        base, stamp = bases[i // LINKS_PER_FILE]
        task = TASKS[i % 3]
        generated = (i // 3) % 4 != 0
        eid = f"{task}-{i:07d}"
        os.link(base, episodes / f"{eid}.h5")
        verdict = (None, "accepted", "accepted", "rejected")[i % 4] if generated else (None, "accepted")[i % 2]
        checks = (8 * (verdict == "accepted") + 1 * (i % 17 != 0) + 2 * (i % 13 != 0) + 4) if generated else None
        created = f"2026-12-16T{(i // 3600) % 24:02d}:{(i // 60) % 60:02d}:{i % 60:02d}+00:00"
        rows.append((eid, task, "generated" if generated else "synthetic", "scale", 100, 5.0, 1, None, created, "{}", 0, stamp[0], stamp[1], verdict, "", checks))
    db = sqlite3.connect(path / CATALOG_FILE)
    try:
        db.execute("BEGIN")
        db.execute("DELETE FROM episodes")
        db.executemany(
            "INSERT INTO episodes (id, task, source, operator, n_samples, duration_s, complete, parent, created, metrics, recording,"
            " file_size, file_mtime_ns, verdict, verdict_reason, checks) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            rows,
        )
        db.execute("COMMIT")
    finally:
        db.close()
    for b in episodes.glob(".scale-base-*"):
        b.unlink()
    return path
