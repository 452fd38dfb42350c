"""A mixture-density (GMM) head over a whole action chunk: ``bc-gmm``'s multimodal output.

An L2-trained network predicts the *mean* of what the demonstrations did in a state. Where they
branch (push: which face of the block first, when ``|dx|`` is close to ``|dy|``) the mean is a
motion no demonstration made: the block is pushed diagonally and slides off the paddle. A mixture
density network (Bishop 1994) instead predicts ``K`` candidate chunks with a probability each:

    p(chunk | obs) = sum_k pi_k(obs) * N(targets | mu_k(obs), diag sigma_k(obs)^2)
                                     * prod_i Bernoulli(gripper_i | sigmoid(l_k,i(obs)))

over the whole chunk (``H`` steps x 7 joint targets, normalised as in :mod:`.policy`, and the
``H`` gripper commands). One component is one coherent future (where the arm goes *and* when the
fingers close), so at run time the policy **commits to a mode for the chunk**: it takes the most
probable component's mean (deterministic; no sampling): one coherent future, never the mean of
two. The committed chunks are executed as ``bc-chunk``'s are; temporal ensembling (the default)
averages successive committed chunks, which mostly come from the same component, and measured
better than a receding horizon (docs/learning.md).

Two losses train the same head: :func:`nll`, the mixture's likelihood with learned variances,
and :func:`wta`, relaxed winner-takes-all (the hard-assignment limit with fixed equal
variances). On 25 demonstrations the likelihood fitted the means loosely (the variances
absorbed the error) and its policies were worse than plain L2 chunks; ``wta`` fits each branch as
sharply as L2 does and is ``bc-gmm``'s default (measured in docs/learning.md).

Network output layout per observation (``K`` modes, ``H`` steps, ``J`` = ``width`` target columns:
7 joint targets, or 3 grip-point coordinates with ``action_space="ee"``)::

    [ K mixture logits | K*H*J means | K*H*J log-stds | K*H gripper logits ]

or, with a **shared gripper** (``shared_gripper=True``, ``bc-gmm``'s default since issue 10's
last round), ``H`` gripper logits common to every component instead of ``K*H``. Per-component
gripper logits are trained (almost) only on the samples their component wins, so a component
picked in a state it rarely wins there (pick_place: the approach component chosen again while
the block is held) carries untrained logits near 0 and the fingers open mid-carry; a shared
gripper is trained on every sample (the mixture factorises: p = p(gripper) * sum_k pi_k N_k).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .errors import require_torch

JOINTS = 7
LOG_STD_MIN = -5.0
LOG_STD_MAX = 2.0
"""Bounds of the predicted log standard deviations (normalised units): keeps the likelihood
finite where the demonstrations agree exactly (the final hold)."""


def output_dim(modes: int, chunk: int, shared_gripper: bool = False, width: int = JOINTS) -> int:
    """Width of the network's last layer for ``modes`` components over ``chunk`` steps of
    ``width`` target columns each (7 joint targets; 3 for grip-point targets)."""
    return modes * (1 + 2 * chunk * width) + (chunk if shared_gripper else modes * chunk)


def split(out: Any, modes: int, chunk: int, shared_gripper: bool = False, width: int = JOINTS) -> tuple[Any, Any, Any, Any]:
    """``out`` (B, output_dim) -> mixture logits (B, K), means (B, K, H, J), log-stds (B, K, H, J)
    (clamped) and gripper logits (B, K, H; with ``shared_gripper`` the same H logits for every
    component). Works on torch tensors and numpy arrays."""
    b = out.shape[0]
    n = chunk * width
    i = 0
    logits = out[:, i:i + modes]
    i += modes
    mu = out[:, i:i + modes * n].reshape(b, modes, chunk, width)
    i += modes * n
    raw = out[:, i:i + modes * n].reshape(b, modes, chunk, width)
    i += modes * n
    if shared_gripper:
        g = out[:, i:i + chunk][:, None]
        grip = g.expand(b, modes, chunk) if hasattr(g, "expand") else np.broadcast_to(g, (b, modes, chunk))
    else:
        grip = out[:, i:i + modes * chunk].reshape(b, modes, chunk)
    log_std = raw.clamp(LOG_STD_MIN, LOG_STD_MAX) if hasattr(raw, "clamp") else np.clip(raw, LOG_STD_MIN, LOG_STD_MAX)
    return logits, mu, log_std, grip


def nll(out: Any, targets: Any, gripper: Any, modes: int, chunk: int, shared_gripper: bool = False, width: int = JOINTS) -> Any:
    """Mean negative log-likelihood per chunk step of ``targets`` (B, H, J; normalised) and
    ``gripper`` (B, H; 0 open / 1 closed) under the mixture ``out`` predicts (a torch scalar).
    Divided by ``H`` so its scale does not grow with the chunk."""
    torch = require_torch()
    logits, mu, log_std, grip = split(out, modes, chunk, shared_gripper, width)
    y = targets[:, None]  # (B, 1, H, J)
    z = (y - mu) * torch.exp(-log_std)
    gauss = -0.5 * z.pow(2) - log_std - 0.5 * math.log(2 * math.pi)  # (B, K, H, J)
    g = gripper[:, None].expand_as(grip)
    bern = -torch.nn.functional.binary_cross_entropy_with_logits(grip, g, reduction="none")  # (B, K, H)
    comp = gauss.sum(dim=(2, 3)) + bern.sum(dim=2)  # (B, K): log p(chunk | mode k)
    log_mix = torch.log_softmax(logits, dim=1)
    return -torch.logsumexp(log_mix + comp, dim=1).mean() / chunk


def wta(out: Any, targets: Any, gripper: Any, modes: int, chunk: int, relax: float = 0.05, shared_gripper: bool = False, width: int = JOINTS) -> Any:
    """Relaxed winner-takes-all loss (multiple-choice learning; Rupprecht et al. 2017) for the
    same output layout: per sample the component whose chunk is closest (squared error of the
    normalised targets + gripper BCE) gets weight ``1 - relax``, the others ``relax / (K - 1)``;
    plus the cross-entropy of the mixture logits against the winner. It is the hard-assignment
    limit of :func:`nll` with equal, fixed variances: the means are fitted as sharply as by L2,
    yet each branch of the demonstrations keeps its own component. The log-stds are not used.
    With ``shared_gripper`` the gripper term is equal for every component: it does not change
    the winner and is trained on every sample at full weight."""
    torch = require_torch()
    logits, mu, _, grip = split(out, modes, chunk, shared_gripper, width)
    se = (targets[:, None] - mu).pow(2).mean(dim=(2, 3))  # (B, K)
    g = gripper[:, None].expand_as(grip)
    bce = torch.nn.functional.binary_cross_entropy_with_logits(grip, g, reduction="none").mean(dim=2)
    err = se + bce
    win = err.detach().argmin(dim=1)
    w = torch.full_like(err, relax / max(1, modes - 1) if modes > 1 else 0.0)
    w.scatter_(1, win[:, None], 1.0 - relax if modes > 1 else 1.0)
    return (w * err).sum(dim=1).mean() + torch.nn.functional.cross_entropy(logits, win)


def decode(out: NDArray[np.float64], modes: int, chunk: int, shared_gripper: bool = False, width: int = JOINTS) -> tuple[NDArray[np.float64], NDArray[np.float64], int]:
    """The committed chunk of one observation's output ``out`` (output_dim,): the most probable
    component's means (H, J; normalised) and gripper logits (H,), and which component it was."""
    logits, mu, _, grip = split(np.asarray(out)[None], modes, chunk, shared_gripper, width)
    k = int(np.argmax(logits[0]))
    return mu[0, k], grip[0, k], k
