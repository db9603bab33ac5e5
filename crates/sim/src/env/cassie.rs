//! Cassie (the MuJoCo Menagerie biped) as an environment: the control loop of an expert family
//! (PD targets at the family's rate, its gait clock), pushes, and a grid of commands. An episode
//! is one [`EpisodePlan`] (command, length, push): [`Cassie::begin`] starts one, and
//! `reset(seed)` starts the grid's episode `seed`. The action is the ten motors' PD targets minus
//! their offsets; the reward is the named terms of `reward::reward`.
use super::{BoxSpace, Env, EnvId, EnvSpec, EpisodeClock, ModelSource, StepInfo, StepOutcome, check_len};
use crate::assets;
use crate::policy::control::{Actuation, ControlSpec};
use crate::reward::{self, RobotState, TERM_NAMES};
use crate::sim::cassie::{ACTION_OFFSET, MOTOR_NAMES, NQ, NU, NV};
use crate::sim::observe::{Layout, ObsContext};
use crate::sim::{CassieSim, Health, StepSample};
use cassette_data::error::{Error, Result};
use cassette_data::record::{DatasetSpec, Dim};
use std::path::Path;

/// A push on the pelvis during an episode.
#[derive(Debug, Clone, PartialEq)]
pub struct Push {
    /// Policy step at which the push starts.
    pub start_step: usize,
    /// World-frame force on the pelvis (N).
    pub force: [f64; 3],
    /// Physics steps it lasts.
    pub sim_steps: usize,
}

/// One episode: its command, length and push, a pure function of (recipe, seed, id)
/// (`collect::plan` makes them from a recipe; the evaluator makes its own).
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodePlan {
    pub episode_id: u64,
    pub command_speed: f64,
    pub command_turn_rate: f64,
    pub policy_steps: usize,
    pub push: Option<Push>,
    /// The speed the acting policy is commanded when it is not the recorded `command_speed`
    /// (a recipe's `[relabel]`): the dataset's observation, reward and command columns keep
    /// `command_speed`, so the behaviour earns less than the expert would for that command.
    pub acting_speed: Option<f64>,
    /// A command that changes inside the episode (a recipe's `[command_change]`).
    pub command_change: Option<CommandChange>,
}

/// The command an episode switches to: from policy step `at_step`, in a step (`ramp_steps` 0) or
/// a linear ramp over `ramp_steps` policy steps.
#[derive(Debug, Clone, PartialEq)]
pub struct CommandChange {
    pub at_step: usize,
    pub speed: f64,
    pub turn_rate: f64,
    pub ramp_steps: usize,
}

impl EpisodePlan {
    /// The recorded command (speed, turn rate) in effect at policy step `step`.
    pub fn command_at(&self, step: usize) -> [f64; 2] {
        let from = [self.command_speed, self.command_turn_rate];
        let Some(c) = self.command_change.as_ref().filter(|c| step >= c.at_step) else { return from };
        let done = if c.ramp_steps == 0 { 1.0 } else { ((step - c.at_step + 1) as f64 / c.ramp_steps as f64).min(1.0) };
        [from[0] + done * (c.speed - from[0]), from[1] + done * (c.turn_rate - from[1])]
    }

    /// What the acting policy is commanded at `step`: the recorded command, shifted by the
    /// relabel offset when there is one.
    pub fn acting_command_at(&self, step: usize) -> [f64; 2] {
        let [speed, turn] = self.command_at(step);
        [speed + self.acting_speed.map_or(0.0, |a| a - self.command_speed), turn]
    }
}

/// Watches a Cassie episode as it runs (e.g. a hardware-style log recorder). It only reads: the
/// episode is the same with and without one.
pub trait EpisodeObserver {
    /// At the start of policy step `step`, before its physics steps: sim time (s), the command in
    /// effect and the policy's action (the dataset's action row).
    fn control_step(&mut self, step: usize, time: f64, speed: f64, turn_rate: f64, action: &[f32]);
    /// After each physics step (2 kHz), with the state that step started from.
    fn sim_step(&mut self, sample: &StepSample<'_>);
}

/// The dataset spec of Cassie episodes (and of conversions of their logs): the observation
/// layout, the motors' PD targets as actions, the reward terms and the rates.
pub fn dataset_spec(layout: Layout, control: &ControlSpec, sim_dt: f64) -> DatasetSpec {
    DatasetSpec {
        observation_layout: layout.name().into(),
        observations: layout.dims(),
        actions: MOTOR_NAMES
            .iter()
            .map(|m| Dim::new(format!("{m}_target"), "rad (PD target minus motor offset)"))
            .collect(),
        reward_terms: TERM_NAMES.iter().map(|s| s.to_string()).collect(),
        qpos_dim: Some(NQ),
        qvel_dim: Some(NV),
        control_hz: control.control_hz(sim_dt),
        sim_hz: Some(1.0 / sim_dt),
        infos: Vec::new(),
    }
}

/// Truth-side robot state for the reward, from the simulator after `sim.forward()`.
pub fn robot_state(sim: &CassieSim, ctx: &ObsContext, phase_period: f64) -> RobotState {
    let feet = sim.feet();
    RobotState::from_pose(
        sim.qpos(),
        sim.qvel(),
        ctx,
        phase_period,
        [feet[0].force, feet[1].force],
        [feet[0].velocity, feet[1].velocity],
    )
}

/// An observation in one layout, kept as computed (f32) and as the layer's f64.
struct Observed {
    layout: Layout,
    ctx: ObsContext,
    f32s: Vec<f32>,
    f64s: Vec<f64>,
}

impl Observed {
    fn new(layout: Layout, ctx: ObsContext) -> Self {
        Observed { layout, ctx, f32s: vec![0.0; layout.dim()], f64s: vec![0.0; layout.dim()] }
    }

    fn observe(&mut self, sim: &CassieSim) {
        self.layout.observe(sim, &mut self.ctx, &mut self.f32s);
        self.widen();
    }

    fn widen(&mut self) {
        for (w, &x) in self.f64s.iter_mut().zip(&self.f32s) {
            *w = x as f64;
        }
    }
}

pub struct Cassie {
    sim: CassieSim,
    control: ControlSpec,
    phase_add: f64,
    control_dt: f64,
    spec: EnvSpec,
    /// The episodes `reset(seed)` picks from (seed = index).
    grid: Vec<EpisodePlan>,
    plan: EpisodePlan,
    clock: EpisodeClock,
    step: usize,
    /// What the policy acts on (`control.layout`).
    acting: Observed,
    /// What a dataset stores; `None` when it is the acting layout.
    recorded: Option<Observed>,
    prev_action: [f32; NU],
    terms: Vec<f64>,
    perturbed: bool,
    /// The recorded command of the last step (its dataset row).
    command: [f64; 2],
}

impl Cassie {
    /// Cassie driven by the control loop `control` (its gait clock advancing `phase_add` per
    /// step), storing observations in `record_layout`; `grid` is what `reset(seed)` picks from.
    pub fn new(
        sim: CassieSim,
        control: ControlSpec,
        phase_add: f64,
        record_layout: Layout,
        grid: Vec<EpisodePlan>,
    ) -> Self {
        let control_dt = sim.timestep() * control.sim_steps as f64;
        let ranges = sim.motor_ranges();
        let action = BoxSpace {
            low: (0..NU).map(|i| ranges[i][0] - ACTION_OFFSET[i]).collect(),
            high: (0..NU).map(|i| ranges[i][1] - ACTION_OFFSET[i]).collect(),
        };
        let spec = EnvSpec {
            id: EnvId::Cassie,
            reference: "Cassie (MuJoCo Menagerie), an expert family's control loop, pushes, a command grid",
            model: ModelSource::File(Path::new(assets::MODEL_DIR).join("scene.xml")),
            observation: BoxSpace::unbounded(control.layout.dim()),
            action,
            dt: control_dt,
            max_episode_steps: grid.iter().map(|p| p.policy_steps).max().unwrap_or(0),
            score: None,
        };
        let ctx = ObsContext::new(control.phase_period, control_dt);
        let recorded = (record_layout != control.layout).then(|| Observed::new(record_layout, ctx.clone()));
        let plan = grid.first().cloned().unwrap_or(EpisodePlan {
            episode_id: 0,
            command_speed: 0.0,
            command_turn_rate: 0.0,
            policy_steps: 0,
            push: None,
            acting_speed: None,
            command_change: None,
        });
        let command = plan.command_at(0);
        Cassie {
            acting: Observed::new(control.layout, ctx),
            sim,
            control,
            phase_add,
            control_dt,
            spec,
            grid,
            clock: EpisodeClock::new(plan.policy_steps),
            plan,
            step: 0,
            recorded,
            prev_action: [0.0; NU],
            terms: vec![0.0; TERM_NAMES.len()],
            perturbed: false,
            command,
        }
    }

    /// [`Cassie::new`] with the model from the asset directory.
    pub fn load(
        assets_dir: &Path,
        control: ControlSpec,
        phase_add: f64,
        record_layout: Layout,
        grid: Vec<EpisodePlan>,
    ) -> Result<Self> {
        let sim = CassieSim::load(&assets_dir.join(assets::MODEL_DIR))?;
        Ok(Cassie::new(sim, control, phase_add, record_layout, grid))
    }

    /// `cassette envs` and `EnvId::Cassie.make`: the apex expert's loop (apex49, clock advance 2)
    /// on a speed grid of 0 to 3 m/s straight ahead, 10 s per episode.
    pub fn standard(assets_dir: &Path) -> Result<Self> {
        let sim = CassieSim::load(&assets_dir.join(assets::MODEL_DIR))?;
        let control = ControlSpec::apex();
        let steps = (10.0 / (sim.timestep() * control.sim_steps as f64)).round() as usize;
        let grid = (0..7)
            .map(|i| EpisodePlan {
                episode_id: i,
                command_speed: 0.5 * i as f64,
                command_turn_rate: 0.0,
                policy_steps: steps,
                push: None,
                acting_speed: None,
                command_change: None,
            })
            .collect();
        let layout = control.layout;
        Ok(Cassie::new(sim, control, 2.0, layout, grid))
    }

    pub fn sim(&self) -> &CassieSim {
        &self.sim
    }

    pub fn control(&self) -> &ControlSpec {
        &self.control
    }

    pub fn plan(&self) -> &EpisodePlan {
        &self.plan
    }

    /// The acting observation as computed (what a torch policy takes).
    pub fn policy_observation(&self) -> &[f32] {
        &self.acting.f32s
    }

    /// Starts `plan` from the standing pose.
    pub fn begin(&mut self, plan: &EpisodePlan) {
        self.plan = plan.clone();
        self.command = plan.command_at(0);
        self.clock = EpisodeClock::new(plan.policy_steps);
        self.step = 0;
        self.sim.reset_standing();
        self.sim.set_motor_damping(match self.control.actuation {
            Actuation::ExplicitPd => None,
            Actuation::DampedPdDelayed { .. } => Some(&self.control.kd),
        });
        let mut ctx = ObsContext::new(self.control.phase_period, self.control_dt);
        ctx.speed = plan.command_speed;
        ctx.turn_rate = plan.command_turn_rate;
        if plan.acting_speed.is_some() && self.recorded.is_none() {
            // The dataset's observation carries the recorded command, the policy's another.
            self.recorded = Some(Observed::new(self.acting.layout, ctx.clone()));
        }
        // The recorded observation keeps its own context (its layout may read it differently).
        if let Some(r) = self.recorded.as_mut() {
            r.ctx = ctx.clone();
            r.observe(&self.sim);
        }
        ctx.speed = plan.acting_command_at(0)[0];
        self.acting.ctx = ctx;
        self.acting.observe(&self.sim);
    }

    /// One policy step with an observer of its physics steps.
    pub fn step_observed(&mut self, action: &[f64], observer: Option<&mut dyn EpisodeObserver>) -> Result<StepOutcome> {
        check_len(self.spec.id, "action", action, NU)?;
        let mut act = [0f32; NU];
        for (a, &x) in act.iter_mut().zip(action) {
            *a = x as f32;
        }
        if self.step == 0 {
            self.prev_action = act;
        }
        self.actuate(&act, observer);
        self.advance_clock();
        self.sim.forward();
        let health = self.sim.health();
        if health == Health::Diverged {
            return Err(Error::Diverged { env: self.spec.id.to_string(), step: self.step });
        }
        // Scored against the recorded command (the same as the acting one unless relabelled).
        let scored = self.recorded.as_ref().map_or(&self.acting.ctx, |r| &r.ctx);
        let r = reward::reward(&robot_state(&self.sim, scored, self.control.phase_period), &act, &self.prev_action);
        self.terms.clear();
        self.terms.extend_from_slice(&r.terms);
        self.command = [scored.speed, scored.turn_rate];
        self.set_commands(self.step + 1);
        self.acting.observe(&self.sim);
        if let Some(rec) = self.recorded.as_mut() {
            rec.observe(&self.sim);
        }
        self.prev_action = act;
        self.step += 1;
        Ok(self.clock.tick(r.total, health == Health::Fallen))
    }

    /// The commands of policy step `step` into the observations' contexts (a no-op unless the
    /// plan's command changes).
    fn set_commands(&mut self, step: usize) {
        if self.plan.command_change.is_none() {
            return;
        }
        let [speed, turn] = self.plan.command_at(step);
        let acting = self.plan.acting_command_at(step);
        (self.acting.ctx.speed, self.acting.ctx.turn_rate) = (acting[0], acting[1]);
        if let Some(r) = self.recorded.as_mut() {
            (r.ctx.speed, r.ctx.turn_rate) = (speed, turn);
        }
    }

    /// Starts a due push and runs the family's PD loop for one policy step.
    fn actuate(&mut self, act: &[f32; NU], observer: Option<&mut dyn EpisodeObserver>) {
        let c = &self.control;
        let mut target = [0.0; NU];
        for i in 0..NU {
            target[i] = act[i] as f64 + ACTION_OFFSET[i];
        }
        if let Some(p) = self.plan.push.as_ref().filter(|p| p.start_step == self.step) {
            self.sim.start_push(p.force, p.sim_steps);
        }
        self.perturbed = self.sim.pushing();
        let (t, time) = (self.step, self.sim.time());
        let [speed, turn] = self.plan.command_at(self.step);
        let mut on_step = observer.map(|o| {
            o.control_step(t, time, speed, turn, act);
            move |s: &StepSample<'_>| o.sim_step(s)
        });
        let on_step = on_step.as_mut().map(|f| f as &mut dyn FnMut(&StepSample<'_>));
        match c.actuation {
            Actuation::ExplicitPd => self.sim.step_pd_observed(&target, &c.kp, &c.kd, c.sim_steps, on_step),
            Actuation::DampedPdDelayed { delay } => {
                self.sim.step_pd_delayed_observed(&target, &c.kp, delay, c.sim_steps, on_step)
            }
        }
    }

    /// The gait clock and the commanded heading advance once per policy step.
    fn advance_clock(&mut self) {
        let ctx = &mut self.acting.ctx;
        ctx.phase = self.control.advance_phase(ctx.phase, self.phase_add);
        ctx.heading += ctx.turn_rate * self.control_dt;
        if let Some(r) = self.recorded.as_mut() {
            r.ctx.phase = ctx.phase;
            r.ctx.heading = ctx.heading;
        }
    }
}

impl Env for Cassie {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    /// Starts episode `seed` of the grid (wrapping around), from standing.
    fn reset(&mut self, seed: u64) -> &[f64] {
        if !self.grid.is_empty() {
            let plan = self.grid[(seed % self.grid.len() as u64) as usize].clone();
            self.begin(&plan);
        }
        &self.acting.f64s
    }

    fn step(&mut self, action: &[f64]) -> Result<StepOutcome> {
        self.step_observed(action, None)
    }

    fn observation(&self) -> &[f64] {
        &self.acting.f64s
    }

    fn recorded_observation(&self) -> &[f64] {
        self.recorded.as_ref().map_or(&self.acting.f64s, |r| &r.f64s)
    }

    fn set_state(&mut self, qpos: &[f64], qvel: &[f64]) -> Result<()> {
        check_len(self.spec.id, "qpos", qpos, NQ)?;
        check_len(self.spec.id, "qvel", qvel, NV)?;
        self.sim.set_state(qpos, qvel);
        self.acting.observe(&self.sim);
        if let Some(r) = self.recorded.as_mut() {
            r.observe(&self.sim);
        }
        Ok(())
    }

    fn qpos(&self) -> &[f64] {
        self.sim.qpos()
    }

    fn qvel(&self) -> &[f64] {
        self.sim.qvel()
    }

    fn time(&self) -> f64 {
        self.sim.time()
    }

    fn observation_context(&self) -> Option<&ObsContext> {
        Some(&self.acting.ctx)
    }

    fn step_info(&self) -> StepInfo<'_> {
        StepInfo { reward_terms: &self.terms, command: self.command, perturbed: self.perturbed }
    }

    fn reward_term_names(&self) -> &[&'static str] {
        &TERM_NAMES
    }

    fn step_watched(&mut self, action: &[f64], observer: &mut dyn EpisodeObserver) -> Result<StepOutcome> {
        self.step_observed(action, Some(observer))
    }

    fn frames_per_step(&self) -> usize {
        self.control.sim_steps
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::assets::test_dir;

    #[test]
    fn reset_starts_the_grid_episode_the_plan_truncates_and_pushes_flag_their_steps() {
        let mut env = Cassie::standard(&test_dir()).unwrap();
        assert_eq!(env.reset(3).len(), 49);
        assert_eq!(env.plan().command_speed, 1.5);
        let zero = [0.0; NU];
        let push = Push { start_step: 1, force: [50.0, 0.0, 0.0], sim_steps: 60 };
        let plan = EpisodePlan {
            episode_id: 9,
            command_speed: 0.0,
            command_turn_rate: 0.0,
            policy_steps: 3,
            push: Some(push),
            acting_speed: None,
            command_change: None,
        };
        env.begin(&plan);
        let mut seen = vec![];
        for _ in 0..3 {
            let out = env.step(&zero).unwrap();
            seen.push((out.terminated, out.truncated, env.step_info().perturbed));
            assert_eq!(env.step_info().reward_terms.len(), TERM_NAMES.len());
        }
        assert_eq!(seen, [(false, false, false), (false, false, true), (false, true, false)]);
        assert!((env.time() - 3.0 * env.spec().dt).abs() < 1e-9);
        let err = env.step(&[0.0; 3]).unwrap_err().to_string();
        assert_eq!(err, "cassie: action has 3 values, the environment takes 10");
    }
}
