"""Peer for benches/replay_load.rs: what a Python offline-RL trainer does to load a cassette
dataset — pyarrow reads the columns a replay buffer needs from every part, then numpy makes the
contiguous float32 arrays (observations, actions, next_observations, rewards, not_done).
Prints the best wall time of `reps` runs in seconds."""
import glob, sys, time
import numpy as np
import pyarrow.parquet as pq

def load(dataset):
    files = sorted(glob.glob(f"{dataset}/data/part-*.parquet"))
    cols = ["observations", "actions", "next_observations", "rewards", "terminals"]
    t = pq.read_table(files, columns=cols)
    def matrix(name):
        c = t.column(name).combine_chunks()
        width = len(c[0])
        return np.ascontiguousarray(c.flatten().to_numpy().astype(np.float32, copy=False).reshape(-1, width))
    obs, act, nxt = matrix("observations"), matrix("actions"), matrix("next_observations")
    rew = t.column("rewards").to_numpy().astype(np.float32)
    not_done = 1.0 - t.column("terminals").to_numpy().astype(np.float32)
    return obs, act, nxt, rew, not_done

dataset, reps = sys.argv[1], int(sys.argv[2])
best = float("inf")
for _ in range(reps):
    t0 = time.perf_counter()
    arrays = load(dataset)
    best = min(best, time.perf_counter() - t0)
print(best, arrays[0].shape[0])
