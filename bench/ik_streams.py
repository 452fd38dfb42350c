"""Why streams that leave the workspace and come back miss 1 mm after 0.5 s: per-class counts.

Runs :meth:`FetchIK.track` on the random streams of ``tests/test_ik_streams.py`` (same generator,
same seed, 30 Hz) and, for every stream that is not back within 1 mm half a second after the
target is reachable again, names the reason from what the tracker answered in the frames that miss
(from ``back`` + 0.5 s on):

* ``joint limit``: a revolute joint at its position limit (within 0.02 rad) while missing -- the
  arm followed a path into a limit where it cannot follow the target;
* ``orientation kept``: the orientation met (within 2 deg) while the position misses -- the pose
  weight traded position for orientation (near the elbow/wrist singularities of the stretched arm
  the target's path needs more joint speed on the branch the arm came back on);
* ``position first, catching up``: neither -- the position leads and is still on its way.

Each failing stream is also tested for the static part of recoverability: the least position
error reachable at ``back`` + 0.5 s from the joints at ``back`` within the velocity limits
(box-bounded least squares from 12 starts) for the target of that frame. A stream whose least
error exceeds 1 mm cannot be recovered by any tracker from where the arm was; one below 1 mm may
still be one whose moving target cannot be followed from there on (``bench/ik_follow.py`` solves
for the whole trajectory; docs/ik.md).

``--rev REV`` runs ``src/ardemo/robot/ik.py`` of that git revision instead of the working tree
(the before/after comparison, in this process); ``--streams 986,1178`` runs only those streams of
the ``--n`` generated (the same targets as in the whole run: a late stream's case in a second);
``--against REV`` runs that revision's as well, alternating stream by stream in this process (the
CPU ratio and its late streams).

    nice -n 15 .venv/bin/python bench/ik_streams.py [--n 2000] [--seed 1] [--rev main] [--streams I,J] [--against main]
"""

from __future__ import annotations

import argparse
import importlib.util
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.progress import track as progress
from rich.table import Table
from scipy.optimize import least_squares

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
from test_ik_streams import RATE, VMAX, make_streams  # noqa: E402  (the test's own stream generator)

from ardemo.robot import FetchIK  # noqa: E402

LATE = int(0.5 * RATE)  # frames after ``back`` from which the error must stay within 1 mm


def ik_class(rev: str | None) -> type:
    """``FetchIK`` of the working tree, or of ``src/ardemo/robot/ik.py`` at git revision ``rev``."""
    if rev is None:
        return FetchIK
    src = subprocess.run(["git", "-C", str(ROOT), "show", f"{rev}:src/ardemo/robot/ik.py"], check=True, capture_output=True, text=True).stdout
    path = Path(tempfile.mkdtemp(prefix="ardemo-ik-rev-")) / "ik_rev.py"
    path.write_text(src)
    spec = importlib.util.spec_from_file_location("ardemo.robot._ik_rev", path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod.FetchIK


def classify(pe: np.ndarray, re: np.ndarray, at_limit: np.ndarray, back: int) -> str | None:
    """The reason a stream misses (None if it is back within 1 mm from ``back`` + 0.5 s on)."""
    miss = np.zeros(len(pe), dtype=bool)
    miss[back + LATE :] = pe[back + LATE :] > 1e-3
    if not miss.any():
        return None
    if at_limit[miss].any():
        return "joint limit"
    if np.all(re[miss] <= np.deg2rad(2.0)):
        return "orientation kept"
    return "position first, catching up"


def least_error(ik: FetchIK, q_back: np.ndarray, target: np.ndarray, horizon: float) -> float:
    """m: the least position error reachable within ``horizon`` s from ``q_back`` at the velocity
    limits (and within the joint box), from 12 starts."""
    lo = np.maximum(ik.lower, q_back - VMAX * horizon)
    hi = np.minimum(ik.upper, q_back + VMAX * horizon)
    rng = np.random.default_rng(0)
    best = np.inf
    for j in range(12):
        x0 = np.clip(q_back, lo, hi) if j == 0 else rng.uniform(lo, hi)
        r = least_squares(lambda q: ik.kin.fk(q).pos - target, x0, bounds=(lo, hi), xtol=1e-12, ftol=1e-12, gtol=1e-12)
        best = min(best, float(np.linalg.norm(r.fun)))
    return best


def run_one(ik: FetchIK, streams: dict, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Track stream ``k`` from its start: per frame the position error (m), the orientation error
    (rad), the at-limit flag and the joints (N, 7)."""
    N = streams["pos"].shape[1]
    ik.reset(streams["q0"][k])
    pe, re, lim, Q = np.empty(N), np.empty(N), np.zeros(N, dtype=bool), np.empty((N, 7))
    for i in range(N):
        r = ik.track(streams["pos"][k, i], streams["quat"][k, i], dt=1.0 / RATE)
        pe[i], re[i], lim[i], Q[i] = r.pos_error, r.rot_error, r.at_limit, r.joints
    return pe, re, lim, Q


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=2000)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--rev", default=None, help="git revision of src/ardemo/robot/ik.py to run instead of the working tree")
    ap.add_argument("--streams", default=None, help="comma-separated stream indices to run (default: all --n)")
    ap.add_argument("--against", default=None, help="git revision whose ik.py also runs, alternating stream by stream (CPU and late counts of both)")
    args = ap.parse_args()
    console = Console()
    streams = make_streams(args.n, seed=args.seed)
    ks = list(range(args.n)) if args.streams is None else [int(s) for s in args.streams.split(",")]
    if any(not 0 <= k < args.n for k in ks):
        ap.error(f"--streams must be indices below --n ({args.n})")
    ik = ik_class(args.rev)()
    other = None if args.against is None else ik_class(args.against)()
    other_cpu, other_late = 0.0, []
    back = streams["back"]
    N = streams["pos"].shape[1]
    n = len(ks)
    settle = np.zeros(n)
    classes: Counter[str] = Counter()
    failing: list[tuple[int, str, float, float]] = []
    cpu = 0.0
    for j, k in enumerate(progress(ks, description=f"{n} streams", console=console)):
        if other is not None:  # first, so that neither always runs on the other's warm caches
            c0 = time.process_time()
            pe_o = run_one(other, streams, k)[0]
            other_cpu += time.process_time() - c0
            if np.any(pe_o[back + LATE :] > 1e-3):
                other_late.append(k)
        c0 = time.process_time()
        pe, re, lim, Q = run_one(ik, streams, k)
        q_back = Q[back - 1]
        cpu += time.process_time() - c0
        over = np.nonzero(pe[back:] > 1e-3)[0]
        settle[j] = 0.0 if len(over) == 0 else (over[-1] + 1) / RATE
        c = classify(pe, re, lim, back)
        if c is not None:
            classes[c] += 1
            failing.append((k, c, float(settle[j]), least_error(ik, q_back, streams["pos"][k, back - 1 + LATE], LATE / RATE)))
    table = Table(title=f"{n} streams (seed {args.seed}, ik.py {args.rev or 'working tree'}), {cpu:.0f} CPU s")
    table.add_column("")
    table.add_column("value", justify="right")
    table.add_row("settle median / p99 / max (s)", f"{np.median(settle):.3f} / {np.percentile(settle, 99):.3f} / {settle.max():.3f}")
    table.add_row("back within 1 mm by 0.5 s", f"{np.mean(settle <= 0.5):.2%} ({int(np.sum(settle <= 0.5))})")
    for c in ("orientation kept", "joint limit", "position first, catching up"):
        table.add_row(f"missing: {c}", str(classes[c]))
    recoverable = sum(1 for f in failing if f[3] <= 1e-3)
    table.add_row("missing, target at +0.5 s reachable from back", f"{recoverable} of {len(failing)}")
    if other is not None:
        table.add_row(f"CPU s: ik.py {args.against} vs this, ratio", f"{other_cpu:.1f} vs {cpu:.1f}, {cpu / max(other_cpu, 1e-9):.2f}x")
        table.add_row(f"ik.py {args.against}: late", f"{len(other_late)} {other_late[:10]}")
    console.print(table)
    for k, c, s, e in failing[:20]:
        console.print(f"  stream {k}: {c}, settles at {s:.3f} s; least error reachable at 0.5 s {1e3 * e:.3f} mm")


if __name__ == "__main__":
    main()
