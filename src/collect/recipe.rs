//! Collector recipes (`collectors/*.toml`): which expert, which command grid, which pushes,
//! which seed and observation layout. Unknown keys and out-of-range values are errors that name
//! the file and the field.
use crate::toml_error::toml_error;
use cassette_data::error::{Error, IoContext, Result};
use cassette_sim::env::EnvId;
use serde::{Deserialize, Serialize};
use std::path::Path;

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Recipe {
    /// Dataset name, recorded in the manifest.
    pub name: String,
    #[serde(default)]
    pub description: String,
    /// Master seed; each episode draws its own stream from (seed, episode_id).
    pub seed: u64,
    /// Cassie when given (the default); run recipes of the other environments are `EnvRecipe`s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub env: Option<EnvId>,
    pub expert: ExpertSpec,
    pub observation: ObservationSpec,
    pub grid: Grid,
    pub episode: EpisodeSpec,
    #[serde(default)]
    pub push: PushSpec,
    /// Noise model of `collect --hardware-log` (defaults when absent; unused without the flag).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hardware_log: Option<cassette_sim::hwlog::NoiseModel>,
    /// Exploration injected into the expert's actions (none when absent).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub exploration: Option<ExplorationSpec>,
    /// Episodes whose expert is commanded another speed than the recorded one (none when absent).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub relabel: Option<RelabelSpec>,
    /// A degraded expert: noise on what it observes, a delay before its actions act (none when absent).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub degrade: Option<DegradeSpec>,
    /// Commands that change inside an episode (none when absent).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub command_change: Option<CommandChangeSpec>,
}

/// `[command_change]`: in a share of the episodes the command switches once, at a time drawn
/// uniformly from `at`, to a speed and a turn rate drawn uniformly from their ranges, in a step or
/// a linear ramp. The dataset's command columns and observation follow it.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CommandChangeSpec {
    /// Share of episodes whose command changes (default 1).
    #[serde(default = "all")]
    pub share: f64,
    /// Seconds after the episode start (default [2.0, 4.0]).
    #[serde(default = "change_at")]
    pub at: [f64; 2],
    /// The new speed, m/s (default [0.0, 3.0], the expert's range).
    #[serde(default = "any_speed")]
    pub speed: [f64; 2],
    /// The new turn rate, rad/s (default [0.0, 0.0]; at most π/8).
    #[serde(default)]
    pub turn_rate: [f64; 2],
    /// 0 (default): a step; more: a linear ramp from the old command over this many seconds.
    #[serde(default)]
    pub ramp_seconds: f64,
}

fn change_at() -> [f64; 2] {
    [2.0, 4.0]
}

fn any_speed() -> [f64; 2] {
    [0.0, MAX_SPEED]
}

/// `[relabel]`: sub-optimal data of known quality. In a share of the episodes the expert is
/// commanded the recorded speed plus an offset, while the dataset's observation, reward and
/// command columns keep the recorded speed; `infos.command_offset` holds the offset (0 in the
/// other episodes), so a mixture's quality is known per episode.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RelabelSpec {
    /// Share of episodes relabelled, drawn per episode (default 0.5).
    #[serde(default = "half")]
    pub share: f64,
    /// The offset (m/s) is drawn uniformly from this range per relabelled episode (default
    /// [-1.0, -0.5]: the expert walks slower than the command it is scored on). Every grid speed
    /// plus every offset must stay within the expert's 0..3 m/s.
    #[serde(default = "slower")]
    pub speed_offset: [f64; 2],
}

fn half() -> f64 {
    0.5
}

fn slower() -> [f64; 2] {
    [-1.0, -0.5]
}

/// `[degrade]`: an expert worse than itself. `observation_noise` adds N(0, σ²) to every value the
/// expert observes (σ in each value's own unit; the dataset records the clean observation);
/// `action_delay` executes each action that many policy steps late (the first steps repeat the
/// first action; the dataset records what was executed). Per transition, `infos.degraded` is 1.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct DegradeSpec {
    /// σ of the noise on the expert's observation (default 0).
    #[serde(default)]
    pub observation_noise: f64,
    /// Policy steps between the expert's decision and its execution (default 0).
    #[serde(default)]
    pub action_delay: usize,
    /// Share of episodes degraded, drawn per episode (default 1).
    #[serde(default = "all")]
    pub share: f64,
}

fn all() -> f64 {
    1.0
}

/// `[exploration]`: what is added to the expert's actions before they are executed. The dataset
/// records the executed action, and per transition the episode's noise level (`infos.action_noise`)
/// and whether the action was a random one (`infos.random_action`).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ExplorationSpec {
    /// Gaussian noise σ as a share of each joint's action range (default [0.0]). With several
    /// levels, episode k runs at levels[k % n], so one dataset holds them all.
    #[serde(default = "no_noise")]
    pub action_noise: Vec<f64>,
    /// Share of transitions whose action is drawn uniformly from the action range instead
    /// (default 0).
    #[serde(default)]
    pub epsilon: f64,
    /// What a noise level is drawn for: `"episode"` (default; episode k runs at levels[k % n])
    /// or `"transition"` (every step draws one of the levels, uniformly).
    #[serde(default)]
    pub level_per: LevelPer,
}

/// The unit that one noise level holds for (`exploration.level_per`).
#[derive(Debug, Clone, Copy, Default, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum LevelPer {
    #[default]
    Episode,
    Transition,
}

fn no_noise() -> Vec<f64> {
    vec![0.0]
}

impl ExplorationSpec {
    /// The noise levels episode `episode_id` draws from: its own one, or all of them when a
    /// level is drawn per transition.
    pub fn levels(&self, episode_id: u64) -> Vec<f64> {
        match self.level_per {
            LevelPer::Episode => vec![self.action_noise[episode_id as usize % self.action_noise.len()]],
            LevelPer::Transition => self.action_noise.clone(),
        }
    }
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ExpertSpec {
    /// Policy file, relative to the asset directory (or an absolute path / a cassette checkpoint).
    pub policy: String,
    /// Gait clock advance per policy step (apex: between 1 and 2).
    #[serde(default)]
    pub phase_add: Option<f64>,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ObservationSpec {
    /// Observation layout stored in the dataset (e.g. "apex49").
    pub layout: String,
}

/// Values as an explicit list or as an evenly spaced range.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(untagged)]
pub enum Values {
    List(Vec<f64>),
    Range { start: f64, stop: f64, count: usize },
}

impl Values {
    pub fn expand(&self) -> Vec<f64> {
        match self {
            Values::List(v) => v.clone(),
            Values::Range { start, stop, count } => match count {
                0 => vec![],
                1 => vec![*start],
                n => (0..*n).map(|i| start + (stop - start) * i as f64 / (n - 1) as f64).collect(),
            },
        }
    }
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Grid {
    /// Forward speed commands (m/s), 0 to 3.0.
    pub speeds: Values,
    /// Turn-rate commands (rad/s), 0 to π/8.
    pub turn_rates: Values,
    /// Episodes collected per (speed, turn) command.
    #[serde(default = "one")]
    pub episodes_per_command: usize,
}

fn one() -> usize {
    1
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct EpisodeSpec {
    /// Seconds from standing before the recorded gait cycles are counted (recorded too).
    pub warmup_seconds: f64,
    /// Gait cycles recorded per command after the warm-up.
    pub gait_cycles: usize,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PushSpec {
    /// Share of episodes that get one push.
    pub probability: f64,
    /// Force magnitude range (N), drawn uniformly; the direction is uniform in the horizontal plane.
    pub force: [f64; 2],
    /// Push duration (s).
    pub duration: f64,
    /// Push start time range (s from the episode start).
    pub start: [f64; 2],
}

impl Default for PushSpec {
    fn default() -> Self {
        PushSpec { probability: 0.0, force: [0.0, 0.0], duration: 0.2, start: [1.0, 2.0] }
    }
}

pub const MAX_SPEED: f64 = 3.0;
/// Longest `degrade.action_delay` (policy steps, about a second at 33 Hz).
pub const MAX_ACTION_DELAY: usize = 40;
pub const MAX_TURN_RATE: f64 = std::f64::consts::PI / 8.0 + 1e-9;

/// Bounds on the sizes a recipe implies, checked before anything is allocated for them: valid but
/// absurd numbers (`count = 1e9`, `gait_cycles = 1e12`) would otherwise abort on allocation.
pub const MAX_GRID_VALUES: usize = 10_000;
pub const MAX_EPISODES: usize = 1_000_000;
pub const MAX_WARMUP_SECONDS: f64 = 600.0;
pub const MAX_GAIT_CYCLES: usize = 10_000;
/// Longest push (s) and latest push start (s): longer than any episode the bounds above allow.
pub const MAX_PUSH_SECONDS: f64 = 3600.0;

/// Any collector recipe: Cassie's command sweep, a run in another environment (picked by its
/// `env` key; absent or "cassie" is Cassie's), or run recipes end to end (a `concat` key).
#[derive(Debug, Clone, Serialize, PartialEq)]
#[serde(untagged)]
pub enum CollectRecipe {
    Cassie(Recipe),
    Env(super::env_recipe::EnvRecipe),
    Concat(super::concat::ConcatRecipe),
}

impl CollectRecipe {
    /// Reads and validates a recipe file; the original text is kept for the manifest.
    pub fn load(path: &Path) -> Result<(CollectRecipe, String)> {
        let text = std::fs::read_to_string(path).at(path)?;
        Ok((CollectRecipe::parse(&text, path)?, text))
    }

    pub fn parse(text: &str, path: &Path) -> Result<CollectRecipe> {
        let table: toml::Table = toml::from_str(text).map_err(|e| toml_error(&e, path))?;
        if table.contains_key("concat") {
            return super::concat::ConcatRecipe::parse(text, path).map(CollectRecipe::Concat);
        }
        match table.get("env").map(|v| v.as_str()) {
            None => Recipe::parse(text, path).map(CollectRecipe::Cassie),
            Some(Some(id)) if id == EnvId::Cassie.as_str() => Recipe::parse(text, path).map(CollectRecipe::Cassie),
            Some(Some(_)) => super::env_recipe::EnvRecipe::parse(text, path).map(CollectRecipe::Env),
            Some(None) => Err(Error::invalid(path, "env", "must be a string (an id of `cassette envs`)")),
        }
    }

    pub fn name(&self) -> &str {
        match self {
            CollectRecipe::Cassie(r) => &r.name,
            CollectRecipe::Env(r) => &r.name,
            CollectRecipe::Concat(r) => &r.name,
        }
    }

    pub fn seed(&self) -> u64 {
        match self {
            CollectRecipe::Cassie(r) => r.seed,
            CollectRecipe::Env(r) => r.seed,
            CollectRecipe::Concat(r) => r.seed(),
        }
    }

    pub fn set_seed(&mut self, seed: u64) {
        match self {
            CollectRecipe::Cassie(r) => r.seed = seed,
            CollectRecipe::Env(r) => r.seed = seed,
            CollectRecipe::Concat(r) => r.set_seed(seed),
        }
    }

    /// The noise model of `--hardware-log` (Cassie's recipes only).
    pub fn hardware_log(&self) -> Option<&cassette_sim::hwlog::NoiseModel> {
        match self {
            CollectRecipe::Cassie(r) => r.hardware_log.as_ref(),
            CollectRecipe::Env(_) | CollectRecipe::Concat(_) => None,
        }
    }

    pub fn to_json(&self) -> serde_json::Value {
        serde_json::to_value(self).expect("recipes serialise")
    }
}

impl Recipe {
    /// Reads and validates a recipe file; the original text is kept for the manifest.
    pub fn load(path: &Path) -> Result<(Recipe, String)> {
        let text = std::fs::read_to_string(path).at(path)?;
        let recipe = Recipe::parse(&text, path)?;
        Ok((recipe, text))
    }

    pub fn parse(text: &str, path: &Path) -> Result<Recipe> {
        let recipe: Recipe = toml::from_str(text).map_err(|e| toml_error(&e, path))?;
        recipe.validate(path)?;
        Ok(recipe)
    }

    fn validate(&self, path: &Path) -> Result<()> {
        if let Some(env) = self.env.filter(|e| *e != EnvId::Cassie) {
            return Err(Error::invalid(
                path,
                "env",
                format!("is '{env}'; a recipe with [expert] and [grid] sweeps Cassie's commands"),
            ));
        }
        self.validate_grid(path)?;
        self.validate_episode(path)?;
        self.validate_push(path)?;
        self.validate_exploration(path)?;
        self.validate_relabel(path)?;
        self.validate_degrade(path)?;
        self.validate_command_change(path)?;
        if let Some(noise) = &self.hardware_log {
            noise.validate(path)?;
        }
        cassette_sim::sim::observe::Layout::parse(&self.observation.layout)
            .map_err(|e| Error::invalid(path, "observation.layout", e.to_string()))?;
        Ok(())
    }

    fn validate_grid(&self, path: &Path) -> Result<()> {
        let bad = |field: &str, reason: String| Err(Error::invalid(path, field, reason));
        for (field, v) in [("grid.speeds", &self.grid.speeds), ("grid.turn_rates", &self.grid.turn_rates)] {
            let n = match v {
                Values::List(l) => l.len(),
                Values::Range { count, .. } => *count,
            };
            if n > MAX_GRID_VALUES {
                return bad(field, format!("has {n} values; at most {MAX_GRID_VALUES} per axis"));
            }
        }
        let speeds = self.grid.speeds.expand();
        let turns = self.grid.turn_rates.expand();
        if speeds.is_empty() {
            return bad("grid.speeds", "needs at least one speed".into());
        }
        if turns.is_empty() {
            return bad("grid.turn_rates", "needs at least one turn rate".into());
        }
        if let Some(v) = speeds.iter().find(|v| !(0.0..=MAX_SPEED).contains(*v)) {
            return bad("grid.speeds", format!("{v} m/s is outside 0..{MAX_SPEED} m/s (the expert's range)"));
        }
        if let Some(v) = turns.iter().find(|v| !(0.0..=MAX_TURN_RATE).contains(*v)) {
            return bad("grid.turn_rates", format!("{v} rad/s is outside 0..π/8 rad/s"));
        }
        let per = self.grid.episodes_per_command;
        if per == 0 {
            return bad("grid.episodes_per_command", "must be at least 1".into());
        }
        let episodes = speeds.len().saturating_mul(turns.len()).saturating_mul(per);
        if episodes > MAX_EPISODES {
            return bad(
                "grid.episodes_per_command",
                format!(
                    "{} speeds × {} turn rates × {per} = {episodes} episodes; at most {MAX_EPISODES} per recipe",
                    speeds.len(),
                    turns.len()
                ),
            );
        }
        Ok(())
    }

    fn validate_episode(&self, path: &Path) -> Result<()> {
        let bad = |field: &str, reason: String| Err(Error::invalid(path, field, reason));
        let warmup = self.episode.warmup_seconds;
        if !(0.0..=MAX_WARMUP_SECONDS).contains(&warmup) {
            return bad(
                "episode.warmup_seconds",
                format!("{warmup} must be a number of seconds in 0..{MAX_WARMUP_SECONDS}"),
            );
        }
        if !(1..=MAX_GAIT_CYCLES).contains(&self.episode.gait_cycles) {
            return bad("episode.gait_cycles", format!("{} must be in 1..{MAX_GAIT_CYCLES}", self.episode.gait_cycles));
        }
        if let Some(a) = self.expert.phase_add
            && !(a > 0.0 && a.is_finite())
        {
            return bad("expert.phase_add", format!("{a} must be positive"));
        }
        Ok(())
    }

    fn validate_exploration(&self, path: &Path) -> Result<()> {
        let Some(x) = &self.exploration else { return Ok(()) };
        if x.action_noise.is_empty() || x.action_noise.len() > MAX_GRID_VALUES {
            return Err(Error::invalid(
                path,
                "exploration.action_noise",
                format!("has {} levels; give 1 to {MAX_GRID_VALUES}", x.action_noise.len()),
            ));
        }
        if let Some(bad) = x.action_noise.iter().find(|s| !(0.0..=1.0).contains(*s)) {
            return Err(Error::invalid(
                path,
                "exploration.action_noise",
                format!("{bad} is not a share of the joint range in 0..1"),
            ));
        }
        if !(0.0..=1.0).contains(&x.epsilon) {
            return Err(Error::invalid(
                path,
                "exploration.epsilon",
                format!("{} is not a share of transitions in 0..1", x.epsilon),
            ));
        }
        Ok(())
    }

    fn validate_relabel(&self, path: &Path) -> Result<()> {
        let Some(r) = &self.relabel else { return Ok(()) };
        if !(0.0..=1.0).contains(&r.share) {
            return Err(Error::invalid(
                path,
                "relabel.share",
                format!("{} is not a share of episodes in 0..1", r.share),
            ));
        }
        let [lo, hi] = r.speed_offset;
        if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
            return Err(Error::invalid(
                path,
                "relabel.speed_offset",
                format!("[{lo}, {hi}] must be a range [low, high] of m/s"),
            ));
        }
        let speeds = self.grid.speeds.expand();
        let (min, max) = speeds.iter().fold((f64::MAX, f64::MIN), |(a, b), &v| (a.min(v), b.max(v)));
        for commanded in [min + lo, max + hi] {
            if !(-1e-9..=MAX_SPEED + 1e-9).contains(&commanded) {
                let reason = format!(
                    "[{lo}, {hi}] would command the expert {commanded} m/s (grid speeds {min}..{max}), outside its range 0..{MAX_SPEED} m/s"
                );
                return Err(Error::invalid(path, "relabel.speed_offset", reason));
            }
        }
        Ok(())
    }

    fn validate_degrade(&self, path: &Path) -> Result<()> {
        let Some(d) = &self.degrade else { return Ok(()) };
        if !(d.observation_noise >= 0.0 && d.observation_noise <= 10.0) {
            return Err(Error::invalid(
                path,
                "degrade.observation_noise",
                format!("{} must be a σ in 0..10", d.observation_noise),
            ));
        }
        if d.action_delay > MAX_ACTION_DELAY {
            return Err(Error::invalid(
                path,
                "degrade.action_delay",
                format!("{} policy steps is more than {MAX_ACTION_DELAY}", d.action_delay),
            ));
        }
        if !(0.0..=1.0).contains(&d.share) {
            return Err(Error::invalid(
                path,
                "degrade.share",
                format!("{} is not a share of episodes in 0..1", d.share),
            ));
        }
        Ok(())
    }

    fn validate_command_change(&self, path: &Path) -> Result<()> {
        let Some(c) = &self.command_change else { return Ok(()) };
        let bad = |field: &str, reason: String| Err(Error::invalid(path, format!("command_change.{field}"), reason));
        if !(0.0..=1.0).contains(&c.share) {
            return bad("share", format!("{} is not a share of episodes in 0..1", c.share));
        }
        let ordered = |r: [f64; 2]| r[0].is_finite() && r[1].is_finite() && r[0] <= r[1];
        if !(ordered(c.at) && c.at[0] >= 0.0) {
            return bad("at", format!("{:?} must be a range [low, high] of seconds ≥ 0", c.at));
        }
        let length = self.episode.warmup_seconds + 60.0;
        if c.at[1] > length {
            return bad("at", format!("{} s lies past any episode's end", c.at[1]));
        }
        if !(ordered(c.speed) && c.speed[0] >= 0.0 && c.speed[1] <= MAX_SPEED) {
            return bad("speed", format!("{:?} must be a range within the expert's 0..{MAX_SPEED} m/s", c.speed));
        }
        if !(ordered(c.turn_rate) && c.turn_rate[0] >= 0.0 && c.turn_rate[1] <= MAX_TURN_RATE) {
            return bad("turn_rate", format!("{:?} must be a range within 0..π/8 rad/s", c.turn_rate));
        }
        if !(0.0..=60.0).contains(&c.ramp_seconds) {
            return bad("ramp_seconds", format!("{} must be seconds in 0..60", c.ramp_seconds));
        }
        if let Some(r) = &self.relabel
            && (c.speed[0] + r.speed_offset[0] < -1e-9 || c.speed[1] + r.speed_offset[1] > MAX_SPEED + 1e-9)
        {
            return Err(Error::invalid(
                path,
                "relabel.speed_offset",
                format!(
                    "{:?} would take the changed command's speeds {:?} outside the expert's 0..{MAX_SPEED} m/s",
                    r.speed_offset, c.speed
                ),
            ));
        }
        Ok(())
    }

    fn validate_push(&self, path: &Path) -> Result<()> {
        let bad = |field: &str, reason: String| Err(Error::invalid(path, field, reason));
        let p = &self.push;
        if !(0.0..=1.0).contains(&p.probability) {
            return bad("push.probability", format!("{} is not a share in 0..1", p.probability));
        }
        // Every comparison with NaN is false, so NaN (and inf, past the maximum) is refused.
        let range_ok = |r: [f64; 2], max: f64| r[0] >= 0.0 && r[0] <= r[1] && r[1] <= max;
        if !range_ok(p.force, 1e6) {
            return bad("push.force", format!("{:?} is not a range [low, high] of newtons in 0..1e6", p.force));
        }
        if !(0.0..=MAX_PUSH_SECONDS).contains(&p.duration) {
            return bad(
                "push.duration",
                format!("{} must be a number of seconds in 0..{MAX_PUSH_SECONDS}", p.duration),
            );
        }
        if !range_ok(p.start, MAX_PUSH_SECONDS) {
            return bad(
                "push.start",
                format!("{:?} is not a range [low, high] of seconds in 0..{MAX_PUSH_SECONDS}", p.start),
            );
        }
        Ok(())
    }

    /// The recipe as JSON, for the manifest.
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::to_value(self).expect("recipes serialise")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = r#"
name = "t"
seed = 1
[expert]
policy = "policies/apex/x.pt"
[observation]
layout = "apex49"
[grid]
speeds = { start = 0.0, stop = 3.0, count = 7 }
turn_rates = [0.0]
[episode]
warmup_seconds = 1.0
gait_cycles = 5
"#;

    #[test]
    fn parses_and_expands() {
        let r = Recipe::parse(GOOD, Path::new("t.toml")).unwrap();
        assert_eq!(r.grid.speeds.expand(), vec![0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0]);
        assert_eq!(r.push.probability, 0.0);
    }

    #[test]
    fn unknown_key_names_file_and_key() {
        let text = GOOD.replace("gait_cycles = 5", "gait_cycles = 5\ngait_cylces = 4");
        let e = Recipe::parse(&text, Path::new("bad.toml")).unwrap_err().to_string();
        assert!(e.contains("bad.toml") && e.contains("gait_cylces"), "{e}");
    }

    #[test]
    fn hardware_log_section_is_optional_and_checked() {
        let r = Recipe::parse(GOOD, Path::new("t.toml")).unwrap();
        assert!(r.hardware_log.is_none());
        assert!(!r.to_json().to_string().contains("hardware_log"), "recipes without the section hash as before");
        let text = format!("{GOOD}\n[hardware_log]\ngyro_noise = 0.002\n");
        let r = Recipe::parse(&text, Path::new("t.toml")).unwrap();
        assert_eq!(r.hardware_log.unwrap().gyro_noise, 0.002);
        let text = format!("{GOOD}\n[hardware_log.drop_probability]\nimu = 2.0\n");
        let e = Recipe::parse(&text, Path::new("t.toml")).unwrap_err().to_string();
        assert!(e.contains("hardware_log.drop_probability.imu"), "{e}");
    }

    #[test]
    fn absurd_sizes_and_non_finite_numbers_name_the_key() {
        let cases = [
            ("count = 7", "count = 1000000000", "grid.speeds"),
            ("gait_cycles = 5", "gait_cycles = 1000000000000", "episode.gait_cycles"),
            ("warmup_seconds = 1.0", "warmup_seconds = 1e9", "episode.warmup_seconds"),
            ("warmup_seconds = 1.0", "warmup_seconds = nan", "episode.warmup_seconds"),
            (
                "turn_rates = [0.0]",
                "turn_rates = [0.0]\nepisodes_per_command = 9223372036854775807",
                "grid.episodes_per_command",
            ),
        ];
        for (from, to, key) in cases {
            let e = Recipe::parse(&GOOD.replace(from, to), Path::new("big.toml")).unwrap_err().to_string();
            assert!(e.contains("big.toml") && e.contains(key), "{to}: {e}");
        }
        let push = |body: &str| format!("{GOOD}\n[push]\nprobability = 0.5\n{body}\n");
        for (body, key) in [
            ("force = [40.0, 90.0]\nduration = nan\nstart = [0.3, 0.6]", "push.duration"),
            ("force = [40.0, 90.0]\nduration = inf\nstart = [0.3, 0.6]", "push.duration"),
            ("force = [40.0, 90.0]\nduration = 0.2\nstart = [nan, 0.6]", "push.start"),
            ("force = [40.0, 90.0]\nduration = 0.2\nstart = [0.3, inf]", "push.start"),
            ("force = [40.0, nan]\nduration = 0.2\nstart = [0.3, 0.6]", "push.force"),
            ("force = [40.0, inf]\nduration = 0.2\nstart = [0.3, 0.6]", "push.force"),
        ] {
            let e = Recipe::parse(&push(body), Path::new("p.toml")).unwrap_err().to_string();
            assert!(e.contains(key), "{body}: {e}");
        }
        assert!(
            Recipe::parse(&push("force = [40.0, 90.0]\nduration = 0.2\nstart = [0.3, 0.6]"), Path::new("p.toml"))
                .is_ok()
        );
    }

    #[test]
    fn negative_speed_is_refused() {
        let text = GOOD.replace("start = 0.0, stop = 3.0", "start = -1.0, stop = 3.0");
        let e = Recipe::parse(&text, Path::new("neg.toml")).unwrap_err().to_string();
        assert!(e.contains("neg.toml") && e.contains("grid.speeds") && e.contains("-1"), "{e}");
    }

    /// Every shipped Cassie recipe parses; the paper-scale one is the paper's grid (31 speeds 0.1
    /// apart × 5 turn rates up to π/8).
    #[test]
    fn the_shipped_cassie_recipes_parse() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("collectors");
        let mut n = 0;
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "toml") {
                Recipe::load(&path).unwrap_or_else(|e| panic!("{e}"));
                n += 1;
            }
        }
        assert!(n >= 10, "{n} recipes");
        for (name, section) in [
            ("cassie-relabel-mix.toml", "relabel"),
            ("cassie-degrade-mix.toml", "degrade"),
            ("cassie-delay2-mix.toml", "degrade"),
            ("cassie-offline-rl.toml", "exploration"),
        ] {
            let (r, _) = Recipe::load(&dir.join(name)).unwrap();
            let has = match section {
                "relabel" => r.relabel.is_some(),
                "degrade" => r.degrade.is_some(),
                _ => r.exploration.is_some(),
            };
            assert!(has, "{name} has its [{section}]");
        }
        let (r, _) = Recipe::load(&dir.join("paper-scale.toml")).unwrap();
        let (speeds, turns) = (r.grid.speeds.expand(), r.grid.turn_rates.expand());
        assert_eq!((speeds.len(), turns.len()), (31, 5));
        assert!(
            (speeds[1] - 0.1).abs() < 1e-9 && (turns[4] - std::f64::consts::PI / 8.0).abs() < 1e-5,
            "{speeds:?} {turns:?}"
        );
    }
}
