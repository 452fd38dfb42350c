"""demonstrator: the synthetic AR demonstrator, a stand-in for a person wearing a headset.

For a task and a scene it emits the HandFrame stream a headset would emit (25 WebXR joints,
headset frame, 60 Hz by default) with minimum-jerk reaches, dwells at key poses, sigmoid pinches,
physiological tremor, hand-tracking bias, jitter, latency and dropouts, and a calibration error,
together with the ground truth (noise-free EE path, key events). See :mod:`.synth`. Opt-in, for
push: a closed-loop demonstrator that watches the block (through a callback that replays the
recording) and re-aims after every leg, with DART-style perturbations of its first leg
(:mod:`.reaim`).
"""

from .config import NOISE_TERMS, DemonstratorConfig
from .errors import DemonstratorError
from .reaim import Perturbation, ReaimConfig, ReaimResult, synthesize_reaiming
from .record import episode_seed, record_demo, record_synthetic_episode, synthesize_dataset
from .synth import SyntheticDemo, sample_and_synthesize, synthesize

__all__ = [
    "NOISE_TERMS",
    "DemonstratorConfig",
    "DemonstratorError",
    "Perturbation",
    "ReaimConfig",
    "ReaimResult",
    "SyntheticDemo",
    "episode_seed",
    "record_demo",
    "record_synthetic_episode",
    "sample_and_synthesize",
    "synthesize",
    "synthesize_dataset",
    "synthesize_reaiming",
]
