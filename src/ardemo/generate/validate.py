"""Validate a generated demonstration twice, as ARCADE does: replay it in simulation (ardemo's
joint-driven judge and the stock gymnasium-robotics judge) and compare its EE path with the
source's path after the object-centric alignment by dynamic time warping.

The aligned source path is the source moved into the new scene (:mod:`.transfer`), i.e. what the
generated demonstration was meant to do; the generated path is FK of its joints, what the robot
does. DTW (``dtaidistance``'s C implementation, Euclidean in 3-D, a Sakoe-Chiba window of
:data:`DTW_WINDOW` of the length) is reported as an RMS per matched point, metres:
``dtw / sqrt(max(N, M))``. It catches IK that lagged behind (velocity limits), joint limits and
unreachable stretches, which a lucky replay may hide.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from numpy.typing import NDArray

from ..dataset.schema import Episode
from ..sim import JudgeKit
from .errors import GenerationError

DTW_MAX_RMS = 0.02
"""m: a generated path further than this (DTW RMS) from the aligned source path is rejected."""
DTW_WINDOW = 0.1
"""Sakoe-Chiba window as a fraction of the longer path."""
DTW_POINTS = 400
"""Both paths are resampled to at most this many points (by time) before DTW."""


@dataclass(frozen=True)
class Validation:
    """Both checks of one generated episode.

    Attributes:
        ardemo_success, gymnasium_success: the two judges' verdicts.
        ardemo_distance, gymnasium_distance: their final distances (m; see ReplayResult).
        dtw_rms: DTW distance of the generated EE path to the aligned source path, RMS per point (m).
        max_ik_error: largest IK position error along the generated path (m).
        valid: both judges succeeded and dtw_rms <= the threshold.
        reason: "" when valid, else why not (one sentence).
    """

    ardemo_success: bool
    gymnasium_success: bool
    ardemo_distance: float
    gymnasium_distance: float
    dtw_rms: float
    max_ik_error: float
    valid: bool
    reason: str

    def to_dict(self) -> dict:
        return asdict(self)


def _resample(t: NDArray[np.float64], p: NDArray[np.float64], n: int) -> NDArray[np.float64]:
    if len(t) <= n:
        return np.ascontiguousarray(p, dtype=np.float64)
    tu = np.linspace(t[0], t[-1], n)
    return np.ascontiguousarray(np.stack([np.interp(tu, t, p[:, j]) for j in range(3)], axis=1))


def dtw_rms(t_a: NDArray[np.float64], a: NDArray[np.float64], t_b: NDArray[np.float64], b: NDArray[np.float64]) -> float:
    """DTW distance of two 3-D paths (see the module docstring), metres RMS per point."""
    try:
        from dtaidistance import dtw_ndim
    except ImportError:  # pragma: no cover - a core dependency
        raise GenerationError("dtaidistance is not installed; install ardemo again (pip install -e .)") from None
    x, y = _resample(t_a, a, DTW_POINTS), _resample(t_b, b, DTW_POINTS)
    w = max(2, int(DTW_WINDOW * max(len(x), len(y))), abs(len(x) - len(y)) + 1)
    d = float(dtw_ndim.distance_fast(x, y, window=w))
    return d / float(np.sqrt(max(len(x), len(y))))


def validate(ep: Episode, aligned_time: NDArray[np.float64], aligned_pos: NDArray[np.float64], kit: JudgeKit, max_dtw: float = DTW_MAX_RMS) -> Validation:
    """Judge ``ep`` in both sims and by DTW against the aligned source path."""
    ours, stock = kit.judge(ep, ("ardemo", "gymnasium"))
    d = dtw_rms(np.asarray(ep.time), np.asarray(ep.ee_pos), aligned_time, aligned_pos)
    why = []
    if not ours.success:
        why.append(f"ardemo's judge failed it (final distance {ours.final_distance:.3f} m)")
    if not stock.success:
        why.append(f"the gymnasium judge failed it (final distance {stock.final_distance:.3f} m)")
    if not d <= max_dtw:
        why.append(f"its path is {d:.3f} m (DTW RMS) from the aligned source, over {max_dtw:.3f} m")
    return Validation(
        ardemo_success=bool(ours.success), gymnasium_success=bool(stock.success), ardemo_distance=float(ours.final_distance),
        gymnasium_distance=float(stock.final_distance), dtw_rms=d, max_ik_error=float(np.max(ep.ik_error)) if len(ep) else 0.0,
        valid=not why, reason="; ".join(why),
    )
