"""Log episodes to Rerun (``ardemo view``): the way roboticists look at their data.

One Rerun recording holds one episode or a whole dataset. Every episode lives under
``/episodes/<id>/`` on the timeline ``time`` (seconds since the episode's first sample, so each
episode runs on its own clock):

==============================  ============================================================
entity                          what
==============================  ============================================================
``ee/path``                     static line strip: the recorded EE path (robot base frame, m)
``ee/position``                 the EE at each sample (one point per sample time)
``keys``                        static points: key data points (red turn∩dense, green grasp,
                                orange release, blue start/end), labelled by kind
``hand``                        the tracked hand joints at each sample, mapped into the robot
                                base frame with the episode's calibration (samples that were
                                not tracked log no points)
``gripper``, ``pinch``          scalars over time (1 = closed; thumb–index distance in m)
``joints/<name>``               the seven arm joints over time (rad)
``ik_error``                    the IK residual over time (m)
``scene/*``                     static: block (box), goal, waypoints (base frame)
``robot/...``                   the Fetch twin: meshes from ardemo's generated URDF, its arm
                                joints animated along ``/joints`` (frame-based transforms,
                                frames prefixed ``<id>/``)
==============================  ============================================================

Rerun is an optional extra (``pip install 'ardemo[view]'``); :func:`require_rerun` says so in one
sentence when it is missing. Rerun's CLI and viewer keep anonymous-usage analytics under the
user's config folder; :func:`quiet_rerun_env` points them at a private folder with analytics
switched off before the SDK is imported.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..dataset.schema import KEY_ENDPOINT, KEY_GRASP, KEY_RELEASE, KEY_TURN_DENSE, Episode
from ..errors import ArdemoError

if TYPE_CHECKING:
    from ..dataset import Dataset

TIMELINE = "time"
"""Name of the Rerun timeline (a duration: seconds since the episode's first sample)."""
KEY_COLORS = {KEY_TURN_DENSE: (214, 39, 40), KEY_GRASP: (44, 160, 44), KEY_RELEASE: (255, 127, 14), KEY_ENDPOINT: (31, 63, 255)}
KEY_LABELS = {KEY_TURN_DENSE: "turn∩dense", KEY_GRASP: "grasp", KEY_RELEASE: "release", KEY_ENDPOINT: "start/end"}
BLOCK_HALF = 0.025
"""m: half the edge of the task block (the stock Fetch block)."""


class ViewError(ArdemoError):
    """Rerun is missing or an episode could not be logged."""


def quiet_rerun_env(config_dir: str | os.PathLike[str] | None = None) -> Path:
    """Point Rerun's config and data folders (``$XDG_CONFIG_HOME/rerun``, ``$XDG_DATA_HOME/rerun``)
    at ``config_dir`` (default: a folder under the system temp dir) and write an analytics config
    there with analytics disabled; returns the folder. Call before ``import rerun``: it changes
    this process's environment (and that of a viewer it spawns) only."""
    root = Path(config_dir) if config_dir is not None else Path(tempfile.gettempdir()) / f"ardemo-rerun-{os.getuid()}"
    cfg = root / "config" / "rerun"
    data = root / "data" / "rerun" / "analytics"
    cfg.mkdir(parents=True, exist_ok=True)
    data.mkdir(parents=True, exist_ok=True)
    f = cfg / "analytics.json"
    f.write_text(json.dumps({"analytics_enabled": False, "analytics_id": "ardemo-disabled", "metadata": {},
                             "config_file_path": str(f), "data_dir_path": str(data)}))
    os.environ["XDG_CONFIG_HOME"] = str(root / "config")
    os.environ["XDG_DATA_HOME"] = str(root / "data")
    return root


def require_rerun() -> Any:
    """The ``rerun`` module, or ViewError with the one install step when it is missing."""
    try:
        import rerun as rr
    except ImportError:
        raise ViewError("Rerun is not installed; install it with: pip install 'ardemo[view]' (rerun-sdk==0.41.0).") from None
    return rr


def episode_key_points(ep: Episode) -> tuple[np.ndarray, np.ndarray]:
    """Sample indices and kinds of the episode's key points: its ``/keys`` when it has them, else
    the paper's Algorithm 1 run in memory with the default parameters (nothing is written)."""
    if ep.keys is not None and len(ep.keys):
        kind = ep.key_kind if ep.key_kind is not None else np.zeros(len(ep.keys), np.uint8)
        return np.asarray(ep.keys, np.int64), np.asarray(kind, np.uint8)
    if len(ep) < 3:
        return np.arange(len(ep), dtype=np.int64), np.full(len(ep), KEY_ENDPOINT, np.uint8)
    from ..processing import process_episode

    from .demonstrations import raw_key_indices

    return raw_key_indices(ep, process_episode(ep, "paper", None))


def hand_in_base(ep: Episode) -> np.ndarray | None:
    """``/hand`` joint positions mapped into the robot base frame, (N, J, 3) metres (NaN where
    untracked), or None when the episode has no hand data."""
    if ep.hand is None:
        return None
    h = np.asarray(ep.hand, dtype=np.float64)[:, :, :3]
    T = np.asarray(ep.meta.calibration, dtype=np.float64)
    return h @ T[:3, :3].T + T[:3, 3]


class _Robot:
    """The Fetch URDF written once to a temporary folder (meshes referenced by absolute path)."""

    def __init__(self) -> None:
        from ..robot.assets import fetch_mesh_dir
        from ..robot.urdf import fetch_urdf

        self._dir = tempfile.TemporaryDirectory(prefix="ardemo-urdf-")
        self.path = Path(self._dir.name) / "fetch.urdf"
        self.path.write_text(fetch_urdf(str(fetch_mesh_dir()) + "/"))

    def close(self) -> None:
        self._dir.cleanup()


def log_episode(rec: Any, ep: Episode, robot: _Robot | None = None, prefix: str | None = None) -> str:
    """Log one episode to the recording stream ``rec`` under ``prefix`` (default
    ``/episodes/<id>``); returns the prefix. See the module docstring for the entities."""
    import rerun as rr

    base = prefix or f"/episodes/{ep.id}"
    n = len(ep)
    if n == 0:
        raise ViewError(f"episode {ep.id} has no samples to view.")
    t = np.asarray(ep.time, dtype=np.float64) - float(ep.time[0])
    times = [rr.TimeColumn(TIMELINE, duration=t)]
    meta = ep.meta
    rec.log(base, rr.TextDocument(
        f"episode {ep.id}\ntask {ep.task}, source {meta.source}, operator {meta.operator or '-'}\n"
        f"{n} samples, {ep.duration:.2f} s, complete {meta.complete}\n"
        f"verdict {getattr(meta, 'verdict', None) or 'unreviewed'} {getattr(meta, 'verdict_reason', '')}"
    ), static=True)

    ee = np.asarray(ep.ee_pos, dtype=np.float64)
    rec.log(f"{base}/ee/path", rr.LineStrips3D([ee], colors=[(76, 114, 176)], radii=[0.002]), static=True)
    rec.send_columns(f"{base}/ee/position", indexes=times, columns=rr.Points3D.columns(positions=ee, radii=np.full(n, 0.008)))

    spatial = ["ee/path", "ee/position"]
    ki, kk = episode_key_points(ep)
    if len(ki):
        spatial.append("keys")
        rec.log(f"{base}/keys", rr.Points3D(
            ee[ki], colors=[KEY_COLORS.get(int(k), (128, 128, 128)) for k in kk],
            labels=[KEY_LABELS.get(int(k), str(int(k))) for k in kk], radii=np.full(len(ki), 0.012),
        ), static=True)

    hand = hand_in_base(ep)
    if hand is not None:
        spatial.append("hand")
        ok = np.all(np.isfinite(hand), axis=2)  # (N, J)
        lengths = ok.sum(axis=1)
        rec.send_columns(f"{base}/hand", indexes=times,
                         columns=rr.Points3D.columns(positions=hand[ok].reshape(-1, 3)).partition(lengths=lengths.tolist()))

    rec.send_columns(f"{base}/gripper", indexes=times, columns=rr.Scalars.columns(scalars=np.asarray(ep.gripper, np.float64)))
    pinch = np.asarray(ep.pinch, np.float64)
    if np.any(np.isfinite(pinch)):
        keep = np.isfinite(pinch)
        rec.send_columns(f"{base}/pinch", indexes=[rr.TimeColumn(TIMELINE, duration=t[keep])],
                         columns=rr.Scalars.columns(scalars=pinch[keep]))
    rec.send_columns(f"{base}/ik_error", indexes=times, columns=rr.Scalars.columns(scalars=np.asarray(ep.ik_error, np.float64)))
    names = list(meta.joint_names) or [f"joint{i}" for i in range(ep.joints.shape[1])]
    for j, name in enumerate(names):
        rec.send_columns(f"{base}/joints/{name}", indexes=times, columns=rr.Scalars.columns(scalars=np.asarray(ep.joints[:, j], np.float64)))

    spatial += [f"scene/{k}" for k in _log_scene(rec, ep, f"{base}/scene")]
    if robot is not None:
        _log_robot(rec, ep, robot, f"{base}/robot", t)
        # the 3-D data is in the robot base frame: put it in the model's root frame
        frame = rr.CoordinateFrame(f"{ep.id}/base_link")
        for sub in spatial:
            rec.log(f"{base}/{sub}", frame, static=True)
    return base


def _log_scene(rec: Any, ep: Episode, base: str) -> list[str]:
    """Log the scene's block, goal and waypoints; returns the names logged."""
    import rerun as rr

    sc = ep.scene
    done = []
    if "block_pos" in sc:
        q = np.asarray(sc.get("block_quat", [1.0, 0.0, 0.0, 0.0]), np.float64)
        rec.log(f"{base}/block", rr.Boxes3D(
            centers=[np.asarray(sc["block_pos"], np.float64)], half_sizes=[[BLOCK_HALF] * 3],
            quaternions=[rr.Quaternion(xyzw=[q[1], q[2], q[3], q[0]])], colors=[(200, 40, 40)], labels=["block"],
        ), static=True)
        done.append("block")
    if "goal_pos" in sc:
        done.append("goal")
        rec.log(f"{base}/goal", rr.Points3D([np.asarray(sc["goal_pos"], np.float64)], colors=[(44, 160, 44)], radii=[0.02], labels=["goal"]), static=True)
    if "waypoints" in sc and np.size(sc["waypoints"]):
        w = np.asarray(sc["waypoints"], np.float64).reshape(-1, 3)
        rec.log(f"{base}/waypoints", rr.Points3D(w, colors=[(44, 160, 44)] * len(w), radii=np.full(len(w), 0.02),
                                                  labels=[f"waypoint {i + 1}" for i in range(len(w))]), static=True)
        done.append("waypoints")
    return done


def _log_robot(rec: Any, ep: Episode, robot: _Robot, base: str, t: np.ndarray) -> None:
    import rerun as rr
    from rerun.urdf import UrdfTree

    # the SDK takes entity_path_prefix as one path part (it escapes "/"), so the model's chunks
    # are moved under ``base`` here instead
    tree = UrdfTree.from_file_path(robot.path, frame_prefix=f"{ep.id}/", static_transform_entity_path=f"{base}/tf_static")

    def under_base(chunk: Any) -> Any:
        path = chunk.entity_path
        return chunk if path.startswith(base + "/") else chunk.with_entity_path(f"{base}/{path.lstrip('/')}")

    rec.send_chunks(tree.stream().map(under_base))
    times = [rr.TimeColumn(TIMELINE, duration=t)]
    names = list(ep.meta.joint_names)
    for j, name in enumerate(names):
        joint = tree.get_joint_by_name(name)
        if joint is None:
            continue
        rec.send_columns(f"{base}/tf/{name}", indexes=times, columns=joint.compute_transform_columns(ep.joints[:, j].tolist(), clamp=False))


def view_episodes(
    episodes: Iterable[Episode],
    out: str | os.PathLike[str] | None,
    *,
    spawn: bool = False,
    application_id: str = "ardemo",
    recording_name: str = "",
    robot: bool = True,
    progress: Callable[[int], None] | None = None,
) -> dict[str, Any]:
    """Log ``episodes`` to one Rerun recording: saved to ``out`` (an ``.rrd`` file) and/or streamed
    to a spawned viewer (``spawn``). Returns ``{"episodes": [ids], "out": path or None,
    "spawned": bool}``. Call :func:`quiet_rerun_env` first."""
    rr = require_rerun()
    if out is None and not spawn:
        raise ViewError("nowhere to send the recording: give an .rrd file or spawn a viewer.")
    import uuid

    rec = rr.RecordingStream(application_id, recording_id=uuid.uuid4())
    if recording_name:
        rec.send_recording_name(recording_name)
    sinks = []
    if out is not None:
        out = Path(out)
        if out.suffix != ".rrd":
            raise ViewError(f"{out} must end in .rrd.")
        try:
            out.parent.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise ViewError(f"cannot write {out}: {e.strerror or e}") from None
        sinks.append(rr.FileSink(str(out)))
    if spawn:
        exe = viewer_executable()
        if exe is None:
            raise ViewError("no Rerun viewer executable found (it comes with rerun-sdk); save an .rrd with --out instead.")
        rr.spawn(connect=False, hide_welcome_screen=True, executable_path=exe)
        sinks.append(rr.GrpcSink())
    rec.set_sinks(*sinks)
    rec.log("/", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    bot = _Robot() if robot else None
    ids: list[str] = []
    try:
        for ep in episodes:
            log_episode(rec, ep, bot)
            ids.append(ep.id)
            if progress is not None:
                progress(1)
        rec.flush()
    finally:
        rec.disconnect()
        if bot is not None:
            bot.close()
    return {"episodes": ids, "out": None if out is None else str(out), "spawned": bool(spawn)}


def view_target(path: str | os.PathLike[str], task: str | None = None) -> tuple["Dataset", list[str]]:
    """Resolve ``ardemo view``'s argument: a dataset folder (its episodes, or those of ``task``)
    or an episode file ``DATASET/episodes/<id>.h5``. Returns the open dataset and the ids."""
    from ..dataset import Dataset

    p = Path(path)
    if p.is_file() and p.suffix == ".h5":
        ds = Dataset.open(p.parent.parent)
        if p.stem not in ds:
            raise ViewError(f"{p} is not an episode of the dataset {p.parent.parent}.")
        return ds, [p.stem]
    ds = Dataset.open(p)
    ids = ds.ids(task=task)
    if not ids:
        ds.close()
        raise ViewError(f"{p} has no finished episodes{f' of task {task}' if task else ''} to view.")
    return ds, ids


def viewer_executable() -> str | None:
    """The Rerun viewer binary: the one shipped in the ``rerun_cli`` package, else ``rerun`` on PATH."""
    import shutil

    try:
        import rerun_cli

        exe = Path(rerun_cli.__file__).parent / "rerun"
        if exe.is_file():
            return str(exe)
    except ImportError:
        pass
    return shutil.which("rerun")


def viewer_available() -> bool:
    """Whether a Rerun viewer window can be shown here: a display is set and the viewer exists."""
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")) and viewer_executable() is not None
