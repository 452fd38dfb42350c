"""Errors of the learning room (one clear sentence each; the CLI prints it and exits 1)."""

from ..errors import ArdemoError


class LearnError(ArdemoError):
    """Learning data, training or evaluation cannot go on: an empty or all-failed dataset, a run
    directory from another policy or spec version, a task the run was not trained on."""


class MissingExtraError(LearnError):
    """An optional dependency (torch) is not installed."""


def require_torch():
    """``import torch`` or a :class:`MissingExtraError` saying what to install."""
    try:
        import torch
    except ImportError:
        raise MissingExtraError(
            "Training and evaluating policies needs PyTorch: install the learn extra with "
            "pip install -e '.[learn]' (torch==2.13.0, CPU)."
        ) from None
    return torch


class SymmetryError(LearnError):
    """A symmetry augmentation that does not fit the policy (a 90 degree rotation of joint
    targets or absolute inputs) or that ardemo does not know."""
