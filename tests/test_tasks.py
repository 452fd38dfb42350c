"""Tasks: stock-table constants, seeded reachable scene sampling, plans, success criteria."""

import xml.etree.ElementTree as ET

import numpy as np
import pytest

from ardemo.errors import TaskError
from ardemo.robot import HOME_JOINTS, TOP_DOWN_QUAT, FetchIK, FetchKinematics
from ardemo.robot.assets import fetch_xml_dir
from ardemo.robot.fetch import BASE_POS_IN_STOCK_WORLD, velocity_limits_array
from ardemo.tasks import TASK_NAMES, KIND_ARRIVAL, KIND_GRASP, KIND_RELEASE, KIND_START, get_task
from ardemo.tasks import table
from ardemo.tasks.definitions import AIR_GOAL_MAX_HEIGHT, MIN_GOAL_DISTANCE, MIN_WAYPOINT_SPACING, REACH_MIN_CLEARANCE


@pytest.fixture(scope="module")
def ik():
    return FetchIK()


@pytest.fixture(scope="module")
def scenes(ik):
    """A few sampled scenes per task (seeded), shared by the tests below."""
    out = {}
    for name in TASK_NAMES:
        task = get_task(name, ik=ik)
        rng = np.random.default_rng(1234)
        out[name] = [task.sample_scene(rng) for _ in range(6)]
    return out


def test_task_names_and_unknown_task():
    assert TASK_NAMES == ("reach3", "push", "pick_place")
    for name in TASK_NAMES:
        assert get_task(name).name == name
    with pytest.raises(TaskError) as exc:
        get_task("stack")
    assert "reach3, push, pick_place" in str(exc.value)


def test_table_constants_match_the_stock_mjcf_in_both_frames():
    root = ET.parse(fetch_xml_dir() / "pick_and_place.xml").getroot()
    body = root.find(".//body[@name='table0']")
    assert np.allclose([float(v) for v in body.get("pos").split()], table.TABLE_POS_WORLD)
    assert np.allclose([float(v) for v in body.find("geom").get("size").split()], table.TABLE_HALF_SIZE)
    block = root.find(".//geom[@name='object0']")
    assert float(block.get("mass")) == table.BLOCK_MASS
    assert np.allclose([float(v) for v in block.get("size").split()], table.BLOCK_HALF)
    assert table.TABLE_TOP_Z == pytest.approx(0.4)
    assert np.allclose(table.TABLE_POS_BASE, [0.6081, 0.0059, 0.2])
    assert table.TABLE_X_RANGE_BASE == pytest.approx((0.3581, 0.8581))
    p = np.array([1.25, 0.53, 0.42])
    assert np.allclose(table.base_to_world(table.world_to_base(p)), p)
    assert np.allclose(table.world_to_base(p), p - BASE_POS_IN_STOCK_WORLD)


def test_stock_env_reset_matches_the_constants():
    gym = pytest.importorskip("gymnasium")
    import gymnasium_robotics

    gym.register_envs(gymnasium_robotics)
    for env_id, grip in (("FetchPickAndPlace-v4", table.INITIAL_GRIP_WORLD), ("FetchPush-v4", table.INITIAL_GRIP_PUSH_WORLD)):
        env = gym.make(env_id)
        env.reset(seed=0)
        u = env.unwrapped
        assert np.allclose(u.initial_gripper_xpos, grip, atol=2e-4), env_id
        assert u.height_offset == pytest.approx(table.BLOCK_Z, abs=1e-5)
        assert u.obj_range == table.OBJ_RANGE and u.target_range == table.TARGET_RANGE
        assert u.distance_threshold == table.DISTANCE_THRESHOLD
        env.close()


def test_start_pose_and_paddle_come_from_the_robot_model():
    kin = FetchKinematics()
    assert np.linalg.norm(kin.fk(HOME_JOINTS).pos - table.START_GRIP_POS) < 5e-4
    m = kin.model
    for name in ("robot0:r_gripper_finger_link", "robot0:l_gripper_finger_link"):
        g = m.geom(name)
        # gripper z (finger width) -> base x, gripper y (thickness) -> base y when pointing down
        assert m.geom_size[g.id][2] == pytest.approx(table.PADDLE_HALF_X)
    # the outer face of a closed finger: body offset 0.0159, geom offset -0.008, half 0.007
    assert table.PADDLE_HALF_Y == pytest.approx(0.0149)
    assert table.paddle_half_extent([1.0, 0.0]) == pytest.approx(0.0135)
    assert table.paddle_half_extent([0.0, -2.0]) == pytest.approx(0.0149)


def test_scene_sampling_is_seeded():
    for name in TASK_NAMES:
        task = get_task(name)
        a = task.sample_scene(np.random.default_rng(7))
        b = task.sample_scene(np.random.default_rng(7))
        c = task.sample_scene(np.random.default_rng(8))
        assert a.keys() == b.keys() == set(task.scene_keys)
        for k in a:
            np.testing.assert_array_equal(a[k], b[k])
        key = "waypoints" if name == "reach3" else "block_pos"
        assert not np.allclose(a[key], c[key])


def test_scenes_lie_in_the_stock_ranges_on_the_table(scenes):
    grip = table.INITIAL_GRIP_BASE
    for sc in scenes["reach3"]:
        w = sc["waypoints"]
        assert w.shape == (3, 3)
        assert np.all(np.abs(w - grip) <= table.TARGET_RANGE + 1e-12)
        assert np.all(w[:, 2] >= table.TABLE_TOP_Z + REACH_MIN_CLEARANCE)
        assert table.on_table(w)
        pts = np.vstack([table.START_GRIP_POS, w])
        assert np.all(np.linalg.norm(np.diff(pts, axis=0), axis=1) >= MIN_WAYPOINT_SPACING)
    for name, center in (("push", table.INITIAL_GRIP_PUSH_BASE), ("pick_place", table.INITIAL_GRIP_BASE)):
        for sc in scenes[name]:
            b, g = sc["block_pos"], sc["goal_pos"]
            assert b[2] == pytest.approx(table.BLOCK_Z)
            np.testing.assert_array_equal(sc["block_quat"], [1.0, 0.0, 0.0, 0.0])
            assert np.all(np.abs(b[:2] - center[:2]) <= table.OBJ_RANGE)
            assert np.linalg.norm(b[:2] - center[:2]) >= table.MIN_BLOCK_FROM_GRIP
            assert np.all(np.abs(g[:2] - center[:2]) <= table.TARGET_RANGE)
            assert table.on_table(np.array([b, g]), margin=0.03)
            if name == "push":
                assert g[2] == pytest.approx(table.BLOCK_Z)
                assert np.linalg.norm(g[:2] - b[:2]) >= MIN_GOAL_DISTANCE
            else:
                assert table.BLOCK_Z - 1e-12 <= g[2] <= table.BLOCK_Z + AIR_GOAL_MAX_HEIGHT
                assert np.linalg.norm(g - b) >= MIN_GOAL_DISTANCE


def test_pick_place_goals_are_on_the_table_by_default_and_in_the_air_on_request(ik):
    rng = np.random.default_rng(99)
    default = get_task("pick_place", ik=ik)
    heights = np.array([default.sample_scene(rng)["goal_pos"][2] - table.BLOCK_Z for _ in range(8)])
    assert np.all(heights == 0.0)
    stock = get_task("pick_place", ik=ik, air_goal_probability=table.AIR_GOAL_PROBABILITY)
    heights = np.array([stock.sample_scene(rng)["goal_pos"][2] - table.BLOCK_Z for _ in range(16)])
    in_air = heights > 1e-9
    assert 2 <= in_air.sum() <= 14
    assert np.all(heights[~in_air] == 0.0)


def test_every_sampled_target_converges_in_a_fresh_ik(scenes):
    fresh = FetchIK()
    for name, scs in scenes.items():
        task = get_task(name)
        for sc in scs:
            for kf in task.plan(sc):
                res = fresh.solve(kf.pos, TOP_DOWN_QUAT)
                assert res.converged, (name, kf.name, kf.pos, res.pos_error)


def test_unreachable_scenes_are_refused(ik):
    task = get_task("pick_place", ik=ik)
    far = {"block_pos": [0.95, 0.0, table.BLOCK_Z], "block_quat": [1, 0, 0, 0], "goal_pos": [0.6, 0.0, table.BLOCK_Z]}
    assert not task.is_reachable(far)
    ok = {"block_pos": [0.6, 0.1, table.BLOCK_Z], "block_quat": [1, 0, 0, 0], "goal_pos": [0.6, -0.1, table.BLOCK_Z]}
    assert task.is_reachable(ok)


def test_reach3_plan():
    task = get_task("reach3")
    w = np.array([[0.6, 0.1, 0.5], [0.7, 0.0, 0.6], [0.55, -0.1, 0.47]])
    plan = task.plan({"waypoints": w})
    assert [k.kind for k in plan] == [KIND_START] + [KIND_ARRIVAL] * 3
    np.testing.assert_array_equal(np.array([k.pos for k in plan[1:]]), w)
    assert all(k.gripper == 0 for k in plan)
    assert all(np.allclose(k.quat, TOP_DOWN_QUAT) for k in plan)


def test_push_plan_pushes_the_block_centre_onto_the_goal_face_on():
    task = get_task("push")
    b = np.array([0.62, 0.08, table.BLOCK_Z])
    g = np.array([0.70, -0.05, table.BLOCK_Z])
    plan = task.plan({"block_pos": b, "block_quat": [1, 0, 0, 0], "goal_pos": g})
    A, G, R = KIND_ARRIVAL, KIND_GRASP, KIND_RELEASE
    assert [k.kind for k in plan] == [KIND_START, G, A, A, A, A, A, A, A, R]
    assert [k.gripper for k in plan] == [0, 1, 1, 1, 1, 1, 1, 1, 1, 0]  # closed from the first pinch to the release
    np.testing.assert_array_equal(plan[1].pos, plan[0].pos)  # pinch at the start
    legs = task.push_legs({"block_pos": b, "block_quat": [1, 0, 0, 0], "goal_pos": g})
    # the longer leg (y, 13 cm) first, then x (8 cm); each along a face of the axis-aligned block
    assert [tuple(u) for _, u, _ in legs] == [(0.0, -1.0, 0.0), (1.0, 0.0, 0.0)]
    block = b.copy()
    for i, (start, u, contact) in enumerate(legs):
        above, pre, end, lift = (k.pos for k in plan[2 + 4 * i : 6 + 4 * i])
        np.testing.assert_allclose(start, block)
        assert pre[2] == pytest.approx(table.BLOCK_Z) and end[2] == pytest.approx(table.BLOCK_Z)
        assert np.allclose(above[:2], pre[:2]) and above[2] > pre[2] + 0.05
        # behind the block on the push line
        assert np.linalg.norm(np.cross(pre - block, u)) < 1e-12 and (pre - block) @ u < -(table.BLOCK_HALF + 0.013)
        axis = int(np.argmax(np.abs(u)))
        block[axis] = g[axis]
        # stops where the paddle's front face holds the block's centre on the leg's target
        assert (block - end) @ u == pytest.approx(table.BLOCK_HALF + table.paddle_half_extent(u[:2]))
        assert np.linalg.norm(np.cross(end - block, u)) < 1e-12
        assert np.allclose(lift[:2], end[:2]) and lift[2] > end[2]
        assert plan[4 + 4 * i].straight
    np.testing.assert_allclose(block, g)  # after the last leg the block's centre is on the goal


def test_push_plan_skips_a_negligible_leg():
    task = get_task("push")
    b = np.array([0.62, 0.08, table.BLOCK_Z])
    plan = task.plan({"block_pos": b, "block_quat": [1, 0, 0, 0], "goal_pos": b + [0.12, 0.01, 0.0]})
    assert len(task.push_legs({"block_pos": b, "block_quat": [1, 0, 0, 0], "goal_pos": b + [0.12, 0.01, 0.0]})) == 1
    assert [k.name for k in plan] == ["start", "pinch", "above_pre_push", "pre_push", "push_end", "lift_release"]


def test_pick_place_plan():
    task = get_task("pick_place")
    b = np.array([0.6, 0.1, table.BLOCK_Z])
    g = np.array([0.7, -0.1, table.BLOCK_Z + 0.2])
    plan = task.plan({"block_pos": b, "block_quat": [1, 0, 0, 0], "goal_pos": g})
    assert [k.name for k in plan] == ["start", "above_block", "grasp", "lift", "above_goal", "release", "retreat"]
    assert [k.kind for k in plan] == [KIND_START, KIND_ARRIVAL, KIND_GRASP, KIND_ARRIVAL, KIND_ARRIVAL, KIND_RELEASE, KIND_ARRIVAL]
    assert [k.gripper for k in plan] == [0, 0, 1, 1, 1, 0, 0]
    np.testing.assert_array_equal(plan[2].pos, b)  # grasp at the block's centre height
    np.testing.assert_array_equal(plan[5].pos, g)
    assert plan[1].pos[2] > b[2] and plan[4].pos[2] > g[2] and plan[6].pos[2] > g[2]


def test_reach3_success_on_crafted_paths():
    task = get_task("reach3")
    w = np.array([[0.6, 0.1, 0.5], [0.7, 0.0, 0.6], [0.55, -0.1, 0.47]])
    sc = {"waypoints": w}
    start = table.START_GRIP_POS

    def through(points, n=50):
        pts = [start] + list(points)
        return np.vstack([np.linspace(a, b, n) for a, b in zip(pts[:-1], pts[1:])])

    assert task.success_from_ee_path(through(w), sc)
    d = task.waypoint_detail(through(w), sc)
    assert d.reached == (True, True, True) and d.index[0] < d.index[1] < d.index[2]
    assert max(d.min_distance) < 1e-9
    # wrong order: 1, 3, 2 -> the third is not visited after the second
    d = task.waypoint_detail(through(w[[0, 2, 1]]), sc)
    assert d.reached == (True, True, False) and not d.success
    # passing 1.9 cm beside each waypoint counts, 2.1 cm does not
    side = np.array([0.0, 0.0, 1.0])
    assert task.success_from_ee_path(through(w + 0.019 * side), sc)
    d = task.waypoint_detail(through(w + 0.021 * side), sc)
    assert d.reached == (False, False, False)
    assert d.min_distance[0] == pytest.approx(0.021, abs=1e-9) and np.isinf(d.min_distance[1])
    # never going to the last one
    d = task.waypoint_detail(through(w[:2]), sc)
    assert d.reached == (True, True, False) and d.n_reached == 2
    with pytest.raises(TaskError):
        task.success_from_ee_path(np.zeros((5, 2)), sc)
    with pytest.raises(TaskError):
        task.success_from_block([0.6, 0.0, 0.42], sc)


def test_block_success_and_final_distance():
    for name in ("push", "pick_place"):
        task = get_task(name)
        g = np.array([0.7, 0.0, table.BLOCK_Z])
        sc = {"block_pos": [0.6, 0.1, table.BLOCK_Z], "block_quat": [1, 0, 0, 0], "goal_pos": g}
        assert task.success_from_block(g + [0.049, 0.0, 0.0], sc)
        assert not task.success_from_block(g + [0.0, 0.051, 0.0], sc)
        assert not task.success_from_block(g + [0.03, 0.03, 0.03], sc)  # 5.2 cm in 3-D
        assert task.final_distance(g + [0.03, 0.04, 0.0], sc) == pytest.approx(0.05)
        with pytest.raises(TaskError):
            task.success_from_ee_path(np.zeros((3, 3)), sc)
        with pytest.raises(TaskError):
            task.final_distance([np.nan, 0, 0], sc)


def test_invalid_scenes_raise_task_errors():
    push = get_task("push")
    with pytest.raises(TaskError, match="lacks 'goal_pos'"):
        push.plan({"block_pos": [0.6, 0, 0.42], "block_quat": [1, 0, 0, 0]})
    with pytest.raises(TaskError, match="shape"):
        push.plan({"block_pos": [0.6, 0], "block_quat": [1, 0, 0, 0], "goal_pos": [0.7, 0, 0.42]})
    with pytest.raises(TaskError, match="NaN"):
        get_task("reach3").plan({"waypoints": np.full((3, 3), np.nan)})
    with pytest.raises(TaskError, match="coincides"):
        push.plan({"block_pos": [0.6, 0, 0.42], "block_quat": [1, 0, 0, 0], "goal_pos": [0.6, 0, 0.42]})


def test_min_segment_durations_keep_the_stream_within_joint_velocity_limits(ik):
    """A move timed at its minimum duration is followed by the real stream IK without hitting the
    velocity limits; the same move twice as fast is not."""
    task = get_task("pick_place", ik=ik)
    sc = {"block_pos": [0.80, -0.06, table.BLOCK_Z], "block_quat": [1, 0, 0, 0], "goal_pos": [0.53, 0.02, table.BLOCK_Z]}
    plan = task.plan(sc)
    T = task.min_segment_durations(plan)
    assert len(T) == len(plan) - 1 and all(t >= 0.0 for t in T)
    i = [k.name for k in plan].index("above_goal")  # the long radial move back towards the robot
    a, b, Ti = plan[i - 1].pos, plan[i].pos, T[i - 1]
    assert Ti > 1.875 * np.linalg.norm(b - a) / 0.6  # slower than a brisk human reach

    def run(duration):
        stream = FetchIK()
        stream.reset(ik.solve(a, TOP_DOWN_QUAT).joints)
        n = int(round(duration * 60))
        tau = np.arange(1, n + 1) / n
        s = tau**3 * (10 - 15 * tau + 6 * tau**2)
        q_prev, worst = stream.last_joints, 0.0
        for si in s:
            r = stream.track(a + si * (b - a), TOP_DOWN_QUAT, dt=1 / 60)
            worst = max(worst, float(np.max(np.abs(r.joints - q_prev) * 60 / velocity_limits_array())))
            q_prev = r.joints
        return worst

    assert run(Ti) < 0.85
    assert run(0.5 * Ti) > 0.99
