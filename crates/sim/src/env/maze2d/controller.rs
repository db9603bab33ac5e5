//! D4RL's Maze2D expert (d4rl/pointmaze/waypoint_controller.py, q_iteration.py) and its
//! dataset run (scripts/generation/generate_maze2d_datasets.py).
//!
//! Planning: Q-iteration on the cell grid (actions noop, up (0,−1), down (0,+1), left (−1,0),
//! right (+1,0); a move into a wall or off the grid is a noop; reward 1 in the target cell; 50
//! iterations from zero, γ 0.99), then the greedy rollout (ties to the lowest action, at most 100
//! cells) from the rounded position. Every waypoint but the target is its cell minus U(0,1)·0.2 per
//! coordinate. Control: clip(10·(waypoint − pos) − vel, ±1). "Moved" is the distance travelled
//! since the last call; the next waypoint is taken when within 0.1 of the current one and moved
//! < 0.1, and the task is done when within 0.1 of the rounded target and moved < 0.1.
use super::{Env, Layout, Maze, Maze2d, Tile};
use cassette_data::error::Result;
use cassette_data::rng::Rng;

/// The grid moves in gridcraft's order.
const MOVES: [[i64; 2]; 5] = [[0, 0], [0, -1], [0, 1], [-1, 0], [1, 0]];
const ITERATIONS: usize = 50;
const GAMMA: f64 = 0.99;
const MAX_WAYPOINTS: usize = 100;
const SOLVE_THRESH: f64 = 0.1;
const P_GAIN: f64 = 10.0;
const D_GAIN: f64 = -1.0;

/// Python's `int(round(x))`: ties go to the even integer.
fn gridify(p: [f64; 2]) -> [i64; 2] {
    [p[0].round_ties_even() as i64, p[1].round_ties_even() as i64]
}

fn norm(a: [f64; 2], b: [f64; 2]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

pub struct WaypointController {
    rows: usize,
    /// next[s][a]: the cell reached from state s = x + y·rows by move a.
    next: Vec<[usize; 5]>,
    jitter: f64,
    rng: Rng,
    /// The rounded target the waypoints lead to. D4RL starts it at −1000·ONES, and its ONES is
    /// zeros, so (0, 0); a target rounding to (0, 0) (always a wall here) would not plan.
    target: [f64; 2],
    waypoints: Vec<[f64; 2]>,
    at: usize,
    prev: [f64; 2],
}

impl WaypointController {
    /// D4RL's controller for `maze`, its waypoint jitter drawn from `seed`.
    pub fn new(maze: &Maze, seed: u64) -> Self {
        let rows = maze.rows();
        let n = rows * maze.cols();
        let open = |x: i64, y: i64| {
            x >= 0
                && y >= 0
                && (x as usize) < rows
                && (y as usize) < maze.cols()
                && maze.tile(x as usize, y as usize) != Tile::Wall
        };
        let next = (0..n)
            .map(|s| {
                let (x, y) = ((s % rows) as i64, (s / rows) as i64);
                MOVES
                    .map(|[dx, dy]| if open(x + dx, y + dy) { (x + dx) as usize + (y + dy) as usize * rows } else { s })
            })
            .collect();
        WaypointController {
            rows,
            next,
            jitter: 0.2,
            rng: Rng::new(seed),
            target: [0.0; 2],
            waypoints: Vec::new(),
            at: 0,
            prev: [0.0; 2],
        }
    }

    /// Scales the waypoint jitter (D4RL: 0.2); 0 makes the controller deterministic.
    pub fn with_jitter(mut self, jitter: f64) -> Self {
        self.jitter = jitter;
        self
    }

    fn index(&self, c: [i64; 2]) -> usize {
        let clamp = |v: i64, n: usize| v.clamp(0, n as i64 - 1) as usize;
        clamp(c[0], self.rows) + clamp(c[1], self.next.len() / self.rows) * self.rows
    }

    /// The greedy cell path from `start` to `target` (cells as (x, y); off-grid cells are clamped
    /// onto the grid, where D4RL would fail).
    pub fn plan(&self, start: [i64; 2], target: [i64; 2]) -> Vec<[i64; 2]> {
        let n = self.next.len();
        let goal = self.index(target);
        let mut q = vec![[0.0f64; 5]; n];
        let mut v = vec![0.0f64; n];
        for _ in 0..ITERATIONS {
            for (vs, qs) in v.iter_mut().zip(&q) {
                *vs = qs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            }
            for (s, qs) in q.iter_mut().enumerate() {
                let r = if s == goal { 1.0 } else { 0.0 };
                for a in 0..5 {
                    qs[a] = r + GAMMA * v[self.next[s][a]];
                }
            }
        }
        let mut s = self.index(start);
        let mut path = Vec::new();
        for _ in 0..MAX_WAYPOINTS {
            // np.argmax: the first maximum.
            let a = (0..5).fold(0, |best, a| if q[s][a] > q[s][best] { a } else { best });
            s = self.next[s][a];
            path.push([(s % self.rows) as i64, (s / self.rows) as i64]);
            if s == goal {
                break;
            }
        }
        path
    }

    fn new_target(&mut self, start: [f64; 2], target: [f64; 2]) {
        let (start, target) = (gridify(start), gridify(target));
        let path = self.plan(start, target);
        self.waypoints = path
            .iter()
            .map(|&c| {
                let mut w = [c[0] as f64, c[1] as f64];
                if c != target {
                    for x in &mut w {
                        *x -= self.rng.unit_f64() * self.jitter;
                    }
                }
                w
            })
            .collect();
        self.at = 0;
        self.prev = [start[0] as f64, start[1] as f64];
        self.target = [target[0] as f64, target[1] as f64];
    }

    /// The action toward `target` from position `pos` with velocity `vel`, and whether the task
    /// is done (arrived and settled).
    pub fn action(&mut self, pos: [f64; 2], vel: [f64; 2], target: [f64; 2]) -> ([f64; 2], bool) {
        let cell = gridify(target);
        if norm(self.target, [cell[0] as f64, cell[1] as f64]) > 1e-3 {
            self.new_target(pos, target);
        }
        let moved = norm(self.prev, pos);
        let solved = norm(pos, self.target) < SOLVE_THRESH && moved < SOLVE_THRESH;
        // Settling on the last waypoint (the target) is `solved`, so the index stays in range; only
        // a path cut at 100 cells could run past it (D4RL fails there), and then the last is held.
        let wp = if solved { self.target } else { self.waypoints[self.at.min(self.waypoints.len() - 1)] };
        let act = [0, 1].map(|i| (P_GAIN * (wp[i] - pos[i]) + D_GAIN * vel[i]).clamp(-1.0, 1.0));
        if !solved && norm(pos, wp) < SOLVE_THRESH && moved < SOLVE_THRESH {
            self.at += 1;
        }
        self.prev = pos;
        (act, solved)
    }
}

/// One row of D4RL's Maze2D generation run, before the rewards are relabelled.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GenRow {
    /// The observation the action was computed from (see [`D4rlRun`] on goal switches).
    pub obs: [f64; 4],
    pub action: [f64; 2],
    /// infos/goal: the target the controller was steering to.
    pub goal: [f64; 2],
    /// infos/qpos, infos/qvel: the simulator's state when the row was written.
    pub qpos: [f64; 2],
    pub qvel: [f64; 2],
    /// The simulator's observation after the step (the true next state, which the next row's
    /// `obs` repeats except after a goal switch).
    pub next_obs: [f64; 4],
    /// The controller arrived or the step cap (the evaluation episode length) was hit; a new
    /// random target follows. D4RL stored it as `terminals`; it is a timeout in meaning.
    pub goal_switch: bool,
}

/// generate_maze2d_datasets.py: one continuous run from a single reset; whenever the controller
/// is done, or the evaluation episode length has passed since the last switch, a new random
/// target is drawn and the run goes on without a reset. With noise, N(0, σ²) is added to the
/// controller's action before the clip. As in D4RL, the row after a switch repeats the
/// observation of the switching row (the script does not advance it), while qpos/qvel show where
/// the point mass really is.
pub struct D4rlRun {
    env: Maze2d,
    controller: WaypointController,
    rng: Rng,
    noise: Option<f64>,
    obs: [f64; 4],
    since_switch: usize,
    cap: usize,
}

impl D4rlRun {
    pub fn new(layout: Layout, seed: u64, noise: Option<f64>) -> Result<Self> {
        let mut rng = Rng::new(seed);
        let mut env = Maze2d::new(layout)?;
        let controller = WaypointController::new(env.maze(), rng.next_u64());
        let target = env.random_target(&mut rng);
        env.set_target(target);
        let o = env.reset(rng.next_u64());
        let obs = [o[0], o[1], o[2], o[3]];
        Ok(D4rlRun { env, controller, rng, noise, obs, since_switch: 0, cap: layout.max_episode_steps() })
    }

    pub fn env(&self) -> &Maze2d {
        &self.env
    }

    /// Computes the next row and steps the simulator.
    pub fn next_row(&mut self) -> Result<GenRow> {
        let s = self.obs;
        let goal = self.env.target();
        let (mut act, mut done) = self.controller.action([s[0], s[1]], [s[2], s[3]], goal);
        if let Some(sigma) = self.noise {
            for a in &mut act {
                *a += sigma * self.rng.normal_f64();
            }
        }
        let act = act.map(|a| a.clamp(-1.0, 1.0));
        done |= self.since_switch >= self.cap;
        let (q, v) = (self.env.qpos(), self.env.qvel());
        let (qpos, qvel) = ([q[0], q[1]], [v[0], v[1]]);
        self.env.step(&act)?;
        let o = self.env.observation();
        let row =
            GenRow { obs: s, action: act, goal, qpos, qvel, next_obs: [o[0], o[1], o[2], o[3]], goal_switch: done };
        self.since_switch += 1;
        if done {
            let target = self.env.random_target(&mut self.rng);
            self.env.set_target(target);
            self.since_switch = 0;
        } else {
            self.obs = row.next_obs;
        }
        Ok(row)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rounding_is_pythons() {
        assert_eq!(gridify([2.5, 3.5]), [2, 4]);
        assert_eq!(gridify([-0.5, 1.49]), [0, 1]);
    }

    #[test]
    fn the_planner_walks_around_the_u() {
        let maze = Maze::parse(Layout::Umaze.text()).unwrap();
        let c = WaypointController::new(&maze, 0);
        // From the bottom-left (3, 1) to the goal (1, 1): right along row 3, up column 3, back row 1.
        assert_eq!(c.plan([3, 1], [1, 1]), vec![[3, 2], [3, 3], [2, 3], [1, 3], [1, 2], [1, 1]]);
        assert_eq!(c.plan([1, 1], [1, 1]), vec![[1, 1]]);
    }

    #[test]
    fn the_controller_reaches_the_goal_from_every_cell_of_every_maze() {
        for layout in Layout::ALL {
            let mut env = Maze2d::new(layout).unwrap();
            let goal = env.target();
            for (k, cell) in env.maze().reset_cells().into_iter().enumerate() {
                let mut ctl = WaypointController::new(env.maze(), k as u64);
                env.set_state(&[cell[0] as f64, cell[1] as f64], &[0.0, 0.0]).unwrap();
                let mut arrived = None;
                for t in 0..layout.max_episode_steps() {
                    let o = env.observation().to_vec();
                    let (act, done) = ctl.action([o[0], o[1]], [o[2], o[3]], goal);
                    if done {
                        arrived = Some(t);
                        break;
                    }
                    env.step(&act).unwrap();
                }
                let o = env.observation();
                assert!(arrived.is_some(), "{layout:?} from {cell:?}: at ({:.2}, {:.2}) after the episode", o[0], o[1]);
                assert!(norm([o[0], o[1]], goal) < SOLVE_THRESH);
            }
        }
    }

    #[test]
    fn the_run_switches_goals_and_repeats_d4rls_row() {
        let mut run = D4rlRun::new(Layout::Umaze, 5, None).unwrap();
        let rows: Vec<GenRow> = (0..3000).map(|_| run.next_row().unwrap()).collect();
        let switches: Vec<usize> = rows.iter().enumerate().filter(|(_, r)| r.goal_switch).map(|(i, _)| i).collect();
        assert!(switches.len() >= 5, "{} goal switches in 3000 steps", switches.len());
        let i = switches[0];
        assert_eq!(rows[i + 1].obs, rows[i].obs, "the row after a switch keeps the observation");
        assert_ne!(rows[i + 1].qpos, [rows[i].obs[0], rows[i].obs[1]], "while qpos moved on");
        assert_ne!(rows[i + 1].goal, rows[i].goal);
        // Same seed, same run; noise changes the actions.
        let mut again = D4rlRun::new(Layout::Umaze, 5, None).unwrap();
        assert!(rows.iter().take(500).all(|r| again.next_row().unwrap() == *r));
        let mut noisy = D4rlRun::new(Layout::Umaze, 5, Some(0.5)).unwrap();
        assert!((0..50).any(|t| noisy.next_row().unwrap().action != rows[t].action));
    }
}
