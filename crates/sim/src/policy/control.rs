//! How each expert family is driven: its observation layout, control rate, PD loop and clock.
use super::{PolicyInfo, PolicyKind};
use crate::sim::observe::Layout;
use cassette_data::error::{Error, Result};

/// How PD targets become motor torques inside one policy step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Actuation {
    /// apex: torque = kp·(target − q) − kd·q̇, divided by the gear and clipped to the control range.
    ExplicitPd,
    /// roadrunner: torque = kp·(target − q) with kd as the model's damping on the motor dofs, the
    /// motor's speed-dependent torque limit, and a torque delay of `delay` physics steps
    /// (roadrunner's buffer of delay + 1 slots).
    DampedPdDelayed { delay: usize },
}

/// How the gait clock wraps at the end of a cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ClockWrap {
    /// apex: the clock runs 0, add, …, up to the period, then restarts at 0.
    RestartAtZero,
    /// roadrunner's PeriodicClock: past the period it subtracts the period.
    Modulo,
}

#[derive(Debug, Clone, PartialEq)]
pub struct ControlSpec {
    pub family: &'static str,
    pub layout: Layout,
    /// Physics steps per policy step (the Menagerie model runs at 2 kHz).
    pub sim_steps: usize,
    pub kp: [f64; 10],
    pub kd: [f64; 10],
    pub actuation: Actuation,
    /// Gait clock period in the policy's units, and the default advance per policy step.
    pub phase_period: f64,
    pub phase_add: f64,
    pub clock: ClockWrap,
}

const RR_KP: [f64; 10] = [80.0, 80.0, 110.0, 110.0, 50.0, 80.0, 80.0, 110.0, 110.0, 50.0];
const RR_KD: [f64; 10] = [8.0, 8.0, 10.0, 10.0, 5.0, 8.0, 8.0, 10.0, 10.0, 5.0];

impl ControlSpec {
    /// apex feed-forward experts: 33.3 Hz, PD gains P/D from the apex environment.
    pub fn apex() -> Self {
        ControlSpec {
            family: "apex",
            layout: Layout::Apex49,
            sim_steps: 60,
            kp: [100.0, 100.0, 88.0, 96.0, 50.0, 100.0, 100.0, 88.0, 96.0, 50.0],
            kd: [10.0, 10.0, 8.0, 9.6, 5.0, 10.0, 10.0, 8.0, 9.6, 5.0],
            actuation: Actuation::ExplicitPd,
            phase_period: 27.0,
            // 2.0 reproduces the published tracking (2.05 m/s at 2, 2.91 at 3); 1.5 falls short above 2 m/s.
            phase_add: 2.0,
            clock: ClockWrap::RestartAtZero,
        }
    }

    /// roadrunner LSTM experts: 50 Hz, kp/kd from the roadrunner Cassie env, a 6-step torque delay,
    /// and a 0.7 s gait clock counted in seconds (1/50 s per policy step). `layout` is
    /// `Roadrunner38` (LocomotionEnv, no clock input) or `RoadrunnerClock44` (LocomotionClockEnv);
    /// the clock also runs for the 38-value policy, for the reward's gait phase.
    pub fn roadrunner(layout: Layout) -> Self {
        ControlSpec {
            family: "roadrunner",
            layout,
            sim_steps: 40,
            kp: RR_KP,
            kd: RR_KD,
            actuation: Actuation::DampedPdDelayed { delay: 6 },
            phase_period: 0.7,
            phase_add: 0.02,
            clock: ClockWrap::Modulo,
        }
    }

    /// The control loop a policy was trained with, for a dataset observation layout.
    pub fn for_layout(layout: Layout) -> Self {
        match layout {
            Layout::Apex49 => Self::apex(),
            Layout::Roadrunner38 | Layout::RoadrunnerClock44 => Self::roadrunner(layout),
        }
    }

    /// The control spec for a policy, chosen by its observation width.
    pub fn for_obs_dim(obs_dim: usize) -> Option<Self> {
        match obs_dim {
            49 => Some(Self::apex()),
            38 => Some(Self::roadrunner(Layout::Roadrunner38)),
            44 => Some(Self::roadrunner(Layout::RoadrunnerClock44)),
            _ => None,
        }
    }

    /// The control spec for a loaded policy: apex and roadrunner files by family and width,
    /// cassette checkpoints by the `observation_layout` they were trained on.
    pub fn for_policy(info: &PolicyInfo) -> Result<Self> {
        let spec = match info.kind {
            PolicyKind::Apex | PolicyKind::Roadrunner => {
                Self::for_obs_dim(info.obs_dim).filter(|c| (c.family == "apex") == (info.kind == PolicyKind::Apex))
            }
            PolicyKind::Checkpoint => {
                let name = info.notes.iter().find(|(k, _)| k == "observation_layout").map(|(_, v)| v.as_str());
                let Some(name) = name else {
                    return Err(Error::invalid(
                        &info.path,
                        "observation_layout",
                        "the checkpoint does not name its observation layout",
                    ));
                };
                let layout =
                    Layout::parse(name).map_err(|e| Error::invalid(&info.path, "observation_layout", e.to_string()))?;
                Some(Self::for_layout(layout))
            }
        };
        let spec = spec.ok_or_else(|| {
            Error::invalid(
                &info.path,
                "observation",
                format!("no {:?} control loop known for a {}-value observation", info.kind, info.obs_dim),
            )
        })?;
        if spec.layout.dim() != info.obs_dim {
            return Err(Error::invalid(
                &info.path,
                "observation",
                format!(
                    "the policy takes {} values, its layout {} has {}",
                    info.obs_dim,
                    spec.layout.name(),
                    spec.layout.dim()
                ),
            ));
        }
        Ok(spec)
    }

    pub fn control_hz(&self, timestep: f64) -> f64 {
        1.0 / (timestep * self.sim_steps as f64)
    }

    /// Policy steps in one gait cycle.
    pub fn cycle_steps(&self, phase_add: f64) -> usize {
        match self.clock {
            // 0, add, 2·add, … up to the period, then 0 again.
            // Saturating: a tiny phase_add gives a huge count, which `collect` refuses, not 0.
            ClockWrap::RestartAtZero => ((self.phase_period / phase_add + 1e-9).floor() as usize).saturating_add(1),
            ClockWrap::Modulo => (self.phase_period / phase_add).round().max(1.0) as usize,
        }
    }

    /// Advances the gait clock by one policy step.
    pub fn advance_phase(&self, phase: f64, phase_add: f64) -> f64 {
        match self.clock {
            ClockWrap::RestartAtZero => {
                if phase + phase_add <= self.phase_period {
                    phase + phase_add
                } else {
                    0.0
                }
            }
            ClockWrap::Modulo => {
                let p = phase + phase_add;
                if p > self.phase_period { p - self.phase_period } else { p }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn roadrunner_runs_at_50_hz_with_a_35_step_cycle() {
        let c = ControlSpec::roadrunner(Layout::RoadrunnerClock44);
        assert_eq!(c.control_hz(0.0005), 50.0);
        assert_eq!(c.cycle_steps(c.phase_add), 35);
        // The clock wraps by subtracting the period, so it keeps its fraction.
        let p = c.advance_phase(0.69, 0.02);
        assert!((p - 0.01).abs() < 1e-12, "{p}");
    }

    #[test]
    fn apex_clock_restarts_at_zero() {
        let c = ControlSpec::apex();
        assert_eq!(c.cycle_steps(2.0), 14);
        assert_eq!(c.advance_phase(26.0, 2.0), 0.0);
        assert_eq!(c.advance_phase(24.0, 2.0), 26.0);
    }

    #[test]
    fn checkpoints_choose_the_loop_of_their_layout() {
        let mut info = PolicyInfo {
            kind: PolicyKind::Checkpoint,
            path: "a.safetensors".into(),
            obs_dim: 38,
            act_dim: 10,
            layers: vec![256, 10],
            recurrent: false,
            notes: vec![("observation_layout".into(), "roadrunner38".into())],
        };
        let c = ControlSpec::for_policy(&info).unwrap();
        assert_eq!((c.family, c.sim_steps), ("roadrunner", 40));
        info.notes[0].1 = "apex49".into();
        let e = ControlSpec::for_policy(&info).unwrap_err().to_string();
        assert!(e.contains("38") && e.contains("apex49"), "{e}");
        info.notes.clear();
        assert!(ControlSpec::for_policy(&info).unwrap_err().to_string().contains("observation_layout"));
    }
}
