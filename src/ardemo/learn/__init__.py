"""learn: the observation/action spec, learning data from episodes, BC policies, training, evaluation.

* :mod:`.spec`: the versioned observation/action layout every consumer shares (exports too).
* :mod:`.data`: episodes -> fixed-rate (obs, action) arrays by replaying them in the MuJoCo Fetch.
* :mod:`.symmetry`: the training samples' images under the square's symmetry group (D4).
* :mod:`.policy`, :mod:`.train`, :mod:`.evaluate`: need PyTorch (the ``learn`` extra) and import it
  lazily; this package imports without it.
"""

from .data import Drop, LearningEpisode, build_learning_data, describe_drops, episode_learning_data, resample
from .errors import LearnError, MissingExtraError
from .spec import ACTION_DIM, ACTION_FIELDS, SPEC_VERSION, Field, Spec, spec_for, spec_from_dict

__all__ = [
    "ACTION_DIM", "ACTION_FIELDS", "Drop", "Field", "LearnError", "LearningEpisode", "MissingExtraError", "SPEC_VERSION",
    "Spec", "build_learning_data", "describe_drops", "episode_learning_data", "resample", "spec_for", "spec_from_dict",
]
