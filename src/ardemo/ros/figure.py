"""The figure of a sim-fetch trace: commanded (desired) vs measured joints, and the tracking error."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from . import limits as L


def read_trace(path: str | Path) -> tuple[dict[str, np.ndarray], list[str]]:
    """The numeric columns of a sim-fetch ``--trace`` CSV by name, and the scene id of each row
    (a partly written last row is skipped)."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    head = rows[0]
    body = [r for r in rows[1:] if len(r) == len(head)]
    data = np.array([r[:-1] for r in body], dtype=np.float64).reshape(-1, len(head) - 1)
    return {name: data[:, i] for i, name in enumerate(head[:-1])}, [r[-1] for r in body]


def plot_trace(path: str | Path, out: str | Path, scene: str | None = None, title: str | None = None) -> Path:
    """Plot the rows of ``scene`` (default: the last scene in the trace) to a PNG at ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols, scenes = read_trace(path)
    scene = scenes[-1] if scene is None else scene
    sel = np.array([s == scene for s in scenes])
    t = cols["t"][sel] - cols["t"][sel][0]
    fig, axes = plt.subplots(2, 1, figsize=(10, 7), sharex=True, gridspec_kw={"height_ratios": [3, 1.3]})
    colours = plt.cm.tab10(np.arange(7))
    for j, name in enumerate(L.JOINT_NAMES):
        d, m = cols[f"desired_{name}"][sel], cols[f"measured_{name}"][sel]
        axes[0].plot(t, d, "--", color=colours[j], lw=1.2)
        axes[0].plot(t, m, "-", color=colours[j], lw=1.0, alpha=0.8, label=name.removesuffix("_joint"))
        axes[1].plot(t, np.degrees(m - d), color=colours[j], lw=0.9)
    axes[0].set_ylabel("joint (rad)\n-- commanded, — measured")
    axes[0].legend(ncol=4, fontsize=8, loc="upper right")
    axes[1].set_ylabel("measured − commanded (°)")
    axes[1].set_xlabel("simulated time since the scene was placed (s)")
    active = cols["goal_active"][sel] > 0
    for ax in axes:
        ax.fill_between(t, 0, 1, where=active, color="0.9", transform=ax.get_xaxis_transform(), zorder=0)
        ax.grid(alpha=0.3)
    axes[0].set_title(title or f"sim-fetch: {scene} (grey: an arm goal is active)")
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
