"""Run by .venv-interop's Python: a 2-epoch low-dim BC run of robomimic 0.3's own train script
(robomimic/scripts/train.py) on an ardemo robomimic export, on the CPU, rollouts off.

Usage: python train_robomimic.py FILE OUT_DIR OBS_KEY [OBS_KEY ...]
Writes OUT_DIR/bc_config.json, then runs the train script; its output goes to stdout.
"""

import json
import os
import runpy
import sys

from robomimic.config import config_factory

path, out_dir, obs_keys = sys.argv[1], sys.argv[2], sys.argv[3:]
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
