"""robomimic HDF5 (the layout robomimic 0.3's ``SequenceDataset`` and ``train.py`` read).

::

    data                    attrs: total (steps over all demos), env_args (JSON), ardemo_spec (JSON)
      demo_<i>              attrs: num_samples, ardemo_episode, ardemo_source, ardemo_processed, ...
        obs/<field>         (T, size) float64, one dataset per field of the learning spec
        next_obs/<field>    (T, size) the observation one step later (the last step repeats its own)
        actions             (T, 8) joint-target deltas (rad) + gripper command (+1 close, -1 open)
        rewards             (T,) 1 where the task's success criterion holds on obs, else 0
        dones               (T,) 1 at the last step
        states              (T, S) MuJoCo full physics state (time, qpos, qvel, act) of the replay
    mask/train, mask/valid  demo names (bytes): a deterministic 90/10 split (valid: every 10th demo,
                            at least one when there are two or more)

Steps are ``control_dt`` (0.04 s) apart: see :mod:`.learning`. The last step lies in the settle
period of the replay (the target is held, the action's deltas are 0), so repeating its
observation as its ``next_obs`` is what the simulator shows after it. Frames: ``base_link``;
quaternions w, x, y, z (the learning spec's convention).
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from pathlib import Path

import h5py
import numpy as np

from ..dataset import Dataset
from ..sim.env import ENV_IDS
from .common import ExportResult, atomic_target, prepare_output
from .errors import ExportError
from .learning import LearningExport, build_export_data, step_rewards

GYM_ENV_TYPE = 2
"""robomimic's ``EnvType.GYM_TYPE``: env_args name a gymnasium id (``ardemo/FetchJoint*-v0``)."""


def split_masks(n: int) -> tuple[list[int], list[int]]:
    """Demo indices of ``mask/train`` and ``mask/valid``: every 10th demo (from the 10th, or the
    last of fewer than 10) is valid, at least one when ``n >= 2``; the rest train."""
    valid = list(range(9, n, 10)) or ([n - 1] if n >= 2 else [])
    return [i for i in range(n) if i not in valid], valid


def write_robomimic(data: LearningExport, path: Path, source: str = "") -> list[int]:
    """Write ``data`` to the HDF5 file ``path`` (atomically); the steps per demo."""
    spec = data.spec
    env_args = {
        "env_name": ENV_IDS[data.task],
        "type": GYM_ENV_TYPE,
        "env_kwargs": {"task": data.task, "control_dt": spec.control_dt},
    }
    tmp = atomic_target(path)
    steps: list[int] = []
    try:
        with h5py.File(tmp, "w") as f:
            grp = f.create_group("data")
            for i, le in enumerate(data.episodes):
                g = grp.create_group(f"demo_{i}")
                n = len(le)
                obs = le.obs
                nxt = np.concatenate([obs[1:], obs[-1:]], axis=0)
                for name, sl in spec.obs_slices().items():
                    g.create_dataset(f"obs/{name}", data=obs[:, sl])
                    g.create_dataset(f"next_obs/{name}", data=nxt[:, sl])
                g.create_dataset("actions", data=le.actions)
                g.create_dataset("rewards", data=step_rewards(spec, obs))
                dones = np.zeros(n, dtype=np.int64)
                dones[-1] = 1
                g.create_dataset("dones", data=dones)
                if le.states is None:
                    raise ExportError(f"episode {le.id}'s learning data has no simulator states for robomimic's 'states'")
                g.create_dataset("states", data=le.states)
                g.attrs["num_samples"] = n
                g.attrs["ardemo_episode"] = le.id
                g.attrs["ardemo_source"] = le.source
                g.attrs["ardemo_processed"] = bool(le.processed)
                g.attrs["ardemo_parent"] = le.parent
                steps.append(n)
            grp.attrs["total"] = int(sum(steps))
            grp.attrs["env_args"] = json.dumps(env_args)
            grp.attrs["ardemo_spec"] = json.dumps(spec.to_dict())
            grp.attrs["ardemo_task_description"] = data.description
            grp.attrs["ardemo_source_dataset"] = source
            grp.attrs["ardemo_dropped"] = json.dumps(data.dropped)
            train, valid = split_masks(len(data.episodes))
            for key, idx in (("train", train), ("valid", valid)):
                f.create_dataset(f"mask/{key}", data=np.array([f"demo_{i}".encode() for i in idx], dtype="S"))
        os.replace(tmp, path)
    except OSError as e:
        tmp.unlink(missing_ok=True)
        raise ExportError(f"could not write {path}: {e.strerror or e}") from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return steps


def export_robomimic(
    ds: Dataset, out: Path, *, accepted_only: bool = False, task: str | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> ExportResult:
    """Export one task's episodes of ``ds`` as the robomimic file ``out`` (``.hdf5``)."""
    out = prepare_output(Path(out), folder=False)
    data = build_export_data(ds, accepted_only=accepted_only, task=task, progress=progress)
    steps = write_robomimic(data, out, source=str(ds.path))
    return ExportResult(
        format="robomimic", path=out, files=[out], episodes=[le.id for le in data.episodes], samples=steps,
        dropped=data.dropped, skipped=data.skipped,
    )
