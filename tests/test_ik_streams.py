"""Statistics of :meth:`FetchIK.track` on random target streams that leave the workspace and come back.

Each stream starts at a reachable pose near full extension (the arm nearly straight, anywhere in
its pan/lift range), then the target leaves the workspace -- straight beyond reach, swinging round
through the back (past the pan limit), or up over the top -- while the hand spins up to 1.5 turns
about its own axis, comes back to the pose it left, moves on to a nearby pose at a quarter of the
joint velocity limits and holds. At the moment the target is back (``back``) it is reachable by
construction (the forward kinematics of a feasible configuration). Streams are generated for all
at once with numpy.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from ardemo.robot import ARM_JOINTS, HOME_JOINTS, FetchIK, FetchKinematics
from ardemo.robot.fetch import VELOCITY_LIMITS
from ardemo.robot.ik import RECOVER_SPEED

RATE = 30.0  # Hz: a slow headset's rate (the steps are twice those of 60 Hz), half the frames to run
# frames: hold 0.1 s, out 0.5 s, away 0.3 s, back 0.5 s, move on 0.8 s, hold 0.3 s
PHASES = (3, 15, 9, 15, 24, 9)
ROLL = [ARM_JOINTS.index(n) for n in ("upperarm_roll_joint", "forearm_roll_joint", "wrist_roll_joint")]
VMAX = np.array([VELOCITY_LIMITS[n] for n in ARM_JOINTS])


def _smooth(s):
    s = np.clip(s, 0.0, 1.0)
    return s**3 * (10.0 - 15.0 * s + 6.0 * s * s)


def _qmul(a, b):
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw], -1)


def _rotate(v, axis, ang):
    """Rodrigues: rotate vectors v (..., 3) about unit axes (..., 3) by ang (...)."""
    c, s = np.cos(ang)[..., None], np.sin(ang)[..., None]
    return v * c + np.cross(axis, v) * s + axis * np.sum(axis * v, -1, keepdims=True) * (1.0 - c)


def make_streams(n: int, seed: int = 0) -> dict:
    """n streams of len(sum(PHASES)) targets (positions (n, N, 3), w-first quaternions (n, N, 4))."""
    rng = np.random.default_rng(seed)
    kin = FetchKinematics()
    h, o_, a_, b_, m_, _ = PHASES
    N = sum(PHASES)
    i_out, i_back, i_move = h, h + o_ + a_ + b_, h + o_ + a_ + b_ + m_
    # the start: near full extension anywhere in the pan/lift range, rolls within half a turn of home
    q0 = np.zeros((n, 7))
    q0[:, 0] = rng.uniform(-1.5, 1.5, n)
    q0[:, 1] = rng.uniform(-1.15, 1.0, n)
    q0[:, 3] = rng.uniform(-0.3, 0.3, n)
    q0[:, 5] = rng.uniform(-0.3, 0.3, n)
    q0[:, ROLL] = HOME_JOINTS[ROLL] + rng.uniform(-np.pi, np.pi, (n, 3))
    # after coming back: a pose near the one it left, reached at a quarter of the velocity limits
    # (minimum jerk peaks at 1.875x the mean), then held
    span = 0.25 * VMAX * (m_ / RATE) / 1.875
    box = FetchIK()  # reachable = inside the IK's box (the limits less LIMIT_MARGIN)
    q1 = np.clip(q0 + rng.uniform(-1.0, 1.0, (n, 7)) * span, box.lower, box.upper)
    s = _smooth(np.arange(m_ + PHASES[5]) / m_)
    Q = q0[:, None] + (q1 - q0)[:, None] * s[None, :, None]
    P_move, R_move = kin.fk_many(Q.reshape(-1, 7))
    p0, R0 = kin.fk_many(q0)
    # away: on a sphere round the shoulder, D beyond the start's radius, swung by theta
    c = np.array([0.0326, 0.0, 0.786])  # shoulder pan axis at the height of the lift axis
    r0 = np.linalg.norm(p0 - c, axis=1)
    d0 = (p0 - c) / r0[:, None]
    kind = rng.integers(0, 3, n)  # 0 beyond reach, 1 through the back, 2 over the top
    axis = np.zeros((n, 3))
    axis[:, 2] = np.where(q0[:, 0] >= 0.0, 1.0, -1.0)  # swing on past the pan limit
    over = np.cross(d0, [0.0, 0.0, 1.0])
    over_n = np.linalg.norm(over, axis=1, keepdims=True)
    over = np.where(over_n > 1e-6, over / np.maximum(over_n, 1e-9), [0.0, 1.0, 0.0])
    top = kind == 2
    axis[top] = -over[top]  # rotates d0 up towards +z and on over the head
    theta_max = np.where(kind == 0, 0.0, rng.uniform(0.6, 1.4, n))
    D = rng.uniform(0.3, 0.8, n)
    t = np.arange(N)
    bump = _smooth((t - i_out) / o_) - _smooth((t - (i_back - b_)) / b_)  # 0 -> 1 -> 0
    away = slice(i_out, i_back)
    radius = r0[:, None] + D[:, None] * bump[None, away]
    dirs = _rotate(np.repeat(d0[:, None], i_back - i_out, 1), axis[:, None], theta_max[:, None] * bump[None, away])
    pos = np.empty((n, N, 3))
    pos[:, :i_out] = p0[:, None]
    pos[:, away] = c + radius[..., None] * dirs
    pos[:, i_back:] = P_move.reshape(n, -1, 3)
    # the hand spins about its own x axis (the fingers) while away: up to 1.5 turns, and back
    spin = rng.uniform(-3.0 * np.pi, 3.0 * np.pi, n)[:, None] * np.sin(np.pi * np.clip((t - i_out) / (i_back - i_out), 0.0, 1.0))[None]
    quat = np.empty((n, N, 4))
    quat[:, :i_back] = _qmul(np.repeat(R0[:, None], i_back, 1), np.stack([np.cos(spin[:, :i_back] / 2), np.sin(spin[:, :i_back] / 2), 0 * spin[:, :i_back], 0 * spin[:, :i_back]], -1))
    quat[:, i_back:] = R_move.reshape(n, -1, 4)
    return {"pos": pos, "quat": quat, "q0": q0, "kind": kind, "back": i_back}


def run_streams(ik: FetchIK, streams: dict) -> dict:
    """Track every stream from its start pose; per-stream statistics."""
    kin = ik.kin
    dt = 1.0 / RATE
    n, N, _ = streams["pos"].shape
    back = streams["back"]
    settle = np.zeros(n)  # s after ``back`` until the error stays within 1 mm
    worst_late = np.zeros(n)  # m: worst position error from back + 0.5 s on
    max_step = np.zeros(n)  # the largest step, as a multiple of the velocity limit times dt
    max_jump = np.zeros(n)  # rad: the largest step of any joint
    roll_out = np.zeros(n)  # rad: furthest any roll joint got from home
    bad_limits = np.zeros(n, dtype=bool)
    finite = np.ones(n, dtype=bool)
    late = back + int(0.5 * RATE)
    lo, hi = np.where(np.isfinite(kin.lower), kin.lower, -np.inf), np.where(np.isfinite(kin.upper), kin.upper, np.inf)
    for k in range(n):
        q_prev = streams["q0"][k]
        ik.reset(q_prev)
        errs = np.empty(N)
        for i in range(N):
            r = ik.track(streams["pos"][k, i], streams["quat"][k, i], dt=dt)
            q = r.joints
            finite[k] &= bool(np.all(np.isfinite(q))) and np.isfinite(r.pos_error)
            step = float(np.max(np.abs(q - q_prev) / (VMAX * dt)))
            max_step[k] = max(max_step[k], step)
            max_jump[k] = max(max_jump[k], float(np.max(np.abs(q - q_prev))))
            bad_limits[k] |= bool(np.any(q < lo - 1e-9) or np.any(q > hi + 1e-9))
            roll_out[k] = max(roll_out[k], float(np.max(np.abs(q[ROLL] - HOME_JOINTS[ROLL]))))
            errs[i] = r.pos_error
            q_prev = q
        over = np.nonzero(errs[back:] > 1e-3)[0]
        settle[k] = 0.0 if len(over) == 0 else (over[-1] + 1) / RATE
        worst_late[k] = float(np.max(errs[late:]))
    return {"settle": settle, "worst_late": worst_late, "max_step": max_step, "max_jump": max_jump, "roll_out": roll_out, "bad_limits": bad_limits, "finite": finite}


@pytest.mark.slow
def test_streams_that_leave_the_workspace_recover_within_half_a_second():
    """2,000 streams (30 Hz, 2.5 s each; ~55 CPU s): joints finite, within their limits and the
    roll bound, no step above pi nor above RECOVER_SPEED times the velocity limits (catching up;
    tests/test_robot.py checks the limits themselves while tracking); every stream back within
    1 mm half a second after the target is reachable again."""
    t0 = time.process_time()  # CPU seconds: the budget is ~90 s of one core
    streams = make_streams(2000, seed=1)
    stats = run_streams(FetchIK(), streams)
    elapsed = time.process_time() - t0
    settle = stats["settle"]
    print(
        f"\n2000 streams x {streams['pos'].shape[1]} frames in {elapsed:.0f} CPU s: settle median {np.median(settle):.3f} s, "
        f"p99 {np.percentile(settle, 99):.3f} s, max {settle.max():.3f} s; worst error from +0.5 s {1e3 * stats['worst_late'].max():.3f} mm; "
        f"largest step {stats['max_step'].max():.3f} of the velocity limit ({stats['max_jump'].max():.3f} rad); "
        f"furthest roll from home {stats['roll_out'].max():.3f} rad"
    )
    assert np.all(stats["finite"])
    assert not np.any(stats["bad_limits"])
    assert np.all(stats["roll_out"] <= 2 * np.pi + 1e-9)
    assert np.all(stats["max_step"] <= RECOVER_SPEED + 1e-9) and np.all(stats["max_jump"] < np.pi)
    # back within 1 mm 0.5 s after the target is reachable again: all 2,000 seen, max 0.167 s
    # (p99 0.167 s; ten seeds of bench/ik_streams.py, 20,000 streams: max 0.2 s). At the
    # velocity limits while catching up 1998 (median 0.033 s, p99 0.400 s): 2 came back along
    # the pan limit with the upper arm roll at its velocity limit and settled in 0.63-0.93 s
    # (docs/ik.md).
    assert np.median(settle) <= 0.05 and np.percentile(settle, 99) <= 0.3
    assert np.all(settle <= 0.5) and stats["worst_late"].max() <= 1e-3
