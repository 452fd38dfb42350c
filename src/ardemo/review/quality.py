"""Quality flags of one take, computed when it ends: is this demonstration worth keeping?

Every flag is derived from what the episode file holds (so it can be recomputed any time):

================================ ==============================================================
flag                             meaning
================================ ==============================================================
``tracked_fraction``             share of samples with the hand tracked (``/tracked``)
``reachable_fraction``           share of samples whose IK residual is within the capture's
                                 reachable tolerance (``/ik_error`` <= 2 mm)
``ik_error_p95_m``               95th percentile of ``/ik_error`` (m)
``velocity_limited_fraction``    share of sample intervals where some arm joint moved at
                                 >= 98 % of its Fetch velocity limit (the IK stream was cut
                                 there, so the arm lagged the hand)
``duration_s``, ``n_samples``    the take's length
``success``                      the task's criterion after replaying ``/joints`` in ardemo's
                                 joint-driven MuJoCo Fetch (:func:`ardemo.sim.replay_episode`);
                                 None when the take cannot be replayed (``judge_error`` says why)
``final_distance_m``             the replay's final distance (block to goal, or the worst
                                 waypoint's closest approach)
================================ ==============================================================

JSON never holds NaN: a value that cannot be computed is None.
"""

from __future__ import annotations

import time as _time
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from ..capture.session import REACHABLE_POS_TOL
from ..dataset.schema import Episode
from ..errors import ArdemoError
from ..robot.fetch import ARM_JOINTS, VELOCITY_LIMITS

VELOCITY_LIMITED_RATIO = 0.98
"""An interval counts as velocity-limited when some joint's speed reaches this share of its limit."""
QUALITY_VERSION = 1


@dataclass(frozen=True)
class QualityFlags:
    """The quality flags of one take (see the module docstring; SI units, fractions in 0..1)."""

    n_samples: int
    duration_s: float
    tracked_fraction: float | None
    reachable_fraction: float | None
    ik_error_p95_m: float | None
    velocity_limited_fraction: float | None
    success: bool | None
    final_distance_m: float | None
    judge: str = "ardemo"
    judge_error: str = ""
    computed_s: float = 0.0
    version: int = QUALITY_VERSION

    def to_json(self) -> dict[str, Any]:
        """Plain JSON values; non-finite numbers become None."""
        out = asdict(self)
        for k, v in out.items():
            if isinstance(v, float) and not np.isfinite(v):
                out[k] = None
        return out

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> "QualityFlags":
        names = cls.__dataclass_fields__
        return cls(**{k: v for k, v in d.items() if k in names})


def _finite_or_none(x: float) -> float | None:
    x = float(x)
    return x if np.isfinite(x) else None


def velocity_limited_fraction(ep: Episode) -> float | None:
    """Share of sample intervals where some arm joint moved at >= 98 % of its velocity limit."""
    if len(ep) < 2:
        return None
    names = list(ep.meta.joint_names) or list(ARM_JOINTS)
    vmax = np.array([VELOCITY_LIMITS.get(n, np.inf) for n in names])
    dt = np.diff(np.asarray(ep.time, np.float64))
    speed = np.abs(np.diff(np.asarray(ep.joints, np.float64), axis=0)) / dt[:, None]
    return float(np.mean(np.any(speed >= VELOCITY_LIMITED_RATIO * vmax, axis=1)))


class QualityAssessor:
    """Computes :class:`QualityFlags`; keeps one replay env per task (building one takes ~0.2 s).

    Not thread-safe (MuJoCo state): use one per thread, or guard it with a lock.
    """

    def __init__(self, judge: bool = True) -> None:
        self.judge = judge
        self._envs: dict[str, Any] = {}
        self._kin: Any = None

    def assess(self, ep: Episode) -> QualityFlags:
        """The flags of ``ep`` (replaying it when ``judge``)."""
        t0 = _time.perf_counter()
        n = len(ep)
        ik = np.asarray(ep.ik_error, np.float64)
        finite = ik[np.isfinite(ik)]
        success: bool | None = None
        dist: float | None = None
        err = ""
        if self.judge:
            try:
                res = self._replay(ep)
                success, dist = bool(res.success), _finite_or_none(res.final_distance)
            except ArdemoError as e:
                err = str(e)
        else:
            err = "not judged"
        return QualityFlags(
            n_samples=n,
            duration_s=float(ep.duration),
            tracked_fraction=float(np.mean(ep.tracked)) if n else None,
            reachable_fraction=float(np.mean(finite <= REACHABLE_POS_TOL)) if finite.size else None,
            ik_error_p95_m=float(np.percentile(finite, 95)) if finite.size else None,
            velocity_limited_fraction=velocity_limited_fraction(ep),
            success=success,
            final_distance_m=dist,
            judge_error=err,
            computed_s=round(_time.perf_counter() - t0, 3),
        )

    def _replay(self, ep: Episode) -> Any:
        from ..robot.kinematics import FetchKinematics
        from ..sim import FetchJointEnv, replay_episode
        from ..sim.scene import check_task

        check_task(ep.task)
        if self._kin is None:
            self._kin = FetchKinematics()
        env = self._envs.get(ep.task)
        if env is None:
            env = self._envs[ep.task] = FetchJointEnv(ep.task)
        return replay_episode(ep, env=env, kinematics=self._kin)

    def close(self) -> None:
        for env in self._envs.values():
            env.close()
        self._envs.clear()

    def __enter__(self) -> "QualityAssessor":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
