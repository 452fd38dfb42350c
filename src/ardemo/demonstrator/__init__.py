"""demonstrator: the synthetic AR demonstrator, a stand-in for a person wearing a headset.

For a task and a scene it emits the HandFrame stream a headset would emit (25 WebXR joints,
headset frame, 60 Hz by default) with minimum-jerk reaches, dwells at key poses, sigmoid pinches,
physiological tremor, hand-tracking bias, jitter, latency and dropouts, and a calibration error,
together with the ground truth (noise-free EE path, key events). See :mod:`.synth`.
"""

from .config import NOISE_TERMS, DemonstratorConfig
from .record import episode_seed, record_synthetic_episode, synthesize_dataset
from .synth import SyntheticDemo, sample_and_synthesize, synthesize

__all__ = [
    "NOISE_TERMS",
    "DemonstratorConfig",
    "SyntheticDemo",
    "episode_seed",
    "record_synthetic_episode",
    "sample_and_synthesize",
    "synthesize",
    "synthesize_dataset",
]
