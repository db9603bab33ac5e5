//! How each expert family is driven: its observation layout, control rate, PD gains and clock.
use crate::sim::observe::Layout;

#[derive(Debug, Clone, PartialEq)]
pub struct ControlSpec {
    pub family: &'static str,
    pub layout: Layout,
    /// Physics steps per policy step (the Menagerie model runs at 2 kHz).
    pub sim_steps: usize,
    pub kp: [f64; 10],
    pub kd: [f64; 10],
    /// Gait clock period in the policy's units, and the default advance per policy step.
    pub phase_period: f64,
    pub phase_add: f64,
}

impl ControlSpec {
    /// apex feed-forward experts: 33.3 Hz, PD gains P/D from the apex environment.
    pub fn apex() -> Self {
        ControlSpec {
            family: "apex",
            layout: Layout::Apex49,
            sim_steps: 60,
            kp: [100.0, 100.0, 88.0, 96.0, 50.0, 100.0, 100.0, 88.0, 96.0, 50.0],
            kd: [10.0, 10.0, 8.0, 9.6, 5.0, 10.0, 10.0, 8.0, 9.6, 5.0],
            phase_period: 27.0,
            // 2.0 reproduces the published tracking (2.05 m/s at 2, 2.91 at 3); 1.5 falls short above 2 m/s.
            phase_add: 2.0,
        }
    }

    /// The control spec for a policy, chosen by its observation width.
    pub fn for_obs_dim(obs_dim: usize) -> Option<Self> {
        match obs_dim {
            49 => Some(Self::apex()),
            _ => None,
        }
    }

    pub fn control_hz(&self, timestep: f64) -> f64 {
        1.0 / (timestep * self.sim_steps as f64)
    }

    /// Policy steps in one gait cycle: the clock runs 0, add, 2·add, … up to the period, then restarts.
    pub fn cycle_steps(&self, phase_add: f64) -> usize {
        (self.phase_period / phase_add + 1e-9).floor() as usize + 1
    }

    /// Advances the clock the way apex does: past the period it restarts at 0.
    pub fn advance_phase(&self, phase: f64, phase_add: f64) -> f64 {
        if phase + phase_add <= self.phase_period { phase + phase_add } else { 0.0 }
    }
}
