"""Loads a cassette LeRobot export with LeRobot itself (LeRobotDataset, offline) and prints what it
reads as JSON: every frame's state, action, reward, done flag, indices and task, the episode
table, and the shapes of one DataLoader batch. Runs in .deps/bench-venv (pip install lerobot).

Usage: python lerobot_check.py ROOT REPO_ID
"""
import json
import os
import sys

os.environ.setdefault("HF_HUB_OFFLINE", "1")

import torch
from lerobot.datasets.lerobot_dataset import LeRobotDataset


def main(root, repo_id):
    ds = LeRobotDataset(repo_id, root=root)
    frames = []
    for i in range(ds.num_frames):
        x = ds[i]
        frames.append({
            "state": x["observation.state"].tolist(),
            "action": x["action"].tolist(),
            "reward": float(x["next.reward"]),
            "done": bool(x["next.done"]),
            "episode_index": int(x["episode_index"]),
            "frame_index": int(x["frame_index"]),
            "index": int(x["index"]),
            "timestamp": float(x["timestamp"]),
            "task": x["task"],
        })
    batch = next(iter(torch.utils.data.DataLoader(ds, batch_size=16, shuffle=True)))
    eps = ds.meta.episodes
    print(json.dumps({
        "num_episodes": ds.num_episodes,
        "num_frames": ds.num_frames,
        "fps": ds.fps,
        "frames": frames,
        "episode_lengths": [int(n) for n in eps["length"]],
        "batch_shapes": {k: list(v.shape) for k, v in batch.items() if hasattr(v, "shape")},
        "stats_keys": sorted(ds.meta.stats.keys()),
    }))


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
