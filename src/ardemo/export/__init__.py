"""export: ardemo datasets in the formats other tools read (DESIGN.md room ``export/``).

* ``robomimic``: one HDF5 file (:mod:`.robomimic`), observations and actions of the learning spec.
* ``lerobot``: a LeRobot v3.0 dataset folder written with pyarrow (:mod:`.lerobot`), fixed fps.
* ``rosbag`` / ``mcap``: one ROS1 bag / ROS1 MCAP file per episode (:mod:`.ros`).

Which episodes are used follows the verdicts contract: complete ones, never rejected ones,
unreviewed ones unless ``accepted_only``. See docs/export.md.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from ..dataset import Dataset
from .common import ExportResult, removed_on_failure
from .errors import ExportError

FORMATS: tuple[str, ...] = ("robomimic", "lerobot", "rosbag", "mcap")


def export_dataset(
    ds: Dataset, fmt: str, out: str | Path, *, accepted_only: bool = False, task: str | None = None,
    fps: int | None = None, progress: Callable[[int, int], None] | None = None,
) -> ExportResult:
    """Export the episodes of ``ds`` to ``out`` in format ``fmt`` (one of :data:`FORMATS`).

    ``task``: only that task's episodes (robomimic and LeRobot hold one task; a dataset of several
    needs it). ``fps``: LeRobot's frame rate (default 25, the policies' control rate).
    ``progress(done, total)`` is called after each episode. Raises :class:`ExportError` for an
    unknown format, an output that exists, or a selection with nothing to export.
    """
    if fmt not in FORMATS:
        raise ExportError(f"unknown export format {fmt!r}; choose one of {', '.join(FORMATS)}")
    out = Path(out)
    if out.resolve() == Path(ds.path).resolve() or Path(ds.path).resolve() in out.resolve().parents:
        raise ExportError(f"--out {out} is inside the dataset {ds.path}; export somewhere else")
    if fps is not None and fmt != "lerobot":
        raise ExportError("--fps applies to the lerobot format only (the others keep their own timing)")
    with removed_on_failure(out):  # a failed export leaves nothing half-written
        if fmt == "robomimic":
            from .robomimic import export_robomimic

            return export_robomimic(ds, out, accepted_only=accepted_only, task=task, progress=progress)
        if fmt == "lerobot":
            from .lerobot import DEFAULT_FPS, export_lerobot

            return export_lerobot(ds, out, accepted_only=accepted_only, task=task, fps=DEFAULT_FPS if fps is None else fps, progress=progress)
        from .ros_export import export_ros

        return export_ros(ds, fmt, out, accepted_only=accepted_only, task=task, progress=progress)


__all__ = ["FORMATS", "ExportError", "ExportResult", "export_dataset"]
