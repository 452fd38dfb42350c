"""Can the moving target of a late stream be followed at all from where the tracker was at ``back``?

For a stream of ``tests/test_ik_streams.py`` (same generator, seed and 30 Hz) this runs
:meth:`FetchIK.track` (the working tree's, or ``--rev``'s), takes its joints ``q_s`` at the last
frame before the target is reachable again (``back`` - 1, as ``bench/ik_streams.py`` does), and
solves, over the joints q_k of every frame from ``back`` to the stream's end (7 x 33 variables),

    minimise  sum_k  w_k |p(q_k) - p*_k|^2          (w_k = 1 from back + 0.5 s on, 1e-3 before)
    subject to  lower <= q_k <= upper               (the IK's box: limits less LIMIT_MARGIN, roll bound)
                |q_k - q_{k-1}| <= VMAX / 30 Hz     (the test's velocity box, q_{back-1} = q_s)

as a sequential convex program: the grip point's position linearised at the current trajectory
(MuJoCo's Jacobians), each step a dense box- and difference-constrained QP (DAQP) inside a trust
box, accepted on the true objective (the box grows or shrinks with the agreement of model and
truth). The least squares is then turned into the least *maximum* error from back + 0.5 s by
Lawson's reweighting of those frames (each round re-solves with the weights times the errors).
Several initialisations: the tracker's own answers, the arm held at ``q_s``, and the tracker's
answers with the shoulder pan held 0.1-0.4 rad off its limit (each projected onto the
constraints first). Position only: the test measures the grip point's position.

A stream is *followable* when some trajectory is within 1 mm on every frame from back + 0.5 s on.
``--free-start`` also frees ``q_s`` itself (within the box, a small pull towards the tracker's):
what the arm would have needed when the target became reachable.

``--early-weight`` sets the weight of the frames before back + 0.5 s (1 = every frame counts
alike). Results (1178 and 1514 of seed 1 followable, 993 of seed 2 not): docs/ik.md, "Following
the last ones".

    nice -n 15 .venv/bin/python bench/ik_follow.py [--seed 1] [--streams 1178,1514] [--early-weight 1e-3]
    nice -n 15 .venv/bin/python bench/ik_follow.py --seed 2 --streams 993 --free-start [--pull 0.1]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import daqp
import mujoco
import numpy as np
from rich.console import Console
from rich.table import Table

sys.path.insert(0, str(Path(__file__).resolve().parent))
from ik_streams import LATE, ik_class, run_one  # noqa: E402  (FetchIK of a revision; the 0.5 s in frames)
from test_ik_streams import RATE, VMAX, make_streams  # noqa: E402  (the test's own stream generator)

from ardemo.robot import ARM_JOINTS, FetchKinematics  # noqa: E402
from ardemo.robot.fetch import GRIP_SITE, mjcf_joint  # noqa: E402

PAN, ROLL = ARM_JOINTS.index("shoulder_pan_joint"), ARM_JOINTS.index("upperarm_roll_joint")
EARLY_WEIGHT = 1e-3  # weight of the frames before back + 0.5 s (they only need to lead there)
PROX = 1e-8  # m^2/rad^2: Levenberg term of each QP (keeps its Hessian positive definite)


class PositionModel:
    """Grip-site positions (m, base frame) and their Jacobians (m/rad) for many joint vectors."""

    def __init__(self) -> None:
        self.kin = FetchKinematics()
        m = self.kin.model
        self._site = m.site(GRIP_SITE).id
        self._cols = np.array([m.jnt_dofadr[m.joint(mjcf_joint(n)).id] for n in ARM_JOINTS])
        self._jacp = np.zeros((3, m.nv))

    def __call__(self, Q: np.ndarray, jac: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
        m, d = self.kin.model, self.kin.data
        P = np.empty((len(Q), 3))
        J = np.empty((len(Q), 3, 7)) if jac else None
        for k, q in enumerate(Q):
            d.qpos[self.kin.qpos_index] = q
            mujoco.mj_kinematics(m, d)
            P[k] = d.site_xpos[self._site]
            if J is not None:
                mujoco.mj_comPos(m, d)
                mujoco.mj_jacSite(m, d, self._jacp, None, self._site)
                J[k] = self._jacp[:, self._cols]
        return P, J


class Follow:
    """The trajectory program of the module notes for one start ``q_s`` and targets ``T`` (M, 3).

    With ``free_start`` the start is a variable too (row 0 of the trajectory), pulled towards
    ``q_s`` with weight ``start_pull`` (m/rad) and bound by nothing but the box.
    """

    def __init__(self, fk: PositionModel, q_s: np.ndarray, T: np.ndarray, w: np.ndarray, lo: np.ndarray, hi: np.ndarray, vstep: np.ndarray, free_start: bool = False, start_pull: float = 1e-3) -> None:
        self.fk, self.q_s, self.lo, self.hi, self.v = fk, q_s, lo, hi, vstep
        self.free = free_start
        self.pull = start_pull
        # with a free start row 0 is q_s's variable, with no target (weight 0)
        self.T = np.vstack([q_s[None, :3] * 0, T]) if free_start else T
        self.w = np.concatenate([[0.0], w]) if free_start else w.astype(float)
        M = len(self.T)
        n = 7 * M
        # difference rows: q_k - q_{k-1} for k = 1..M-1 (the first frame's step from a fixed q_s is a bound)
        A = np.zeros((7 * (M - 1), n))
        for k in range(1, M):
            for j in range(7):
                A[7 * (k - 1) + j, 7 * k + j] = 1.0
                A[7 * (k - 1) + j, 7 * (k - 1) + j] = -1.0
        self.A = A
        self.sense = np.zeros(n + len(A), dtype=np.intc)

    def objective(self, Q: np.ndarray) -> tuple[float, np.ndarray]:
        P, _ = self.fk(Q, jac=False)
        e = np.linalg.norm(P - self.T, axis=1)
        f = float(np.sum(self.w * e * e))
        if self.free:
            f += self.pull**2 * float(np.sum((Q[0] - self.q_s) ** 2))
        return f, e

    def _bounds(self, Q: np.ndarray, rho: float) -> tuple[np.ndarray, np.ndarray]:
        lb = np.maximum(self.lo - Q, -rho)
        ub = np.minimum(self.hi - Q, rho)
        if not self.free:  # the first frame is one step from the fixed start
            lb[0] = np.maximum(lb[0], self.q_s - self.v - Q[0])
            ub[0] = np.minimum(ub[0], self.q_s + self.v - Q[0])
        D = np.diff(Q, axis=0)
        glb, gub = (-self.v - D).ravel(), (self.v - D).ravel()
        # Q itself is feasible: keep 0 inside every interval against rounding
        return np.concatenate([np.minimum(lb.ravel(), 0.0), np.minimum(glb, 0.0)]), np.concatenate([np.maximum(ub.ravel(), 0.0), np.maximum(gub, 0.0)])

    def project(self, Q0: np.ndarray) -> np.ndarray:
        """The feasible trajectory nearest ``Q0`` (least squares in joint space)."""
        Q = np.clip(np.repeat(self.q_s[None], len(self.T), 0), self.lo, self.hi)  # feasible
        n = Q.size
        H = np.eye(n)
        lb, ub = self._bounds(Q, np.inf)
        x, _, flag, _ = daqp.solve(H, -(Q0 - Q).ravel(), self.A, ub, lb, self.sense)
        if flag <= 0:
            return Q
        return Q + x.reshape(Q.shape)

    def solve(self, Q: np.ndarray, iterations: int = 300) -> tuple[np.ndarray, np.ndarray]:
        """SCP from a feasible ``Q``: the locally least weighted objective (trajectory, errors)."""
        f, e = self.objective(Q)
        rho = 0.2
        for _ in range(iterations):
            P, J = self.fk(Q)
            a = P - self.T
            n = Q.size
            H = np.zeros((n, n))
            g = np.zeros(n)
            for k in range(len(Q)):
                s = slice(7 * k, 7 * k + 7)
                H[s, s] = self.w[k] * J[k].T @ J[k]
                g[s] = self.w[k] * J[k].T @ a[k]
            if self.free:
                H[:7, :7] += self.pull**2 * np.eye(7)
                g[:7] += self.pull**2 * (Q[0] - self.q_s)
            H.flat[:: n + 1] += PROX
            lb, ub = self._bounds(Q, rho)
            x, _, flag, _ = daqp.solve(2.0 * H, 2.0 * g, self.A, ub, lb, self.sense)
            if flag <= 0:
                rho *= 0.25
                if rho < 1e-7:
                    break
                continue
            pred = -float(x @ H @ x + 2.0 * g @ x)  # model decrease (>= 0)
            if pred <= 1e-16 + 1e-10 * f:
                break
            Qn = np.clip(Q + x.reshape(Q.shape), self.lo, self.hi)
            fn, en = self.objective(Qn)
            ratio = (f - fn) / pred
            if fn < f:
                Q, f, e = Qn, fn, en
                if ratio > 0.75 and np.max(np.abs(x)) > 0.9 * rho:
                    rho = min(2.0 * rho, 1.0)
            if ratio < 0.25:
                rho *= 0.25
            if rho < 1e-7:
                break
        return Q, e

    def minimax(self, Q: np.ndarray, late: np.ndarray, rounds: int = 12) -> tuple[np.ndarray, np.ndarray]:
        """Lawson's reweighting of the frames ``late`` (bool per row) from a least-squares
        answer: the trajectory of the least maximum error over them found, and its errors."""
        Q, e = self.solve(Q)
        best = (float(np.max(e[late])), Q, e)
        w0 = self.w.copy()
        for _ in range(rounds):
            wl = self.w[late] * np.maximum(e[late], 1e-9)
            self.w = self.w.copy()
            self.w[late] = wl * late.sum() / wl.sum()
            Q, e = self.solve(Q)
            if float(np.max(e[late])) < best[0]:
                best = (float(np.max(e[late])), Q, e)
        self.w = w0
        return best[1], best[2]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=2000)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--streams", default="1178,1514")
    ap.add_argument("--rev", default=None, help="git revision of src/ardemo/robot/ik.py for the tracker")
    ap.add_argument("--free-start", action="store_true", help="free the joints at back - 1 as well (what the arm would have needed)")
    ap.add_argument("--early-weight", type=float, default=EARLY_WEIGHT, help="weight of the frames before back + 0.5 s (1 = every frame alike)")
    ap.add_argument("--pull", type=float, default=1e-3, help="m/rad: with --free-start, the weight pulling the free start towards the tracker's")
    args = ap.parse_args()
    console = Console()
    streams = make_streams(args.n, seed=args.seed)
    ik = ik_class(args.rev)()
    fk = PositionModel()
    back = streams["back"]
    N = streams["pos"].shape[1]
    vstep = VMAX / RATE
    table = Table(title=f"Following the moving target from the tracker's joints at back (seed {args.seed}), max error from back + 0.5 s")
    for c in ("stream", "start", "max error (mm)", "followable", "pan at back / +0.5 s / end", "upperarm roll at back / +0.5 s / end", "CPU s"):
        table.add_column(c, justify="right" if c not in ("stream", "start") else "left")
    for k in [int(s) for s in args.streams.split(",")]:
        pe, _, _, Qt = run_one(ik, streams, k)
        q_s = Qt[back - 1]
        T = streams["pos"][k, back:]
        late = np.arange(back, N) >= back + LATE
        w = np.where(late, 1.0, args.early_weight)
        prob = Follow(fk, q_s, T, w, ik.lower, ik.upper, vstep, free_start=args.free_start, start_pull=args.pull)
        ofs = 1 if args.free_start else 0
        late_rows = np.concatenate([[False], late]) if args.free_start else late
        inits = {"tracker's answers": Qt[back - 1 :] if args.free_start else Qt[back:], "held at q_s": np.repeat(q_s[None], N - back + ofs, 0)}
        pan_lo, pan_hi = ik.lower[PAN], ik.upper[PAN]
        for d in (0.1, 0.2, 0.4):
            Qp = (Qt[back - 1 :] if args.free_start else Qt[back:]).copy()
            Qp[:, PAN] = np.clip(Qp[:, PAN], pan_lo + d, pan_hi - d)
            inits[f"pan {d} rad off its limit"] = Qp
        worst_tr = float(np.max(pe[back + LATE :]))
        table.add_row(str(k), "tracker (ik.py)", f"{1e3 * worst_tr:.3f}", "yes" if worst_tr <= 1e-3 else "no", f"{Qt[back - 1, PAN]:+.3f} / {Qt[back - 1 + LATE, PAN]:+.3f} / {Qt[-1, PAN]:+.3f}", f"{Qt[back - 1, ROLL]:+.3f} / {Qt[back - 1 + LATE, ROLL]:+.3f} / {Qt[-1, ROLL]:+.3f}", "")
        for name, Q0 in inits.items():
            c0 = time.process_time()
            Q, e = prob.minimax(prob.project(Q0), late_rows)
            emax = float(np.max(e[late_rows]))
            # the same rows as the tracker's columns: back - 1 (q_s or the free start), back - 1 + LATE, end
            Qfull = np.vstack([q_s[None], Q]) if not args.free_start else Q
            table.add_row("", name, f"{1e3 * emax:.3f}", "yes" if emax <= 1e-3 else "no", f"{Qfull[0, PAN]:+.3f} / {Qfull[LATE, PAN]:+.3f} / {Qfull[-1, PAN]:+.3f}", f"{Qfull[0, ROLL]:+.3f} / {Qfull[LATE, ROLL]:+.3f} / {Qfull[-1, ROLL]:+.3f}", f"{time.process_time() - c0:.1f}")
            if args.free_start:
                dq = Q[0] - q_s
                console.print(f"  stream {k}, {name}: start moved by {np.array2string(dq, precision=3)} rad (max {np.max(np.abs(dq) / VMAX):.2f} s at the velocity limits)")
    console.print(table)


if __name__ == "__main__":
    main()
