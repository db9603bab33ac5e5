"""JAX peer for benches/train_updates.rs: the TD3+BC update as JAX offline-RL libraries run it
(jax.jit over the whole update, optax Adam), batch 256, obs 40, act 10, the same shapes and
hyperparameters as the PyTorch peer. Prints one JSON line with updates/s.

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
    import optax

    n, s_dim, a_dim, batch, hidden = 100_000, 40, 10, 256, 256
    gamma, tau, noise, clip, alpha = 0.99, 0.005, 0.2, 0.5, 2.5
    key = jax.random.PRNGKey(0)
    ks = jax.random.split(key, 8)
    data = {
        "s": jax.random.normal(ks[0], (n, s_dim)),
        "a": jax.random.uniform(ks[1], (n, a_dim), minval=-1, maxval=1),
        "s2": jax.random.normal(ks[2], (n, s_dim)),
        "r": jax.random.normal(ks[3], (n, 1)),
        "nd": (jax.random.uniform(ks[4], (n, 1)) > 0.01).astype(jnp.float32),
    }

    def mlp_init(k, sizes):
        layers = []
        for i, (fan_in, fan_out) in enumerate(zip(sizes[:-1], sizes[1:])):
            k1, k2, k = jax.random.split(k, 3)
            bound = 1.0 / jnp.sqrt(fan_in)
            layers.append((jax.random.uniform(k1, (fan_in, fan_out), minval=-bound, maxval=bound),
                           jax.random.uniform(k2, (fan_out,), minval=-bound, maxval=bound)))
        return layers

    def mlp(params, x):
        for w, b in params[:-1]:
            x = jax.nn.relu(x @ w + b)
        w, b = params[-1]
        return x @ w + b

    actor_apply = lambda p, s: jnp.tanh(mlp(p, s))
    critic_apply = lambda p, s, a: (mlp(p[0], jnp.concatenate([s, a], 1)), mlp(p[1], jnp.concatenate([s, a], 1)))

    actor = mlp_init(ks[5], [s_dim, hidden, hidden, a_dim])
    critic = (mlp_init(ks[6], [s_dim + a_dim, hidden, hidden, 1]), mlp_init(ks[7], [s_dim + a_dim, hidden, hidden, 1]))
    opt = optax.adam(3e-4)
    state = {"actor": actor, "critic": critic, "actor_t": actor, "critic_t": critic,
             "a_opt": opt.init(actor), "c_opt": opt.init(critic)}

    def sample(k):
        idx = jax.random.randint(k, (batch,), 0, n)
        return {name: v[idx] for name, v in data.items()}

    def critic_step(st, b, k):
        eps = jnp.clip(jax.random.normal(k, b["a"].shape) * noise, -clip, clip)
        a2 = jnp.clip(actor_apply(st["actor_t"], b["s2"]) + eps, -1, 1)
        tq1, tq2 = critic_apply(st["critic_t"], b["s2"], a2)
        y = jax.lax.stop_gradient(b["r"] + b["nd"] * gamma * jnp.minimum(tq1, tq2))

        def loss(cp):
            q1, q2 = critic_apply(cp, b["s"], b["a"])
            return jnp.mean((q1 - y) ** 2) + jnp.mean((q2 - y) ** 2)

        g = jax.grad(loss)(st["critic"])
        upd, c_opt = opt.update(g, st["c_opt"])
        return {**st, "critic": optax.apply_updates(st["critic"], upd), "c_opt": c_opt}

    def actor_step(st, b):
        def loss(ap):
            pi = actor_apply(ap, b["s"])
            q = critic_apply(st["critic"], b["s"], pi)[0]
            lmbda = jax.lax.stop_gradient(alpha / jnp.mean(jnp.abs(q)))
            return -lmbda * jnp.mean(q) + jnp.mean((pi - b["a"]) ** 2)

        g = jax.grad(loss)(st["actor"])
        upd, a_opt = opt.update(g, st["a_opt"])
        soft = lambda t, o: jax.tree_util.tree_map(lambda x, y: tau * y + (1 - tau) * x, t, o)
        actor = optax.apply_updates(st["actor"], upd)
        return {**st, "actor": actor, "a_opt": a_opt,
                "actor_t": soft(st["actor_t"], actor), "critic_t": soft(st["critic_t"], st["critic"])}

    # Two updates per call, the second with the delayed actor update (policy_freq = 2), so no
    # Python branch sits inside the compiled step.
    @jax.jit
    def two_updates(st, k):
        k1, k2, k3, k4 = jax.random.split(k, 4)
        st = critic_step(st, sample(k1), k2)
        b = sample(k3)
        st = critic_step(st, b, k4)
        return actor_step(st, b)

    k = jax.random.PRNGKey(1)
    for _ in range(10):  # compile and warm up
        k, sub = jax.random.split(k)
        state = two_updates(state, sub)
    jax.block_until_ready(state)
    pairs = max(args.updates // 2, 1)
    t0 = time.perf_counter()
    for _ in range(pairs):
        k, sub = jax.random.split(k)
        state = two_updates(state, sub)
    jax.block_until_ready(state)
    dt = time.perf_counter() - t0
    print(json.dumps({"updates_per_s": 2 * pairs / dt, "threads": args.threads, "jax": jax.__version__}))


if __name__ == "__main__":
    main()
