"""A re-statement of D4RL's Maze2D (d4rl/pointmaze/maze_model.py, waypoint_controller.py,
q_iteration.py) with the `mujoco` package, for tests/env_maze2d.rs. D4RL itself does not install here
(gym < 0.24, mujoco_py), so this file restates it from its source, step for step.

usage: maze2d_ref.py LAYOUT RUNS STEPS SEED

Prints JSON with
- "check": qvel after one step from qpos (3, 1), qvel 0, action (1, 0);
- "runs": random states (set as set_state does) and random actions (50% beyond ±1, so the clip is
  exercised; every other run pushes one way for 25 steps at a time, so the ball passes the ±5
  velocity clip), with the observations and sparse rewards against the layout's goal;
- "plans": the greedy cell path of the Q-iteration planner from every open cell to the goal and to
  a few other cells;
- "closed_loop": controller + environment from a few states with the waypoint jitter set to 0
  (D4RL draws it from numpy's global stream; 0 makes the two languages comparable).
"""
import json
import sys

import mujoco
import numpy as np

WALL, EMPTY, GOAL = 10, 11, 12


def parse_maze(maze_str):
    lines = maze_str.strip().split("\\")
    arr = np.zeros((len(lines), len(lines[0])), dtype=np.int32)
    for w, line in enumerate(lines):
        for h, tile in enumerate(line):
            arr[w][h] = {"#": WALL, "G": GOAL}.get(tile, EMPTY)
    return arr


def point_maze_xml(arr):
    # maze_model.point_maze, written out as XML. MuJoCo 3 no longer accepts coordinate="local"
    # (local is the only frame it has), so that attribute is left out.
    walls = "".join(
        f'<geom conaffinity="1" type="box" name="wall_{w}_{h}" material="wall" pos="{w + 1.0} {h + 1.0} 0" size="0.5 0.5 0.2"/>'
        for w in range(arr.shape[0]) for h in range(arr.shape[1]) if arr[w, h] == WALL)
    return f"""<mujoco model="point_maze">
<compiler inertiafromgeom="true" angle="radian"/>
<option timestep="0.01" gravity="0 0 0" iterations="20" integrator="Euler"/>
<default><joint damping="1" limited="false"/>
<geom friction=".5 .1 .1" density="1000" margin="0.002" condim="1" contype="2" conaffinity="1"/></default>
<asset>
<texture type="2d" name="groundplane" builtin="checker" rgb1="0.2 0.3 0.4" rgb2="0.1 0.2 0.3" width="100" height="100"/>
<texture name="skybox" type="skybox" builtin="gradient" rgb1=".4 .6 .8" rgb2="0 0 0" width="800" height="800" mark="random" markrgb="1 1 1"/>
<material name="groundplane" texture="groundplane" texrepeat="20 20"/>
<material name="wall" rgba=".7 .5 .3 1"/>
<material name="target" rgba=".6 .3 .3 1"/>
</asset>
<visual><headlight ambient=".4 .4 .4" diffuse=".8 .8 .8" specular="0.1 0.1 0.1"/><map znear=".01"/><quality shadowsize="2048"/></visual>
<worldbody>
<geom name="ground" size="40 40 0.25" pos="0 0 -0.1" type="plane" contype="1" conaffinity="0" material="groundplane"/>
<body name="particle" pos="1.2 1.2 0">
<geom name="particle_geom" type="sphere" size="0.1" rgba="0.0 0.0 1.0 0.0" contype="1"/>
<site name="particle_site" pos="0.0 0.0 0" size="0.2" rgba="0.3 0.6 0.3 1"/>
<joint name="ball_x" type="slide" pos="0 0 0" axis="1 0 0"/>
<joint name="ball_y" type="slide" pos="0 0 0" axis="0 1 0"/>
</body>
<site name="target_site" pos="0.0 0.0 0" size="0.2" material="target"/>
{walls}
</worldbody>
<actuator>
<motor joint="ball_x" ctrlrange="-1.0 1.0" ctrllimited="true" gear="100"/>
<motor joint="ball_y" ctrlrange="-1.0 1.0" ctrllimited="true" gear="100"/>
</actuator>
</mujoco>"""


class Maze:
    def __init__(self, layout):
        self.arr = parse_maze(layout)
        self.model = mujoco.MjModel.from_xml_string(point_maze_xml(self.arr))
        self.data = mujoco.MjData(self.model)
        self.target = np.array(list(zip(*np.where(self.arr == GOAL)))[0], dtype=np.float64)

    def set_state(self, qpos, qvel):
        self.data.qpos[:] = qpos
        self.data.qvel[:] = qvel
        mujoco.mj_forward(self.model, self.data)

    def step(self, action):
        action = np.clip(action, -1.0, 1.0)
        self.set_state(self.data.qpos.copy(), np.clip(self.data.qvel, -5.0, 5.0))  # clip_velocity
        self.data.ctrl[:] = action
        mujoco.mj_step(self.model, self.data)
        ob = np.concatenate([self.data.qpos, self.data.qvel])
        reward = 1.0 if np.linalg.norm(ob[0:2] - self.target) <= 0.5 else 0.0
        return ob, reward


# gridcraft: actions noop, up, down, left, right; a blocked move is a noop (teps = 0).
MOVES = [(0, 0), (0, -1), (0, 1), (-1, 0), (1, 0)]


def plan(arr, start, target, jitter_rng=None):
    w, h = arr.shape
    n = w * h
    xy = lambda s: (s % w, s // w)
    idx = lambda c: c[0] + c[1] * w

    def nxt(s, a):
        x, y = xy(s)
        nx, ny = x + MOVES[a][0], y + MOVES[a][1]
        if nx < 0 or nx >= w or ny < 0 or ny >= h or arr[nx, ny] == WALL:
            return s
        return idx((nx, ny))

    t = np.zeros((n, 5, n))
    for s in range(n):
        for a in range(5):
            t[s, a, nxt(s, a)] = 1.0
    r = np.zeros((n, 5))
    r[idx(target), :] = 1.0
    q = np.zeros((n, 5))
    for _ in range(50):
        q = r + 0.99 * t.dot(np.max(q, axis=1))
    s, ti, path = idx(start), idx(target), []
    for _ in range(100):
        s = nxt(s, int(np.argmax(q[s])))
        path.append(list(xy(s)))
        if s == ti:
            break
    return path


class Controller:
    """waypoint_controller.WaypointController with the waypoint jitter as a parameter."""

    def __init__(self, arr, jitter=0.0):
        self.arr, self.jitter = arr, jitter
        self._target = np.zeros(2)  # D4RL: -1000 * ONES, and ONES is zeros
        self._waypoints, self._idx, self._prev = [], 0, np.zeros(2)

    def action(self, loc, vel, target):
        grid = lambda p: (int(round(p[0])), int(round(p[1])))
        if np.linalg.norm(self._target - np.array(grid(target))) > 1e-3:
            start, tgt = grid(loc), grid(target)
            cells = plan(self.arr, start, tgt)
            self._waypoints = [np.array(c, dtype=np.float64) - (0.0 if tuple(c) == tgt else self.jitter) for c in cells]
            self._idx, self._prev, self._target = 0, np.array(start, dtype=np.float64), np.array(tgt, dtype=np.float64)
        dist = np.linalg.norm(loc - self._target)
        vel_norm = np.linalg.norm(self._prev - loc)
        not_solved = dist >= 0.1 or vel_norm >= 0.1
        wp = self._waypoints[self._idx] if not_solved else self._target
        act = 10.0 * (wp - loc) - 1.0 * vel
        if not_solved and np.linalg.norm(loc - wp) < 0.1 and vel_norm < 0.1:
            self._idx += 1
        self._prev = loc
        return np.clip(act, -1.0, 1.0), not not_solved


def main():
    layout, n_runs, n_steps, seed = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
    rng = np.random.default_rng(seed)
    maze = Maze(layout)
    open_cells = [list(map(int, c)) for c in zip(*np.where(maze.arr != WALL))]
    maze.set_state(np.array([3.0, 1.0]), np.zeros(2))
    maze.step(np.array([1.0, 0.0]))
    check = maze.data.qvel.tolist()
    runs = []
    for k in range(n_runs):
        cell = open_cells[rng.integers(len(open_cells))]
        qpos = np.array(cell, dtype=np.float64) + rng.uniform(-0.1, 0.1, 2)
        qvel = rng.normal(0.0, 3.0, 2)
        actions = rng.uniform(-1.5, 1.5, (n_steps, 2))
        if k % 2 == 1:
            actions = np.repeat(actions[::25], 25, axis=0)[:n_steps]
        maze.set_state(qpos, qvel)
        obs, rewards = [], []
        for a in actions:
            o, rew = maze.step(a)
            obs.append(o.tolist())
            rewards.append(rew)
        runs.append({"qpos": qpos.tolist(), "qvel": qvel.tolist(), "actions": actions.tolist(), "obs": obs, "rewards": rewards})
    goal = [int(v) for v in maze.target]
    plans = []
    for c in open_cells:
        for tgt in [goal, open_cells[rng.integers(len(open_cells))]]:
            plans.append({"start": c, "target": tgt, "path": plan(maze.arr, c, tgt)})
    closed = []
    for _ in range(3):
        cell = open_cells[rng.integers(len(open_cells))]
        qpos = np.array(cell, dtype=np.float64) + rng.uniform(-0.1, 0.1, 2)
        maze.set_state(qpos, np.zeros(2))
        ctl = Controller(maze.arr)
        obs = np.concatenate([maze.data.qpos, maze.data.qvel])
        trace, done_at = [], None
        for i in range(n_steps):
            act, done = ctl.action(obs[0:2], obs[2:4], maze.target)
            if done and done_at is None:
                done_at = i
            obs, _ = maze.step(act)
            trace.append(obs.tolist())
        closed.append({"qpos": qpos.tolist(), "obs": trace, "done_at": done_at})
    json.dump({"check": check, "runs": runs, "plans": plans, "closed_loop": closed}, sys.stdout)


if __name__ == "__main__":
    main()
