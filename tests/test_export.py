"""`ardemo export`: ROS1 bag / MCAP read back by rosbags, mcap-ros1-support and (when installed)
Debian's rosbag; the robomimic and LeRobot files checked against the learning data they hold;
selection by verdicts; error paths. The consumers' own heavy readers (robomimic, ledataset,
lerobot-doctor) are exercised in test_export_interop.py."""

import csv
import io
import json
import os
import shutil
import subprocess
import sys

import h5py
import numpy as np
import pyarrow.parquet as pq
import pytest

from ardemo.dataset import Dataset
from ardemo.export import ExportError, export_dataset
from ardemo.export.common import episode_start_ns
from ardemo.learn import build_learning_data, spec_for
from ardemo.robot import ARM_JOINTS
from export_fixtures import make_datasets


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    return make_datasets(tmp_path_factory.mktemp("export"))


def ardemo(*args):
    env = {**os.environ, "COLUMNS": "200"}
    return subprocess.run([sys.executable, "-m", "ardemo", *map(str, args)], capture_output=True, text=True, env=env, timeout=600)


def xyzw(q_wxyz):
    return np.array([q_wxyz[1], q_wxyz[2], q_wxyz[3], q_wxyz[0]])


# ------------------------------------------------------------------ ROS1 bag and MCAP


@pytest.fixture(scope="module")
def bags(data, tmp_path_factory):
    out = tmp_path_factory.mktemp("bags") / "bags"
    with Dataset.open(data["raw"]) as ds:
        result = export_dataset(ds, "rosbag", out)
    return out, result


def stamp_ns(stamp):
    """A header stamp in ns: rosbags' Time (sec, nanosec) or genpy's (secs, nsecs)."""
    return stamp.sec * 10**9 + stamp.nanosec if hasattr(stamp, "sec") else stamp.secs * 10**9 + stamp.nsecs


def check_episode_stream(ep, msgs):
    """``msgs``: topic -> list of (log_time_ns, decoded message) from some reader."""
    n = len(ep)
    t_ns = episode_start_ns(ep) + np.round(ep.time * 1e9).astype(np.int64)
    js = msgs["/joint_states"]
    assert len(js) == n and len(msgs["/ardemo/ee_pose"]) == n and len(msgs["/ardemo/gripper"]) == n
    for i in (0, n // 2, n - 1):
        t, m = js[i]
        assert t == t_ns[i] and stamp_ns(m.header.stamp) == t_ns[i] and m.header.seq == i
        assert list(m.name)[:7] == list(ARM_JOINTS) and "torso_lift_joint" in m.name
        np.testing.assert_allclose(np.asarray(m.position)[:7], ep.joints[i], atol=1e-12)
        t, p = msgs["/ardemo/ee_pose"][i]
        assert t == t_ns[i] and p.header.frame_id == "base_link"
        np.testing.assert_allclose([p.pose.position.x, p.pose.position.y, p.pose.position.z], ep.ee_pos[i], atol=1e-12)
        o = p.pose.orientation
        np.testing.assert_allclose([o.x, o.y, o.z, o.w], xyzw(ep.ee_quat[i]), atol=1e-12)  # ROS order x, y, z, w
        assert msgs["/ardemo/gripper"][i][1].data == bool(ep.gripper[i])
    assert [m.data for _, m in msgs["/ardemo/gripper"]].count(True) == int(ep.gripper.sum())
    tracked = int(np.sum(ep.tracked & np.all(np.isfinite(ep.hand.reshape(n, -1)), axis=1)))
    hand = msgs["/ardemo/hand"]
    assert len(hand) == tracked > 0 and len(hand[0][1].poses) == ep.hand.shape[1] and hand[0][1].header.frame_id == "headset"
    info = json.loads(msgs["/ardemo/episode"][0][1].data)
    assert info["id"] == ep.id and info["task"] == "push" and info["scene"]["goal_pos"] == ep.scene["goal_pos"].tolist()


def test_rosbag_export_reads_back_with_rosbags(data, bags):
    from rosbags.highlevel import AnyReader

    out, result = bags
    ids = data["raw_ids"]
    # the rejected take is never exported; the others are (accepted and unreviewed)
    assert sorted(result.episodes) == sorted([ids[0], ids[2], ids[3]]) and result.skipped == "skipped 1 rejected"
    assert sorted(p.name for p in out.iterdir()) == sorted(f"{i}.bag" for i in result.episodes)
    with Dataset.open(data["raw"]) as ds:
        ep = ds.load(ids[2])
    with AnyReader([out / f"{ids[2]}.bag"]) as reader:
        assert {c.topic: c.msgtype for c in reader.connections}["/ardemo/ee_pose"] == "geometry_msgs/msg/PoseStamped"
        assert next(c for c in reader.connections if c.topic == "/ardemo/episode").ext.latching == 1
        msgs: dict = {}
        for conn, t, raw in reader.messages():
            msgs.setdefault(conn.topic, []).append((t, reader.deserialize(raw, conn.msgtype)))
    check_episode_stream(ep, msgs)


def test_mcap_export_reads_back_with_mcap_ros1(data, tmp_path):
    from mcap.reader import make_reader
    from mcap_ros1.decoder import DecoderFactory

    with Dataset.open(data["raw"]) as ds:
        result = export_dataset(ds, "mcap", tmp_path / "mcap", accepted_only=True)
        ep = ds.load(data["raw_ids"][0])
    assert result.episodes == [ep.id] and result.skipped == "skipped 1 rejected, 2 unreviewed"
    with open(result.files[0], "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])  # decodes with its own genpy, from the schema text
        assert reader.get_header().profile == "ros1"
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        assert json.loads(meta["ardemo.episode"]["json"])["id"] == ep.id
        msgs: dict = {}
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            assert schema.encoding == "ros1msg" and channel.message_encoding == "ros1"
            msgs.setdefault(channel.topic, []).append((message.log_time, decoded))
    check_episode_stream(ep, msgs)


@pytest.mark.skipif(shutil.which("rosbag") is None or shutil.which("rostopic") is None,
                    reason="Debian's ROS (rosbag, rostopic) is not installed; scripts/install_ros.sh installs it")
def test_debian_rosbag_reads_the_bag(data, bags):
    out, result = bags
    eid = result.episodes[0]
    path = out / f"{eid}.bag"
    r = subprocess.run(["rosbag", "info", "--yaml", str(path)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    with Dataset.open(data["raw"]) as ds:
        ep = ds.load(eid)
    text = r.stdout
    assert "sensor_msgs/JointState" in text and "3066dcd76a6cfaef579bd0f34173e9fd" in text  # Noetic's MD5
    assert f"messages: {result.samples[0]}" in text
    # rostopic deserializes every message with genpy from the definitions in the bag
    r = subprocess.run(["rostopic", "echo", "-b", str(path), "-p", "/ardemo/ee_pose"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    rows = list(csv.DictReader(io.StringIO(r.stdout)))
    assert len(rows) == len(ep)
    last = rows[-1]
    np.testing.assert_allclose([float(last[f"field.pose.position.{a}"]) for a in "xyz"], ep.ee_pos[-1], atol=1e-9)
    np.testing.assert_allclose([float(last[f"field.pose.orientation.{a}"]) for a in "xyzw"], xyzw(ep.ee_quat[-1]), atol=1e-9)
    assert int(last["%time"]) == episode_start_ns(ep) + round(ep.time[-1] * 1e9)


# ------------------------------------------------------------------ robomimic and LeRobot files


@pytest.fixture(scope="module")
def learning(data):
    """What the exports must hold: the learning data of the selected processed episodes."""
    with Dataset.open(data["processed"]) as ds:
        ids = ds.select().ids
        les, drops = build_learning_data(ds, ids, spec_for("push"))
    assert not drops and len(les) >= 2
    return les


@pytest.fixture(scope="module")
def robomimic_file(data, tmp_path_factory):
    path = tmp_path_factory.mktemp("rm") / "push.hdf5"
    r = ardemo("export", data["processed"], "--format", "robomimic", "--out", path)
    assert r.returncode == 0, r.stderr
    with Dataset.open(data["processed"]) as ds:
        skipped = ds.select().summary()
    assert skipped.startswith("skipped ") and skipped in r.stdout and str(path) in r.stdout.replace("\n", "")
    return path


def test_robomimic_file_holds_the_learning_data(robomimic_file, learning):
    spec = learning[0].spec
    with h5py.File(robomimic_file, "r") as f:
        data = f["data"]
        assert len(data) == len(learning) and data.attrs["total"] == sum(len(le) for le in learning)
        env_args = json.loads(data.attrs["env_args"])
        assert env_args["env_name"] == "ardemo/FetchJointPush-v0" and env_args["type"] == 2
        assert json.loads(data.attrs["ardemo_spec"]) == spec.to_dict()
        masks = {k: sorted(x.decode() for x in f[f"mask/{k}"][:]) for k in ("train", "valid")}
        assert sorted(masks["train"] + masks["valid"]) == sorted(data) and masks["valid"]
        for i, le in enumerate(learning):
            g = data[f"demo_{i}"]
            assert g.attrs["ardemo_episode"] == le.id and g.attrs["num_samples"] == len(le)
            np.testing.assert_array_equal(g["actions"][:], le.actions)
            for name, sl in spec.obs_slices().items():
                np.testing.assert_array_equal(g[f"obs/{name}"][:], le.obs[:, sl])
                np.testing.assert_array_equal(g[f"next_obs/{name}"][:-1], le.obs[1:, sl])
            assert g["states"].shape[0] == len(le) and g["dones"][-1] == 1 and g["dones"][:-1].sum() == 0
            rewards = g["rewards"][:]
            assert rewards[-1] == 1.0 and rewards[0] == 0.0  # the block ends at the goal, starts away from it


def test_lerobot_export_is_fixed_rate_with_consistent_meta(data, learning, tmp_path):
    with Dataset.open(data["processed"]) as ds:
        episodes = [ds.load(le.id) for le in learning]
        result = export_dataset(ds, "lerobot", tmp_path / "le", fps=20)
    # processed episodes have irregular sample times; the export is uniform at exactly 1/fps
    assert any(np.ptp(np.diff(ep.time)) > 0.05 for ep in episodes)
    root = result.path
    info = json.loads((root / "meta/info.json").read_text())
    assert info["codebase_version"] == "v3.0" and info["fps"] == 20 and info["total_episodes"] == len(learning)
    frames = pq.read_table(root / "data/chunk-000/file-000.parquet").to_pydict()
    assert info["total_frames"] == len(frames["index"]) == sum(result.samples)
    assert frames["index"] == list(range(len(frames["index"])))
    ts, fi, ei = (np.array(frames[k]) for k in ("timestamp", "frame_index", "episode_index"))
    np.testing.assert_allclose(ts, fi / 20.0, atol=1e-6)
    eps = pq.read_table(root / "meta/episodes/chunk-000/file-000.parquet").to_pydict()
    for e, (a, b, n) in enumerate(zip(eps["dataset_from_index"], eps["dataset_to_index"], eps["length"])):
        assert b - a == n and set(ei[a:b]) == {e} and fi[a] == 0
    # the 20 fps replay spans the same motion as the 25 Hz one
    assert abs(eps["length"][0] / 20.0 - len(learning[0]) / 25.0) <= 0.1
    state = np.array(frames["observation.state"])
    stats = json.loads((root / "meta/stats.json").read_text())
    np.testing.assert_allclose(stats["observation.state"]["mean"], state.mean(axis=0), rtol=1e-5, atol=1e-6)
    assert len(info["features"]["observation.state"]["names"]) == state.shape[1] == spec_for("push").obs_dim
    side = json.loads((root / "meta/ardemo.json").read_text())
    assert [e["id"] for e in side["episodes"]] == [le.id for le in learning]


# ------------------------------------------------------------------ errors a user will hit


def test_export_errors_are_one_sentence(data, tmp_path):
    existing = tmp_path / "taken"
    existing.mkdir()
    (existing / "mine.txt").write_text("keep")
    r = ardemo("export", data["raw"], "--format", "mcap", "--out", existing)
    assert r.returncode == 1 and "already exists" in r.stderr and "Traceback" not in r.stderr
    assert (existing / "mine.txt").read_text() == "keep"
    r = ardemo("export", data["raw"], "--format", "csv", "--out", tmp_path / "x")
    assert r.returncode != 0 and "robomimic" in r.stderr and not (tmp_path / "x").exists()
    r = ardemo("export", data["raw"], "--format", "rosbag", "--out", data["raw"] / "bags")
    assert r.returncode == 1 and "inside the dataset" in r.stderr
    with Dataset.open(data["processed"]) as ds:
        with pytest.raises(ExportError, match="no reach3 episodes|no episodes"):
            export_dataset(ds, "robomimic", tmp_path / "r.hdf5", task="reach3")
        with pytest.raises(ExportError, match="--fps"):
            export_dataset(ds, "rosbag", tmp_path / "b", fps=30)
    assert not (tmp_path / "r.hdf5").exists() and not (tmp_path / "b").exists()


def test_mixed_tasks_need_a_task_for_learning_formats(tmp_path):
    from ardemo.sim.scripted import scripted_episode

    ds = Dataset.create(tmp_path / "mixed")
    for task in ("reach3", "push"):
        ds.write_episode(scripted_episode(task))
    with pytest.raises(ExportError, match="--task"):
        export_dataset(ds, "lerobot", tmp_path / "le")
    assert not (tmp_path / "le").exists()
    result = export_dataset(ds, "lerobot", tmp_path / "le", task="reach3")
    assert result.episodes == ds.ids(task="reach3") and json.loads((tmp_path / "le/meta/info.json").read_text())["total_episodes"] == 1
    result = export_dataset(ds, "rosbag", tmp_path / "bags")  # ROS bags take any mix
    assert len(result.files) == 2
    ds.close()


def test_processed_bag_marks_the_key_data_points(data, tmp_path):
    from rosbags.highlevel import AnyReader

    with Dataset.open(data["processed"]) as ds:
        result = export_dataset(ds, "rosbag", tmp_path / "bags")
        ep = ds.load(result.episodes[0])
    assert ep.keys is not None and len(ep.keys) > 2
    with AnyReader([result.files[0]]) as reader:
        keys = [(t, reader.deserialize(raw, c.msgtype).data) for c, t, raw in reader.messages() if c.topic == "/ardemo/key"]
        times = [t for c, t, _ in reader.messages() if c.topic == "/joint_states"]
    assert [k for _, k in keys] == ep.key_kind.tolist() and {2, 3} <= {k for _, k in keys}  # a grasp and a release
    assert [t for t, _ in keys] == [times[i] for i in ep.keys]


def test_message_times_come_from_created_exactly():
    from ardemo.dataset import EpisodeMeta
    from ardemo.sim.scripted import scripted_episode

    ep = scripted_episode("push")
    ep.meta = EpisodeMeta(**{**ep.meta.__dict__, "created": "2026-12-16T09:14:53.250000+01:00"})
    assert episode_start_ns(ep) == 1797408893_250000000  # 08:14:53.25 UTC, no float rounding
    ep.meta.created = "yesterday"
    with pytest.raises(ExportError, match="created"):
        episode_start_ns(ep)


def test_damaged_episode_is_dropped_and_a_failed_export_leaves_nothing(data, tmp_path):
    with Dataset.open(data["raw"]) as ds:
        eid = data["raw_ids"][0]  # the accepted take
        path = ds.episode_path(eid)
        good = path.read_bytes()
        path.write_bytes(good[: len(good) // 3])  # damaged after the catalog saw it
        try:
            result = export_dataset(ds, "rosbag", tmp_path / "bags")
            assert eid in result.dropped and "truncated" in result.dropped[eid] and len(result.episodes) == 2
            assert sorted(p.stem for p in (tmp_path / "bags").iterdir()) == sorted(result.episodes)
            # --accepted-only leaves only the damaged take: an error, and nothing half-written
            with pytest.raises(ExportError, match="could be read"):
                export_dataset(ds, "mcap", tmp_path / "mcap", accepted_only=True)
            assert not (tmp_path / "mcap").exists()
            (tmp_path / "empty").mkdir()
            with pytest.raises(ExportError):
                export_dataset(ds, "robomimic", tmp_path / "empty" / "x.hdf5", accepted_only=True)
            with pytest.raises(ExportError):
                export_dataset(ds, "lerobot", tmp_path / "empty", accepted_only=True)
            assert (tmp_path / "empty").is_dir() and not any((tmp_path / "empty").iterdir())
        finally:
            path.write_bytes(good)
