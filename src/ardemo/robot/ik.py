"""Inverse kinematics of the Fetch arm: box-constrained damped least squares on the real MuJoCo model.

The problem, for arm joints q (rad, ``ARM_JOINTS`` order) and a target pose (p*, R*) of the grip site
in the robot base frame:

    minimise  f_w(q) = |p(q) - p*|^2 + w^2 |log(R(q) R*^T)|^2 + c^2 |q - HOME_JOINTS|^2
    subject to  lower <= q <= upper

with the position error in metres, the orientation error as a rotation vector (rad, base frame),
``w`` the orientation weight (m/rad) and ``c`` (``posture_cost``) a small pull towards home that
resolves the arm's redundancy (it keeps solutions continuous and the roll joints unwound).

The iteration is Levenberg-Marquardt: each step solves the damped Gauss-Newton model
``(J^T J + lambda I) dq = -J^T r`` under the box (joint limits, the continuous-joint bound, a
per-step trust box and, in streams, the velocity limits) as a small QP (DAQP, or qpsolvers for
another ``solver``; an unconstrained step that fits the box needs no QP). A step is accepted only
if it lowers ``f_w`` (then lambda falls), otherwise it is rejected and lambda rises; the loop
stops at convergence, on stagnation (lambda beyond ``LAMBDA_MAX`` or accepted steps that no
longer lower ``f_w``) or after its iteration budget. So the answer is always the best iterate, the
answer moves smoothly with the target (a 1e-12 m change of the target does not change it
materially), and results never contain NaN. The Jacobians are MuJoCo's (``mj_jacSite``); the
rotation error's Jacobian includes the inverse left Jacobian of SO(3), so the model is exact to
first order even for large orientation errors.

Targets that cannot be met. When the position cannot be reached the position comes first: the
answer is the closest feasible grip position, the orientation as good as it can be there (for
``[1.8, 0, 0.6]`` the straight arm pointing at it, 0.662 m short; a grid over the straight arm and
20,000 random configurations find none closer). :meth:`FetchIK.solve` does this in a second
phase with the orientation weight ``PRIORITY_WEIGHT`` when no seed converged, comparing answers
by position error first (ties within 10 um by orientation error, ties within 1e-4 rad by the
distance from home, then by seed order, so the choice cannot flip on a rounding difference).
:meth:`FetchIK.track` uses the pose weight of ``solve`` while it tracks, so that a hand moving
faster than the arm keeps the gripper's orientation and the arm lags in position (a tilted
gripper pushes a block off its line; with the position first, 2 of 10 synthetic pushes failed).
From the moment the target leaves the arm's reach sphere until the pose is met again and settled
(a quarter of the tolerances, no joint at its velocity limit), it puts the position first
(orientation weight ``stream_orientation_cost``, default ``PRIORITY_WEIGHT``, 0.003 m/rad: a
radian counts like 3 mm): the stretched arm points at the hand, and when the hand comes back
after spinning faster than the wrist can follow, the grip point is on the target at once and the
orientation catches up. While recovering, a frame whose first half of the budget still misses a
target within reach by more than ``PRIORITY_POS`` spends the second half with the orientation
weight ``RECOVER_WEIGHT`` (0.0003 m/rad): an orientation error of 2-3 rad (a hand spun while away)
counts like 6-9 mm at ``PRIORITY_WEIGHT`` and took the joint speed the position needed (in
``tests/test_ik_streams.py`` 1995 -> 1997 of 2,000 streams back within 1 mm at 0.5 s, the median
return time 0.067 -> 0.033 s). The posture weight is scaled with the orientation
weight. While recovering with the target within reach, a revolute joint within ``LIMIT_BAND``
(0.2 rad) of its box edge also pays ``LIMIT_COST`` (0.003 m/rad) per radian into that band: the arm
that comes back along the shoulder lift limit uses its redundancy to leave it while the grip point
is on the target, instead of being pushed back onto it by the moving target with the upper arm roll
at its velocity limit in the lift's place (1997 -> 1998 of the 2,000 test streams, 1998 -> 1999 of
a second seed's). Only while recovering, so the live path is unchanged (everywhere, at 0.01 m/rad,
it was worse: 98.95 %).

Position priority. Near the singularities of the stretched arm (elbow straight, wrist flex near
zero) a pose path can need more joint speed on the arm's branch than the velocity limits give;
the pose weight then trades position for orientation (in ``tests/test_ik_streams.py`` that kept
about 3 % of the streams 1-5 mm off for more than 0.5 s after they came back; on synthetic
demonstrations it was most of the IK error's p99 of 9 mm). So a frame's iteration budget is split:
when the first half with the pose weight misses a target within reach by more than
``PRIORITY_POS`` (0.5 mm), the second half puts the position first (from that answer, in the
same velocity box), and if that meets the position it is the answer and the following frames
put the position first for as long as some joint moves at its velocity limit: the grip point
stays on the target and the orientation lags until the arm has slack to give it back. If the
position first does not meet the position either (a hand that simply moves faster than the arm
can follow) the pose weight's answer stands: the gripper keeps its orientation while the arm
catches up, as pushes need. A frame already in the position first whose first half misses by more
than ``PRIORITY_POS`` goes on with the position first for the rest of its budget; beyond
``POS_TOL`` the next frame starts with the pose weight again. (Restarting that frame from the
previous joints with the pose weight and half the budget threw the grip point 13-20 mm off for one
frame while the arm was at its velocity limit: a single bad recorded sample, and in the stream
statistics a stream late at 0.5 s.) A roll joint at its bound is left to the global choice below.
The budget per frame is unchanged, so is the cost per frame.

Catching up. While a stream recovers with the target back within reach (it left the reach sphere
and the pose is not met and settled again), every joint may move at ``RECOVER_SPEED`` (2) times
its velocity limit for ``RECOVER_S`` (1 s) from the moment the target is back within the reach
sphere, never more than ``MAX_STEP_DT`` at the limit gives in one step. At the
limits themselves the arm that came back on the branch the out-of-reach stretch left it on could
not always follow a target that moves on (along the pan or lift limit, or where the target's path
needs more speed of the remaining joints): in ``tests/test_ik_streams.py`` 5 of 8,000 streams (four
seeds) were still off by more than 1 mm 0.5 s after the target was back, one provably (nothing
within the limits gets nearer than 7.9 mm), and every tracker variant tried moved the misses to
other streams. At twice the limits all 20,000 streams of ten seeds are back within 0.2 s. The twin
then moves faster than the real arm for those fractions of a second; the recorded joints are
a preview of the path, not its timing: ``ardemo robot check`` times every trajectory to
``--speed`` x the MoveIt limits before it is sent, and ``review``'s velocity-limited share counts
those samples. ``FetchIK(recover_speed=1.0)`` keeps the twin at the arm's speed throughout. Only
the recovery is faster: a stream that tracks, or moves to a globally chosen solution (a wrist
unwinding a turn), does so at the velocity limits.

Continuous joints. ``upperarm_roll``, ``forearm_roll`` and ``wrist_roll`` have no position limit
on the real Fetch; unbounded, they wound up on out-of-reach stretches (32.9 rad was seen), and a
replay of such joints spins the real arm through every turn. Each is kept within
``CONTINUOUS_RANGE`` (2 pi) of ``HOME_JOINTS`` by the box: within one turn either way of home
every orientation is reachable turning either way round, so no reachable pose is lost. A seed or
warm start already outside is followed from where it is (the bound is widened to it: the joint
is never pulled back with a jump, and never winds further).

Neither a bound nor a local minimum traps a stream. When a stream's answer has missed the target
by more than ``STUCK_POS`` / ``STUCK_ROT`` for ``STUCK_S``, never moving at full speed and without
the objective falling by a fifth, :meth:`FetchIK.track` chooses globally: it solves from the
answer with each roll joint that sits at its bound moved by 2 pi inwards (the same physical pose)
and, failing that, from ``HOME_JOINTS`` and the restarts; of the solutions that meet the target it
takes the one nearest in joint space (the least travel time at the velocity limits). The arm then
moves there in joint space at its velocity limits (a wrist held at its bound unwinds a turn, as
a real arm would have to), the destination following the target frame by frame, and tracks
locally from there. A target beyond the arm's reach sphere is not searched; after a search that
found nothing the next waits ``GLOBAL_RETRY_S`` unless the target moved (2 cm or 10 degrees), and
a search costs at most ``GLOBAL_ITERATIONS`` iterations per seed. A stream stuck with the position
met (and no roll joint at its bound) does not search: the joint-space move to another branch took
the grip point 75-200 mm off a target it was on, for 5-7 degrees of orientation (streams 887 and
1742 of the third seed of the test's generator came in late by it); recovering, it hands over to the pose weight, which takes the orientation on
from where the arm is.

Streams (:meth:`FetchIK.track`) warm-start from the previous answer and keep every joint within
its velocity limit over the frame interval (``RECOVER_SPEED`` times it while catching up, above;
either capped at the limit over ``MAX_STEP_DT``, so that no joint moves more than about 2.3 rad
between two samples even across a long tracking gap): recorded ``/joints`` are continuous (no step
above pi) and stay within the bound.
"""

from __future__ import annotations

import math
from ctypes import c_int
from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import IKTargetError
from ..transforms import quat_normalize
from .fetch import ARM_JOINTS, GRIP_SITE, HOME_JOINTS, LIMIT_MARGIN, VELOCITY_LIMITS, FetchModelOptions, mjcf_joint
from .kinematics import FetchKinematics, Pose

try:  # DAQP is mink's default QP solver and a dependency of mink (qpsolvers[daqp])
    import daqp as _daqp
except ImportError:  # pragma: no cover - without it every constrained step goes through qpsolvers
    _daqp = None

POS_TOL = 1e-3
"""Position tolerance (m) for a converged solution."""
ROT_TOL = np.deg2rad(1.0)
"""Orientation tolerance (rad) for a converged solution."""
CONTINUOUS_RANGE = 2.0 * np.pi
"""rad: each continuous joint is kept within this of ``HOME_JOINTS`` (see the module notes)."""
CONTINUOUS_JOINTS = ("upperarm_roll_joint", "forearm_roll_joint", "wrist_roll_joint")
"""The Fetch arm's continuous (roll) joints."""
PRIORITY_WEIGHT = 0.003
"""m/rad: the orientation weight that puts the position first (solve's second phase, streams)."""
PRIORITY_POS = 0.5 * POS_TOL
"""m: a stream answer with the pose weight that misses a target within reach by more than this
puts the position first from the next frame on (see the module notes)."""
RECOVER_WEIGHT = 0.0003
"""m/rad: the orientation weight of the second half of a frame's budget while a stream recovers
and the first half missed a target within reach by more than ``PRIORITY_POS`` (a radian counts
like 0.3 mm: at ``PRIORITY_WEIGHT`` an orientation error of 2-3 rad, a hand spun while away,
counts like 6-9 mm and takes the joint speed the position needs; see the module notes)."""
LIMIT_BAND = 0.2
"""rad: while a stream recovers (the target back within reach, the pose not met yet), a revolute
joint closer than this to its box edge pays ``LIMIT_COST`` per radian into the band (see the module
notes)."""
LIMIT_COST = 0.003
"""m/rad: the weight of that band (a radian into it counts like 3 mm, 0.1 rad like 0.3 mm): below
the position, so the grip point is not traded for it, above ``RECOVER_WEIGHT``."""
MAX_STEP_DT = 1.0
"""s: the longest frame interval the velocity limits are applied over (see the module notes)."""
RECOVER_SPEED = 2.0
"""The velocity limits are multiplied by this while a stream recovers with the target back within
reach (see the module notes): the twin catches up with the hand faster than the real arm moves.
``ardemo robot check`` times every trajectory to ``--speed`` x the MoveIt limits before a robot
moves, so no real arm ever does this speed. 1.0 keeps the twin at the arm's speed throughout."""
RECOVER_S = 1.0
"""s: how long after the target comes back within the reach sphere ``RECOVER_SPEED`` applies (a
target within the sphere may still be unreachable, too close to the body: the twin does not flail
at it faster than the arm could)."""
GLOBAL_RETRY_S = 0.25
"""s: after a global search found no solution, a stream retries it at most this often (unless the
target moved)."""
GLOBAL_ITERATIONS = 60
"""Iterations per seed of a stream's global search (from a fresh seed a reachable target
converges in far fewer)."""
STUCK_POS = 5e-3
"""m: a stream answer within this (and ``STUCK_ROT``) of the target is never stuck."""
STUCK_ROT = np.deg2rad(5.0)
"""rad: see ``STUCK_POS``."""
STUCK_S = 0.1
"""s: a stream that has missed the target this long without the objective falling by a fifth is
stuck (see the module notes)."""
LAMBDA0 = 1e-4
"""Initial Levenberg-Marquardt damping (units of J^T J: m^2/rad^2)."""
LAMBDA_MIN = 1e-9
LAMBDA_MAX = 1e4
"""The damping at which a stalled iteration stops (a step would be below ~1e-4 of a gradient step)."""
STEP_BOX = 0.6
"""rad: the largest change of one joint in one iteration (a trust box; outside a recovery halved
after each rejected trial step, reset when a step is accepted)."""
STEP_MIN = 1e-7
"""rad: a descent ends when its step is below this on every joint (0.1 um at the grip point per
metre of lever: nothing left to gain)."""
_TIE_POS = 1e-5  # m: position errors closer than this are a tie (then the orientation decides)
_TIE_ROT = 1e-4  # rad: orientation errors closer than this are a tie (then the nearer home)
_GAIN_MIN = 1e-6  # relative decrease of f below which an accepted step ends a descent
_POLISH_GAIN = 0.1  # the same within the tolerances (the next frame polishes on)
_STALL = 1e-7  # relative decrease of f over _STALL_WINDOW trials below which an iteration has stalled
_STALL_WINDOW = 8


@dataclass(frozen=True)
class IKResult:
    """One IK answer.

    Attributes:
        joints: (7,) arm joints (rad, ``ARM_JOINTS`` order); always finite and within limits.
        pos_error: distance (m) between the target and FK(joints).
        rot_error: angle (rad) between the target orientation and FK(joints) (0 if position-only).
        converged: both errors within tolerance (``POS_TOL``, ``ROT_TOL``).
        at_limit: some joint is within 0.02 rad of a position limit.
        velocity_limited: a stream step was held at the joint velocity limits.
        iterations: iterations (trial steps) used.
    """

    joints: NDArray[np.float64]
    pos_error: float
    rot_error: float
    converged: bool
    at_limit: bool
    velocity_limited: bool
    iterations: int


@dataclass
class _Eval:
    """The kinematics of one iterate: errors, residual pieces and the objective f_w."""

    q: NDArray[np.float64]
    pe: float
    re: float
    dp: NDArray[np.float64]  # p(q) - p*, base frame (m)
    phi: NDArray[np.float64] | None  # log(R(q) R*^T), base frame (rad); None = position only
    f: float
    pos: NDArray[np.float64]
    quat: NDArray[np.float64]

    @property
    def done(self) -> bool:
        """Close enough that iterating on is pointless (a quarter of the tolerances)."""
        return self.pe <= 0.25 * POS_TOL and self.re <= 0.25 * ROT_TOL


_EYE3 = np.eye(3)


def _so3_left_jacobian_inverse(phi: NDArray[np.float64]) -> NDArray[np.float64]:
    """J_l^-1(phi): d log(exp(w) exp(phi)) / dw at w = 0 (identity where it is singular, at pi).

    I - P/2 + k P^2 with P = [phi]x and P^2 = phi phi^T - |phi|^2 I, in floats (one array)."""
    x, y, z = phi.tolist()
    th2 = x * x + y * y + z * z
    th = math.sqrt(th2)
    if th > 3.0:  # near pi the log itself jumps; the plain angular Jacobian is the better model
        return _EYE3
    k = 0.0 if th < 1e-6 else 1.0 / th2 - (1.0 + math.cos(th)) / (2.0 * th * math.sin(th))
    d = 1.0 - k * th2
    kxy, kxz, kyz = k * x * y, k * x * z, k * y * z
    return np.array([
        [d + k * x * x, 0.5 * z + kxy, -0.5 * y + kxz],
        [-0.5 * z + kxy, d + k * y * y, 0.5 * x + kyz],
        [0.5 * y + kxz, -0.5 * x + kyz, d + k * z * z],
    ])


class FetchIK:
    """IK for the grip site of the fixed-base Fetch arm (see the module notes).

    One instance owns one ``MjModel``/``MjData`` pair and the stream state; it is not thread-safe.

    Args:
        orientation_cost: orientation weight w (m/rad) of :meth:`solve` (0 = position only).
        posture_cost: weight c of the posture regulariser towards ``HOME_JOINTS``.
        max_iterations: iterations for :meth:`solve` (per seed and phase).
        stream_iterations: at most this many iterations per :meth:`track` call.
        restarts: extra seeds :meth:`solve` tries when the first does not converge.
        solver: QP backend for constrained steps (``daqp`` directly; another name via qpsolvers).
        options: the model (torso height, fingers).
        stream_orientation_cost: the orientation weight of :meth:`track` while it recovers from
            a target beyond reach (position first, see the module notes; at most
            ``orientation_cost``).
        recover_speed: factor (>= 1) on the velocity limits while a stream catches up with a
            target back within reach (``RECOVER_SPEED``; 1 = the twin never outpaces the arm).
    """

    def __init__(
        self,
        orientation_cost: float = 0.5,
        posture_cost: float = 1e-3,
        max_iterations: int = 200,
        stream_iterations: int = 8,
        restarts: int = 4,
        solver: str = "daqp",
        options: FetchModelOptions = FetchModelOptions(),
        stream_orientation_cost: float = PRIORITY_WEIGHT,
        recover_speed: float = RECOVER_SPEED,
    ) -> None:
        if not (math.isfinite(recover_speed) and recover_speed >= 1.0):
            raise ValueError(f"recover_speed must be a finite factor >= 1 on the velocity limits, got {recover_speed!r}")
        self.recover_speed = float(recover_speed)
        self.kin = FetchKinematics(options)
        self.model = self.kin.model
        self.data = mujoco.MjData(self.model)
        self.solver = solver
        self.max_iterations = max_iterations
        self.restarts = restarts
        self.stream_iterations = stream_iterations
        self.orientation_cost = float(orientation_cost)
        self.stream_orientation_cost = min(float(stream_orientation_cost), self.orientation_cost)
        self.posture_cost = float(posture_cost)
        m = self.model
        ids = [m.joint(mjcf_joint(n)).id for n in ARM_JOINTS]
        self._qadr = np.asarray(m.jnt_qposadr[ids], dtype=np.int64)
        self._dadr = np.asarray(m.jnt_dofadr[ids], dtype=np.int64)
        # the arm's Jacobian columns: a slice when they are contiguous (the plain arm), else indices
        d0 = int(self._dadr[0])
        self._dcols = slice(d0, d0 + 7) if np.array_equal(self._dadr, np.arange(d0, d0 + 7)) else self._dadr
        self._site_id = m.site(GRIP_SITE).id
        self._home = np.asarray(HOME_JOINTS, dtype=np.float64).copy()
        self._roll = np.array([ARM_JOINTS.index(n) for n in CONTINUOUS_JOINTS], dtype=np.int64)
        # the box: the real position limits less LIMIT_MARGIN (what a real arm may be sent), and
        # HOME +- CONTINUOUS_RANGE on the roll joints
        lo, hi = self.kin.lower + LIMIT_MARGIN, self.kin.upper - LIMIT_MARGIN
        lo[self._roll] = self._home[self._roll] - CONTINUOUS_RANGE
        hi[self._roll] = self._home[self._roll] + CONTINUOUS_RANGE
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            raise IKTargetError("the Fetch model has an unlimited joint that is not one of the roll joints")
        self.lower, self.upper = lo, hi
        self._lower_l, self._upper_l, self._roll_l = lo.tolist(), hi.tolist(), self._roll.tolist()
        self.vmax = np.array([VELOCITY_LIMITS[n] for n in ARM_JOINTS])
        # the reach sphere: centred on the shoulder pan axis at the height of the shoulder lift
        # axis; the straight arm pointing forward is the farthest the grip point gets from it
        mujoco.mj_kinematics(m, self.data)
        pan, lift = (m.joint(mjcf_joint(n)).id for n in ("shoulder_pan_joint", "shoulder_lift_joint"))
        self._reach_c = np.array([self.data.xanchor[pan][0], self.data.xanchor[pan][1], self.data.xanchor[lift][2]])
        self._reach_r = float(np.linalg.norm(self.kin.fk(np.zeros(7)).pos - self._reach_c)) + POS_TOL
        # the limit band of a recovering stream: revolute joints only (the rolls have no limit)
        self._band_lo, self._band_hi = lo + LIMIT_BAND, hi - LIMIT_BAND
        self._band_lo[self._roll], self._band_hi[self._roll] = -np.inf, np.inf
        margin = LIMIT_MARGIN + 1e-6  # IKResult.at_limit: at the box's edge (within 1e-6 rad)
        self._at_lo, self._at_hi = self.kin.lower + margin, self.kin.upper - margin
        self._at_lo_l, self._at_hi_l = self._at_lo.tolist(), self._at_hi.tolist()
        self._jacp = np.zeros((3, m.nv))
        self._jacr = np.zeros((3, m.nv))
        self._quat = np.zeros(4)
        self._qerr = np.zeros(4)
        self._tconj = np.zeros(4)
        self._phi = np.zeros(3)
        self._sense = np.zeros(7, dtype=c_int)
        self._dq = np.zeros(7)
        self._J6 = np.zeros((6, 7))  # stacked Jacobian of the weighted pose residual
        self._r6 = np.zeros(6)
        self._no_rows = np.zeros((0, 7))
        self._eye7 = np.eye(7)
        # the target of the current call
        self._tpos = np.zeros(3)
        self._target_in_reach = True
        self._tquat: NDArray[np.float64] | None = None
        # stream state
        self._last: NDArray[np.float64] | None = None
        self._lam = LAMBDA0
        self._t = 0.0  # stream time (s)
        self._recovering = False  # the target left the reach sphere and the pose is not met again yet
        self._back_at: float | None = None  # stream time the recovering target came back within the reach sphere
        self._priority = False  # the position first while the pose weight would give it up (see the notes)
        self._stuck_ref: tuple[float, float] | None = None  # (time, objective) while missing the target
        self._retry_at = -math.inf
        self._retry_target: tuple[NDArray[np.float64], NDArray[np.float64] | None] | None = None
        self._dest: NDArray[np.float64] | None = None  # where a global choice sends the arm
        self._pose_q: NDArray[np.float64] | None = None  # the joints of the last answer, and their pose
        self._band_k = 0.0  # m/rad: the limit band's weight in the objective now (0 = off)
        self._pose: Pose | None = None

    # -- kinematics and the objective -----------------------------------------------------------
    def _set_target(self, pos: ArrayLike, quat: ArrayLike | None) -> None:
        p = np.asarray(pos, dtype=np.float64)
        if p.shape != (3,) or not all(map(math.isfinite, p.tolist())):
            raise IKTargetError("IK target position must be 3 finite numbers (m)")
        self._tpos = p.copy()
        dx, dy, dz = (p - self._reach_c).tolist()
        self._target_in_reach = math.sqrt(dx * dx + dy * dy + dz * dz) <= self._reach_r
        if quat is None:
            self._tquat = None
            return
        q = np.asarray(quat, dtype=np.float64)
        if q.shape != (4,) or not all(map(math.isfinite, q.tolist())) or float(q @ q) < 1e-18:
            raise IKTargetError("IK target quaternion must be 4 finite numbers (w, x, y, z), not all zero")
        q = quat_normalize(q)
        self._tquat = q
        mujoco.mju_negQuat(self._tconj, q)

    def _c2(self, w: float) -> float:
        """The posture weight squared for orientation weight ``w``: scaled with it, so that the
        posture pulls the orientation off by the same small amount whatever the weight."""
        if self._tquat is None or self.orientation_cost <= 0.0:
            return self.posture_cost**2
        return (self.posture_cost * w / self.orientation_cost) ** 2

    def _eval(self, q: NDArray[np.float64], w: float) -> _Eval:
        """Forward kinematics of ``q`` into ``self.data`` and the objective f_w there."""
        q = np.array(q, dtype=np.float64)
        d = self.data
        d.qpos[self._qadr] = q
        mujoco.mj_kinematics(self.model, d)
        pos = d.site_xpos[self._site_id].copy()
        mujoco.mju_mat2Quat(self._quat, d.site_xmat[self._site_id])
        quat = self._quat.copy()
        dp = pos - self._tpos
        dx, dy, dz = dp.tolist()
        pe2 = dx * dx + dy * dy + dz * dz
        dq = q - self._home
        f = pe2 + self._c2(w) * float(dq @ dq)
        if self._band_k > 0.0:
            b = self._band(q)
            f += self._band_k**2 * float(b @ b)
        if self._tquat is None:
            return _Eval(q, math.sqrt(pe2), 0.0, dp, None, f, pos, quat)
        mujoco.mju_mulQuat(self._qerr, quat, self._tconj)  # R(q) R*^T
        mujoco.mju_quat2Vel(self._phi, self._qerr, 1.0)  # its rotation vector, angle in [0, pi]
        phi = self._phi.copy()
        px, py, pz = phi.tolist()
        re2 = px * px + py * py + pz * pz
        return _Eval(q, math.sqrt(pe2), math.sqrt(re2), dp, phi, f + w * w * re2, pos, quat)

    def _band(self, q: NDArray[np.float64]) -> NDArray[np.float64]:
        """rad: how far each joint of ``q`` is into the limit band (negative below the lower
        limit's band, positive above the upper one's, 0 outside the band and for the rolls)."""
        return np.minimum(q - self._band_lo, 0.0) + np.maximum(q - self._band_hi, 0.0)

    def _gradient_model(self, ev: _Eval, w: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(J^T J, J^T r) of f_w at ``ev`` (whose kinematics ``self.data`` holds)."""
        m, d = self.model, self.data
        mujoco.mj_comPos(m, d)
        mujoco.mj_jacSite(m, d, self._jacp, self._jacr, self._site_id)
        c2 = self._c2(w)
        if ev.phi is not None and w > 0.0:
            J = self._J6
            J[:3] = self._jacp[:, self._dcols]
            np.matmul(_so3_left_jacobian_inverse(ev.phi), self._jacr[:, self._dcols], out=J[3:])
            J[3:] *= w
            r = self._r6
            r[:3] = ev.dp
            np.multiply(ev.phi, w, out=r[3:])
        else:
            J, r = self._jacp[:, self._dcols], ev.dp
        Jt = J.T
        A = Jt @ J
        g = Jt @ r
        g += c2 * (ev.q - self._home)
        A.flat[::8] += c2
        if self._band_k > 0.0:  # residual k * band(q), d/dq = k where a joint is in the band
            b = self._band(ev.q)
            k2 = self._band_k**2
            g += k2 * b
            A.flat[::8] += np.where(b != 0.0, k2, 0.0)
        return A, g

    def _box_step(self, A: NDArray[np.float64], g: NDArray[np.float64], lam: float, lo: NDArray[np.float64], hi: NDArray[np.float64]) -> NDArray[np.float64]:
        """argmin 0.5 dq^T (A + lam I) dq + g^T dq subject to lo <= dq <= hi."""
        H = A.copy()
        H.flat[::8] += lam
        L = H.copy()
        mujoco.mju_cholFactor(L, 0.0)  # H is positive definite (lam > 0, posture > 0)
        dq = self._dq
        mujoco.mju_cholSolve(dq, L, g)
        dq = -dq
        if _within(dq.tolist(), lo.tolist(), hi.tolist()):
            return dq
        if _daqp is not None and self.solver == "daqp":
            x, _, exitflag, _ = _daqp.solve(H, g, self._no_rows, hi, lo, self._sense)
            if exitflag > 0:
                return np.minimum(np.maximum(x, lo), hi)
        else:
            import qpsolvers

            x = qpsolvers.solve_qp(H, g, lb=lo, ub=hi, solver=self.solver)
            if x is not None:
                return np.minimum(np.maximum(x, lo), hi)
        return np.minimum(np.maximum(dq, lo), hi)  # pragma: no cover - a box QP with H positive definite is always solvable

    def _descend(self, ev: _Eval, w: float, lo: NDArray[np.float64], hi: NDArray[np.float64], iterations: int, lam: float) -> tuple[_Eval, int, float]:
        """Levenberg-Marquardt from ``ev`` within ``lo <= q <= hi``: at most ``iterations``
        trial steps; returns the best iterate (``self.data`` holds its kinematics only if the
        last trial was accepted), the trials used and the final damping.

        Except while a stream recovers (whose orientation comes back by these same descents,
        and whose statistics every change of them shuffled), a descent also ends early once
        what it is for is met (:meth:`_met`) and a step is rejected or gains less than
        ``_POLISH_GAIN``, or when a step gains less than ``_GAIN_MIN``; and a rejected step is
        halved as well as damped more (at the velocity box a step is held at the box whatever a
        small damping does, and was tried again unchanged). Without these 4.3 % of the live
        path's frames (synthetic demonstrations) spent the whole budget, mostly on steps that
        gained nothing; with them 0.3 % (docs/ik.md has the cost per frame)."""
        it = 0
        model: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None
        f_ref = ev.f  # stagnation: f must fall by a fraction _STALL every _STALL_WINDOW trials
        economy = not self._recovering
        radius = STEP_BOX
        while it < iterations and not ev.done:
            if model is None:
                model = self._gradient_model(ev, w)
            A, g = model
            box_lo = np.maximum(lo - ev.q, -radius)
            box_hi = np.minimum(hi - ev.q, radius)
            dq = self._box_step(A, g, lam, box_lo, box_hi)
            step = max(map(abs, dq.tolist()))
            if step == 0.0 or (economy and step < STEP_MIN):  # held at the box in every descent direction
                break
            it += 1
            trial = self._eval(np.minimum(np.maximum(ev.q + dq, lo), hi), w)
            if trial.f < ev.f:
                gain = ev.f - trial.f
                ev, model = trial, None
                lam = max(lam / 3.0, LAMBDA_MIN)
                if economy:
                    radius = STEP_BOX
                    if gain < _POLISH_GAIN * (ev.f + gain) and (gain < _GAIN_MIN * (ev.f + gain) or self._met(ev, w)):
                        break
            else:
                lam *= 4.0
                if lam > LAMBDA_MAX:
                    break
                if economy:
                    radius = 0.5 * step
                    if self._met(ev, w):
                        break
            if it % _STALL_WINDOW == 0:
                if f_ref - ev.f <= _STALL * f_ref:
                    break
                f_ref = ev.f
        return ev, it, lam

    def _met(self, ev: _Eval, w: float) -> bool:
        """What a descent with weight ``w`` is for is met at ``ev``: the pose within the
        tolerances, or with the position first (``w`` below the pose weight) the position
        within ``PRIORITY_POS``. Past that a descent only polishes, while it pays."""
        if ev.pe > POS_TOL:
            return False
        return ev.re <= ROT_TOL or (w < self.orientation_cost and ev.pe <= PRIORITY_POS)

    def _bounds(self, q0: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The box for a start ``q0``: limits and roll bounds, the latter widened to ``q0``."""
        return np.minimum(self.lower, q0), np.maximum(self.upper, q0)

    def _result(self, ev: _Eval, iterations: int, velocity_limited: bool = False) -> IKResult:
        q = ev.q.copy()
        self._pose_q, self._pose = q.copy(), Pose(ev.pos.copy(), ev.quat.copy())
        return IKResult(
            joints=q,
            pos_error=ev.pe,
            rot_error=ev.re,
            converged=bool(ev.pe <= POS_TOL and ev.re <= ROT_TOL),
            at_limit=any(v <= lo or v >= hi for v, lo, hi in zip(q.tolist(), self._at_lo_l, self._at_hi_l)),
            velocity_limited=velocity_limited,
            iterations=iterations,
        )

    @staticmethod
    def _converged(ev: _Eval) -> bool:
        return ev.pe <= POS_TOL and ev.re <= ROT_TOL

    def _position_first(self, a: _Eval, b: _Eval) -> bool:
        """``a`` is better than ``b``: lower position error; within ``_TIE_POS`` lower
        orientation error; within ``_TIE_ROT`` too, nearer home (less wound)."""
        if abs(a.pe - b.pe) > _TIE_POS:
            return a.pe < b.pe
        if abs(a.re - b.re) > _TIE_ROT:
            return a.re < b.re
        return float(np.sum((a.q - self._home) ** 2)) < float(np.sum((b.q - self._home) ** 2)) - 1e-9

    def _seeds(self, first: NDArray[np.float64], lo: NDArray[np.float64], hi: NDArray[np.float64]):
        """``first``, then ``restarts`` deterministic pseudo-random seeds (rolls within +-pi)."""
        yield first
        rng = np.random.default_rng(0)
        slo, shi = self.kin.lower.copy(), self.kin.upper.copy()
        slo[self._roll], shi[self._roll] = -np.pi, np.pi
        for _ in range(self.restarts):
            yield np.clip(rng.uniform(slo, shi) * 0.9, lo, hi)

    def _global(self, q0: NDArray[np.float64], seeds: list[NDArray[np.float64]]) -> _Eval | None:
        """Solve from ``seeds`` or, if none of them meets the target, from restarts; of the
        answers that meet it the one nearest ``q0`` in travel time at the velocity limits (None
        if none meets it)."""
        w = self.orientation_cost
        restarts = list(self._seeds(self._home, self.lower, self.upper))[1:]
        for group in (seeds, restarts):
            best, best_cost = None, math.inf
            for s in group:
                ev, _, _ = self._descend(self._eval(s, w), w, self.lower, self.upper, min(self.max_iterations, GLOBAL_ITERATIONS), LAMBDA0)
                if self._converged(ev):
                    cost = float(np.max(np.abs(ev.q - q0) / self.vmax))
                    if cost < best_cost:
                        best, best_cost = ev, cost
            if best is not None:
                return best
        return None

    # -- public API ----------------------------------------------------------------------------
    def solve(self, pos: ArrayLike, quat: ArrayLike | None = None, seed: ArrayLike | None = None) -> IKResult:
        """Iterate to convergence for one target pose (base frame; ``quat`` None = position only).

        From the seed (default ``HOME_JOINTS``) and, if it does not converge, up to ``restarts``
        deterministic pseudo-random seeds; when none converges, a second phase puts the position
        first (see the module notes) and the answer is the closest feasible pose found.
        """
        self._band_k = 0.0
        self._set_target(pos, quat)
        q0 = np.clip(np.asarray(HOME_JOINTS if seed is None else seed, dtype=np.float64), self.kin.lower, self.kin.upper)
        lo, hi = self._bounds(q0)
        w = self.orientation_cost
        tried: list[_Eval] = []
        total = 0
        best: _Eval | None = None
        for s in self._seeds(q0, lo, hi):
            ev, n, _ = self._descend(self._eval(s, w), w, lo, hi, self.max_iterations, LAMBDA0)
            total += n
            tried.append(ev)
            if best is None or ev.f < best.f - _TIE_POS**2:
                best = ev
            if self._converged(ev):
                return self._result(ev, total)
        assert best is not None
        # no seed met the pose: position first, from each answer of the first phase
        wp = min(PRIORITY_WEIGHT, w)
        for ev in tried:
            ev2, n, _ = self._descend(self._eval(ev.q, wp), wp, lo, hi, self.max_iterations, LAMBDA0)
            total += n
            for cand in (ev, ev2):
                if self._position_first(cand, best):
                    best = cand
        return self._result(best, total)

    def reset(self, joints: ArrayLike | None = None) -> None:
        """Forget the stream state; the next :meth:`track` starts from ``joints`` (or solves fresh)."""
        self._last = None if joints is None else np.clip(np.asarray(joints, dtype=np.float64), self.kin.lower, self.kin.upper)
        self._lam = LAMBDA0
        self._t = 0.0
        self._recovering = False
        self._back_at = None
        self._priority = False
        self._stuck_ref = None
        self._retry_at = -math.inf
        self._retry_target = None
        self._dest = None

    @property
    def last_joints(self) -> NDArray[np.float64] | None:
        """The joints of the last stream answer (None before the first)."""
        return None if self._last is None else self._last.copy()

    def achieved_pose(self, result: IKResult) -> Pose:
        """FK of ``result.joints`` (the grip site's pose, base frame). Free for the joints of the
        answer this solver returned last (their pose was computed with it); others cost one FK."""
        if self._pose is not None and self._pose_q is not None and result.joints.tolist() == self._pose_q.tolist():
            return Pose(self._pose.pos.copy(), self._pose.quat.copy())
        return self.kin.fk(result.joints)

    def _stuck(self, ev: _Eval) -> bool:
        """Whether a stream answer ``ev`` (not converged, not velocity-limited) is stuck: it has
        missed the target for ``STUCK_S``, never at full speed, and the objective has not fallen
        by a fifth over that time."""
        if self._stuck_ref is None:
            self._stuck_ref = (self._t, ev.f)
            return False
        t_ref, f_ref = self._stuck_ref
        if self._t - t_ref < STUCK_S - 1e-9:
            return False
        self._stuck_ref = (self._t, ev.f)
        return ev.f > 0.8 * f_ref

    def _may_search(self) -> bool:
        """A global search could find something: the target is within the reach sphere, and
        either the retry time has come or the target moved since the last search that failed."""
        if not self._in_reach():
            return False
        if self._t >= self._retry_at or self._retry_target is None:
            return True
        pos, quat = self._retry_target
        if float(np.linalg.norm(self._tpos - pos)) > 0.02:
            return True
        if (quat is None) != (self._tquat is None):
            return True
        return quat is not None and self._tquat is not None and 2.0 * math.acos(min(1.0, abs(float(quat @ self._tquat)))) > np.deg2rad(10.0)

    def _in_reach(self) -> bool:
        """The target is within the arm's reach sphere (decided when it was set)."""
        return self._target_in_reach

    def _stream_descent(self, q_prev: NDArray[np.float64], w: float, lo: NDArray[np.float64], hi: NDArray[np.float64]) -> tuple[_Eval, int, float]:
        """One frame's descent from ``q_prev`` within the velocity box, with the position priority
        (see the module notes) in the same iteration budget: the first half of it with the weight
        in force; then, if that answer misses a target within reach by more than ``PRIORITY_POS``,
        the rest with the other weight (position first after the pose weight, the pose weight
        after a position-first miss; while recovering, ``RECOVER_WEIGHT``), else the rest with
        the same weight. Returns the answer, the iterations used and the weight it was evaluated
        with."""
        half = max(1, self.stream_iterations // 2)
        rest = self.stream_iterations - half
        ev, n, lam = self._descend(self._eval(q_prev, w), w, lo, hi, half, self._lam)
        self._carry(lam)
        if ev.done or rest <= 0 or self._recovering or ev.pe <= PRIORITY_POS or not self._in_reach() or self._unwound_seeds(ev.q):
            if self._priority and (ev.pe > PRIORITY_POS or self._unwound_seeds(ev.q)):
                self._priority = False  # a roll joint at its bound: the global choice's case
            if self._recovering and rest > 0 and ev.pe > PRIORITY_POS and w > RECOVER_WEIGHT and self._in_reach():
                ws = RECOVER_WEIGHT
                evs, m, _ = self._descend(self._eval(ev.q, ws), ws, lo, hi, rest, LAMBDA0)
                return evs, n + m, ws
            if not ev.done and rest > 0 and n >= half:
                ev, m, lam = self._descend(ev, w, lo, hi, rest, self._lam)
                self._carry(lam)
                n += m
            return ev, n, w
        if self._priority:  # on with the position first; missing beyond POS_TOL, the pose weight from the next frame
            self._priority = ev.pe <= POS_TOL
            ev, m, lam = self._descend(ev, w, lo, hi, rest, self._lam)
            self._carry(lam)
            return ev, n + m, w
        wp = self.stream_orientation_cost
        evp, m, _ = self._descend(self._eval(ev.q, wp), wp, lo, hi, rest, LAMBDA0)
        if evp.pe <= PRIORITY_POS:  # the pose weight gave up the position: put it first
            self._priority = True
            return evp, n + m, wp
        return ev, n + m, w

    def _carry(self, lam: float) -> None:
        """Keep a frame's final damping for the next frame, unless the frame stalled beyond
        ``LAMBDA_MAX``: then the next starts from ``LAMBDA0`` (its target has moved; carried on,
        the damping grew fourfold a frame, every first trial was rejected and half of each
        frame's budget was lost -- 1e37 was seen)."""
        self._lam = LAMBDA0 if lam > LAMBDA_MAX else lam

    def _unwound_seeds(self, q: NDArray[np.float64]) -> list[NDArray[np.float64]]:
        """``q`` with every roll joint at its bound moved by 2 pi inwards (none if none is)."""
        ql = q.tolist()
        shift = [(j, -2.0 * np.pi if ql[j] >= self._upper_l[j] - 1e-6 else 2.0 * np.pi) for j in self._roll_l
                 if ql[j] >= self._upper_l[j] - 1e-6 or ql[j] <= self._lower_l[j] + 1e-6]
        if not shift:
            return []
        seed = q.copy()
        for j, d in shift:
            seed[j] += d
        return [seed]

    def track(self, pos: ArrayLike, quat: ArrayLike | None = None, dt: float | None = None) -> IKResult:
        """Follow a stream of targets: warm start from the previous answer.

        Args:
            pos, quat: target in the base frame (``quat`` None = position only).
            dt: seconds since the previous target; each joint moves at most its Fetch velocity
                limit times ``dt`` (``recover_speed`` times that while catching up after the
                target was beyond reach; capped at the limit times ``MAX_STEP_DT``). None = 1/60 s. The first
                call of a stream (or after :meth:`reset` without joints) solves to convergence
                from ``HOME_JOINTS``.
        """
        if self._last is None:
            res = self.solve(pos, quat)
            self._last = res.joints.copy()
            return res
        self._set_target(pos, quat)
        dt = 1.0 / 60.0 if dt is None or not math.isfinite(dt) or dt <= 0 else float(dt)
        self._t += dt
        q_prev = self._last
        reach = self.vmax * min(dt, MAX_STEP_DT)
        # position first from when the target leaves the reach sphere until the pose is met
        # again; otherwise the pose weight of solve (see the module notes)
        if not self._in_reach():
            self._recovering = True
            self._back_at = None
        elif self._recovering:  # back within reach: catch up at recover_speed for RECOVER_S
            if self._back_at is None:
                self._back_at = self._t
            if self._t - self._back_at < RECOVER_S - 1e-9:  # no step above the limit over MAX_STEP_DT
                reach = np.minimum(self.recover_speed * reach, self.vmax * MAX_STEP_DT)
        lo_b, hi_b = self._bounds(q_prev)
        lo, hi = np.maximum(lo_b, q_prev - reach), np.minimum(hi_b, q_prev + reach)
        # recovering within reach: keep the revolute joints out of their limit bands where the
        # position allows (see the module notes)
        self._band_k = LIMIT_COST if self._recovering and self._in_reach() else 0.0
        w = self.stream_orientation_cost if self._recovering or self._priority else self.orientation_cost
        iters = 0
        if self._dest is not None:  # on the way to a globally chosen solution
            wd = self.orientation_cost
            dest, iters, _ = self._descend(self._eval(self._dest, wd), wd, self.lower, self.upper, self.stream_iterations, LAMBDA0)
            if self._converged(dest):
                q = np.minimum(np.maximum(dest.q, lo), hi)
                self._dest = None if np.array_equal(q, dest.q) else dest.q  # None: arrived
                ev = self._eval(q, w)
                self._last = ev.q
                self._stuck_ref = None
                return self._result(ev, iters, velocity_limited=self._dest is not None)
            self._dest = None  # the target left the reach of that branch: track locally
        ev, n, w = self._stream_descent(q_prev, w, lo, hi)
        iters += n
        limited = any(a >= r for a, r in zip(np.abs(ev.q - q_prev).tolist(), (reach * (1.0 - 1e-9)).tolist()))
        if (ev.pe <= STUCK_POS and ev.re <= STUCK_ROT) or limited:  # nearly met, or at full speed: not stuck
            self._stuck_ref = None
        elif not self._stuck(ev):
            pass
        elif ev.pe <= POS_TOL and not self._unwound_seeds(ev.q):
            # the position met (and no roll joint at its bound): no global choice, which would
            # move the grip point off the target through joint space for the orientation alone;
            # recovering, the pose weight takes the orientation on from here
            self._recovering = False
        elif self._may_search():
            dest = self._global(q_prev, self._unwound_seeds(ev.q))
            if dest is None:
                self._retry_at = self._t + GLOBAL_RETRY_S
                self._retry_target = (self._tpos.copy(), None if self._tquat is None else self._tquat.copy())
            else:
                self._dest = dest.q
                ev = self._eval(np.minimum(np.maximum(dest.q, lo), hi), w)
                limited = True
        self._last = ev.q
        if ev.done and not limited:  # met and settled: the pose weight cannot pull it off now
            self._recovering = False
        if not limited:  # slack in every joint: the pose weight can have the orientation back
            self._priority = False
        return self._result(ev, iters, velocity_limited=limited and not self._converged(ev))


def _within(values: list[float], lower: list[float], upper: list[float]) -> bool:
    """lower <= values <= upper elementwise (False for NaN), on Python floats: cheaper than
    numpy for seven numbers."""
    return all(lo <= v <= hi for v, lo, hi in zip(values, lower, upper))
