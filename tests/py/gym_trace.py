"""Gymnasium 1.4.0 traces for the Gym-MuJoCo fidelity test (tests/env_gym_fidelity.rs).

usage: gym_trace.py ENV_ID XML_FILE STATES STEPS SEED

For each of STATES runs it sets a random state (env.unwrapped.set_state) and steps STEPS random
actions through the unwrapped environment; after a terminating step the next step starts from a
new random state, so the healthy dynamics and the termination test are exercised many times. It
prints JSON: per run the states it set (with the step they precede), the actions and what gymnasium
returned (observation, reward, terminated, x position). Actions are drawn 20% beyond the action
bounds so that MuJoCo's control clamping (and the cost of the unclamped action) is exercised too.
"""
import json
import sys

import gymnasium as gym
import numpy as np


def main():
    env_id, xml, n_states, n_steps, seed = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4]), int(sys.argv[5])
    env = gym.make(env_id, xml_file=xml).unwrapped
    rng = np.random.default_rng(seed)
    low, high = env.action_space.low.astype(np.float64), env.action_space.high.astype(np.float64)
    runs = []
    for k in range(n_states):
        env.reset(seed=seed + k)
        actions = rng.uniform(1.2 * low, 1.2 * high, (n_steps, env.model.nu))
        obs, rewards, terminated, x, states = [], [], [], [], []
        term = True
        for i, a in enumerate(actions):
            if term:
                qpos = env.init_qpos + rng.uniform(-0.1, 0.1, env.model.nq)
                qvel = env.init_qvel + rng.uniform(-1.0, 1.0, env.model.nv)
                env.unwrapped.set_state(qpos, qvel)
                states.append({"step": i, "qpos": qpos.tolist(), "qvel": qvel.tolist()})
            o, r, term, _trunc, info = env.step(a)
            obs.append(o.tolist())
            rewards.append(float(r))
            terminated.append(bool(term))
            x.append(float(info["x_position"]))
        runs.append({"states": states, "actions": actions.tolist(),
                     "obs": obs, "rewards": rewards, "terminated": terminated, "x": x})
    json.dump({"env": env_id, "gymnasium": gym.__version__, "dt": env.dt, "runs": runs}, sys.stdout)


if __name__ == "__main__":
    main()
