"""The exports read by their consumers' OWN code, in the separate venv .venv-interop
(scripts/install_interop.sh; scripts/test.sh creates it): robomimic 0.3.0's SequenceDataset and a
2-epoch BC run of its train script, ledataset's LeRobotDataset, and lerobot-doctor. The data is
exported by ardemo in the test; the readers run as subprocesses of that venv's Python."""

import json
import os
import subprocess
from pathlib import Path

import h5py
import numpy as np
import pyarrow.parquet as pq
import pytest

from ardemo.dataset import Dataset
from ardemo.export import export_dataset
from export_fixtures import make_datasets

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]
INTEROP = ROOT / ".venv-interop"
SCRIPTS = Path(__file__).resolve().parent / "interop"


@pytest.fixture(scope="module")
def interop_python():
    py = INTEROP / "bin" / "python"
    if not (INTEROP / ".ardemo-interop-installed").exists() or not py.exists():
        pytest.fail(f"the export readers' venv {INTEROP} is missing: run bash scripts/install_interop.sh")
    return py


def run(cmd, tmp_path, timeout=300):
    """Run ``cmd`` offline, with Hugging Face caches under ``tmp_path`` (nothing in the home folder)."""
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "HF_DATASETS_OFFLINE": "1", "PYTHONWARNINGS": "ignore", "COLUMNS": "200",
           "HF_HOME": str(tmp_path / "hf-home")}
    env.pop("VIRTUAL_ENV", None)
    env.pop("PYTHONPATH", None)
    return subprocess.run([str(c) for c in cmd], capture_output=True, text=True, timeout=timeout, env=env)


@pytest.fixture(scope="module")
def processed(tmp_path_factory):
    return make_datasets(tmp_path_factory.mktemp("interop"))["processed"]


def test_robomimic_reads_and_trains_on_the_export(interop_python, processed, tmp_path):
    path = tmp_path / "push.hdf5"
    with Dataset.open(processed) as ds:
        result = export_dataset(ds, "robomimic", path)
    with h5py.File(path, "r") as f:
        keys = sorted(f["data/demo_0/obs"])
        masks = {k: [x.decode() for x in f[f"mask/{k}"][:]] for k in ("train", "valid")}
        demo = {d: (f[f"data/{d}/actions"][:], {k: f[f"data/{d}/obs/{k}"][:] for k in keys}) for d in f["data"]}
    r = run([interop_python, SCRIPTS / "check_robomimic.py", path, tmp_path / "runs", *keys], tmp_path)
    line = next((ln for ln in r.stdout.splitlines() if ln.startswith("ARDEMO_READ ")), None)
    assert line is not None, r.stdout[-3000:] + r.stderr[-3000:]
    read = json.loads(line[len("ARDEMO_READ "):])
    for filt in ("train", "valid"):
        got = read[filt]
        # filter_by_attribute picked exactly the demos of that mask, with their lengths
        assert got["demos"] == masks[filt] and got["len"] == sum(got["num_samples"].values())
        assert all(got["num_samples"][d] == len(demo[d][0]) for d in got["demos"])
        actions, obs = demo[got["demos"][0]]
        assert got["actions_shape"] == [10, 8]
        np.testing.assert_allclose(got["first_actions"], actions[:10], atol=1e-12)
        for k in keys:
            np.testing.assert_allclose(got["first_obs"][k], obs[k][0], atol=1e-12)
            np.testing.assert_allclose(got["first_next_obs"][k], obs[k][1], atol=1e-12)
    assert sum(len(read[f]["demos"]) for f in read) == len(result.episodes)
    # robomimic's train.py catches its own exceptions and still exits 0: read what it printed
    assert "finished run successfully!" in r.stdout, r.stdout[-4000:] + r.stderr[-2000:]
    assert "Train Epoch 2" in r.stdout and "Validation Epoch 2" in r.stdout
    losses = [float(ln.split(":")[1].strip(" ,")) for ln in r.stdout.splitlines() if ln.strip().startswith('"Loss"')]
    assert len(losses) >= 2 and all(np.isfinite(losses))
    assert list((tmp_path / "runs").rglob("model_epoch_2.pth")), "robomimic saved no checkpoint"


def test_lerobot_loader_and_doctor_accept_the_export(interop_python, processed, tmp_path):
    root = tmp_path / "push-lerobot"
    with Dataset.open(processed) as ds:
        result = export_dataset(ds, "lerobot", root)
    frames = pq.read_table(root / "data/chunk-000/file-000.parquet").to_pydict()
    r = run([interop_python, SCRIPTS / "read_lerobot.py", root], tmp_path)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    got = json.loads(r.stdout.strip().splitlines()[-1])
    assert got["len"] == len(frames["index"]) == sum(result.samples)
    assert got["num_episodes"] == len(result.episodes) and got["fps"] == 25
    assert got["episode_lengths"] == result.samples
    assert {"observation.state", "action", "timestamp", "frame_index", "episode_index", "index", "task_index"} <= set(got["features"])
    assert got["task"] == "push the block on the table to the goal"
    np.testing.assert_allclose(got["first_state"], frames["observation.state"][0], rtol=0, atol=0)
    # the 3-frame action chunk is frames 0, 1, 2 of episode 0
    np.testing.assert_allclose(got["first_action"], np.array(frames["action"][:3]), rtol=0, atol=0)
    assert got["state_shape"] == [len(got["state_names"])] and got["action_shape"] == [3, 8]
    assert got["second_episode_first"] == {"episode_index": 1, "frame_index": 0, "index": result.samples[0]}
    assert got["last_episode_index"] == len(result.episodes) - 1 and got["last_frame_index"] == result.samples[-1] - 1
    assert abs(got["last_timestamp"] - (result.samples[-1] - 1) / 25) < 1e-5

    doctor = INTEROP / "bin" / "lerobot-doctor"
    r = run([doctor, "check", "--json", root], tmp_path)
    report = json.loads(r.stdout[r.stdout.index("{"):])
    failed = [c["name"] for c in report["checks"] if c["severity"] == "FAIL"]
    assert not failed, json.dumps(report, indent=1)[:4000]
    assert report["codebase_version"] == "v3.0" and report["total_frames"] == sum(result.samples)
    assert {c["name"]: c["severity"] for c in report["checks"]}["Temporal Consistency"] == "PASS"


def test_torchvision_shim_is_what_makes_torchvision_import(interop_python, tmp_path):
    """The CUDA-built torchvision under the CPU torch: the .pth shim declares the missing operator
    schemas, so the import (and transforms) work; the ops themselves still fail loudly."""
    code = (
        "import json, torch, torchvision, _ardemo_torchvision_shim as s\n"
        "from torchvision.transforms import v2\n"
        "x = v2.Resize((4, 4))(torch.zeros(3, 8, 8))\n"
        "try:\n    torchvision.ops.nms(torch.zeros(1, 4), torch.zeros(1), 0.5); nms = 'ran'\n"
        "except Exception as e:\n    nms = type(e).__name__\n"
        "print(json.dumps({'declared': s.declared, 'torch': torch.__version__, 'shape': list(x.shape), 'nms': nms}))\n"
    )
    r = run([interop_python, "-c", code], tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    got = json.loads(r.stdout.strip().splitlines()[-1])
    assert got["torch"].startswith("2.13.0") and got["shape"] == [3, 4, 4]
    assert got["declared"] is True and got["nms"] != "ran"

