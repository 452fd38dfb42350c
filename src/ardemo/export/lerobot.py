"""LeRobot dataset v3.0, written with pyarrow (what ``LeRobotDataset`` of lerobot / ledataset reads).

::

    OUT/meta/info.json                           codebase_version v3.0, fps, features, totals, paths
    OUT/meta/stats.json                          per feature: min, max, mean, std, count, q01..q99
    OUT/meta/tasks.parquet                       index: task text, column task_index
    OUT/meta/episodes/chunk-000/file-000.parquet one row per episode: length, tasks, where its
                                                 frames are (data/chunk_index, data/file_index,
                                                 dataset_from_index, dataset_to_index), its stats
    OUT/data/chunk-000/file-000.parquet          one row per frame (below)
    OUT/meta/ardemo.json                         ardemo's side: spec, episode ids, dropped episodes

Frame features: ``observation.state`` (float32, the learning spec's observation vector, names =
``field.component``), ``action`` (float32, 8: joint-target deltas over one frame (rad) + gripper
command +1/-1), ``timestamp`` (float32, s since the episode start = frame_index / fps),
``frame_index``, ``episode_index``, ``index`` (global frame), ``task_index`` (int64).

LeRobot assumes one fixed ``fps``. Episodes are replayed and sampled at exactly ``1 / fps``
(:mod:`.learning`), so processed episodes with irregular sample times come out uniform too: the
joint-target path the replay commands is sampled at each frame and differenced into the action.
No videos (the state is low-dimensional).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..dataset import Dataset
from ..sim.env import CONTROL_DT
from .common import ExportResult, prepare_output
from .errors import ExportError
from .learning import LearningExport, build_export_data

CODEBASE_VERSION = "v3.0"
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
EPISODES_PATH = "meta/episodes/chunk-000/file-000.parquet"
QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)
DEFAULT_FPS = int(round(1.0 / CONTROL_DT))
"""25: the policies' control rate (:data:`ardemo.sim.env.CONTROL_DT`)."""

_SCALARS = {"timestamp": "float32", "frame_index": "int64", "episode_index": "int64", "index": "int64", "task_index": "int64"}


def _pa() -> Any:
    import pyarrow as pa
    import pyarrow.parquet as pq

    return pa, pq


def feature_stats(x: NDArray) -> dict[str, list]:
    """LeRobot's per-feature statistics of (N, D) values: min, max, mean, std, count, q01..q99."""
    x = np.asarray(x, dtype=np.float64).reshape(len(x), -1)
    out: dict[str, list] = {
        "min": x.min(axis=0).tolist(), "max": x.max(axis=0).tolist(), "mean": x.mean(axis=0).tolist(),
        "std": x.std(axis=0).tolist(), "count": [int(len(x))],
    }
    for q in QUANTILES:
        out[f"q{int(round(q * 100)):02d}"] = np.quantile(x, q, axis=0).tolist()
    return out


def _frames(data: LearningExport, fps: int) -> dict[str, NDArray]:
    """Every frame of every episode as columns (in episode order)."""
    cols: dict[str, list[NDArray]] = {k: [] for k in ("observation.state", "action", *_SCALARS)}
    start = 0
    for e, le in enumerate(data.episodes):
        n = len(le)
        frame = np.arange(n, dtype=np.int64)
        cols["observation.state"].append(le.obs.astype(np.float32))
        cols["action"].append(le.actions.astype(np.float32))
        cols["timestamp"].append((frame / fps).astype(np.float32))
        cols["frame_index"].append(frame)
        cols["episode_index"].append(np.full(n, e, dtype=np.int64))
        cols["index"].append(start + frame)
        cols["task_index"].append(np.zeros(n, dtype=np.int64))
        start += n
    return {k: np.concatenate(v) for k, v in cols.items()}


def _features(data: LearningExport) -> dict[str, Any]:
    spec = data.spec
    feats: dict[str, Any] = {
        "observation.state": {"dtype": "float32", "shape": [spec.obs_dim], "names": spec.obs_names()},
        "action": {"dtype": "float32", "shape": [spec.action_dim], "names": spec.action_names()},
    }
    feats.update({k: {"dtype": t, "shape": [1], "names": None} for k, t in _SCALARS.items()})
    return feats


def _vector_column(pa: Any, x: NDArray) -> Any:
    """(N, D) -> a fixed-size-list column (what HF datasets writes for a fixed-shape feature)."""
    flat = pa.array(np.ascontiguousarray(x).reshape(-1))
    return pa.FixedSizeListArray.from_arrays(flat, x.shape[1])


def write_lerobot(data: LearningExport, out: Path, fps: int, robot: str = "fetch", source: str = "") -> list[int]:
    """Write ``data`` (sampled at ``1 / fps``) as a LeRobot v3.0 dataset in the folder ``out``."""
    pa, pq = _pa()
    frames = _frames(data, fps)
    lengths = [len(le) for le in data.episodes]
    feats = _features(data)
    try:
        (out / "meta" / "episodes" / "chunk-000").mkdir(parents=True, exist_ok=True)
        (out / "data" / "chunk-000").mkdir(parents=True, exist_ok=True)
        table = pa.table({
            k: _vector_column(pa, v) if v.ndim == 2 else pa.array(v) for k, v in frames.items()
        })
        pq.write_table(table, out / DATA_PATH.format(chunk_index=0, file_index=0), compression="snappy")

        tasks = pa.table({"task_index": pa.array([0], pa.int64()), "task": pa.array([data.description])})
        # pandas reads this back with the task text as the index (LeRobot looks tasks up by text)
        tasks = tasks.replace_schema_metadata({b"pandas": json.dumps({
            "index_columns": ["task"], "column_indexes": [], "columns": [
                {"name": "task_index", "field_name": "task_index", "pandas_type": "int64", "numpy_type": "int64", "metadata": None},
                {"name": "task", "field_name": "task", "pandas_type": "unicode", "numpy_type": "object", "metadata": None},
            ], "creator": {"library": "pyarrow", "version": pa.__version__}, "pandas_version": "2.2.0",
        }).encode()})
        pq.write_table(tasks, out / "meta" / "tasks.parquet")

        ep_cols: dict[str, list] = {
            "episode_index": [], "tasks": [], "length": [], "data/chunk_index": [], "data/file_index": [],
            "dataset_from_index": [], "dataset_to_index": [], "meta/episodes/chunk_index": [], "meta/episodes/file_index": [],
        }
        ep_stats: list[dict[str, dict[str, list]]] = []
        start = 0
        for e, n in enumerate(lengths):
            for k, v in (("episode_index", e), ("tasks", [data.description]), ("length", n), ("data/chunk_index", 0),
                         ("data/file_index", 0), ("dataset_from_index", start), ("dataset_to_index", start + n),
                         ("meta/episodes/chunk_index", 0), ("meta/episodes/file_index", 0)):
                ep_cols[k].append(v)
            ep_stats.append({k: feature_stats(frames[k][start:start + n]) for k in feats})
            start += n
        for k in feats:
            for stat in ep_stats[0][k]:
                ep_cols[f"stats/{k}/{stat}"] = [s[k][stat] for s in ep_stats]
        pq.write_table(pa.table(ep_cols), out / EPISODES_PATH)

        stats = {k: feature_stats(frames[k]) for k in feats}
        (out / "meta" / "stats.json").write_text(json.dumps(stats, indent=2) + "\n")
        info = {
            "codebase_version": CODEBASE_VERSION, "robot_type": robot,
            "total_episodes": len(lengths), "total_frames": int(sum(lengths)), "total_tasks": 1,
            "chunks_size": 1000, "data_files_size_in_mb": 100, "video_files_size_in_mb": 200,
            "fps": int(fps), "splits": {"train": f"0:{len(lengths)}"},
            "data_path": DATA_PATH, "video_path": None, "features": feats,
        }
        (out / "meta" / "info.json").write_text(json.dumps(info, indent=4) + "\n")
        side = {
            "spec": data.spec.to_dict(), "task": data.task, "source_dataset": source,
            "episodes": [{"episode_index": e, "id": le.id, "source": le.source, "processed": bool(le.processed),
                          "parent": le.parent, "recorded_samples": le.n_samples} for e, le in enumerate(data.episodes)],
            "dropped": data.dropped,
        }
        (out / "meta" / "ardemo.json").write_text(json.dumps(side, indent=2) + "\n")
    except OSError as e:
        raise ExportError(f"could not write {out}: {e.strerror or e}") from None
    return lengths


def export_lerobot(
    ds: Dataset, out: Path, *, accepted_only: bool = False, task: str | None = None, fps: int = DEFAULT_FPS,
    progress: Callable[[int, int], None] | None = None,
) -> ExportResult:
    """Export one task's episodes of ``ds`` as a LeRobot v3.0 dataset folder ``out`` at ``fps``."""
    if int(fps) != fps or not 1 <= fps <= 1000:
        raise ExportError(f"--fps must be a whole number of frames per second between 1 and 1000, got {fps}")
    out = prepare_output(Path(out), folder=True)
    data = build_export_data(ds, accepted_only=accepted_only, task=task, control_dt=1.0 / int(fps), progress=progress)
    lengths = write_lerobot(data, out, int(fps), robot=ds.robot, source=str(ds.path))
    files = sorted(p for p in out.rglob("*") if p.is_file())
    return ExportResult(
        format="lerobot", path=out, files=files, episodes=[le.id for le in data.episodes], samples=lengths,
        dropped=data.dropped, skipped=data.skipped,
    )
