"""Figure: source demonstrations and the ones generated from them.

One column per task. Top: the EE paths seen from above (x, y in the robot base frame, m): the
human source thick and dark, generated ones thin (valid blue, rejected red), each with its block
start (square) and goal (cross) or its waypoints (dots) in its colour. Bottom: height z over
time (s) of the same paths, so the preserved speed profile and dwell at each key point show.
Rendering uses matplotlib's Agg canvas directly (no pyplot, no global state).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from .demonstrations import TASK_ORDER, PlotError

if TYPE_CHECKING:
    from ..dataset import Dataset

SOURCE_COLOR = "#222222"
VALID_COLOR = "#4c72b0"
REJECTED_COLOR = "#d62728"


def plot_generated(source: "Dataset", generated: "Dataset", out: str | os.PathLike[str], per_task: int = 12) -> Path:
    """Draw up to ``per_task`` generated episodes of each task of ``generated`` with their source
    episodes from ``source``; writes a PNG at ``out`` and returns its path."""
    rows = [r for r in generated.catalog() if r.source == "generated" and r.parent]
    tasks = [t for t in TASK_ORDER if any(r.task == t for r in rows)]
    if not tasks:
        raise PlotError(f"{generated.path} holds no generated episodes to draw")
    fig = Figure(figsize=(4.6 * len(tasks), 8.0), dpi=110)
    FigureCanvasAgg(fig)
    for c, task in enumerate(tasks):
        top = fig.add_subplot(2, len(tasks), c + 1)
        bottom = fig.add_subplot(2, len(tasks), len(tasks) + c + 1)
        mine = [r for r in rows if r.task == task][:per_task]
        parents = list(dict.fromkeys(r.parent for r in mine))
        for r in mine:
            ep = generated.load(r.id)
            color = REJECTED_COLOR if r.verdict == "rejected" else VALID_COLOR
            top.plot(ep.ee_pos[:, 0], ep.ee_pos[:, 1], color=color, lw=0.8, alpha=0.7)
            bottom.plot(ep.time, ep.ee_pos[:, 2], color=color, lw=0.8, alpha=0.6)
            _scene(top, ep.scene, color, 20)
        for pid in parents:
            if pid not in source:
                continue
            ep = source.load(pid)
            top.plot(ep.ee_pos[:, 0], ep.ee_pos[:, 1], color=SOURCE_COLOR, lw=2.4)
            bottom.plot(ep.time, ep.ee_pos[:, 2], color=SOURCE_COLOR, lw=2.2)
            _scene(top, ep.scene, SOURCE_COLOR, 60)
        n_rej = sum(r.verdict == "rejected" for r in mine)
        top.set_title(f"{task}: 1 source (black), {len(mine)} generated ({n_rej} rejected, red)", fontsize=9)
        top.set_xlabel("x (m, base frame)")
        top.set_ylabel("y (m)")
        top.set_aspect("equal", adjustable="datalim")
        top.grid(alpha=0.3)
        bottom.set_xlabel("time (s)")
        bottom.set_ylabel("z (m)")
        bottom.grid(alpha=0.3)
    fig.tight_layout()
    out = Path(out)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(out)
    except OSError as e:
        raise PlotError(f"could not write {out}: {e.strerror or e}") from None
    return out


def _scene(ax, scene: dict, color: str, size: float) -> None:
    if "waypoints" in scene:
        w = scene["waypoints"]
        ax.scatter(w[:, 0], w[:, 1], s=size, color=color, marker="o", zorder=3)
    if "block_pos" in scene:
        ax.scatter([scene["block_pos"][0]], [scene["block_pos"][1]], s=size, color=color, marker="s", zorder=3)
        ax.scatter([scene["goal_pos"][0]], [scene["goal_pos"][1]], s=size * 1.5, color=color, marker="x", zorder=3)
