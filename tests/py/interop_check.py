"""Independent readers for cassette's interop exports (run by tests/interop.rs with the test venv).

Each mode reads a file with the real library (h5py, minari, pyarrow, polars) and prints JSON.
  d4rl FILE              keys, shapes, dtypes, metadata and d4rl.qlearning_dataset's transitions
  minari ROOT ID         minari.load_dataset(ID) offline with MINARI_DATASETS_PATH=ROOT, every episode
  rllib DIR              the folder read with pyarrow.parquet and polars
  lerobot DIR            meta/info.json, meta/stats.json and every parquet table of a LeRobot v3 folder
  write-d4rl OUT VARIANT a D4RL file written by h5py, as other tools write them
  bench-h5py FILE ...    times h5py writing and reading the same arrays cassette exports
"""
import glob
import json
import os
import sys
import time

import numpy as np


def tolist(a):
    return np.asarray(a).astype(np.float64).tolist()


def qlearning_dataset(d, max_episode_steps=1000):
    """d4rl.qlearning_dataset's rule: next_obs is the next row, the last row is dropped, and rows
    flagged as timeouts (or, without timeouts, every max_episode_steps-th step) are skipped."""
    n = d["rewards"].shape[0]
    use_timeouts = "timeouts" in d
    keep, step = [], 0
    for i in range(n - 1):
        final = bool(d["timeouts"][i]) if use_timeouts else step == max_episode_steps - 1
        if final:
            step = 0
            continue
        if bool(d["terminals"][i]):
            step = 0
        keep.append(i)
        step += 1
    keep = np.asarray(keep, dtype=np.int64)
    obs = d["observations"][:]
    return {
        "rows": keep.tolist(),
        "observations": tolist(obs[keep]),
        "next_observations": tolist(obs[keep + 1]),
        "actions": tolist(d["actions"][:][keep]),
        "rewards": tolist(d["rewards"][:][keep]),
        "terminals": [bool(x) for x in d["terminals"][:][keep]],
    }


def d4rl(path):
    import h5py

    out = {"keys": {}, "metadata": {}}
    with h5py.File(path, "r") as f:
        def visit(name, obj):
            if isinstance(obj, h5py.Dataset) and not name.startswith("metadata/"):
                out["keys"][name] = {"shape": list(obj.shape), "dtype": str(obj.dtype), "compression": obj.compression}
        f.visititems(visit)
        for k, v in f["metadata"].items():
            x = v[()]
            out["metadata"][k] = x.decode() if isinstance(x, bytes) else float(x)
        out["qlearning"] = qlearning_dataset(f)
        out["both_flags"] = int(np.sum(f["terminals"][:] & f["timeouts"][:]))
    return out


def minari_load(root, dataset_id):
    os.environ["MINARI_DATASETS_PATH"] = root
    import minari

    ds = minari.load_dataset(dataset_id)
    eps = []
    for ep in ds.iterate_episodes():
        eps.append({
            "id": int(ep.id),
            "observations": tolist(ep.observations),
            "actions": tolist(ep.actions),
            "rewards": tolist(ep.rewards),
            "terminations": [bool(x) for x in ep.terminations],
            "truncations": [bool(x) for x in ep.truncations],
            "rewards_dtype": str(ep.rewards.dtype),
            "obs_dtype": str(ep.observations.dtype),
            "info_keys": sorted(ep.infos.keys()) if ep.infos else [],
        })
    meta = ds.storage.metadata
    return {
        "total_episodes": ds.total_episodes,
        "total_steps": ds.total_steps,
        "observation_shape": list(ds.observation_space.shape),
        "action_shape": list(ds.action_space.shape),
        "ref_min_score": meta.get("ref_min_score"),
        "ref_max_score": meta.get("ref_max_score"),
        "episodes": eps,
    }


def write_minari(root, dataset_id, data_format):
    """Writes a 4-episode Box dataset with minari itself (f64 observations, f32 actions), then
    returns what minari.load_dataset reads back."""
    os.environ["MINARI_DATASETS_PATH"] = root
    import warnings

    import gymnasium as gym
    import minari
    from minari.data_collector import EpisodeBuffer

    warnings.simplefilter("ignore")
    rng = np.random.default_rng(7)
    obs_space = gym.spaces.Box(-np.inf, np.inf, (5,), np.float64)
    act_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    buffers = []
    for e in range(4):
        t = 6 + 3 * e
        buffers.append(EpisodeBuffer(
            observations=rng.normal(size=(t + 1, 5)),
            actions=rng.uniform(-1, 1, size=(t, 2)).astype(np.float32),
            rewards=list(rng.normal(size=t)),
            terminations=[False] * (t - 1) + [e % 2 == 0],
            truncations=[False] * (t - 1) + [e % 2 == 1],
        ))
    minari.create_dataset_from_buffers(dataset_id, buffers, observation_space=obs_space, action_space=act_space, data_format=data_format, algorithm_name="test")
    return minari_load(root, dataset_id)


def rllib(folder):
    import polars as pl
    import pyarrow.parquet as pq

    table = pq.read_table(folder)
    df = pl.read_parquet(os.path.join(folder, "*.parquet"))
    return {
        "columns": table.column_names,
        "types": [str(t) for t in table.schema.types],
        "rows": table.num_rows,
        "polars_columns": df.columns,
        "polars_rows": df.height,
        "eps_ids": sorted(set(df["eps_id"].to_list())),
        "rewards_sum": float(df["rewards"].sum()),
        "obs_first": tolist(table.column("obs")[0].as_py()),
        "new_obs_first": tolist(table.column("new_obs")[0].as_py()),
        "terminateds": int(df["terminateds"].sum()),
        "truncateds": int(df["truncateds"].sum()),
        "t_max": int(df["t"].max()),
    }


def lerobot(folder):
    import pyarrow.parquet as pq

    info = json.load(open(os.path.join(folder, "meta", "info.json")))
    stats = json.load(open(os.path.join(folder, "meta", "stats.json")))
    tables = {}
    for p in sorted(glob.glob(os.path.join(folder, "**", "*.parquet"), recursive=True)):
        t = pq.read_table(p)
        tables[os.path.relpath(p, folder)] = {"columns": t.column_names, "rows": t.num_rows}
    data = pq.read_table(os.path.join(folder, "data"))
    eps = pq.read_table(os.path.join(folder, "meta", "episodes")).to_pydict()
    return {
        "info": info,
        "stats_keys": sorted(stats.keys()),
        "tables": tables,
        "index": data.column("index").to_pylist(),
        "episode_index": sorted(set(data.column("episode_index").to_pylist())),
        "done": int(sum(data.column("next.done").to_pylist())),
        "episodes": {k: eps[k] for k in ["episode_index", "length", "dataset_from_index", "dataset_to_index"]},
        "state_width": len(data.column("observation.state")[0].as_py()),
    }


def write_d4rl(out, variant):
    """Episodes of 7, 5 (terminal), 9 and 4 rows, obs 3, act 2, as other tools write D4RL files."""
    import h5py

    rng = np.random.default_rng(0)
    lens, term_eps = [7, 5, 9, 4], {1}
    obs, nxt, act, rew, term, tout = [], [], [], [], [], []
    for e, n in enumerate(lens):
        states = rng.normal(size=(n + 1, 3)).astype(np.float32)
        obs.append(states[:-1]); nxt.append(states[1:])
        act.append(rng.uniform(-1, 1, size=(n, 2)).astype(np.float32))
        rew.append(rng.normal(size=n))
        t = np.zeros(n, bool); o = np.zeros(n, bool)
        (t if e in term_eps else o)[-1] = True
        term.append(t); tout.append(o)
    cat = lambda xs: np.concatenate(xs)
    with h5py.File(out, "w") as f:
        f["observations"] = cat(obs)
        f["rewards"] = cat(rew).astype(np.float64 if variant == "floatflags" else np.float32)
        f["terminals"] = cat(term).astype(np.float32) if variant == "floatflags" else cat(term)
        if variant != "noactions":
            f["actions"] = cat(act)
        if variant in ("full", "floatflags", "noactions"):
            f["timeouts"] = cat(tout)
        if variant in ("full", "nexttimeouts", "floatflags"):
            f["next_observations"] = cat(nxt)
        if variant == "badversion":
            f["timeouts"] = cat(tout)
            f["metadata/cassette_schema_version"] = "99"
        f["metadata/algorithm"] = "h5py-test"
    return {"lens": lens, "observations": tolist(cat(obs)), "actions": tolist(cat(act)), "rewards": tolist(cat(rew).astype(np.float32)), "next_observations": tolist(cat(nxt))}


def hopper_episodes(episodes):
    """Episodes of gymnasium's Hopper-v5 under seeded uniform random actions, as other tools
    record them: observations, actions, rewards, terminations, truncations (float64 states)."""
    import gymnasium as gym

    env = gym.make("Hopper-v5", max_episode_steps=60)
    rng = np.random.default_rng(3)
    out = []
    for e in range(episodes):
        o, _ = env.reset(seed=e)
        obs, act, rew, term, trunc = [o], [], [], [], []
        while True:
            a = rng.uniform(-1, 1, size=3).astype(np.float32)
            o, r, te, tr, _ = env.step(a)
            obs.append(o); act.append(a); rew.append(r); term.append(te); trunc.append(tr)
            if te or tr:
                break
        out.append((np.array(obs), np.array(act), np.array(rew), np.array(term), np.array(trunc)))
    return env, out


def write_d4rl_hopper(out):
    """A D4RL-layout file of Hopper-v5 random episodes, written by h5py with no cassette metadata."""
    import h5py

    _, eps = hopper_episodes(6)
    cat = lambda i, f=lambda x: x: np.concatenate([f(e[i]) for e in eps])
    with h5py.File(out, "w") as f:
        f["observations"] = cat(0, lambda o: o[:-1]).astype(np.float32)
        f["next_observations"] = cat(0, lambda o: o[1:]).astype(np.float32)
        f["actions"] = cat(1)
        f["rewards"] = cat(2).astype(np.float32)
        f["terminals"] = cat(3)
        f["timeouts"] = cat(4)
    return {"episodes": len(eps), "transitions": int(sum(len(e[1]) for e in eps))}


def write_minari_hopper(root, dataset_id):
    """The same episodes as a Minari dataset written by minari itself, with Hopper-v5's env_spec."""
    os.environ["MINARI_DATASETS_PATH"] = root
    import warnings

    import minari
    from minari.data_collector import EpisodeBuffer

    warnings.simplefilter("ignore")
    env, eps = hopper_episodes(4)
    buffers = [EpisodeBuffer(observations=o, actions=a, rewards=list(r), terminations=list(te), truncations=list(tr)) for o, a, r, te, tr in eps]
    minari.create_dataset_from_buffers(dataset_id, buffers, env=env, algorithm_name="random")
    return {"episodes": len(eps)}


def bench_h5py(path, reps):
    """Writes and reads the D4RL arrays of `path` with h5py: gzip level 4 and the same chunk shapes as
    the file (so both sides compress the same chunks), `reps` times; returns every time."""
    import h5py

    arrays, chunks = {}, {}
    with h5py.File(path, "r") as f:
        def grab(name, obj):
            if isinstance(obj, h5py.Dataset) and not name.startswith("metadata/"):
                arrays[name] = obj[:]
                chunks[name] = obj.chunks
        f.visititems(grab)
    out = path + ".h5py.hdf5"
    writes, reads = [], []
    for _ in range(reps):
        t = time.perf_counter()
        with h5py.File(out, "w") as f:
            for k, v in arrays.items():
                # Resizable like cassette's datasets (which also lets a chunk exceed a short array).
                f.create_dataset(k, data=v, compression="gzip", compression_opts=4, chunks=chunks[k], maxshape=(None,) + v.shape[1:])
        writes.append(time.perf_counter() - t)
        t = time.perf_counter()
        with h5py.File(out, "r") as f:
            total = sum(f[k][:].nbytes for k in arrays)
        reads.append(time.perf_counter() - t)
    size = os.path.getsize(out)
    os.remove(out)
    return {"write_s": writes, "read_s": reads, "bytes": int(total), "file_bytes": size, "rows": int(arrays["rewards"].shape[0])}


if __name__ == "__main__":
    mode, args = sys.argv[1], sys.argv[2:]
    result = {
        "d4rl": lambda: d4rl(args[0]),
        "minari": lambda: minari_load(args[0], args[1]),
        "rllib": lambda: rllib(args[0]),
        "lerobot": lambda: lerobot(args[0]),
        "write-d4rl": lambda: write_d4rl(args[0], args[1]),
        "write-minari": lambda: write_minari(args[0], args[1], args[2]),
        "bench-h5py": lambda: bench_h5py(args[0], int(args[1])),
        "write-d4rl-hopper": lambda: write_d4rl_hopper(args[0]),
        "write-minari-hopper": lambda: write_minari_hopper(args[0], args[1]),
    }[mode]()
    json.dump(result, sys.stdout)
