//! Maze2D as D4RL's d4rl/pointmaze/maze_model.py defines it: a point mass (sphere, radius 0.1) on
//! two slide joints, pushed by two motors (gear 100, ctrl ±1) through a maze of walls, one mj_step
//! per environment step, in MJCF generated from a layout string.
//!
//! D4RL's frame of coordinates: rows of the layout are x = qpos[0], columns are y = qpos[1]. The
//! particle body sits at (1.2, 1.2) and wall (w, h) at (w + 1, h + 1), so in qpos coordinates a
//! cell (w, h) is centred at (w − 0.2, h − 0.2) while targets and reset cells are the integers
//! (w, h). A step clips the action to ±1, clips qvel to ±5 and writes it back (set_state, so
//! mj_forward), then steps. Observation [qpos, qvel]; the sparse reward is 1 within 0.5 of the
//! target. Never terminates; truncated at D4RL's episode length.
pub mod controller;

use super::{BoxSpace, Env, EnvId, EnvSpec, EpisodeClock, ModelSource, Physics, ScoreRef, StepOutcome, check_len};
use cassette_data::error::{Error, Result};
use cassette_data::rng::Rng;
use std::fmt::Write;
use std::path::Path;

pub use controller::{D4rlRun, GenRow, WaypointController};

/// D4RL's four Maze2D layouts (rows separated by `\`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Layout {
    Open,
    Umaze,
    Medium,
    Large,
}

impl Layout {
    pub const ALL: [Layout; 4] = [Layout::Open, Layout::Umaze, Layout::Medium, Layout::Large];

    pub fn id(self) -> EnvId {
        match self {
            Layout::Open => EnvId::Maze2dOpen,
            Layout::Umaze => EnvId::Maze2dUmaze,
            Layout::Medium => EnvId::Maze2dMedium,
            Layout::Large => EnvId::Maze2dLarge,
        }
    }

    /// The layout string of d4rl/pointmaze/maze_model.py.
    pub fn text(self) -> &'static str {
        match self {
            Layout::Open => r"#######\#OOOOO#\#OOGOO#\#OOOOO#\#######",
            Layout::Umaze => r"#####\#GOO#\###O#\#OOO#\#####",
            Layout::Medium => r"########\#OO##OO#\#OO#OOO#\##OOO###\#OO#OOO#\#O#OO#O#\#OOO#OG#\########",
            Layout::Large => {
                r"############\#OOOO#OOOOO#\#O##O#O#O#O#\#OOOOOO#OOO#\#O####O###O#\#OO#O#OOOOO#\##O#O#O#O###\#OO#OOO#OGO#\############"
            }
        }
    }

    /// The D4RL environment it reproduces (sparse reward).
    pub fn reference(self) -> &'static str {
        match self {
            Layout::Open => "maze2d-open-v0 (D4RL)",
            Layout::Umaze => "maze2d-umaze-v1 (D4RL)",
            Layout::Medium => "maze2d-medium-v1 (D4RL)",
            Layout::Large => "maze2d-large-v1 (D4RL)",
        }
    }

    /// D4RL's time limit of the evaluation environment.
    pub fn max_episode_steps(self) -> usize {
        match self {
            Layout::Open => 150,
            Layout::Umaze => 300,
            Layout::Medium => 600,
            Layout::Large => 800,
        }
    }

    /// d4rl/infos.py, sparse reward.
    pub fn score(self) -> ScoreRef {
        self.id().score_ref().expect("every Maze2D layout has D4RL references")
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Tile {
    Wall,
    Empty,
    Goal,
}

/// A parsed layout: `rows × cols` tiles, indexed (x, y) = (row, column) as D4RL's maze_arr.
#[derive(Debug, Clone, PartialEq)]
pub struct Maze {
    rows: usize,
    cols: usize,
    tiles: Vec<Tile>,
}

impl Maze {
    /// Parses a layout string as maze_model.parse_maze: `#` wall, `G` goal, `O`, `0` or space empty.
    pub fn parse(text: &str) -> Result<Self> {
        let bad = |reason: String| Error::invalid(Path::new("maze2d layout"), "layout", reason);
        let lines: Vec<&str> = text.trim().split('\\').collect();
        let cols = lines[0].chars().count();
        let mut tiles = Vec::with_capacity(lines.len() * cols);
        for (x, line) in lines.iter().enumerate() {
            if line.chars().count() != cols {
                return Err(bad(format!("row {x} has {} tiles, row 0 has {cols}", line.chars().count())));
            }
            for (y, c) in line.chars().enumerate() {
                tiles.push(match c {
                    '#' => Tile::Wall,
                    'G' => Tile::Goal,
                    'O' | '0' | ' ' => Tile::Empty,
                    _ => return Err(bad(format!("row {x}, column {y}: unknown tile '{c}' (use # O G)"))),
                });
            }
        }
        let maze = Maze { rows: lines.len(), cols, tiles };
        if maze.cells(Tile::Goal).len() > 1 {
            return Err(bad("more than one goal G".into()));
        }
        if maze.cells(Tile::Empty).is_empty() {
            return Err(bad("no empty cell to start in".into()));
        }
        Ok(maze)
    }

    pub fn rows(&self) -> usize {
        self.rows
    }

    pub fn cols(&self) -> usize {
        self.cols
    }

    pub fn tile(&self, x: usize, y: usize) -> Tile {
        self.tiles[x * self.cols + y]
    }

    /// The cells of one kind, in row-major order (np.where's order).
    pub fn cells(&self, kind: Tile) -> Vec<[usize; 2]> {
        (0..self.rows)
            .flat_map(|x| (0..self.cols).map(move |y| [x, y]))
            .filter(|&[x, y]| self.tile(x, y) == kind)
            .collect()
    }

    /// D4RL's empty_and_goal_locations: the empty cells, then the goal. Resets and random
    /// targets pick uniformly from these.
    pub fn reset_cells(&self) -> Vec<[usize; 2]> {
        let mut v = self.cells(Tile::Empty);
        v.extend(self.cells(Tile::Goal));
        v
    }

    /// The evaluation target: the goal cell, else (as D4RL) the first empty cell.
    pub fn goal(&self) -> [f64; 2] {
        let c = self.cells(Tile::Goal).first().copied().unwrap_or_else(|| self.cells(Tile::Empty)[0]);
        [c[0] as f64, c[1] as f64]
    }

    /// maze_model.point_maze as MJCF. The textures, materials and visual settings are left out
    /// (they do not touch the physics; tests/env_maze2d.rs steps against the full model), and so
    /// is `coordinate="local"`, which MuJoCo 3 no longer accepts (local is its only frame).
    pub fn mjcf(&self) -> String {
        let mut walls = String::new();
        for [w, h] in self.cells(Tile::Wall) {
            let _ = write!(
                walls,
                r#"<geom conaffinity="1" type="box" name="wall_{w}_{h}" pos="{} {} 0" size="0.5 0.5 0.2"/>"#,
                w + 1,
                h + 1
            );
        }
        format!(
            r#"<mujoco model="point_maze">
<compiler inertiafromgeom="true" angle="radian"/>
<option timestep="0.01" gravity="0 0 0" iterations="20" integrator="Euler"/>
<default><joint damping="1" limited="false"/>
<geom friction=".5 .1 .1" density="1000" margin="0.002" condim="1" contype="2" conaffinity="1"/></default>
<worldbody>
<geom name="ground" size="40 40 0.25" pos="0 0 -0.1" type="plane" contype="1" conaffinity="0"/>
<body name="particle" pos="1.2 1.2 0">
<geom name="particle_geom" type="sphere" size="0.1" contype="1"/>
<site name="particle_site" pos="0 0 0" size="0.2"/>
<joint name="ball_x" type="slide" pos="0 0 0" axis="1 0 0"/>
<joint name="ball_y" type="slide" pos="0 0 0" axis="0 1 0"/>
</body>
<site name="target_site" pos="0 0 0" size="0.2"/>
{walls}
</worldbody>
<actuator>
<motor joint="ball_x" ctrlrange="-1 1" ctrllimited="true" gear="100"/>
<motor joint="ball_y" ctrlrange="-1 1" ctrllimited="true" gear="100"/>
</actuator>
</mujoco>"#
        )
    }
}

/// D4RL's two reward types; the registered maze2d-* environments are sparse.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reward {
    /// 1 when ‖qpos − target‖ ≤ 0.5, else 0.
    Sparse,
    /// exp(−‖qpos − target‖).
    Dense,
}

impl Reward {
    pub fn at(self, pos: [f64; 2], target: [f64; 2]) -> f64 {
        let d = ((pos[0] - target[0]).powi(2) + (pos[1] - target[1]).powi(2)).sqrt();
        match self {
            Reward::Sparse => f64::from(u8::from(d <= 0.5)),
            Reward::Dense => (-d).exp(),
        }
    }
}

pub struct Maze2d {
    spec: EnvSpec,
    physics: Physics,
    maze: Maze,
    reset_cells: Vec<[usize; 2]>,
    target: [f64; 2],
    reward: Reward,
    obs: [f64; 4],
    clock: EpisodeClock,
}

impl Maze2d {
    /// One of D4RL's mazes with its evaluation target (the goal cell) and sparse reward.
    pub fn new(layout: Layout) -> Result<Self> {
        let maze = Maze::parse(layout.text())?;
        let physics = Physics::from_mjcf(&maze.mjcf(), layout.id().as_str())?;
        let spec = EnvSpec {
            id: layout.id(),
            reference: layout.reference(),
            model: ModelSource::Generated,
            observation: BoxSpace::unbounded(4),
            action: BoxSpace { low: vec![-1.0; 2], high: vec![1.0; 2] },
            dt: physics.timestep(),
            max_episode_steps: layout.max_episode_steps(),
            score: Some(layout.score()),
        };
        let target = maze.goal();
        let reset_cells = maze.reset_cells();
        let mut env = Maze2d {
            spec,
            physics,
            maze,
            reset_cells,
            target,
            reward: Reward::Sparse,
            obs: [0.0; 4],
            clock: EpisodeClock::new(layout.max_episode_steps()),
        };
        env.observe();
        Ok(env)
    }

    /// The same maze with D4RL's dense reward instead.
    pub fn with_reward(mut self, reward: Reward) -> Self {
        self.reward = reward;
        self
    }

    pub fn maze(&self) -> &Maze {
        &self.maze
    }

    pub fn target(&self) -> [f64; 2] {
        self.target
    }

    pub fn set_target(&mut self, target: [f64; 2]) {
        self.target = target;
    }

    /// maze_model.set_target() without an argument: a reset cell + U(±0.1) per coordinate.
    pub fn random_target(&self, rng: &mut Rng) -> [f64; 2] {
        self.near_random_cell(rng)
    }

    fn near_random_cell(&self, rng: &mut Rng) -> [f64; 2] {
        let c = self.reset_cells[rng.below(self.reset_cells.len())];
        [c[0] as f64 + rng.range(-0.1, 0.1), c[1] as f64 + rng.range(-0.1, 0.1)]
    }

    fn observe(&mut self) {
        let (q, v) = (self.physics.qpos(), self.physics.qvel());
        self.obs = [q[0], q[1], v[0], v[1]];
    }
}

impl Env for Maze2d {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    /// maze_model.reset_model: a uniform reset cell + U(±0.1), qvel ~ N(0, 0.1²).
    fn reset(&mut self, seed: u64) -> &[f64] {
        let mut rng = Rng::new(seed);
        self.physics.reset();
        let qpos = self.near_random_cell(&mut rng);
        let qvel = [0.1 * rng.normal_f64(), 0.1 * rng.normal_f64()];
        self.physics.set_state(&qpos, &qvel).expect("the maze has two dofs");
        self.clock.restart();
        self.observe();
        &self.obs
    }

    fn step(&mut self, action: &[f64]) -> Result<StepOutcome> {
        check_len(self.spec.id, "action", action, 2)?;
        let ctrl = [action[0].clamp(-1.0, 1.0), action[1].clamp(-1.0, 1.0)];
        let (q, v) = (self.physics.qpos(), self.physics.qvel());
        let (qpos, qvel) = ([q[0], q[1]], [v[0].clamp(-5.0, 5.0), v[1].clamp(-5.0, 5.0)]);
        self.physics.set_state(&qpos, &qvel)?;
        self.physics.step(&ctrl, 1);
        self.observe();
        let reward = self.reward.at([self.obs[0], self.obs[1]], self.target);
        Ok(self.clock.tick(reward, false))
    }

    fn observation(&self) -> &[f64] {
        &self.obs
    }

    fn set_state(&mut self, qpos: &[f64], qvel: &[f64]) -> Result<()> {
        self.physics.set_state(qpos, qvel)?;
        self.observe();
        Ok(())
    }

    state_from_physics!();
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_check_value_of_the_notes() {
        // From qpos (3, 1), qvel 0, action (1, 0), one step gives qvel_x = 0.238164 (MuJoCo 3.17):
        // 100 N on 4.18879 kg with damping 1, implicit in Euler: 0.01·100 / (4.18879 + 0.01).
        let mut env = Maze2d::new(Layout::Umaze).unwrap();
        env.set_state(&[3.0, 1.0], &[0.0, 0.0]).unwrap();
        env.step(&[1.0, 0.0]).unwrap();
        let v = env.observation()[2];
        assert!((v - 0.238164).abs() < 5e-7, "{v}");
        assert_eq!(env.observation()[3], 0.0);
    }

    #[test]
    fn layouts_parse_with_d4rl_goals_and_sizes() {
        // Goal cells: umaze (1,1), medium (6,6), large (7,9), open (2,3).
        for (layout, goal, rows, cols) in [
            (Layout::Umaze, [1.0, 1.0], 5, 5),
            (Layout::Medium, [6.0, 6.0], 8, 8),
            (Layout::Large, [7.0, 9.0], 9, 12),
            (Layout::Open, [2.0, 3.0], 5, 7),
        ] {
            let m = Maze::parse(layout.text()).unwrap();
            assert_eq!((m.goal(), m.rows(), m.cols()), (goal, rows, cols), "{layout:?}");
            assert_eq!(*m.reset_cells().last().unwrap(), [goal[0] as usize, goal[1] as usize]);
        }
        let err = Maze::parse(r"###\#X#\###").unwrap_err().to_string();
        assert!(err.contains("layout: row 1, column 1: unknown tile 'X'"), "{err}");
        assert!(Maze::parse(r"###\#G#\#G#\###").unwrap_err().to_string().contains("more than one goal"));
        assert!(Maze::parse(r"####\#O#\###").unwrap_err().to_string().contains("row 1 has 3 tiles"));
    }

    #[test]
    fn the_point_mass_has_d4rl_mass_and_never_crosses_a_wall() {
        let mut env = Maze2d::new(Layout::Umaze).unwrap();
        // Row 2 of umaze is "###O#": from (1, 2) pushing +x runs into wall cell (2, 2), which spans
        // x ∈ [1.3, 2.3] in qpos coordinates, so the sphere centre stops near 1.2.
        env.set_state(&[1.0, 2.0], &[0.0, 0.0]).unwrap();
        for _ in 0..300 {
            env.step(&[1.0, 0.0]).unwrap();
        }
        let x = env.observation()[0];
        assert!(x > 1.1 && x < 1.25, "x = {x}");
        // Velocities are clipped to ±5 before each step.
        env.set_state(&[3.0, 1.0], &[9.0, -9.0]).unwrap();
        env.step(&[0.0, 0.0]).unwrap();
        assert!(env.observation()[2] <= 5.0 && env.observation()[3] >= -5.0);
    }

    #[test]
    fn reset_follows_the_d4rl_distribution() {
        let mut env = Maze2d::new(Layout::Medium).unwrap();
        let cells = env.maze().reset_cells();
        let mut seen = std::collections::BTreeSet::new();
        for seed in 0..400 {
            let o = env.reset(seed).to_vec();
            let cell = [o[0].round() as usize, o[1].round() as usize];
            assert!(
                cells.contains(&cell) && (o[0] - cell[0] as f64).abs() <= 0.1 && (o[1] - cell[1] as f64).abs() <= 0.1,
                "{o:?}"
            );
            assert!(o[2].abs() < 0.6 && o[3].abs() < 0.6);
            seen.insert(cell);
        }
        assert_eq!(seen.len(), cells.len(), "400 resets reach every reset cell");
        // Sparse reward against the goal (6, 6); dense = exp(−distance).
        env.set_state(&[6.3, 6.3], &[0.0, 0.0]).unwrap();
        assert_eq!(env.step(&[0.0, 0.0]).unwrap().reward, 1.0);
        assert!((Reward::Dense.at([6.0, 7.0], [6.0, 6.0]) - (-1.0f64).exp()).abs() < 1e-15);
    }
}
