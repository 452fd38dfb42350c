"""The `ardemo` command as a user runs it: real subprocesses, real files, every error path."""

import os
import subprocess
import sys

import h5py
import pytest

from ardemo.dataset import Dataset


def ardemo(*args, cwd=None):
    env = {**os.environ, "COLUMNS": "200"}
    return subprocess.run([sys.executable, "-m", "ardemo", *map(str, args)], capture_output=True, text=True, cwd=cwd, env=env, timeout=600)


def assert_one_sentence_error(r):
    assert r.returncode != 0
    assert "Traceback" not in r.stderr and "Traceback" not in r.stdout
    return r.stderr + r.stdout


@pytest.fixture(scope="module")
def small_dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("cli") / "ds"
    r = ardemo("synth", "--task", "reach3", "--n", "2", "--out", out, "--seed", "1")
    assert r.returncode == 0, r.stderr
    r = ardemo("synth", "--task", "pick_place", "--n", "1", "--out", out, "--seed", "1")
    assert r.returncode == 0, r.stderr
    return out


def test_synth_creates_then_appends_and_info_lists_it(small_dataset):
    ds = Dataset.open(small_dataset)
    assert len(ds.ids(task="reach3")) == 2 and len(ds.ids(task="pick_place")) == 1
    r = ardemo("info", small_dataset)
    assert r.returncode == 0, r.stderr
    assert r.stdout.count("reach3-") == 2 and r.stdout.count("pick_place-") == 1


def test_unknown_task(tmp_path):
    text = assert_one_sentence_error(ardemo("synth", "--task", "juggle", "--n", "1", "--out", tmp_path / "x"))
    assert "juggle" in text and "reach3" in text
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize("n", ["0", "-3"])
def test_non_positive_n(tmp_path, n):
    text = assert_one_sentence_error(ardemo("synth", "--task", "push", "--n", n, "--out", tmp_path / "x"))
    assert "positive" in text


def test_output_path_that_is_not_a_dataset(tmp_path):
    (tmp_path / "file.txt").write_text("hello")
    text = assert_one_sentence_error(ardemo("synth", "--task", "push", "--n", "1", "--out", tmp_path / "file.txt"))
    assert "file.txt" in text
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.md").write_text("mine")
    text = assert_one_sentence_error(ardemo("synth", "--task", "push", "--n", "1", "--out", other))
    assert "not" in text and (other / "notes.md").read_text() == "mine"


def test_info_on_missing_dataset(tmp_path):
    text = assert_one_sentence_error(ardemo("info", tmp_path / "nope"))
    assert "nope" in text


def test_corrupt_and_truncated_episode_files(small_dataset, tmp_path):
    import shutil

    copy = tmp_path / "copy"
    shutil.copytree(small_dataset, copy)
    ds = Dataset.open(copy)
    victim = copy / "episodes" / f"{ds.ids()[0]}.h5"
    data = victim.read_bytes()
    victim.write_bytes(data[: len(data) // 3])  # truncated
    r = ardemo("info", copy)
    # the dataset still opens and lists the good episodes; the broken file is named, exit 1
    text = assert_one_sentence_error(r)
    assert victim.name in text and "truncated" in text
    assert r.stdout.count("reach3-") + r.stdout.count("pick_place-") == 2
    garbage = copy / "episodes" / "garbage.h5"
    garbage.write_bytes(b"not an hdf5 file at all" * 10)
    with pytest.raises(Exception) as exc:
        from ardemo.dataset import read_episode

        read_episode(garbage)
    assert "garbage.h5" in str(exc.value)
    with h5py.File(tmp_path / "alien.h5", "w") as f:
        f["x"] = [1, 2, 3]
    with pytest.raises(Exception) as exc:
        from ardemo.dataset import read_episode

        read_episode(tmp_path / "alien.h5")
    assert "alien.h5" in str(exc.value)


@pytest.mark.slow
def test_quickstart_runs_the_whole_pipeline(tmp_path):
    out = tmp_path / "qs"
    r = ardemo("quickstart", "--out", out, "--n", "1", "--no-video")
    assert r.returncode == 0, r.stderr
    raw, processed = Dataset.open(out / "raw"), Dataset.open(out / "processed")
    assert len(raw) == 3 and len(processed) == 3
    assert {row.parent for row in processed.catalog()} == set(raw.ids())
    assert (out / "demonstrations.png").stat().st_size > 50_000
    assert "replay as delta joints" in r.stdout and str(out / "demonstrations.png") in r.stdout.replace("\n", "")
    assert "BC (bc-gmm) trained on the processed demonstrations" in r.stdout and (out / "bc-run" / "config.json").exists()
    # a second run reuses the folder; a folder that is not a dataset is never deleted
    (out / "raw" / "dataset.json").write_text("{}")
    text = assert_one_sentence_error(ardemo("quickstart", "--out", out, "--n", "1", "--no-video"))
    assert "raw" in text
