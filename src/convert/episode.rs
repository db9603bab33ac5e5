//! Control steps → dataset episodes: estimate the state at every step, build the observation in
//! the dataset's named layout (the simulator's own observation code, fed a rebuilt qpos/qvel),
//! relabel the reward from the estimate, and cut episodes by the recipe's segmentation rules.
//!
//! Step k's transition is (o_k, a_k, o_{k+1}, r_k) with r_k scored on the estimate at step k+1,
//! exactly as the collector scores the state an action led to. The gait clock advances once per
//! control step from 0 at the first action of the file; the heading integrates the turn rate.
use super::recipe::OnStale;
use super::steps::Step;
use cassette_data::dataset::{Episode, Source};
use cassette_data::error::{Error, Result};
use cassette_sim::estimate::{Encoders, Estimate, Estimator, Measurement, PelvisState, robot_state};
use cassette_sim::policy::control::ControlSpec;
use cassette_sim::reward;
use cassette_sim::sim::math::rotate_by;
use cassette_sim::sim::observe::{Layout, ObsContext};

#[derive(Debug, Clone)]
pub struct Segmenting {
    pub by_command: bool,
    pub by_fall: bool,
    pub fall_height: f64,
    pub min_steps: usize,
    pub on_stale: OnStale,
    /// The pelvis must be this far above `fall_height` again before a new episode starts.
    pub recover_margin: f64,
    /// The state topic's linear velocity is in the pelvis (body) frame, not the world frame.
    pub twist_body: bool,
    /// `resample.max_gap_s` and the sensor topics (in `steps::STREAMS` order), then the action
    /// topic, for messages.
    pub max_gap_s: f64,
    pub topics: [String; 5],
}

/// A finished episode and where it came from.
#[derive(Debug, Clone)]
pub struct Built {
    pub episode: Episode,
    /// Control-step index (from the start of the file) of its first transition.
    pub first_step: usize,
    pub stale_steps: usize,
}

/// What a file's steps came to besides episodes.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct BuildCounts {
    /// Episodes dropped: shorter than `min_steps`, or stale with `on_stale = "drop-episode"`.
    pub dropped_short: u64,
    pub dropped_stale: u64,
    /// Steps without any sensor value yet (before a stream's first sample), not used.
    pub steps_without_data: u64,
    /// Steps after a fall, before the robot stood up again.
    pub steps_fallen: u64,
    /// Steps inside gaps of non-finite samples (dropped; each gap cuts the episode), and the gaps.
    pub steps_non_finite: u64,
    pub non_finite_gaps: Vec<NonFiniteGap>,
}

/// A stretch of control steps without a usable value because a sensor sent NaN or infinities.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct NonFiniteGap {
    pub topic: String,
    /// The first and last dropped control step, in seconds from the log's first control step.
    pub from: f64,
    pub to: f64,
    pub steps: u64,
}

/// Gaps listed one by one (the step count covers them all).
const MAX_GAPS_LISTED: usize = 100;

struct Prev {
    obs: Vec<f32>,
    action: Vec<f32>,
    command: [f64; 2],
    imu_integral: [f64; 3],
    time: f64,
    stale: bool,
}

pub struct EpisodeBuilder<'a> {
    est: &'a mut Estimator,
    layout: Layout,
    control: ControlSpec,
    phase_add: f64,
    seg: Segmenting,
    ctx: ObsContext,
    t0: Option<f64>,
    step: usize,
    prev: Option<Prev>,
    cur: Option<(Episode, usize, usize, Vec<f32>)>,
    fallen: bool,
    /// The previous step was inside a non-finite gap (and whether that gap is listed).
    in_gap: Option<bool>,
    pub counts: BuildCounts,
    path: std::path::PathBuf,
}

impl<'a> EpisodeBuilder<'a> {
    // The run's loop settings, each named at the one call site.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        est: &'a mut Estimator,
        layout: Layout,
        control: ControlSpec,
        phase_add: f64,
        phase_period: f64,
        control_dt: f64,
        seg: Segmenting,
        path: &std::path::Path,
    ) -> Self {
        est.reset();
        EpisodeBuilder {
            est,
            layout,
            control,
            phase_add,
            seg,
            ctx: ObsContext::new(phase_period, control_dt),
            t0: None,
            step: 0,
            prev: None,
            cur: None,
            fallen: false,
            in_gap: None,
            counts: BuildCounts::default(),
            path: path.to_path_buf(),
        }
    }

    fn measurement(&self, s: &Step, prev_integral: Option<([f64; 3], f64)>) -> Measurement {
        let encoders = Encoders::from_joint_states(&s.joints[..14], &s.joints[14..]);
        let imu_q = [s.imu[3], s.imu[0], s.imu[1], s.imu[2]];
        let integral = [s.imu[10], s.imu[11], s.imu[12]];
        let (mean_acc_world, dt) = match prev_integral {
            Some((i0, t0)) if s.time > t0 => ([0, 1, 2].map(|a| (integral[a] - i0[a]) / (s.time - t0)), s.time - t0),
            _ => ([0.0; 3], self.ctx.control_dt),
        };
        let state = s.state.filter(|v| v.iter().all(|x| x.is_finite()));
        let estimate = state.map(|v| {
            let (q, lin) = ([v[6], v[3], v[4], v[5]], [v[7], v[8], v[9]]);
            let velocity_world = if self.seg.twist_body { rotate_by(q, lin) } else { lin };
            (PelvisState { position: [v[0], v[1], v[2]], velocity_world }, q)
        });
        Measurement::from_readings(encoders, (imu_q, [s.imu[4], s.imu[5], s.imu[6]]), mean_acc_world, dt, estimate)
    }

    /// Feeds one step; returns an episode when one closes.
    pub fn push(&mut self, s: &Step) -> Result<Option<Built>> {
        let t0 = *self.t0.get_or_insert(s.time);
        if let Some(i) = s.non_finite.iter().position(|&x| x) {
            return self.non_finite_step(s, i, t0);
        }
        self.in_gap = None;
        if !s.imu[..10].iter().chain(&s.joints[..]).all(|x| x.is_finite()) {
            // No sample of a sensor yet: nothing to estimate from.
            self.counts.steps_without_data += 1;
            self.advance_clock(s);
            return Ok(None);
        }
        let stale = s.stale.iter().any(|&x| x);
        if stale && self.seg.on_stale == OnStale::Error {
            let which: Vec<&str> =
                super::steps::STREAMS.iter().zip(s.stale).filter(|(_, st)| *st).map(|(n, _)| *n).collect();
            return Err(Error::invalid(
                &self.path,
                format!("control step at {:.4} s", s.time - t0),
                format!(
                    "stream(s) {} stale or missing (resample.on_stale = \"error\"; use \"hold\" to keep going)",
                    which.join(", ")
                ),
            ));
        }
        let m = self.measurement(s, self.prev.as_ref().map(|p| (p.imu_integral, p.time)));
        let e = self.est.estimate(&m);
        let mut obs = vec![0f32; self.layout.dim()];
        self.ctx.speed = s.command[0];
        self.ctx.turn_rate = s.command[1];
        self.layout.observe_state(&e.qpos, &e.qvel, &mut self.ctx, &mut obs);
        let mut closed = None;
        let fell = self.seg.by_fall && e.qpos[2] < self.seg.fall_height;
        if let Some(p) = self.prev.take() {
            let changed = self.seg.by_command && p.command != s.command;
            closed = self.transition(&p, &obs, &e, stale || p.stale, fell, changed)?;
        }
        if self.fallen && e.qpos[2] > self.seg.fall_height + self.seg.recover_margin {
            self.fallen = false;
        }
        if fell {
            self.fallen = true;
        }
        if self.fallen {
            self.counts.steps_fallen += 1;
        }
        let imu_integral = [s.imu[10], s.imu[11], s.imu[12]];
        if let Some(a) = &s.action
            && !self.fallen
        {
            self.prev = Some(Prev {
                obs,
                action: a.iter().map(|&x| x as f32).collect(),
                command: s.command,
                imu_integral,
                time: s.time,
                stale,
            });
        }
        self.advance_clock(s);
        Ok(closed)
    }

    /// A step inside a non-finite gap: an error with `on_stale = "error"`, else the open episode
    /// ends before the gap (a timeout) and the step is dropped and counted.
    fn non_finite_step(&mut self, s: &Step, stream: usize, t0: f64) -> Result<Option<Built>> {
        let topic = &self.seg.topics[stream];
        if self.seg.on_stale == OnStale::Error {
            let since = s.non_finite_since.map_or("the start of the log".to_string(), |t| format!("{:.4} s", t - t0));
            let at = s.time - t0;
            let why = if stream == super::steps::ACTION {
                format!(
                    "holds NaN or infinite values at the control step at {at:.4} s (the last finite action was at {since})"
                )
            } else {
                format!(
                    "sends NaN or infinite values after {since}, through the control step at {at:.4} s: a gap longer than resample.max_gap_s = {} s",
                    self.seg.max_gap_s
                )
            };
            let how = "resample.on_stale = \"error\"; \"hold\" or \"drop-episode\" split the episode there";
            return Err(Error::invalid(&self.path, format!("topic {topic}"), format!("{why} ({how})")));
        }
        self.counts.steps_non_finite += 1;
        match self.in_gap {
            Some(true) => {
                let g = self.counts.non_finite_gaps.last_mut().expect("a listed gap");
                g.to = s.time - t0;
                g.steps += 1;
            }
            Some(false) => {}
            None => {
                let listed = self.counts.non_finite_gaps.len() < MAX_GAPS_LISTED;
                if listed {
                    self.counts.non_finite_gaps.push(NonFiniteGap {
                        topic: topic.clone(),
                        from: s.time - t0,
                        to: s.time - t0,
                        steps: 1,
                    });
                }
                self.in_gap = Some(listed);
            }
        }
        // The episode after the gap starts afresh, as a new log would: no filter state carried over.
        self.prev = None;
        self.est.reset();
        let closed = self.close(true);
        self.advance_clock(s);
        Ok(closed)
    }

    fn advance_clock(&mut self, s: &Step) {
        self.ctx.phase = self.control.advance_phase(self.ctx.phase, self.phase_add);
        self.ctx.heading += s.command[1] * self.ctx.control_dt;
        self.step += 1;
    }

    /// Records the transition of the previous step, ending in the state `e` observed as `next`.
    fn transition(
        &mut self,
        p: &Prev,
        next: &[f32],
        e: &Estimate,
        stale: bool,
        fell: bool,
        command_changed: bool,
    ) -> Result<Option<Built>> {
        let step_of_prev = self.step - 1;
        let (ep, _, stale_steps, prev_action) = self.cur.get_or_insert_with(|| {
            let ep = Episode {
                source: Some(Source::Hardware),
                reward_terms: vec![Vec::new(); reward::TERM_NAMES.len()],
                ..Default::default()
            };
            (ep, step_of_prev, 0, p.action.clone())
        });
        let r = reward::reward(&robot_state(e, &self.ctx), &p.action, prev_action);
        ep.time.push(p.time - self.t0.unwrap_or(p.time));
        ep.observations.extend_from_slice(&p.obs);
        ep.actions.extend_from_slice(&p.action);
        ep.next_observations.extend_from_slice(next);
        ep.rewards.push(r.total as f32);
        for (col, term) in ep.reward_terms.iter_mut().zip(r.terms) {
            col.push(term as f32);
        }
        ep.terminals.push(fell);
        ep.timeouts.push(false);
        ep.command_speed.push(p.command[0] as f32);
        ep.command_turn_rate.push(p.command[1] as f32);
        ep.perturbed.push(false);
        *stale_steps += usize::from(stale);
        prev_action.clone_from(&p.action);
        if fell || command_changed {
            return Ok(self.close(!fell));
        }
        Ok(None)
    }

    /// Ends the current episode (`timeout` marks a cut that is not a termination).
    fn close(&mut self, timeout: bool) -> Option<Built> {
        let (mut ep, first_step, stale_steps, _) = self.cur.take()?;
        if timeout && let Some(t) = ep.timeouts.last_mut() {
            *t = true;
        }
        if ep.len() < self.seg.min_steps.max(1) {
            self.counts.dropped_short += 1;
            return None;
        }
        if stale_steps > 0 && self.seg.on_stale == OnStale::DropEpisode {
            self.counts.dropped_stale += 1;
            return None;
        }
        ep.episode_id = 0;
        Some(Built { episode: ep, first_step, stale_steps })
    }

    /// The end of the file: the open episode ends as a timeout.
    pub fn finish(&mut self) -> Option<Built> {
        self.prev = None;
        self.close(true)
    }
}
