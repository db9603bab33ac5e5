//! D4RL's reference returns (d4rl/infos.py, REF_MIN_SCORE and REF_MAX_SCORE), which turn a
//! return into D4RL's normalised score. Kept with the data: `inspect` normalises a dataset's
//! returns by its observation layout, and the environments take their references from here.

/// D4RL's reference returns of a task: a uniformly random policy and an expert.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct ScoreRef {
    pub random: f64,
    pub expert: f64,
}

impl ScoreRef {
    /// D4RL's normalised score: 0 = random, 100 = expert.
    pub fn normalise(&self, episode_return: f64) -> f64 {
        100.0 * (episode_return - self.random) / (self.expert - self.random)
    }
}

/// The references of task `id` (an environment id, e.g. `hopper` or `maze2d-umaze`); `None`
/// where D4RL has no such task (Cassie is scored against its dataset instead).
pub fn d4rl_reference(id: &str) -> Option<ScoreRef> {
    let (random, expert) = match id {
        "maze2d-open" => (0.01, 20.66),
        "maze2d-umaze" => (23.85, 161.86),
        "maze2d-medium" => (13.13, 277.39),
        "maze2d-large" => (6.7, 273.99),
        "hopper" => (-20.272305, 3234.3),
        "walker2d" => (1.629008, 4592.3),
        "halfcheetah" => (-280.178953, 12135.0),
        _ => return None,
    };
    Some(ScoreRef { random, expert })
}
