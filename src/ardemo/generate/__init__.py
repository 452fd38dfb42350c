"""ardemo.generate: many demonstrations from few (object-centric segment transfer, validation).

``generate_dataset(src, out, n, ...)`` segments each source demonstration at its key points
(:mod:`.segments`), moves it into new scenes sampled as the task samples them (:mod:`.transfer`),
re-solves joints with the capture's IK, validates every result in both sim judges and by DTW
against the aligned source (:mod:`.validate`) and writes them all (rejected ones too, with the
reason) into ``out``. See docs/generation.md.
"""

from .errors import GenerationError
from .job import METHOD, GenerateJob, GenerateReport, GenItem, GenResult, generate_dataset, generate_episode, new_scene, plan_items
from .segments import Segmentation, plan_structure, segment_episode
from .transfer import Transferred, solve_joints, transfer
from .validate import DTW_MAX_RMS, Validation, dtw_rms, validate

__all__ = [
    "DTW_MAX_RMS", "METHOD", "GenItem", "GenResult", "GenerateJob", "GenerateReport", "GenerationError", "Segmentation", "Transferred",
    "Validation", "dtw_rms", "generate_dataset", "generate_episode", "new_scene", "plan_items", "plan_structure", "segment_episode",
    "solve_joints", "transfer", "validate",
]
