"""An independent TD3+BC, to check cassette's learning against it on the same file.

Trains the TD3+BC paper's algorithm (td3bc_jax_core.py, with the paper's set-up: states
normalised by the data's mean and std + 1e-3, not_done from terminals only) in JAX on a
D4RL-format HDF5 (`cassette export --format d4rl`), and evaluates the deterministic policy in
gymnasium's v5 robot every `--eval-every` updates, 10 episodes, scored with D4RL's references. Prints one JSON line per evaluation.

Runs in .deps/jax-venv (jax[cpu], optax, h5py, gymnasium==1.4.0, mujoco==3.17.0).

Usage: python td3bc_reference.py FILE.hdf5 --env Hopper-v5 [--updates 100000] [--eval-every 5000]
       [--seed 0] [--alpha 2.5] [--threads 1]
"""
import argparse
import json
import os
import time

# D4RL's random and expert returns (d4rl/infos.py), for the normalised score.
REFERENCES = {"Hopper-v5": (-20.272305, 3234.3), "Walker2d-v5": (1.629008, 4592.3), "HalfCheetah-v5": (-280.178953, 12135.0)}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("file")
    ap.add_argument("--env", default="Hopper-v5")
    ap.add_argument("--xml-file", default=None, help="gymnasium's xml_file (D4RL's walker2d.xml)")
    ap.add_argument("--updates", type=int, default=100_000)
    ap.add_argument("--eval-every", type=int, default=5_000)
    ap.add_argument("--eval-episodes", type=int, default=10)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--alpha", type=float, default=2.5)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    if args.threads == 1:
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
        os.environ["XLA_FLAGS"] = "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"
    import gymnasium as gym
    import h5py
    import jax
    import jax.numpy as jnp
    import numpy as np
    import td3bc_jax_core as core

    with h5py.File(args.file, "r") as f:
        s, a, r = f["observations"][:], f["actions"][:], f["rewards"][:]
        s2, term = f["next_observations"][:], f["terminals"][:]
    mean, std = s.mean(0), s.std(0) + 1e-3
    norm = lambda x: (x - mean) / std
    data = {"s": jnp.asarray(norm(s), jnp.float32), "a": jnp.asarray(a, jnp.float32),
            "s2": jnp.asarray(norm(s2), jnp.float32), "r": jnp.asarray(r, jnp.float32)[:, None],
            "nd": jnp.asarray(1.0 - term, jnp.float32)[:, None]}
    st, two_updates = core.make(data, args.alpha, jax.random.PRNGKey(args.seed))

    act = jax.jit(lambda p, x: core.actor_apply(p, x[None])[0])
    env = gym.make(args.env, **({"xml_file": args.xml_file} if args.xml_file else {}))
    lo, hi = REFERENCES[args.env]

    def evaluate(params):
        returns = []
        for ep in range(args.eval_episodes):
            obs, _ = env.reset(seed=args.seed * 1000 + 100 + ep)
            done, total = False, 0.0
            while not done:
                u = np.asarray(act(params, jnp.asarray(norm(obs), jnp.float32)))
                obs, rew, terminated, truncated, _ = env.step(u)
                total += rew
                done = terminated or truncated
            returns.append(total)
        m = float(np.mean(returns))
        return m, 100.0 * (m - lo) / (hi - lo)

    key = jax.random.PRNGKey(args.seed + 1)
    t0, done_updates = time.perf_counter(), 0
    while done_updates < args.updates:
        for _ in range(args.eval_every // 2):
            key, sub = jax.random.split(key)
            st, q_mean = two_updates(st, sub)
        done_updates += 2 * (args.eval_every // 2)
        ret, score = evaluate(st["actor"])
        print(json.dumps({"step": done_updates, "return": ret, "normalised": score, "q_mean": float(q_mean),
                          "seconds": time.perf_counter() - t0}), flush=True)


if __name__ == "__main__":
    main()
