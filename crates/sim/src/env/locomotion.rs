//! Gym-MuJoCo locomotion as gymnasium 1.4.0 defines it: Hopper-v5, Walker2d-v5 (with D4RL's
//! walker2d.xml, feet friction 0.9/1.9) and HalfCheetah-v5, with their default arguments.
//!
//! A step writes the action to ctrl (MuJoCo clamps it to ctrlrange; the control cost uses the
//! action as given) and runs `frame_skip` mj_steps. Observation: qpos without the x position, then
//! qvel (clipped to ±10 for hopper and walker). Reward: forward velocity Δx / dt, plus 1 while
//! healthy (hopper, walker), minus the weighted ‖action‖². Hopper and walker terminate when
//! unhealthy; the cheetah never does. Episodes are truncated at 1000 steps.
use super::{BoxSpace, Env, EnvId, EnvSpec, EpisodeClock, ModelSource, Physics, ScoreRef, StepOutcome, check_len};
use crate::assets;
use cassette_data::error::Result;
use cassette_data::rng::Rng;
use std::path::Path;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Robot {
    Hopper,
    Walker2d,
    HalfCheetah,
}

/// gymnasium's is_healthy: every bound is open, (low, high).
#[derive(Debug, Clone, Copy)]
struct Healthy {
    /// Torso height qpos[1].
    z: (f64, f64),
    /// Torso pitch qpos[2].
    angle: (f64, f64),
    /// Every entry of qpos[2..] and qvel (hopper only).
    state: Option<(f64, f64)>,
}

/// How reset draws the start state around the default pose.
#[derive(Debug, Clone, Copy)]
enum ResetNoise {
    /// qpos and qvel each + U(−s, s).
    Uniform(f64),
    /// qpos + U(−s, s), qvel + s·N(0, 1) (the cheetah).
    UniformNormal(f64),
}

#[derive(Debug, Clone, Copy)]
struct Params {
    id: EnvId,
    reference: &'static str,
    xml: &'static str,
    frame_skip: usize,
    ctrl_cost_weight: f64,
    /// The reward for a healthy step and the health test; None = never terminates.
    healthy: Option<(f64, Healthy)>,
    qvel_clip: Option<f64>,
    reset: ResetNoise,
}

impl Robot {
    pub fn id(self) -> EnvId {
        self.params().id
    }

    pub fn score(self) -> ScoreRef {
        self.id().score_ref().expect("every locomotion robot has D4RL references")
    }

    fn params(self) -> Params {
        match self {
            Robot::Hopper => Params {
                id: EnvId::Hopper,
                reference: "Hopper-v5 (gymnasium 1.4.0)",
                xml: "gymnasium/hopper.xml",
                frame_skip: 4,
                ctrl_cost_weight: 1e-3,
                healthy: Some((
                    1.0,
                    Healthy { z: (0.7, f64::INFINITY), angle: (-0.2, 0.2), state: Some((-100.0, 100.0)) },
                )),
                qvel_clip: Some(10.0),
                reset: ResetNoise::Uniform(5e-3),
            },
            Robot::Walker2d => Params {
                id: EnvId::Walker2d,
                reference: "Walker2d-v5 (gymnasium 1.4.0) with xml_file = walker2d.xml (D4RL's feet friction)",
                xml: "gymnasium/walker2d.xml",
                frame_skip: 4,
                ctrl_cost_weight: 1e-3,
                healthy: Some((1.0, Healthy { z: (0.8, 2.0), angle: (-1.0, 1.0), state: None })),
                qvel_clip: Some(10.0),
                reset: ResetNoise::Uniform(5e-3),
            },
            Robot::HalfCheetah => Params {
                id: EnvId::HalfCheetah,
                reference: "HalfCheetah-v5 (gymnasium 1.4.0)",
                xml: "gymnasium/half_cheetah.xml",
                frame_skip: 5,
                ctrl_cost_weight: 0.1,
                healthy: None,
                qvel_clip: None,
                reset: ResetNoise::UniformNormal(0.1),
            },
        }
    }
}

pub struct Locomotion {
    params: Params,
    spec: EnvSpec,
    physics: Physics,
    /// gymnasium's init_qpos (the model's qpos0); init_qvel is zero.
    init_qpos: Vec<f64>,
    obs: Vec<f64>,
    clock: EpisodeClock,
}

impl Locomotion {
    /// Loads the robot's gymnasium XML from the asset directory, checking its pinned sha256.
    pub fn new(robot: Robot, assets_dir: &Path) -> Result<Self> {
        let params = robot.params();
        let path = assets::require_pinned(assets_dir, params.xml)?;
        let physics = Physics::from_file(&path)?;
        let (nq, nv) = (physics.nq(), physics.nv());
        let ranges = physics.ctrl_range();
        let spec = EnvSpec {
            id: params.id,
            reference: params.reference,
            model: ModelSource::File(path),
            observation: BoxSpace::unbounded(nq - 1 + nv),
            action: BoxSpace {
                low: ranges.iter().map(|r| r[0]).collect(),
                high: ranges.iter().map(|r| r[1]).collect(),
            },
            dt: physics.timestep() * params.frame_skip as f64,
            max_episode_steps: 1000,
            score: Some(robot.score()),
        };
        let init_qpos = physics.qpos0().to_vec();
        let mut env = Locomotion {
            params,
            spec,
            physics,
            init_qpos,
            obs: vec![0.0; nq - 1 + nv],
            clock: EpisodeClock::new(1000),
        };
        env.observe();
        Ok(env)
    }

    fn observe(&mut self) {
        let (q, v) = (self.physics.qpos(), self.physics.qvel());
        let clip = self.params.qvel_clip.unwrap_or(f64::INFINITY);
        self.obs.clear();
        self.obs.extend_from_slice(&q[1..]);
        self.obs.extend(v.iter().map(|x| x.clamp(-clip, clip)));
    }

    fn is_healthy(&self, h: &Healthy) -> bool {
        let inside = |x: f64, (lo, hi): (f64, f64)| lo < x && x < hi;
        let (q, v) = (self.physics.qpos(), self.physics.qvel());
        let state_ok = h.state.is_none_or(|r| q[2..].iter().chain(v).all(|&x| inside(x, r)));
        state_ok && inside(q[1], h.z) && inside(q[2], h.angle)
    }
}

impl Env for Locomotion {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, seed: u64) -> &[f64] {
        let mut rng = Rng::new(seed);
        self.physics.reset();
        let (nq, nv) = (self.physics.nq(), self.physics.nv());
        let (s, normal_qvel) = match self.params.reset {
            ResetNoise::Uniform(s) => (s, false),
            ResetNoise::UniformNormal(s) => (s, true),
        };
        let qpos: Vec<f64> = (0..nq).map(|i| self.init_qpos[i] + rng.range(-s, s)).collect();
        let qvel: Vec<f64> =
            (0..nv).map(|_| if normal_qvel { s * rng.normal_f64() } else { rng.range(-s, s) }).collect();
        self.physics.set_state(&qpos, &qvel).expect("lengths come from the model");
        self.clock.restart();
        self.observe();
        &self.obs
    }

    fn step(&mut self, action: &[f64]) -> Result<StepOutcome> {
        check_len(self.spec.id, "action", action, self.spec.action.dim())?;
        let x_before = self.physics.qpos()[0];
        self.physics.step(action, self.params.frame_skip);
        let forward = (self.physics.qpos()[0] - x_before) / self.spec.dt;
        self.observe();
        let ctrl_cost = self.params.ctrl_cost_weight * action.iter().map(|a| a * a).sum::<f64>();
        let (reward, terminated) = match &self.params.healthy {
            Some((bonus, h)) => {
                let healthy = self.is_healthy(h);
                (forward + if healthy { *bonus } else { 0.0 } - ctrl_cost, !healthy)
            }
            None => (forward - ctrl_cost, false),
        };
        Ok(self.clock.tick(reward, terminated))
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

    fn frames_per_step(&self) -> usize {
        self.params.frame_skip
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::assets::test_dir;

    #[test]
    fn specs_match_gymnasium() {
        // (obs dim, action dim, dt) of Hopper-v5, Walker2d-v5 and HalfCheetah-v5.
        for (robot, obs, act, dt) in
            [(Robot::Hopper, 11, 3, 0.008), (Robot::Walker2d, 17, 6, 0.008), (Robot::HalfCheetah, 17, 6, 0.05)]
        {
            let env = Locomotion::new(robot, &test_dir()).unwrap();
            let s = env.spec();
            assert_eq!((s.observation.dim(), s.action.dim()), (obs, act), "{}", s.id);
            assert!((s.dt - dt).abs() < 1e-12, "{}: dt {}", s.id, s.dt);
            assert!(s.action.low.iter().all(|&l| l == -1.0) && s.action.high.iter().all(|&h| h == 1.0));
        }
    }

    #[test]
    fn reset_is_seeded_and_near_the_default_pose() {
        let mut env = Locomotion::new(Robot::Hopper, &test_dir()).unwrap();
        let a = env.reset(3).to_vec();
        let b = env.reset(3).to_vec();
        let c = env.reset(4).to_vec();
        assert_eq!(a, b);
        assert_ne!(a, c);
        // qpos[1] (z) starts at 1.25 ± 5e-3; velocities within ±5e-3.
        assert!((a[0] - 1.25).abs() <= 5e-3 && a[5..].iter().all(|v| v.abs() <= 5e-3), "{a:?}");
    }

    #[test]
    fn a_hopper_that_falls_terminates_without_the_healthy_bonus() {
        let mut env = Locomotion::new(Robot::Hopper, &test_dir()).unwrap();
        env.reset(0);
        let mut q = env.qpos().to_vec();
        q[1] = 0.5; // torso below the healthy height 0.7
        env.set_state(&q, &vec![0.0; env.qvel().len()]).unwrap();
        let out = env.step(&[0.0, 0.0, 0.0]).unwrap();
        assert!(out.terminated && !out.truncated);
        // No bonus and no control cost: the reward is the forward velocity alone.
        let forward = (env.qpos()[0] - q[0]) / env.spec().dt;
        assert_eq!(out.reward, forward);
    }

    #[test]
    fn a_wrong_or_missing_xml_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let err = Locomotion::new(Robot::Walker2d, dir.path()).err().unwrap().to_string();
        assert!(err.contains("gymnasium/walker2d.xml") && err.contains("not found"), "{err}");
        std::fs::create_dir_all(dir.path().join("gymnasium")).unwrap();
        // walker2d_v5.xml is a valid model with other feet friction: the pin catches it.
        std::fs::copy(test_dir().join("gymnasium/walker2d_v5.xml"), dir.path().join("gymnasium/walker2d.xml")).unwrap();
        let err = Locomotion::new(Robot::Walker2d, dir.path()).err().unwrap().to_string();
        assert!(
            err.contains("asset gymnasium/walker2d.xml: sha256 is 6bed53a6") && err.contains("expected ac13373c"),
            "{err}"
        );
    }
}
