"""Run by .venv-interop's Python: load an ardemo robomimic export with robomimic 0.3's own
SequenceDataset (once per mask/ filter) and print what it read as JSON on the last line.

Usage: python read_robomimic.py FILE OBS_KEY [OBS_KEY ...]
"""

import json
import sys

import numpy as np
import robomimic.utils.obs_utils as ObsUtils
from robomimic.utils.dataset import SequenceDataset

path, obs_keys = sys.argv[1], sys.argv[2:]
ObsUtils.initialize_obs_utils_with_obs_specs({"obs": {"low_dim": obs_keys, "rgb": []}})
out = {}
for filt in ("train", "valid"):
    ds = SequenceDataset(
        hdf5_path=path, obs_keys=obs_keys, dataset_keys=("actions", "rewards", "dones"), load_next_obs=True,
        frame_stack=1, seq_length=10, pad_frame_stack=True, pad_seq_length=True, get_pad_mask=False,
        goal_mode=None, hdf5_cache_mode="all", hdf5_use_swmr=True, hdf5_normalize_obs=False,
        filter_by_attribute=filt,
    )
    item = ds[0]
    demo0 = ds.demos[0]
    out[filt] = {
        "demos": list(ds.demos),
        "len": len(ds),
        "total_num_sequences": int(ds.total_num_sequences),
        "obs_shapes": {k: list(np.asarray(item["obs"][k]).shape) for k in obs_keys},
        "actions_shape": list(np.asarray(item["actions"]).shape),
        "first_demo": demo0,
        "first_actions": np.asarray(item["actions"])[0].tolist(),
        "first_obs": {k: np.asarray(item["obs"][k])[0].tolist() for k in obs_keys},
        "num_samples": {d: int(ds._demo_id_to_demo_length[d]) for d in ds.demos},
    }
print(json.dumps(out))
