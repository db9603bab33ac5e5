//! Observation layouts, built from the simulator state. A dataset names its layout in the manifest,
//! so the evaluator can rebuild the same observation later.
//!
//! The heading frame: turning is commanded by accumulating a heading offset
//! (`heading += turn_rate · dt` each policy step). The pelvis quaternion is shown to the policy as
//! q_yaw(−heading) ⊗ q_pelvis (w ≥ 0), and world velocities are rotated by −heading.
use super::CassieSim;
use super::cassie::*;
use super::math::*;
use cassette_data::error::{Error, Result};
use cassette_data::record::Dim;

/// Per-episode controller state that observations depend on.
#[derive(Debug, Clone)]
pub struct ObsContext {
    /// Gait clock in the policy's own units (apex: 0..27).
    pub phase: f64,
    pub phase_period: f64,
    /// Accumulated heading offset (rad).
    pub heading: f64,
    pub speed: f64,
    pub turn_rate: f64,
    /// Pelvis world velocity at the previous policy step, for the finite-difference acceleration.
    pub prev_world_vel: [f64; 3],
    pub control_dt: f64,
}

impl ObsContext {
    pub fn new(phase_period: f64, control_dt: f64) -> Self {
        ObsContext {
            phase: 0.0,
            phase_period,
            heading: 0.0,
            speed: 0.0,
            turn_rate: 0.0,
            prev_world_vel: [0.0; 3],
            control_dt,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Layout {
    /// The apex expert's 49 values (state-estimator style inputs plus clock and speed command).
    Apex49,
    /// The roadrunner LocomotionEnv's 38 values (no clock; commands vx, vy, yaw rate).
    Roadrunner38,
    /// The roadrunner LocomotionClockEnv's 44 values: the 38, then swing ratios [0.5, 0.5],
    /// period shifts [0, 0.5], and sin, cos of 2π·phase/period (phase in seconds).
    RoadrunnerClock44,
}

impl Layout {
    pub fn parse(name: &str) -> Result<Layout> {
        match name {
            "apex49" => Ok(Layout::Apex49),
            "roadrunner38" => Ok(Layout::Roadrunner38),
            "roadrunner-clock44" => Ok(Layout::RoadrunnerClock44),
            _ => Err(Error::UnknownLayout { name: name.to_string() }),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Layout::Apex49 => "apex49",
            Layout::Roadrunner38 => "roadrunner38",
            Layout::RoadrunnerClock44 => "roadrunner-clock44",
        }
    }

    pub fn dim(self) -> usize {
        match self {
            Layout::Apex49 => 49,
            Layout::Roadrunner38 => 38,
            Layout::RoadrunnerClock44 => 44,
        }
    }

    /// Names and units of each value, in order.
    pub fn dims(self) -> Vec<Dim> {
        let mut d = Vec::with_capacity(self.dim());
        let quat = |d: &mut Vec<Dim>| {
            for c in ["w", "x", "y", "z"] {
                d.push(Dim::new(format!("pelvis_quat_heading_{c}"), "1"));
            }
        };
        let xyz = |d: &mut Vec<Dim>, what: &str, unit: &str| {
            for c in ["x", "y", "z"] {
                d.push(Dim::new(format!("{what}_{c}"), unit));
            }
        };
        let motors = |d: &mut Vec<Dim>, what: &str, unit: &str| {
            for m in MOTOR_NAMES {
                d.push(Dim::new(format!("{m}_{what}"), unit));
            }
        };
        match self {
            Layout::Apex49 => {
                d.push(Dim::new("pelvis_height", "m"));
                quat(&mut d);
                motors(&mut d, "pos", "rad");
                xyz(&mut d, "pelvis_lin_vel_heading", "m/s");
                xyz(&mut d, "pelvis_ang_vel_body", "rad/s");
                motors(&mut d, "vel", "rad/s");
                xyz(&mut d, "pelvis_lin_acc_heading", "m/s^2");
                for j in
                    ["left_shin", "left_tarsus", "left_foot_joint", "right_shin", "right_tarsus", "right_foot_joint"]
                {
                    d.push(Dim::new(format!("{j}_pos"), "rad"));
                }
                for j in
                    ["left_shin", "left_tarsus", "left_foot_joint", "right_shin", "right_tarsus", "right_foot_joint"]
                {
                    d.push(Dim::new(format!("{j}_vel"), "rad/s"));
                }
                d.push(Dim::new("clock_sin", "1"));
                d.push(Dim::new("clock_cos", "1"));
                d.push(Dim::new("command_speed", "m/s"));
            }
            Layout::Roadrunner38 | Layout::RoadrunnerClock44 => {
                quat(&mut d);
                xyz(&mut d, "pelvis_ang_vel_body", "rad/s");
                motors(&mut d, "pos", "rad");
                motors(&mut d, "vel", "rad/s");
                for j in ["left_shin", "left_tarsus", "right_shin", "right_tarsus"] {
                    d.push(Dim::new(format!("{j}_pos"), "rad"));
                }
                for j in ["left_shin", "left_tarsus", "right_shin", "right_tarsus"] {
                    d.push(Dim::new(format!("{j}_vel"), "rad/s"));
                }
                d.push(Dim::new("command_vx", "m/s"));
                d.push(Dim::new("command_vy", "m/s"));
                d.push(Dim::new("command_yaw_rate", "rad/s"));
                if self == Layout::RoadrunnerClock44 {
                    for n in [
                        "swing_ratio_left",
                        "swing_ratio_right",
                        "period_shift_left",
                        "period_shift_right",
                        "clock_sin",
                        "clock_cos",
                    ] {
                        d.push(Dim::new(n, "1"));
                    }
                }
            }
        }
        debug_assert_eq!(d.len(), self.dim());
        d
    }

    /// Writes the observation of the current state into `out` (length `dim()`).
    /// Reads and updates `ctx.prev_world_vel` (Apex49's acceleration), so call once per policy step.
    pub fn observe(self, sim: &CassieSim, ctx: &mut ObsContext, out: &mut [f32]) {
        self.observe_state(sim.qpos(), sim.qvel(), ctx, out);
    }

    /// [`observe`](Self::observe) from a qpos/qvel pair (e.g. one rebuilt from a robot log).
    pub fn observe_state(self, q: &[f64], v: &[f64], ctx: &mut ObsContext, out: &mut [f32]) {
        let mut quat = quat_mul(quat_yaw(-ctx.heading), [q[3], q[4], q[5], q[6]]);
        if quat[0] < 0.0 {
            quat = quat.map(|x| -x);
        }
        let mut w = Writer { out, at: 0 };
        match self {
            Layout::Apex49 => {
                let world_vel = [v[0], v[1], v[2]];
                let acc_world = [0, 1, 2].map(|i| (world_vel[i] - ctx.prev_world_vel[i]) / ctx.control_dt);
                ctx.prev_world_vel = world_vel;
                w.push(q[2]);
                w.extend(quat);
                w.extend(MOTOR_QPOS.map(|i| q[i]));
                w.extend(rotate_into_yaw(world_vel, ctx.heading));
                w.extend([v[3], v[4], v[5]]);
                w.extend(MOTOR_QVEL.map(|i| v[i]));
                w.extend(rotate_into_yaw(acc_world, ctx.heading));
                w.extend(JOINT_QPOS.map(|i| q[i]));
                w.extend(JOINT_QVEL.map(|i| v[i]));
                let angle = 2.0 * std::f64::consts::PI * ctx.phase / ctx.phase_period;
                w.extend([angle.sin(), angle.cos()]);
                w.push(ctx.speed);
            }
            Layout::Roadrunner38 | Layout::RoadrunnerClock44 => {
                w.extend(quat);
                w.extend([v[3], v[4], v[5]]);
                w.extend(MOTOR_QPOS.map(|i| q[i]));
                w.extend(MOTOR_QVEL.map(|i| v[i]));
                w.extend(SPRING_QPOS.map(|i| q[i]));
                w.extend(SPRING_QVEL.map(|i| v[i]));
                w.extend([ctx.speed, 0.0, ctx.turn_rate]);
                if self == Layout::RoadrunnerClock44 {
                    // Fixed walking gait: equal swing ratios, legs half a cycle apart.
                    w.extend([0.5, 0.5, 0.0, 0.5]);
                    let angle = 2.0 * std::f64::consts::PI * ctx.phase / ctx.phase_period;
                    w.extend([angle.sin(), angle.cos()]);
                }
            }
        }
        debug_assert_eq!(w.at, self.dim());
    }
}

struct Writer<'a> {
    out: &'a mut [f32],
    at: usize,
}

impl Writer<'_> {
    fn push(&mut self, x: f64) {
        self.out[self.at] = x as f32;
        self.at += 1;
    }
    fn extend<const N: usize>(&mut self, xs: [f64; N]) {
        for x in xs {
            self.push(x);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::test_sim;

    #[test]
    fn clock44_is_the_38_then_gait_inputs_and_clock() {
        let sim = test_sim();
        let mut ctx = ObsContext::new(0.7, 0.02);
        ctx.speed = 1.2;
        ctx.turn_rate = 0.3;
        ctx.phase = 0.175; // a quarter cycle
        let (mut a, mut b) = (vec![0f32; 38], vec![0f32; 44]);
        Layout::Roadrunner38.observe(&sim, &mut ctx.clone(), &mut a);
        Layout::RoadrunnerClock44.observe(&sim, &mut ctx, &mut b);
        assert_eq!(&b[..38], &a[..]);
        assert_eq!(&a[35..], &[1.2, 0.0, 0.3]);
        assert_eq!(&b[38..42], &[0.5, 0.5, 0.0, 0.5]);
        assert!((b[42] - 1.0).abs() < 1e-6 && b[43].abs() < 1e-6, "{:?}", &b[42..]);
        // Standing pose: upright heading quaternion, motors at their qpos.
        assert_eq!(&a[..4], &[1.0, 0.0, 0.0, 0.0]);
        assert_eq!(a[7], 0.0045);
        let dims = Layout::RoadrunnerClock44.dims();
        assert_eq!(dims.len(), 44);
        assert_eq!(Layout::parse("roadrunner-clock44").unwrap(), Layout::RoadrunnerClock44);
    }
}
