"""Export a dataset as ROS1 bags or ROS1 MCAP files: ``OUT/<episode id>.bag`` / ``.mcap``."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from ..dataset import Dataset
from ..errors import DatasetError
from .bagfile import write_bag
from .common import ExportResult, prepare_output, select_episodes
from .errors import ExportError
from .mcapfile import write_mcap

_WRITERS = {"rosbag": (write_bag, ".bag"), "mcap": (write_mcap, ".mcap")}


def export_ros(
    ds: Dataset, fmt: str, out: Path, *, accepted_only: bool = False, task: str | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> ExportResult:
    """Write one file per selected episode into the folder ``out`` (``fmt``: rosbag or mcap).

    Episodes whose file cannot be read are left out, with the reason, in ``result.dropped``.
    """
    write, suffix = _WRITERS[fmt]
    ids, skipped = select_episodes(ds, accepted_only, task)
    out = prepare_output(Path(out), folder=True)
    result = ExportResult(format=fmt, path=out, skipped=skipped)
    for k, eid in enumerate(ids):
        try:
            ep = ds.load(eid)
        except DatasetError as e:  # a damaged file: listed, the others still exported
            result.dropped[eid] = f"it could not be read: {e}"
        else:
            path = out / f"{eid}{suffix}"
            result.samples.append(write(ep, path))
            result.files.append(path)
            result.episodes.append(eid)
        if progress is not None:
            progress(k + 1, len(ids))
    if not result.episodes:
        raise ExportError(f"none of the {len(ids)} episodes of {ds.path} could be read, so there is nothing to export")
    return result
