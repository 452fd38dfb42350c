"""ardemo.review: judging takes. Quality flags computed at the end of every take (tracking,
reachability, IK error, velocity limiting, duration, success in ardemo's sim judge), rules that
pre-reject broken takes, verdicts set by people (CLI, console, headset) and the data the console's
episode view shows. Imports dataset, capture (constants), robot, processing and sim."""

from .errors import ReviewError
from .quality import QualityAssessor, QualityFlags, velocity_limited_fraction
from .rules import AUTO_BY, QualityRules, load_rules
from .store import (
    FILTERS,
    TakeReview,
    assess_missing,
    assess_take,
    quality_of,
    read_quality_attr,
    review_lock,
    review_rows,
    set_verdicts,
)

__all__ = [
    "AUTO_BY", "FILTERS", "QualityAssessor", "QualityFlags", "QualityRules", "ReviewError", "TakeReview",
    "assess_missing", "assess_take", "load_rules", "quality_of", "read_quality_attr", "review_lock", "review_rows",
    "set_verdicts", "velocity_limited_fraction",
]
