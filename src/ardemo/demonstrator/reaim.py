"""A closed-loop push demonstrator: after every leg it looks where the block is and re-aims.

The default demonstrator is open-loop: it plans every push leg from the *initial* scene
(``PushTask.plan``), so no demonstration ever shows a second, corrective push from a block that
an imperfect first leg left off the line. A person in AR watches the block and re-aims. This
module is that person (opt-in; the default path is untouched):

1. Plan the face-on legs from the initial scene (exactly ``PushTask.push_legs``), optionally
   with a deliberate error in the first leg (DART-style, Laskey et al. 2017, "DART: Noise
   Injection for Robust Imitation Learning": the demonstrator is perturbed while it demonstrates
   and its recovery is recorded; :class:`Perturbation`).
2. Synthesize the demonstration of those legs (the same person model, noise and seed as
   always), record it through the live CaptureSession, and let ``observe`` (a callback from a
   room that may run the sim: :class:`ardemo.sim.observe.BlockObserver`, the judge's delta-joint
   replay) report the block's pose after each leg's lift.
3. Where a leg was planned from a block pose that the replay does not show (by more than
   ``replan_tol_m``), plan it and the rest again from the observed pose; when the block ends more
   than ``tolerance_m`` from the goal, add face-on legs from where it lies (along the block's own
   faces: an imperfect push turns it), up to ``max_legs`` legs. Repeat from 2 until the plan and
   the replay agree.

Why the iteration: synthesis is *not* prefix-deterministic. Extending a plan changes the motion
draws from the keyframe on which the old plan ended (its lift-and-release becomes a plain lift)
and the per-joint tracking-bias stream depends on the frame count, so the re-synthesized prefix
can differ from the one observed. The loop therefore re-observes the whole recording each round
and keeps the final plan only when every re-aimed leg starts from the block the final replay
shows (the residuals are in :class:`ReaimResult`).

Frames and units: robot base frame, metres, radians; times are the recording's ``/time`` (s).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from ..dataset.schema import Episode
from ..robot.fetch import TOP_DOWN_QUAT
from ..tasks import KIND_ARRIVAL, KIND_GRASP, KIND_RELEASE, Keyframe, PushTask, Task, get_task
from ..tasks.definitions import APPROACH_HEIGHT, MIN_PUSH_LEG, PUSH_APPROACH_GAP
from ..tasks.table import BLOCK_HALF, BLOCK_Z, on_table, paddle_half_extent
from .config import DemonstratorConfig
from .errors import DemonstratorError
from .synth import SyntheticDemo, synthesize

Observe = Callable[[Episode, Sequence[float]], list[tuple[NDArray[np.float64], NDArray[np.float64]]]]
"""``observe(recorded_episode, times) -> [(block_pos (3,), block_quat (4,)), ...]``: the block's
pose (base frame) in a replay of the recording at each time (s, the episode's clock)."""
Record = Callable[[SyntheticDemo], Episode]
"""Record a synthesized demonstration through a CaptureSession (in memory) and return it."""

PERTURB_SALT = 0x5EA1
"""Mixed into the episode seed for the perturbation's own stream: no other stream changes."""
LOOK_DELAY_S = 0.05
"""s after the hand comes to rest above a finished leg (plus the tracking latency) at which the
block is looked at: the push ended a dwell and a lift earlier, the block is at rest."""


@dataclass(frozen=True)
class Perturbation:
    """DART-style imprecision of the first leg, drawn per demonstration from its own stream.

    With probability ``fraction`` a demonstration's first leg is perturbed: its contact line is
    shifted sideways (perpendicular to the push, horizontal) by ``±U(lateral_range_m)`` (random
    side) so the paddle meets the block off-centre and turns it, and its stop point moves along the
    push by ``U(stop_range_m)`` (negative: short of the target, positive: past it). Both in m.
    ``fraction = 0`` perturbs nothing (re-aiming then corrects only the person's own errors).
    ``legs`` > 1: each of the first ``legs`` legs (re-aimed ones included) is perturbed the same
    way, each with its own draw (hit or not with probability ``fraction``) from the same stream.
    """

    fraction: float = 0.0
    lateral_range_m: tuple[float, float] = (0.01, 0.025)
    stop_range_m: tuple[float, float] = (-0.05, 0.03)
    legs: int = 1

    def __post_init__(self) -> None:
        if not (math.isfinite(self.fraction) and 0.0 <= self.fraction <= 1.0):
            raise DemonstratorError(f"The perturbed fraction must lie in [0, 1], got {self.fraction}.")
        for name in ("lateral_range_m", "stop_range_m"):
            lo, hi = (float(x) for x in getattr(self, name))
            if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
                raise DemonstratorError(f"{name} must be a (low, high) pair with low <= high, got {getattr(self, name)}.")
        if self.lateral_range_m[0] < 0.0:
            raise DemonstratorError("lateral_range_m are magnitudes (m) and must be >= 0.")
        if self.legs < 1:
            raise DemonstratorError(f"At least the first leg is perturbable (legs >= 1), got {self.legs}.")

    def draws(self, seed: int) -> list[tuple[float, float]]:
        """(lateral m, stop m) of each of the first :attr:`legs` legs of the demonstration of
        episode seed ``seed``; (0, 0) where unperturbed."""
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), PERTURB_SALT]))
        out = []
        for _ in range(self.legs):
            hit, side, lat, stop = rng.uniform(), rng.uniform(), rng.uniform(*self.lateral_range_m), rng.uniform(*self.stop_range_m)
            out.append((0.0, 0.0) if hit >= self.fraction else (float(lat if side < 0.5 else -lat), float(stop)))
        return out

    def draw(self, seed: int) -> tuple[float, float]:
        """(lateral m, stop m) of the first leg (see :meth:`draws`)."""
        return self.draws(seed)[0]


@dataclass(frozen=True)
class ReaimConfig:
    """The closed-loop push demonstrator's settings (see the module docstring).

    Attributes:
        tolerance_m: re-aim when the block's centre ends farther than this from the goal (xy);
            success needs < 5 cm, a person aims better than that.
        max_legs: at most this many push legs in one demonstration (open-loop plans have 1-2).
        min_leg_m: a re-aimed leg shorter than this along its face is left out (the first of a
            re-plan is always kept).
        replan_tol_m: a leg is planned again when the block it was planned from and the block the
            replay shows at its start differ by more than this (xy).
        max_rounds: synthesize-record-replay rounds at most (each costs one replay).
        perturbation: the DART-style error of the first leg (or legs).
    """

    tolerance_m: float = 0.02
    max_legs: int = 4
    min_leg_m: float = 0.01
    replan_tol_m: float = 0.005
    max_rounds: int = 8
    perturbation: Perturbation = field(default_factory=Perturbation)

    def __post_init__(self) -> None:
        for name in ("tolerance_m", "min_leg_m", "replan_tol_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise DemonstratorError(f"{name} must be a positive length (m), got {v}.")
        if self.max_legs < 1 or self.max_rounds < 1:
            raise DemonstratorError("max_legs and max_rounds must be at least 1.")


@dataclass(frozen=True, eq=False)
class Leg:
    """One straight face-on push, as the person plans it.

    Attributes:
        block: (3,) where the person believes the block's centre is when the leg starts.
        direction: (3,) unit horizontal push direction (along one of the block's faces).
        contact: m, grip point behind the block's centre at first touch.
        target: (3,) where the block's centre should end.
        lateral: m, sideways shift of the contact line (perturbation; + = left of ``direction``).
        stop: m, where the grip point stops past (+) or short of (-) the pose that puts the block on
            ``target`` (perturbation).
        observed: planned from an observed block (re-aimed), not from the initial scene.
    """

    block: NDArray[np.float64]
    direction: NDArray[np.float64]
    contact: float
    target: NDArray[np.float64]
    lateral: float = 0.0
    stop: float = 0.0
    observed: bool = False


def block_yaw(quat: NDArray[np.float64]) -> float:
    """Yaw (rad) of a w-first quaternion about the base z axis, folded into [-π/4, π/4): the block
    is a cube, so its faces repeat every quarter turn."""
    w, x, y, z = (float(v) for v in quat)
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return (yaw + math.pi / 4.0) % (math.pi / 2.0) - math.pi / 4.0


def face_legs(
    block_pos: NDArray[np.float64], block_quat: NDArray[np.float64], goal: NDArray[np.float64], min_leg: float, order: int = 1
) -> list[Leg]:
    """Face-on legs that bring a block at ``block_pos`` turned ``block_quat`` to ``goal``: along
    the block's own two face normals, the longer first (``order=-1``: the shorter first), the
    second one only if at least ``min_leg`` m (``PushTask``'s rule, in the block's frame; for an
    unturned block and ``order=1`` the legs of ``PushTask.push_legs``)."""
    a = block_yaw(block_quat)
    axes = (np.array([math.cos(a), math.sin(a), 0.0]), np.array([-math.sin(a), math.cos(a), 0.0]))
    d = np.asarray(goal, dtype=np.float64) - np.asarray(block_pos, dtype=np.float64)
    d[2] = 0.0
    comp = [float(d @ e) for e in axes]
    b = np.array([block_pos[0], block_pos[1], BLOCK_Z], dtype=np.float64)
    legs: list[Leg] = []
    for k in sorted((0, 1), key=lambda k: -order * abs(comp[k])):
        if abs(comp[k]) < min_leg and (legs or abs(comp[1 - k]) >= min_leg):
            continue
        u = axes[k] * (1.0 if comp[k] >= 0 else -1.0)
        target = b + comp[k] * axes[k]
        legs.append(Leg(b.copy(), u, BLOCK_HALF + paddle_half_extent(u), target, observed=True))
        b = target
    return legs


def initial_legs(task: PushTask, scene: dict, lateral: float = 0.0, stop: float = 0.0) -> list[Leg]:
    """The open-loop plan's legs (``task.push_legs``), the first one perturbed by ``lateral`` /
    ``stop`` m."""
    sc = task.validate_scene(scene)
    out = []
    for i, (b, u, contact) in enumerate(task.push_legs(sc)):
        target = b.copy()
        axis = int(np.argmax(np.abs(u)))
        target[axis] = sc["goal_pos"][axis]
        out.append(Leg(b.copy(), u.copy(), float(contact), target, lateral if i == 0 else 0.0, stop if i == 0 else 0.0))
    return out


def leg_keyframes(task: Task, legs: Sequence[Leg], height: float) -> list[Keyframe]:
    """The plan of a push demonstration with these legs: start, pinch, then per leg above the
    pre-push pose -> pre-push pose (``PUSH_APPROACH_GAP`` behind the contact) -> push end
    (straight) -> lift; the last lift releases (``PushTask.plan``'s structure). ``height``: the
    grip point's height while pushing (the scene block's centre height)."""
    up = np.array([0.0, 0.0, APPROACH_HEIGHT])
    start = task._start()
    plan = [start, Keyframe(start.pos, TOP_DOWN_QUAT, 1, KIND_GRASP, "pinch")]
    for i, leg in enumerate(legs):
        u = leg.direction
        side = np.array([-u[1], u[0], 0.0]) * leg.lateral
        pre = leg.block - (leg.contact + PUSH_APPROACH_GAP) * u + side
        end = leg.target - (leg.contact - leg.stop) * u + side
        pre[2] = end[2] = height
        last = i == len(legs) - 1
        tag = f"_{i + 1}"
        plan += [
            Keyframe(pre + up, TOP_DOWN_QUAT, 1, KIND_ARRIVAL, f"above_pre_push{tag}"),
            Keyframe(pre, TOP_DOWN_QUAT, 1, KIND_ARRIVAL, f"pre_push{tag}"),
            Keyframe(end, TOP_DOWN_QUAT, 1, KIND_ARRIVAL, f"push_end{tag}", straight=True),
            Keyframe(end + up, TOP_DOWN_QUAT, 0 if last else 1, KIND_RELEASE if last else KIND_ARRIVAL, "lift_release" if last else f"lift{tag}"),
        ]
    return plan


def lift_keyframe(leg: int) -> int:
    """Index in :func:`leg_keyframes`'s plan of leg ``leg``'s lift (where the person looks)."""
    return 2 + 4 * leg + 3


@dataclass(eq=False)
class ReaimResult:
    """One closed-loop push demonstration.

    Attributes:
        demo: the final synthesized demonstration (its ``plan`` holds the legs' keyframes).
        episode: its recording (in memory; what the dataset receives).
        legs: the legs of the final plan.
        open_loop_legs: how many legs the open-loop plan of the same scene has (1 or 2).
        lateral, stop: the first leg's perturbation (m; 0, 0 when unperturbed).
        rounds: synthesize-record-replay rounds it took.
        residuals: per re-aimed leg, the xy distance (m) between the block it was planned from and
            the block the final replay shows when it starts: how close the plan is to the block
            it meets.
        seen: the block centre (3,) after each leg in the final replay.
        final_distance: m, the block's centre to the goal (xy) after the last leg in that replay.
        converged: every residual within ``replan_tol_m`` (else ``max_rounds`` ran out).
    """

    demo: SyntheticDemo
    episode: Episode
    legs: list[Leg]
    open_loop_legs: int
    lateral: float
    stop: float
    rounds: int
    residuals: list[float]
    seen: list[NDArray[np.float64]]
    final_distance: float
    converged: bool

    @property
    def perturbed(self) -> bool:
        """Some leg was perturbed on purpose."""
        return self.perturbed_legs > 0

    @property
    def perturbed_legs(self) -> int:
        return sum(leg.lateral != 0.0 or leg.stop != 0.0 for leg in self.legs)

    @property
    def extra_legs(self) -> int:
        """Legs beyond the open-loop plan's: corrective pushes."""
        return max(0, len(self.legs) - self.open_loop_legs)

    def summary(self) -> dict:
        """JSON-ready numbers (for logs and benches)."""
        return {
            "legs": len(self.legs), "open_loop_legs": self.open_loop_legs, "extra_legs": self.extra_legs, "perturbed": self.perturbed,
            "perturbed_legs": self.perturbed_legs,
            "lateral_m": self.lateral, "stop_m": self.stop, "rounds": self.rounds, "residuals_m": [float(r) for r in self.residuals],
            "final_distance_m": self.final_distance, "converged": self.converged,
        }


def _feasible(task: Task, plan: Sequence[Keyframe]) -> bool:
    """Every keyframe over the table and reachable top-down (IK converges)."""
    pts = np.array([kf.pos for kf in plan])
    if not on_table(pts, 0.0):
        return False
    ik = task._get_ik()
    return all(ik.solve(kf.pos, kf.quat).converged for kf in plan[2:])


def synthesize_reaiming(
    task: str | Task,
    scene: dict,
    seed: int,
    observe: Observe,
    record: Record,
    config: DemonstratorConfig | None = None,
    reaim: ReaimConfig | None = None,
) -> ReaimResult:
    """Synthesize one closed-loop push demonstration (see the module docstring).

    ``observe`` replays a recording and reports the block; ``record`` records a synthesized
    demonstration in memory (the caller's CaptureSession and IK). Deterministic in (scene, seed,
    config, reaim) given deterministic callbacks. Raises DemonstratorError for a task other than
    the ``faces`` push.
    """
    task_obj = get_task(task) if isinstance(task, str) else task
    if not isinstance(task_obj, PushTask) or task_obj.push_style != "faces":
        raise DemonstratorError("Re-aiming applies to the push task with face-on legs only.")
    rc = reaim or ReaimConfig()
    cfg = config or DemonstratorConfig()
    sc = task_obj.validate_scene(scene)
    goal, height = sc["goal_pos"], float(sc["block_pos"][2])
    errors = rc.perturbation.draws(seed)
    lateral, stop = errors[0]
    legs = initial_legs(task_obj, sc, lateral, stop)
    n_open = len(legs)
    if (lateral or stop) and not _feasible(task_obj, leg_keyframes(task_obj, legs, height)):
        lateral, stop = 0.0, 0.0  # the deliberate error would leave the table or the arm's reach
        legs = initial_legs(task_obj, sc)
    look = cfg.latency_s + LOOK_DELAY_S if cfg.on("latency") else LOOK_DELAY_S
    rounds = 0
    while True:
        rounds += 1
        plan = leg_keyframes(task_obj, legs, height)
        demo = synthesize(task_obj, sc, cfg, seed, plan=plan)
        episode = record(demo)
        assert demo.timeline is not None
        times = [float(demo.timeline.arrival_time[lift_keyframe(i)]) + look for i in range(len(legs))]
        poses = observe(episode, times)
        seen = [p for p, _ in poses]
        residuals = [float(np.linalg.norm(legs[i].block[:2] - seen[i - 1][:2])) for i in range(1, len(legs)) if legs[i].observed]
        stale = next((i for i in range(1, len(legs)) if legs[i].observed and np.linalg.norm(legs[i].block[:2] - seen[i - 1][:2]) > rc.replan_tol_m), None)
        if stale is None:  # the open-loop second leg: re-aim it from the block the first one left
            stale = next((i for i in range(1, len(legs)) if not legs[i].observed), None)
        final = float(np.linalg.norm(seen[-1][:2] - goal[:2]))
        new: list[Leg] | None = None
        if stale is not None:
            new = legs[:stale] + _replan(task_obj, legs[:stale], poses[stale - 1], goal, height, rc, errors)
        elif final > rc.tolerance_m and len(legs) < rc.max_legs and seen[-1][2] > height - BLOCK_HALF:
            more = _replan(task_obj, legs, poses[-1], goal, height, rc, errors)
            new = legs + more if more else None
        if new is None or rounds >= rc.max_rounds or _same(new, legs):
            converged = stale is None
            return ReaimResult(demo, episode, legs, n_open, lateral, stop, rounds, residuals, seen, final, converged)
        legs = new


def _replan(
    task: Task, done: list[Leg], pose: tuple[NDArray[np.float64], NDArray[np.float64]], goal: NDArray[np.float64], height: float,
    rc: ReaimConfig, errors: Sequence[tuple[float, float]] = (),
) -> list[Leg]:
    """Face-on legs from the observed block ``pose`` to the goal, as many as the leg budget and
    the table / the arm's reach allow (empty when it is already within the tolerance). The
    longer face first, as planned from the start; where that leg's pre-push pose is out of reach
    (a turned block near the workspace's edge), the other face first, as a person would.
    ``errors``: the perturbation (lateral, stop) of the demonstration's leg k at index k (legs
    past its end are not perturbed; one whose error is infeasible is pushed without it)."""
    pos, quat = pose
    if float(np.linalg.norm(pos[:2] - goal[:2])) <= rc.tolerance_m:
        return []
    best: list[Leg] = []
    for order in (1, -1):
        plan = face_legs(pos, quat, goal, rc.min_leg_m, order)[: rc.max_legs - len(done)]
        out: list[Leg] = []
        for leg in plan:
            k = len(done) + len(out)
            if k < len(errors) and errors[k] != (0.0, 0.0):
                off = replace(leg, lateral=errors[k][0], stop=errors[k][1])
                if _feasible(task, leg_keyframes(task, done + out + [off], height)):
                    out.append(off)
                    continue
            if not _feasible(task, leg_keyframes(task, done + out + [leg], height)):
                break
            out.append(leg)
        if len(out) == len(plan):
            return out
        best = out if len(out) > len(best) else best
    return best


def _same(a: Sequence[Leg], b: Sequence[Leg]) -> bool:
    return len(a) == len(b) and all(np.allclose(x.block, y.block) and np.allclose(x.direction, y.direction) for x, y in zip(a, b))
