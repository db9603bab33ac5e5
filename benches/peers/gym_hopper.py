"""Peer of benches/envs.rs: Python gymnasium Hopper-v5 steps per second with uniform random actions
(the environment as users make it, with gymnasium's wrappers), resetting at the end of an episode.

usage: gym_hopper.py XML_FILE STEPS SEED  -> prints JSON {"steps_per_s": ...}
"""
import json
import sys
import time

import gymnasium as gym
import numpy as np


def main():
    xml, steps, seed = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    env = gym.make("Hopper-v5", xml_file=xml)
    rng = np.random.default_rng(seed)
    actions = rng.uniform(-1.0, 1.0, (steps, 3))
    env.reset(seed=seed)
    t = time.perf_counter()
    for a in actions:
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
    dt = time.perf_counter() - t
    json.dump({"steps_per_s": steps / dt}, sys.stdout)


if __name__ == "__main__":
    main()
