"""Fetch model, FK and IK on the real MuJoCo model built from gymnasium-robotics' assets."""

import mujoco
import numpy as np
import pytest

from ardemo.robot import ARM_JOINTS, HOME_JOINTS, TOP_DOWN_QUAT, FetchIK, FetchKinematics
from ardemo.robot.fetch import BASE_POS_IN_STOCK_WORLD, VELOCITY_LIMITS, FetchModelOptions, fetch_arm_xml
from ardemo.transforms import quat_angle


@pytest.fixture(scope="module")
def ik():
    return FetchIK()


def test_joint_order_and_limits_are_the_real_fetch():
    assert ARM_JOINTS[0] == "shoulder_pan_joint" and ARM_JOINTS[-1] == "wrist_roll_joint"
    kin = FetchKinematics()
    assert kin.model.nq == 7
    assert kin.lower[0] == pytest.approx(-1.6056) and kin.upper[0] == pytest.approx(1.6056)
    assert np.isinf(kin.lower[2]) and np.isinf(kin.upper[6])  # continuous rolls
    assert VELOCITY_LIMITS["shoulder_pan_joint"] == 1.256 and VELOCITY_LIMITS["wrist_flex_joint"] == 2.268


def test_home_pose_matches_the_stock_env_grip():
    # the stock FetchPickAndPlace-v4 reset puts the grip at (1.3419, 0.7491, 0.5347) in its world
    pose = FetchKinematics().fk(HOME_JOINTS)
    stock = np.array([1.3419, 0.7491, 0.5347]) - BASE_POS_IN_STOCK_WORLD
    assert np.linalg.norm(pose.pos - stock) < 3e-3  # torso 0.0 here vs 0.0013 m in the stock env
    assert np.rad2deg(quat_angle(pose.quat, TOP_DOWN_QUAT)) < 1.0


def test_fingers_option_keeps_finger_joints():
    m = mujoco.MjModel.from_xml_string(fetch_arm_xml(FetchModelOptions(fingers=True)))
    assert m.nq == 9


def test_fk_ik_round_trip_from_random_reachable_configurations(ik):
    rng = np.random.default_rng(7)
    lo = np.where(np.isfinite(ik.kin.lower), ik.kin.lower, -np.pi) * 0.85
    hi = np.where(np.isfinite(ik.kin.upper), ik.kin.upper, np.pi) * 0.85
    worst_pos, worst_rot, n = 0.0, 0.0, 0
    for _ in range(40):
        q = rng.uniform(lo, hi)
        target = ik.kin.fk(q)
        res = ik.solve(target.pos, target.quat)
        check = ik.kin.fk(res.joints)  # independent FK of the answer
        worst_pos = max(worst_pos, np.linalg.norm(check.pos - target.pos))
        worst_rot = max(worst_rot, np.rad2deg(quat_angle(check.quat, target.quat)))
        n += res.converged
    assert n == 40
    assert worst_pos <= 1e-3 and worst_rot <= 1.0


def _closest_reach(kin, target) -> float:
    """Independent reference: the nearest the grip point gets to ``target`` with the arm straight
    (elbow and wrist flex 0), from a grid over shoulder pan and lift refined twice."""
    target = np.asarray(target, dtype=np.float64)
    pan, lift, span = 0.0, 0.0, (1.6, 1.2)
    for _ in range(3):
        best = (np.inf, pan, lift)
        for a in np.linspace(pan - span[0], pan + span[0], 41):
            for b in np.linspace(lift - span[1], lift + span[1], 41):
                q = np.zeros(7)
                q[0], q[1] = np.clip(a, kin.lower[0], kin.upper[0]), np.clip(b, kin.lower[1], kin.upper[1])
                d = float(np.linalg.norm(kin.fk(q).pos - target))
                best = min(best, (d, q[0], q[1]))
        _, pan, lift = best
        span = (span[0] / 15, span[1] / 15)
    return best[0]


def test_unreachable_target_gives_closest_feasible_pose_not_nan(ik):
    target = np.array([1.8, 0.0, 0.6])
    res = ik.solve(target, TOP_DOWN_QUAT)
    assert not res.converged
    assert np.all(np.isfinite(res.joints))
    assert np.all(res.joints >= ik.kin.lower - 1e-9) and np.all(res.joints <= ik.kin.upper + 1e-9)
    reach = np.linalg.norm(ik.kin.fk(res.joints).pos - target)
    assert res.pos_error == pytest.approx(reach, abs=1e-9)
    # the straight arm pointing at the target (home is 1.15 m away, so this window excludes it)
    closest = _closest_reach(ik.kin, target)
    assert abs(closest - 0.6624) < 2e-3
    assert abs(res.pos_error - closest) < 0.01
    elbow, wrist = ARM_JOINTS.index("elbow_flex_joint"), ARM_JOINTS.index("wrist_flex_joint")
    assert abs(res.joints[elbow]) < 0.05 and abs(res.joints[wrist]) < 0.05
    # no configuration of 20,000 random ones gets closer
    rng = np.random.default_rng(3)
    lo, hi = np.where(np.isfinite(ik.kin.lower), ik.kin.lower, -np.pi), np.where(np.isfinite(ik.kin.upper), ik.kin.upper, np.pi)
    pos, _ = ik.kin.fk_many(rng.uniform(lo, hi, size=(20000, 7)))
    assert float(np.min(np.linalg.norm(pos - target, axis=1))) > res.pos_error - 1e-4
    # deterministic: the same answer for a target 1e-12 m away, also position-only
    other = ik.solve(target + [1e-12, 0.0, 0.0], TOP_DOWN_QUAT)
    assert np.max(np.abs(other.joints - res.joints)) < 1e-6 and abs(other.pos_error - res.pos_error) < 1e-9
    assert abs(ik.solve(target).pos_error - closest) < 0.01


def test_solve_keeps_its_best_iterate_near_the_stretched_singular_pose(ik):
    # targets just beyond and just within full extension: the answer never gets worse than the
    # seed and moves continuously with the target (no swings between 0.9 and 2.2 m)
    closest = _closest_reach(ik.kin, [1.8, 0.0, 0.6])
    errs = []
    for x in np.linspace(1.8 - closest - 0.05, 1.8 - closest + 0.05, 11):
        r = ik.solve([x, 0.0, 0.6])
        errs.append(r.pos_error)
        assert r.pos_error <= np.linalg.norm(ik.kin.fk(HOME_JOINTS).pos - [x, 0.0, 0.6]) + 1e-12
    errs = np.array(errs)
    assert np.all(errs[:5] < 1e-3)  # within reach: met
    assert np.all(np.abs(np.diff(errs[6:])) < 0.011)  # beyond: grows with the distance, no swings


def test_track_is_continuous_and_accurate_on_a_smooth_stream():
    ik = FetchIK()
    t = np.arange(0, 3.0, 1 / 72)  # 72 Hz, a Quest-like rate
    s = 10 * (t / 3) ** 3 - 15 * (t / 3) ** 4 + 6 * (t / 3) ** 5  # minimum jerk 0 -> 1
    a, b = np.array([0.55, -0.15, 0.45]), np.array([0.75, 0.2, 0.60])
    path = a + s[:, None] * (b - a)
    prev = None
    steps, errs = [], []
    for ti, p in zip(t, path):
        r = ik.track(p, TOP_DOWN_QUAT, dt=1 / 72)
        if prev is not None:
            steps.append(np.max(np.abs(r.joints - prev)))
        errs.append(r.pos_error)
        prev = r.joints
    assert max(steps) < 0.2
    assert np.median(errs) < 1e-3 and max(errs) < 5e-3


def test_track_respects_velocity_limits_when_the_target_jumps():
    ik = FetchIK()
    ik.track([0.6, -0.2, 0.5], TOP_DOWN_QUAT)
    q0 = ik.last_joints
    r = ik.track([0.6, 0.25, 0.5], TOP_DOWN_QUAT, dt=1 / 60)
    vmax = np.array([VELOCITY_LIMITS[n] for n in ARM_JOINTS])
    assert r.velocity_limited
    assert np.all(np.abs(r.joints - q0) <= vmax / 60 + 1e-9)
    assert not r.converged


def test_a_stream_back_within_reach_catches_up_at_recover_speed():
    # beyond reach for 1 s, then a target within reach far from where the arm waits: the catch-up
    # may outpace the velocity limits by recover_speed (RECOVER_SPEED by default), never more,
    # for RECOVER_S; recover_speed=1 keeps every step within them, and takes longer to get there.
    # After the catch-up a jump of the target is followed at the velocity limits again.
    from ardemo.robot.ik import RECOVER_S, RECOVER_SPEED

    vmax = np.array([VELOCITY_LIMITS[n] for n in ARM_JOINTS])
    back, jump = 60, 60 + int(RECOVER_S * 60) + 60
    reached = {}
    for speed in (RECOVER_SPEED, 1.0):
        ik = FetchIK(recover_speed=speed)
        ik.track([0.6, 0.0, 0.5], TOP_DOWN_QUAT)
        prev, fastest, after, first = ik.last_joints, 0.0, 0.0, None
        for i in range(jump + 120):  # 60 Hz
            target = [1.8, 0.0, 0.6] if i < back else [0.45, -0.45, 0.75] if i < jump else [0.6, 0.25, 0.5]
            r = ik.track(target, TOP_DOWN_QUAT, dt=1 / 60)
            ratio = float(np.max(np.abs(r.joints - prev) / (vmax / 60)))
            if i < back:
                assert ratio <= 1.0 + 1e-9  # beyond reach: at the limits
            elif i < jump:
                fastest = max(fastest, ratio)
                if first is None and r.converged:
                    first = i
            else:
                after = max(after, ratio)
            prev = r.joints
        assert r.converged and first is not None
        assert fastest <= speed + 1e-9
        assert 0.99 <= after <= 1.0 + 1e-9  # the jump: at the velocity limits, not above
        reached[speed] = (first - back) / 60, fastest
    assert reached[RECOVER_SPEED][1] > 1.5  # the catch-up did use the headroom
    assert reached[RECOVER_SPEED][0] < reached[1.0][0]
    with pytest.raises(ValueError, match="recover_speed"):
        FetchIK(recover_speed=0.5)


def test_bad_targets_are_refused(ik):
    with pytest.raises(ValueError):
        ik.solve([np.nan, 0, 0.5])
    with pytest.raises(ValueError):
        ik.solve([0.6, 0, 0.5], [np.inf, 0, 0, 0])


def test_continuous_joints_do_not_wind_up_on_unreachable_targets():
    # upperarm/forearm/wrist roll have no limits; out-of-reach (and too-close) targets used to
    # let them wind up without bound (wrist roll at -25 rad). Solved from scratch or streamed,
    # held or turning, they now stay within one turn of home, and the stream recovers.
    from ardemo.transforms import quat_from_axis_angle, quat_mul

    from ardemo.robot.ik import RECOVER_S, RECOVER_SPEED

    roll = [ARM_JOINTS.index(n) for n in ("upperarm_roll_joint", "forearm_roll_joint", "wrist_roll_joint")]
    bound = 2 * np.pi + 1e-6
    unreachable = ([1.8, 0.0, 0.6], [1.5, 0.5, 1.2], [0.1, 0.0, 0.3])
    ik = FetchIK()
    for p in unreachable:
        res = ik.solve(p, TOP_DOWN_QUAT)
        assert not res.converged and np.all(np.isfinite(res.joints))
        assert np.all(np.abs(res.joints[roll] - HOME_JOINTS[roll]) <= bound)
    ik.reset(HOME_JOINTS)
    worst, prev = 0.0, HOME_JOINTS.copy()
    vmax = np.array([VELOCITY_LIMITS[n] for n in ARM_JOINTS])
    for i in range(900):  # 15 s at 60 Hz, 5 s on each target, the hand turning back and forth
        q = quat_mul(quat_from_axis_angle([0.0, 0.0, 1.0], 0.6 * np.sin(i / 40)), TOP_DOWN_QUAT)
        r = ik.track(unreachable[i // 300], q, dt=1 / 60)
        assert np.all(np.isfinite(r.joints)) and not r.converged
        # the last target is within the reach sphere but too close to the body: the catch-up
        # speed for RECOVER_S after it comes, then the velocity limits again
        speed = RECOVER_SPEED if 600 <= i < 600 + RECOVER_S * 60 else 1.0
        assert np.all(np.abs(r.joints - prev) <= speed * vmax / 60 + 1e-9)
        worst, prev = max(worst, float(np.max(np.abs(r.joints[roll] - HOME_JOINTS[roll])))), r.joints
    assert worst <= bound
    for _ in range(300):  # back in reach: converges again
        r = ik.track([0.6, 0.1, 0.5], TOP_DOWN_QUAT, dt=1 / 60)
    assert r.converged
    # a warm start already beyond that range (a caller's joints) is followed from where it is:
    # never wound further, not pulled back towards home
    wound = HOME_JOINTS.copy()
    wound[6] += 3 * np.pi
    pose = FetchKinematics().fk(wound)
    ik.reset(wound)
    for _ in range(30):
        r = ik.track(pose.pos + [0.0, 0.01, 0.0], pose.quat, dt=1 / 60)
        assert r.joints[6] <= wound[6] + 1e-9
    assert r.converged and abs(r.joints[6] - wound[6]) < 0.2


def test_a_hand_that_keeps_spinning_unwinds_the_wrist_at_its_bound_and_tracks_again():
    # the target spins about the gripper's own axis for three turns: each time the wrist roll
    # reaches its bound (2 pi from home) the stream chooses the solution a turn back, unwinds at
    # the velocity limit (no jump) and tracks again; it is never held at the bound
    from ardemo.transforms import quat_from_axis_angle, quat_mul

    ik = FetchIK()
    kin = FetchKinematics()
    start = HOME_JOINTS.copy()
    start[6] += 1.5 * np.pi  # already 3/4 of a turn wound
    pose = kin.fk(start)
    ik.reset(start)
    vmax = np.array([VELOCITY_LIMITS[n] for n in ARM_JOINTS])
    rate, speed = 60.0, 1.0  # Hz, rad/s
    prev, stretches, run = start.copy(), [], 0
    n = int(3 * 2 * np.pi / speed * rate)
    for i in range(n):
        q = quat_mul(pose.quat, quat_from_axis_angle([1.0, 0.0, 0.0], speed * i / rate))
        r = ik.track(pose.pos, q, dt=1 / rate)
        assert np.all(np.abs(r.joints - prev) <= vmax / rate + 1e-9)
        assert abs(r.joints[6] - HOME_JOINTS[6]) <= 2 * np.pi + 1e-9
        prev = r.joints
        if not r.converged:
            run += 1
        elif run:
            stretches.append(run / rate)
            run = 0
    assert r.converged and run == 0
    # from 3/4 of a turn, three more turns hit the bound three times (at 1/4, 5/4 and 9/4 turns)
    assert len(stretches) == 3
    assert max(stretches) < 2 * np.pi / (vmax[6] - speed) + 0.5  # each: one turn back while the hand turns on
