"""ardemo.processing: key data points (Algorithm 1), key-preserving downsampling, baselines
(every-K, RDP, AWE), smoothers (One-Euro, Savitzky–Golay) and quality metrics.

Entry points: :func:`detect_key_points`, :func:`process_episode`, :func:`process_dataset`,
:func:`episode_metrics`; methods by name in :data:`METHODS` (see docs/processing.md).
"""

from .keyposes import (
    KeyPoints,
    ProcessingError,
    density_scores,
    detect_key_points,
    detect_key_points_reference,
    mean_pairwise_distance,
    turning_angles,
)
from .methods import (
    AWE,
    METHODS,
    RDP,
    Chain,
    EveryK,
    KeyPoseDownsampler,
    Method,
    OneEuro,
    Plan,
    SavGol,
    make_method,
    method_label,
    process_episode,
)
from .metrics import DEFAULT_TOLERANCE_S, aggregate_metrics, episode_metrics, key_event_scores, ldlj, path_sparc, sparc
from .pipeline import ProcessFailure, ProcessJob, ProcessResult, dataset_summary, process_dataset, summarize
from .simplify import awe_indices, rdp_indices
from .smoothing import one_euro, savitzky_golay

__all__ = [
    "AWE",
    "Chain",
    "DEFAULT_TOLERANCE_S",
    "EveryK",
    "KeyPoints",
    "KeyPoseDownsampler",
    "METHODS",
    "Method",
    "OneEuro",
    "Plan",
    "ProcessFailure",
    "ProcessJob",
    "ProcessResult",
    "ProcessingError",
    "RDP",
    "SavGol",
    "aggregate_metrics",
    "awe_indices",
    "dataset_summary",
    "density_scores",
    "detect_key_points",
    "detect_key_points_reference",
    "episode_metrics",
    "key_event_scores",
    "ldlj",
    "make_method",
    "mean_pairwise_distance",
    "method_label",
    "one_euro",
    "path_sparc",
    "process_dataset",
    "process_episode",
    "rdp_indices",
    "savitzky_golay",
    "sparc",
    "summarize",
    "turning_angles",
]
