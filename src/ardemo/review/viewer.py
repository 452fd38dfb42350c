"""What the console's episode view and the headset's take replay show of one episode, as JSON.

Positions are metres in the robot base frame, joints radians in ``joint_names`` order, times
seconds since the first sample; quaternions are **x, y, z, w** (the wire and three.js order; the
library's w-first quaternions are converted here). JSON has no NaN: unknown values are null.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ..dataset import Dataset
from ..dataset.schema import KEY_ENDPOINT, KEY_GRASP, KEY_RELEASE, KEY_TURN_DENSE
from ..processing.keyposes import gripper_changes
from .store import quality_of

VIDEO_DIR = "videos"
"""Replay videos are looked up at ``DATASET/videos/<id>.mp4`` (``ardemo replay DATASET --video DATASET/videos``)."""
KEY_NAMES = {KEY_TURN_DENSE: "turn_dense", KEY_GRASP: "grasp", KEY_RELEASE: "release", KEY_ENDPOINT: "endpoint"}
DECIMALS = 6


def finite_list(a: Any, decimals: int = DECIMALS) -> Any:
    """``a`` as nested lists of floats rounded to ``decimals``, with None where not finite."""
    arr = np.round(np.asarray(a, dtype=np.float64), decimals)
    obj = arr.astype(object)
    obj[~np.isfinite(arr)] = None
    return obj.tolist()


def video_path(ds: Dataset, episode_id: str) -> Path | None:
    """The replay video of an episode, if one was rendered into ``DATASET/videos``."""
    p = ds.path / VIDEO_DIR / f"{episode_id}.mp4"
    return p if p.is_file() else None


def episode_view(ds: Dataset, episode_id: str) -> dict[str, Any]:
    """Everything the episode view draws for ``episode_id``: metadata, verdict, quality flags,
    the sample arrays, key points (the episode's ``/keys``, else Algorithm 1 in memory),
    grasp/release events, the scene and whether a replay video exists."""
    from ..viz.rerun_log import episode_key_points

    ep = ds.load(episode_id)
    row = next((r for r in ds.catalog() if r.id == episode_id), None)
    t = np.asarray(ep.time, np.float64) - float(ep.time[0])
    ki, kk = episode_key_points(ep)
    grasp, release = gripper_changes(ep.gripper)
    events = sorted([{"index": int(i), "t": float(t[i]), "kind": "grasp"} for i in grasp]
                    + [{"index": int(i), "t": float(t[i]), "kind": "release"} for i in release], key=lambda e: e["index"])
    m = ep.meta
    scene: dict[str, Any] = {}
    for k, v in ep.scene.items():
        v = np.asarray(v, np.float64)
        scene[k] = finite_list(v[[1, 2, 3, 0]] if k == "block_quat" else v)  # w,x,y,z -> x,y,z,w
    quat = np.asarray(ep.ee_quat, np.float64)[:, [1, 2, 3, 0]]
    return {
        "id": ep.id, "task": ep.task, "source": m.source, "operator": m.operator, "device": m.device,
        "created": m.created, "complete": bool(m.complete), "parent": m.parent,
        "n_samples": len(ep), "duration_s": float(ep.duration),
        "verdict": m.verdict, "verdict_reason": m.verdict_reason, "verdict_by": m.verdict_by, "verdict_at": m.verdict_at,
        "quality": quality_of(ds, row) if row is not None else None,
        "joint_names": list(m.joint_names),
        "time": finite_list(t),
        "ee_pos": finite_list(ep.ee_pos),
        "ee_quat": finite_list(quat),
        "joints": finite_list(ep.joints),
        "gripper": [int(g) for g in ep.gripper],
        "pinch": finite_list(ep.pinch),
        "tracked": [bool(x) for x in ep.tracked],
        "ik_error": finite_list(ep.ik_error),
        "keys": [{"index": int(i), "t": float(t[i]), "kind": KEY_NAMES.get(int(k), str(int(k)))} for i, k in zip(ki, kk)],
        "events": events,
        "scene": scene,
        "video": video_path(ds, ep.id) is not None,
    }


def filter_options(rows: list[dict[str, Any]]) -> dict[str, list[str]]:
    """The distinct tasks, operators and sources of ``rows`` (for the list's filter menus)."""
    return {k: sorted({r[k] for r in rows if r[k]}) for k in ("task", "operator", "source")}
