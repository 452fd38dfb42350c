"""ardemo.dataset: the episode schema and the episode store (DESIGN.md, "The episode schema").

A dataset folder holds finished episodes as HDF5 files, a SQLite catalog that indexes them, and,
while recording, one append-only journal per live episode. How that survives a writer killed at
any moment is explained in :mod:`ardemo.dataset.writer` (journal + SWMR live view + atomic
rename) and :mod:`ardemo.dataset.store` (``recover()``, run by ``Dataset.open``).
"""

from .catalog import UNREVIEWED, CatalogRow
from .episode_file import read_episode, read_episode_header, write_episode_file
from .schema import (
    DATASET_SCHEMA,
    EVENT_ARRIVAL,
    EVENT_GRASP,
    EVENT_RELEASE,
    HAND_WIDTH,
    KEY_ENDPOINT,
    KEY_GRASP,
    KEY_RELEASE,
    KEY_TURN_DENSE,
    N_ARM_JOINTS,
    SAMPLE_ARRAYS,
    SCENE_KEYS,
    SCENE_SHAPES,
    SCHEMA,
    SOURCES,
    VERDICTS,
    Episode,
    EpisodeMeta,
    new_episode_id,
    now_iso,
)
from .store import Dataset, Selection
from .writer import EpisodeWriter, read_live_view

__all__ = [
    "CatalogRow",
    "DATASET_SCHEMA",
    "Dataset",
    "EVENT_ARRIVAL",
    "EVENT_GRASP",
    "EVENT_RELEASE",
    "Episode",
    "EpisodeMeta",
    "EpisodeWriter",
    "HAND_WIDTH",
    "KEY_ENDPOINT",
    "KEY_GRASP",
    "KEY_RELEASE",
    "KEY_TURN_DENSE",
    "N_ARM_JOINTS",
    "SAMPLE_ARRAYS",
    "SCENE_KEYS",
    "SCENE_SHAPES",
    "SCHEMA",
    "SOURCES",
    "Selection",
    "UNREVIEWED",
    "VERDICTS",
    "new_episode_id",
    "now_iso",
    "read_episode",
    "read_episode_header",
    "read_live_view",
    "write_episode_file",
]
