"""Run by .venv-interop's Python: load an ardemo LeRobot v3.0 export with ledataset's
LeRobotDataset (lerobot-dataset 0.4.4) from its local root, offline, and print what it read as
JSON on the last line (an action chunk of 3 frames per item, as chunking policies load it).

Usage: python read_lerobot.py ROOT
"""

import json
import os
import sys

os.environ.setdefault("HF_HUB_OFFLINE", "1")  # a local root only: never the hub

import numpy as np
from ledataset.datasets.lerobot_dataset import LeRobotDataset, LeRobotDatasetMetadata

root = sys.argv[1]
fps = LeRobotDatasetMetadata("ardemo/export", root=root).fps
# an action chunk of 3 frames, as chunking policies (ACT, diffusion) load it: checks the timestamps
ds = LeRobotDataset("ardemo/export", root=root, delta_timestamps={"action": [0.0, 1.0 / fps, 2.0 / fps]})
meta = ds.meta
first, last = ds[0], ds[len(ds) - 1]
ep1_start = int(meta.episodes[1]["dataset_from_index"]) if meta.total_episodes > 1 else None
second = ds[ep1_start] if ep1_start is not None else None
print(json.dumps({
    "len": len(ds),
    "num_episodes": ds.num_episodes,
    "fps": ds.fps,
    "features": sorted(ds.features),
    "state_names": meta.features["observation.state"]["names"],
    "state_shape": list(first["observation.state"].shape),
    "action_shape": list(first["action"].shape),
    "task": first["task"],
    "first_state": first["observation.state"].numpy().astype(float).tolist(),
    "first_action": first["action"].numpy().astype(float).tolist(),
    "last_episode_index": int(last["episode_index"]),
    "last_frame_index": int(last["frame_index"]),
    "last_timestamp": float(last["timestamp"]),
    "second_episode_first": None if second is None else {
        "episode_index": int(second["episode_index"]), "frame_index": int(second["frame_index"]), "index": int(second["index"])},
    "episode_lengths": [int(e["length"]) for e in meta.episodes],
    "stats_state_mean": np.asarray(meta.stats["observation.state"]["mean"]).astype(float).tolist(),
}))
