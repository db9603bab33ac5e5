//! The record types every source produces and every sink consumes: one `Episode` of transitions,
//! stored column-wise (flat buffers), and the `DatasetSpec` that names its columns.
//! The Arrow schema built from these lives in `dataset/schema.rs` and is mirrored by
//! `schemas/transition.json`.
use serde::{Deserialize, Serialize};

/// A named, unit-carrying dimension of an observation or action vector.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Dim {
    pub name: String,
    pub unit: String,
}

impl Dim {
    pub fn new(name: impl Into<String>, unit: impl Into<String>) -> Self {
        Dim { name: name.into(), unit: unit.into() }
    }
}

/// Where a transition came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Source {
    Sim,
    Hardware,
}

impl Source {
    pub fn as_str(self) -> &'static str {
        match self {
            Source::Sim => "sim",
            Source::Hardware => "hardware",
        }
    }
}

/// The shape of a dataset: what each vector column means. Two datasets can be merged only when
/// their specs agree on observations and actions.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DatasetSpec {
    /// Name of the observation function (e.g. "apex49"); the evaluator rebuilds it by this name.
    pub observation_layout: String,
    pub observations: Vec<Dim>,
    pub actions: Vec<Dim>,
    /// Names of the reward terms, in the order of `Episode::reward_terms`.
    pub reward_terms: Vec<String>,
    /// Ground-truth state widths (MuJoCo nq, nv); `None` for hardware data.
    pub qpos_dim: Option<usize>,
    pub qvel_dim: Option<usize>,
    /// Policy (transition) rate and, for sim data, the physics rate.
    pub control_hz: f64,
    pub sim_hz: Option<f64>,
    /// Per-step vectors a source records besides the fixed columns (D4RL's `infos/goal`, the
    /// exploration noise added to an expert's action), in the order of `Episode::infos`. Absent
    /// from the JSON when empty, so specs written before it read and compare unchanged.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub infos: Vec<InfoColumn>,
}

/// `[-1, 1]` → an action in `[low, high]`, in place: `low + (u + 1) / 2 · (high − low)`, in f32.
/// The trainer, the actor checkpoint and a replayed online buffer all map actions by this one rule,
/// so a replay records bit for bit the actions the online run executed.
pub fn unit_to_action(low: &[f32], high: &[f32], values: &mut [f32]) {
    for ((v, &lo), &hi) in values.iter_mut().zip(low).zip(high) {
        *v = lo + (*v + 1.0) * 0.5 * (hi - lo);
    }
}

/// The `infos` columns a dataset recorded with exploration (`rollout::Exploring`) carries: the
/// episode's noise level and whether each action was a random one (1) or not (0).
pub const ACTION_NOISE_INFO: &str = "action_noise";
pub const RANDOM_ACTION_INFO: &str = "random_action";
/// Per transition: the expert's commanded speed minus the recorded one (a recipe's `[relabel]`).
pub const COMMAND_OFFSET_INFO: &str = "command_offset";
/// Per transition: 1 when the expert was degraded (a recipe's `[degrade]`).
pub const DEGRADED_INFO: &str = "degraded";
/// The infos that measure how far a transition is from the expert's own behaviour, 0 meaning not
/// at all: an episode with any non-zero value is not the expert's (evaluate's R_expert), and data
/// without the column applied none of it (merge fills 0).
pub const QUALITY_INFOS: [&str; 4] = [ACTION_NOISE_INFO, RANDOM_ACTION_INFO, COMMAND_OFFSET_INFO, DEGRADED_INFO];

/// One `infos` vector column: its name and the meaning of each value.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InfoColumn {
    pub name: String,
    pub dims: Vec<Dim>,
}

impl InfoColumn {
    pub fn new(name: impl Into<String>, dims: Vec<Dim>) -> Self {
        InfoColumn { name: name.into(), dims }
    }
    pub fn width(&self) -> usize {
        self.dims.len()
    }
}

impl DatasetSpec {
    pub fn obs_dim(&self) -> usize {
        self.observations.len()
    }
    pub fn act_dim(&self) -> usize {
        self.actions.len()
    }
}

/// One episode of `len()` transitions, column-wise. Vector columns are flat and row-major:
/// `observations[t * obs_dim .. (t + 1) * obs_dim]` is the observation of step `t`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Episode {
    pub episode_id: u64,
    pub source: Option<Source>,
    pub time: Vec<f64>,
    pub observations: Vec<f32>,
    pub actions: Vec<f32>,
    pub next_observations: Vec<f32>,
    pub rewards: Vec<f32>,
    /// One column per reward term, each of length `len()`.
    pub reward_terms: Vec<Vec<f32>>,
    pub terminals: Vec<bool>,
    pub timeouts: Vec<bool>,
    pub command_speed: Vec<f32>,
    pub command_turn_rate: Vec<f32>,
    pub perturbed: Vec<bool>,
    /// Ground truth, sim only: flat `len() * qpos_dim` / `len() * qvel_dim`.
    pub qpos: Option<Vec<f64>>,
    pub qvel: Option<Vec<f64>>,
    /// One flat `len() * width` column per `DatasetSpec::infos` entry, in its order.
    pub infos: Vec<Vec<f64>>,
}

impl Episode {
    pub fn len(&self) -> usize {
        self.rewards.len()
    }
    pub fn is_empty(&self) -> bool {
        self.rewards.is_empty()
    }
}
