"""TD3+BC in JAX (jax.jit over two updates, optax Adam), shared by the trainer bench's peer
(td3bc_jax.py, random data) and the reference trainer (td3bc_reference.py, a D4RL file).

The TD3+BC paper's hyperparameters: 256-256 networks with PyTorch's default initialisation,
Adam 3e-4, batch 256, gamma 0.99, tau 0.005, policy noise 0.2 clipped at 0.5, the actor and the
targets every second update, lambda = alpha / mean|Q| (detached). Actions are in [-1, 1].
"""
import jax
import jax.numpy as jnp
import numpy as np
import optax

GAMMA, TAU, NOISE, CLIP, BATCH, HIDDEN = 0.99, 0.005, 0.2, 0.5, 256, 256


def mlp_init(k, sizes):
    """PyTorch's nn.Linear default: U(+-1/sqrt(fan_in)) for weights and biases."""
    layers = []
    for fan_in, fan_out in zip(sizes[:-1], sizes[1:]):
        k1, k2, k = jax.random.split(k, 3)
        bound = 1.0 / np.sqrt(fan_in)
        layers.append((jax.random.uniform(k1, (fan_in, fan_out), minval=-bound, maxval=bound),
                       jax.random.uniform(k2, (fan_out,), minval=-bound, maxval=bound)))
    return layers


def mlp(params, x):
    for w, b in params[:-1]:
        x = jax.nn.relu(x @ w + b)
    w, b = params[-1]
    return x @ w + b


def actor_apply(p, s):
    return jnp.tanh(mlp(p, s))


def critic_apply(p, s, a):
    sa = jnp.concatenate([s, a], 1)
    return mlp(p[0], sa), mlp(p[1], sa)


def make(data, alpha, key):
    """The initial state and the jitted `two_updates(state, key) -> (state, mean Q)` over `data`
    (s, a, s2, r, nd: arrays of rows; r and nd of shape (n, 1))."""
    n, s_dim, a_dim = data["s"].shape[0], data["s"].shape[1], data["a"].shape[1]
    ks = jax.random.split(key, 3)
    actor = mlp_init(ks[0], [s_dim, HIDDEN, HIDDEN, a_dim])
    critic = (mlp_init(ks[1], [s_dim + a_dim, HIDDEN, HIDDEN, 1]), mlp_init(ks[2], [s_dim + a_dim, HIDDEN, HIDDEN, 1]))
    opt = optax.adam(3e-4)
    state = {"actor": actor, "critic": critic, "actor_t": actor, "critic_t": critic,
             "a_opt": opt.init(actor), "c_opt": opt.init(critic)}

    def sample(k):
        idx = jax.random.randint(k, (BATCH,), 0, n)
        return {name: v[idx] for name, v in data.items()}

    def critic_step(st, b, k):
        eps = jnp.clip(jax.random.normal(k, b["a"].shape) * NOISE, -CLIP, CLIP)
        a2 = jnp.clip(actor_apply(st["actor_t"], b["s2"]) + eps, -1, 1)
        tq1, tq2 = critic_apply(st["critic_t"], b["s2"], a2)
        y = jax.lax.stop_gradient(b["r"] + b["nd"] * GAMMA * jnp.minimum(tq1, tq2))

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
            return -lmbda * jnp.mean(q) + jnp.mean((pi - b["a"]) ** 2), jnp.mean(q)

        (_, q_mean), g = jax.value_and_grad(loss, has_aux=True)(st["actor"])
        upd, a_opt = opt.update(g, st["a_opt"])
        soft = lambda t, o: jax.tree_util.tree_map(lambda x, y: TAU * y + (1 - TAU) * x, t, o)
        new_actor = optax.apply_updates(st["actor"], upd)
        return {**st, "actor": new_actor, "a_opt": a_opt, "actor_t": soft(st["actor_t"], new_actor),
                "critic_t": soft(st["critic_t"], st["critic"])}, q_mean

    # The second update of each pair is the delayed one (policy_freq 2), so no Python branch sits
    # inside the compiled step.
    @jax.jit
    def two_updates(st, k):
        k1, k2, k3, k4 = jax.random.split(k, 4)
        st = critic_step(st, sample(k1), k2)
        b = sample(k3)
        st = critic_step(st, b, k4)
        return actor_step(st, b)

    return state, two_updates
