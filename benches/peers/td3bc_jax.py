"""JAX peer for benches/train_updates.rs: the TD3+BC update as JAX offline-RL libraries run it
(td3bc_jax_core.py: jax.jit over the whole update, optax Adam), batch 256, obs 40, act 10, the
same shapes and hyperparameters as the PyTorch peer. Prints one JSON line with updates/s.

Threads: `--threads 1` pins the process to one core (sched_setaffinity, inherited by every thread
XLA starts) and asks XLA's CPU backend for one intra-op thread. The flags alone do not pin jax 0.10:
measured here, a "one-thread" run still used 1.55 cores. `--threads 2` leaves the defaults, every
core of this 2-core machine.

Usage: python td3bc_jax.py [--updates N] [--threads T]
"""
import argparse
import json
import os
import time


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--updates", type=int, default=1000)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    if args.threads == 1:
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
        os.environ["XLA_FLAGS"] = "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"
    import jax
    import jax.numpy as jnp
    import td3bc_jax_core as core

    n, s_dim, a_dim = 100_000, 40, 10
    ks = jax.random.split(jax.random.PRNGKey(0), 6)
    data = {
        "s": jax.random.normal(ks[0], (n, s_dim)),
        "a": jax.random.uniform(ks[1], (n, a_dim), minval=-1, maxval=1),
        "s2": jax.random.normal(ks[2], (n, s_dim)),
        "r": jax.random.normal(ks[3], (n, 1)),
        "nd": (jax.random.uniform(ks[4], (n, 1)) > 0.01).astype(jnp.float32),
    }
    state, two_updates = core.make(data, 2.5, ks[5])

    k = jax.random.PRNGKey(1)
    for _ in range(10):  # compile and warm up
        k, sub = jax.random.split(k)
        state, _ = two_updates(state, sub)
    jax.block_until_ready(state)
    pairs = max(args.updates // 2, 1)
    t0 = time.perf_counter()
    for _ in range(pairs):
        k, sub = jax.random.split(k)
        state, _ = two_updates(state, sub)
    jax.block_until_ready(state)
    dt = time.perf_counter() - t0
    print(json.dumps({"updates_per_s": 2 * pairs / dt, "threads": args.threads, "jax": jax.__version__}))


if __name__ == "__main__":
    main()
