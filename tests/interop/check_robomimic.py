"""Run by .venv-interop's Python (robomimic 0.3.0): read an ardemo robomimic export with
robomimic's own SequenceDataset, once per mask (filter_by_attribute), print what it read as one
JSON line prefixed ``ARDEMO_READ``, then run robomimic's own train script
(robomimic/scripts/train.py) for a 2-epoch low-dim BC run on the CPU, rollouts off.

Usage: python check_robomimic.py FILE OUT_DIR OBS_KEY [OBS_KEY ...]
"""

import json
import os
import runpy
import sys

import numpy as np
import robomimic.utils.obs_utils as ObsUtils
from robomimic.config import config_factory
from robomimic.utils.dataset import SequenceDataset

path, out_dir, obs_keys = sys.argv[1], sys.argv[2], sys.argv[3:]

# 1. the reader
ObsUtils.initialize_obs_utils_with_obs_specs({"obs": {"low_dim": obs_keys, "rgb": []}})
read = {}
for filt in ("train", "valid"):
    ds = SequenceDataset(
        hdf5_path=path, obs_keys=obs_keys, dataset_keys=("actions", "rewards", "dones"), load_next_obs=True,
        frame_stack=1, seq_length=10, pad_frame_stack=True, pad_seq_length=True, get_pad_mask=False,
        goal_mode=None, hdf5_cache_mode="all", hdf5_use_swmr=True, hdf5_normalize_obs=False,
        filter_by_attribute=filt,
    )
    item = ds[0]
    read[filt] = {
        "demos": list(ds.demos),
        "len": len(ds),
        "obs_shapes": {k: list(np.asarray(item["obs"][k]).shape) for k in obs_keys},
        "actions_shape": list(np.asarray(item["actions"]).shape),
        "first_actions": np.asarray(item["actions"]).astype(float).tolist(),
        "first_obs": {k: np.asarray(item["obs"][k])[0].astype(float).tolist() for k in obs_keys},
        "first_next_obs": {k: np.asarray(item["next_obs"][k])[0].astype(float).tolist() for k in obs_keys},
        "num_samples": {d: int(ds._demo_id_to_demo_length[d]) for d in ds.demos},
    }
    ds.close_and_delete_hdf5_handle()
print("ARDEMO_READ " + json.dumps(read), flush=True)

# 2. robomimic's own training script
config = config_factory("bc")
with config.values_unlocked():
    config.experiment.name = "ardemo_bc"
    config.experiment.validate = True
    config.experiment.epoch_every_n_steps = 20
    config.experiment.validation_epoch_every_n_steps = 5
    config.experiment.rollout.enabled = False
    config.experiment.render_video = False
    config.experiment.logging.terminal_output_to_txt = False
    config.experiment.logging.log_tb = False
    config.experiment.save.enabled = True
    config.experiment.save.every_n_epochs = 2
    config.train.data = path
    config.train.output_dir = out_dir
    config.train.num_epochs = 2
    config.train.batch_size = 16
    config.train.seq_length = 1
    config.train.cuda = False
    config.train.hdf5_cache_mode = "all"
    config.train.hdf5_filter_key = "train"
    config.train.hdf5_validation_filter_key = "valid"
    config.train.num_data_workers = 0
    config.observation.modalities.obs.low_dim = list(obs_keys)
    config.observation.modalities.obs.rgb = []
os.makedirs(out_dir, exist_ok=True)
cfg_path = os.path.join(out_dir, "bc_config.json")
with open(cfg_path, "w") as f:
    json.dump(json.loads(config.dump()), f, indent=2)
sys.argv = ["train.py", "--config", cfg_path]
runpy.run_module("robomimic.scripts.train", run_name="__main__")
