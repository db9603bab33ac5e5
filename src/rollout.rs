//! Runs one episode: the expert drives the simulator at its control rate, and every transition
//! is recorded with its reward terms and ground truth. The episode loop and its observer are
//! shared by the collector, the hardware-log recorder and the evaluator.
use crate::policy::Policy;
use crate::policy::control::{Actuation, ControlSpec};
use crate::record::{DatasetSpec, Dim, Episode, Source};
use crate::reward::{self, RobotState, TERM_NAMES};
use crate::sim::cassie::{ACTION_OFFSET, MOTOR_NAMES, NQ, NV};
use crate::sim::observe::{Layout, ObsContext};
use crate::sim::{CassieSim, Health, StepSample};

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

/// One episode to run: its command, length and push, a pure function of (recipe, seed, id)
/// (`collect::plan` makes them from a recipe; the evaluator makes its own).
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodePlan {
    pub episode_id: u64,
    pub command_speed: f64,
    pub command_turn_rate: f64,
    pub policy_steps: usize,
    pub push: Option<Push>,
}

/// The dataset spec of the episodes a rollout records (and a conversion of their logs): the
/// observation layout, the motors' PD targets as actions, the reward terms and the rates.
pub fn dataset_spec(layout: Layout, control: &ControlSpec, sim_dt: f64) -> DatasetSpec {
    DatasetSpec {
        observation_layout: layout.name().into(),
        observations: layout.dims(),
        actions: MOTOR_NAMES.iter().map(|m| Dim::new(format!("{m}_target"), "rad (PD target minus motor offset)")).collect(),
        reward_terms: TERM_NAMES.iter().map(|s| s.to_string()).collect(),
        qpos_dim: Some(NQ),
        qvel_dim: Some(NV),
        control_hz: control.control_hz(sim_dt),
        sim_hz: Some(1.0 / sim_dt),
    }
}

/// An expert: a policy and the control loop it was trained with.
pub struct Expert {
    pub policy: Box<dyn Policy>,
    pub control: ControlSpec,
    pub phase_add: f64,
}

/// What became of an episode.
pub enum Outcome {
    /// Complete (ended by the time limit or by a fall).
    Done(Episode),
    /// The physics diverged (NaN or MuJoCo instability) at this policy step; nothing is written.
    Diverged { step: usize },
}

/// Watches an episode as it runs (e.g. a hardware-style log recorder). It only reads: the episode
/// is the same with and without one.
pub trait EpisodeObserver {
    /// At the start of policy step `step`, before its physics steps: sim time (s), the command in
    /// effect and the policy's action (the dataset's action row).
    fn control_step(&mut self, step: usize, time: f64, speed: f64, turn_rate: f64, action: &[f32]);
    /// After each physics step (2 kHz), with the state that step started from.
    fn sim_step(&mut self, sample: &StepSample<'_>);
}

/// Truth-side robot state for the reward, from the simulator after `sim.forward()`.
pub fn robot_state(sim: &CassieSim, ctx: &ObsContext, phase_period: f64) -> RobotState {
    let feet = sim.feet();
    RobotState::from_pose(sim.qpos(), sim.qvel(), ctx, phase_period, [feet[0].force, feet[1].force], [feet[0].velocity, feet[1].velocity])
}

/// Runs `plan` from the standing pose, recording observations in `layout`.
pub fn run_episode(sim: &mut CassieSim, expert: &mut Expert, plan: &EpisodePlan, layout: Layout) -> Outcome {
    run_episode_observed(sim, expert, plan, layout, None)
}

/// [`run_episode`] with an observer called at every policy step and every physics step.
pub fn run_episode_observed(
    sim: &mut CassieSim,
    expert: &mut Expert,
    plan: &EpisodePlan,
    layout: Layout,
    mut observer: Option<&mut dyn EpisodeObserver>,
) -> Outcome {
    let c = expert.control.clone();
    let control_dt = sim.timestep() * c.sim_steps as f64;
    sim.reset_standing();
    sim.set_motor_damping(match c.actuation {
        Actuation::ExplicitPd => None,
        Actuation::DampedPdDelayed { .. } => Some(&c.kd),
    });
    expert.policy.reset();
    let mut ctx = ObsContext::new(c.phase_period, control_dt);
    ctx.speed = plan.command_speed;
    ctx.turn_rate = plan.command_turn_rate;
    // The dataset's observation may differ from the expert's; it keeps its own context.
    let mut data_ctx = ctx.clone();

    let (obs_dim, act_dim) = (layout.dim(), expert.policy.act_dim());
    let n = plan.policy_steps;
    let mut ep = Episode { episode_id: plan.episode_id, source: Some(Source::Sim), ..Default::default() };
    ep.observations.reserve(n * obs_dim);
    ep.next_observations.reserve(n * obs_dim);
    ep.actions.reserve(n * act_dim);
    ep.reward_terms = vec![Vec::with_capacity(n); reward::TERM_NAMES.len()];
    let (mut qpos, mut qvel) = (Vec::with_capacity(n * NQ), Vec::with_capacity(n * NV));

    let mut expert_obs = vec![0f32; c.layout.dim()];
    let mut obs = vec![0f32; obs_dim];
    let mut action = vec![0f32; act_dim];
    let mut prev_action = vec![0f32; act_dim];
    c.layout.observe(sim, &mut ctx, &mut expert_obs);
    if layout == c.layout {
        obs.copy_from_slice(&expert_obs);
    } else {
        layout.observe(sim, &mut data_ctx, &mut obs);
    }

    for t in 0..n {
        expert.policy.act(&expert_obs, &mut action);
        if t == 0 {
            prev_action.copy_from_slice(&action);
        }
        let mut target = [0.0; 10];
        for i in 0..10 {
            target[i] = action[i] as f64 + ACTION_OFFSET[i];
        }
        if let Some(p) = plan.push.as_ref().filter(|p| p.start_step == t) {
            sim.start_push(p.force, p.sim_steps);
        }
        let perturbed = sim.pushing();
        let time = sim.time();
        // Ground truth of the state the observation describes (D4RL's infos/qpos convention).
        qpos.extend_from_slice(sim.qpos());
        qvel.extend_from_slice(sim.qvel());
        let mut on_step = observer.as_deref_mut().map(|o| {
            o.control_step(t, time, ctx.speed, ctx.turn_rate, &action);
            move |s: &StepSample<'_>| o.sim_step(s)
        });
        let on_step = on_step.as_mut().map(|f| f as &mut dyn FnMut(&StepSample<'_>));
        match c.actuation {
            Actuation::ExplicitPd => sim.step_pd_observed(&target, &c.kp, &c.kd, c.sim_steps, on_step),
            Actuation::DampedPdDelayed { delay } => sim.step_pd_delayed_observed(&target, &c.kp, delay, c.sim_steps, on_step),
        }

        // Advance the clock and heading, then observe the new state.
        ctx.phase = c.advance_phase(ctx.phase, expert.phase_add);
        ctx.heading += ctx.turn_rate * control_dt;
        data_ctx.phase = ctx.phase;
        data_ctx.heading = ctx.heading;
        sim.forward();
        let health = sim.health();
        if health == Health::Diverged {
            return Outcome::Diverged { step: t };
        }
        let r = reward::reward(&robot_state(sim, &ctx, c.phase_period), &action, &prev_action);

        ep.time.push(time);
        ep.observations.extend_from_slice(&obs);
        ep.actions.extend_from_slice(&action);
        c.layout.observe(sim, &mut ctx, &mut expert_obs);
        if layout == c.layout {
            obs.copy_from_slice(&expert_obs);
        } else {
            layout.observe(sim, &mut data_ctx, &mut obs);
        }
        ep.next_observations.extend_from_slice(&obs);
        ep.rewards.push(r.total as f32);
        for (col, term) in ep.reward_terms.iter_mut().zip(r.terms) {
            col.push(term as f32);
        }
        let fallen = health == Health::Fallen;
        ep.terminals.push(fallen);
        ep.timeouts.push(!fallen && t + 1 == n);
        ep.command_speed.push(plan.command_speed as f32);
        ep.command_turn_rate.push(plan.command_turn_rate as f32);
        ep.perturbed.push(perturbed);
        prev_action.copy_from_slice(&action);
        if fallen {
            break;
        }
    }
    ep.qpos = Some(qpos);
    ep.qvel = Some(qvel);
    Outcome::Done(ep)
}
