//! Recipes of long runs in an environment of the layer (`collectors/d4rl/*.toml`): D4RL's
//! generation procedures, where a dataset is one run of many episodes (Maze2D's goal switches,
//! the locomotion tasks' resets) rather than Cassie's command grid. Unknown keys and
//! out-of-range values are errors that name the file and the field.
use cassette_data::error::{Error, Result};
use cassette_sim::env::EnvId;
use serde::{Deserialize, Serialize};
use std::path::Path;

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct EnvRecipe {
    pub name: String,
    #[serde(default)]
    pub description: String,
    /// Master seed; each chunk of the run draws its own stream from (seed, chunk start).
    pub seed: u64,
    /// An environment of `cassette envs` other than cassie (whose recipes sweep commands).
    pub env: EnvId,
    pub behaviour: BehaviourSpec,
    pub run: RunSpec,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct BehaviourSpec {
    pub kind: BehaviourKind,
    /// Standard deviation of Gaussian noise added to every action before it is clipped to the
    /// action bounds (D4RL's noisy Maze2D runs and Minari's successors use 0.5; its Gym-MuJoCo
    /// experts kept their exploration noise, 0.1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub action_noise: Option<f64>,
    /// `policy` kind: a folder written by `cassette train --online` or one checkpoint file
    /// (paths are relative to the working directory).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub policy: Option<std::path::PathBuf>,
    /// `policy` kind with a run folder: which checkpoint acts. "final" (the run's last policy,
    /// D4RL's expert) or "medium" (D4RL's medium, picked by the candidates' noisy behaviour:
    /// `collect::medium_pick`). Default "final"; for `replay`, where
    /// the buffer stops, default "medium".
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pick: Option<Pick>,
    /// `policy` kind: the sha256 of the checkpoint that acts (the committed behaviour policies
    /// under `policies/` carry it), so another file at that path is refused, not collected from.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sha256: Option<String>,
}

#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum Pick {
    Final,
    Medium,
}

#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum BehaviourKind {
    /// D4RL's Maze2D waypoint controller; a new random goal whenever it arrives (maze2d only).
    Waypoint,
    /// Uniformly random actions inside the action bounds (D4RL's "random" datasets).
    Uniform,
    /// A trained actor (`policy`), D4RL's medium and expert datasets.
    Policy,
    /// The replay buffer of a `train --online` run (`policy`) up to a checkpoint, D4RL's
    /// medium-replay (`pick = "medium"`, the default here) and full-replay (`"final"`).
    Replay,
}

impl BehaviourKind {
    pub fn as_str(self) -> &'static str {
        match self {
            BehaviourKind::Waypoint => "waypoint",
            BehaviourKind::Uniform => "uniform",
            BehaviourKind::Policy => "policy",
            BehaviourKind::Replay => "replay",
        }
    }
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RunSpec {
    /// Transitions in the dataset.
    pub steps: usize,
    /// Transitions per unit of work: one part file, one resumable and distributable piece. Each
    /// chunk starts from its own reset, seeded by (seed, first step).
    #[serde(default = "default_chunk")]
    pub chunk_steps: usize,
}

fn default_chunk() -> usize {
    100_000
}

/// Largest run (D4RL's largest Maze2D set has 4M steps) and chunk (held in memory while it runs).
pub const MAX_RUN_STEPS: usize = 100_000_000;
pub const MAX_CHUNK_STEPS: usize = 1_000_000;
pub const MAX_ACTION_NOISE: f64 = 10.0;

impl EnvRecipe {
    pub fn parse(text: &str, path: &Path) -> Result<EnvRecipe> {
        let recipe: EnvRecipe = toml::from_str(text).map_err(|e| crate::toml_error::toml_error(&e, path))?;
        recipe.validate(path)?;
        Ok(recipe)
    }

    fn validate(&self, path: &Path) -> Result<()> {
        if self.env == EnvId::Cassie {
            return Err(Error::invalid(
                path,
                "env",
                format!("is '{}'; a run recipe takes one of {}", self.env, EnvId::list(EnvId::d4rl())),
            ));
        }
        if self.behaviour.kind == BehaviourKind::Waypoint && !self.env.is_maze2d() {
            return Err(Error::invalid(
                path,
                "behaviour.kind",
                format!("'waypoint' is the Maze2D controller; env '{}' is not a maze", self.env),
            ));
        }
        let b = &self.behaviour;
        match (b.kind, &b.policy) {
            (BehaviourKind::Policy | BehaviourKind::Replay, None) => {
                return Err(Error::missing(
                    path,
                    "behaviour.policy",
                    format!("the {} kind needs a `train --online` folder", b.kind.as_str()),
                ));
            }
            (BehaviourKind::Replay, Some(_)) if b.action_noise.is_some() => {
                return Err(Error::invalid(
                    path,
                    "behaviour.action_noise",
                    "the replay kind records the buffer as it is; it takes no noise",
                ));
            }
            (BehaviourKind::Policy | BehaviourKind::Replay, Some(_)) => {}
            (k, Some(_)) => {
                return Err(Error::invalid(
                    path,
                    "behaviour.policy",
                    format!("applies to the policy kind, not '{}'", k.as_str()),
                ));
            }
            (k, None) if b.pick.is_some() => {
                return Err(Error::invalid(
                    path,
                    "behaviour.pick",
                    format!("applies to the policy kind, not '{}'", k.as_str()),
                ));
            }
            _ => {}
        }
        if let Some(h) = &b.sha256 {
            if b.kind != BehaviourKind::Policy {
                return Err(Error::invalid(
                    path,
                    "behaviour.sha256",
                    format!("applies to the policy kind, not '{}'", b.kind.as_str()),
                ));
            }
            if h.len() != 64 || !h.bytes().all(|c| c.is_ascii_hexdigit() && !c.is_ascii_uppercase()) {
                return Err(Error::invalid(
                    path,
                    "behaviour.sha256",
                    format!("is '{h}'; expected 64 lowercase hex digits"),
                ));
            }
        }
        if let Some(s) = self.behaviour.action_noise
            && !(s.is_finite() && (0.0..=MAX_ACTION_NOISE).contains(&s))
        {
            return Err(Error::invalid(
                path,
                "behaviour.action_noise",
                format!("is {s}; expected a standard deviation from 0 to {MAX_ACTION_NOISE}"),
            ));
        }
        if !(1..=MAX_RUN_STEPS).contains(&self.run.steps) {
            return Err(Error::invalid(
                path,
                "run.steps",
                format!("is {}; expected 1 to {MAX_RUN_STEPS}", self.run.steps),
            ));
        }
        if !(1..=MAX_CHUNK_STEPS).contains(&self.run.chunk_steps) {
            return Err(Error::invalid(
                path,
                "run.chunk_steps",
                format!("is {}; expected 1 to {MAX_CHUNK_STEPS}", self.run.chunk_steps),
            ));
        }
        Ok(())
    }

    /// The first step of every chunk: the run's units, named by the id of their first episode.
    pub fn chunk_starts(&self) -> Vec<u64> {
        (0..self.run.steps).step_by(self.run.chunk_steps).map(|s| s as u64).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const UMAZE: &str = "name = \"m\"\nseed = 1\nenv = \"maze2d-umaze\"\n[behaviour]\nkind = \"waypoint\"\n[run]\nsteps = 250\nchunk_steps = 100\n";

    #[test]
    fn parses_and_chunks() {
        let r = EnvRecipe::parse(UMAZE, Path::new("m.toml")).unwrap();
        assert_eq!(r.chunk_starts(), [0, 100, 200]);
        assert_eq!(r.behaviour.action_noise, None);
    }

    /// Every shipped run recipe parses (the policy ones name `train --online` folders that a
    /// user trains first, so only their keys are checked here).
    #[test]
    fn the_shipped_run_recipes_parse() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("collectors/d4rl");
        let mut n = 0;
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            let r = super::super::recipe::CollectRecipe::parse(&std::fs::read_to_string(&path).unwrap(), &path)
                .unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(path.file_stem().unwrap().to_str(), Some(r.name()));
            n += 1;
        }
        assert_eq!(
            n,
            4 * 2 + 3 * 5,
            "4 mazes (and -noisy), 3 tasks × random/medium/medium-replay/expert/medium-expert"
        );
    }

    #[test]
    fn bad_values_name_the_field() {
        let cases = [
            ("env = \"maze2d-umaze\"", "env = \"cassie\"", "env"),
            ("env = \"maze2d-umaze\"", "env = \"hoper\"", "env"),
            ("env = \"maze2d-umaze\"", "env = \"hopper\"", "behaviour.kind"),
            ("kind = \"waypoint\"", "kind = \"waypoint\"\naction_noise = -1.0", "behaviour.action_noise"),
            ("kind = \"waypoint\"", "kind = \"waypoint\"\naction_noise = nan", "behaviour.action_noise"),
            ("steps = 250", "steps = 0", "run.steps"),
            ("chunk_steps = 100", "chunk_steps = 2000000", "run.chunk_steps"),
            ("chunk_steps = 100", "chunk_steps = 100\nepisodes = 3", "unknown field"),
            ("kind = \"waypoint\"", "kind = \"policy\"", "behaviour.policy"),
            ("kind = \"waypoint\"", "kind = \"waypoint\"\npolicy = \"runs/x\"", "behaviour.policy"),
            ("kind = \"waypoint\"", "kind = \"waypoint\"\npick = \"medium\"", "behaviour.pick"),
            ("kind = \"waypoint\"", "kind = \"replay\"", "behaviour.policy"),
            (
                "kind = \"waypoint\"",
                "kind = \"replay\"\npolicy = \"runs/x\"\naction_noise = 0.1",
                "behaviour.action_noise",
            ),
            ("kind = \"waypoint\"", "kind = \"waypoint\"\nsha256 = \"ab\"", "behaviour.sha256"),
            (
                "kind = \"waypoint\"",
                "kind = \"policy\"\npolicy = \"p.safetensors\"\nsha256 = \"ab\"",
                "64 lowercase hex",
            ),
            (
                "kind = \"waypoint\"",
                "kind = \"policy\"\npolicy = \"runs/x\"\npick = \"best\"",
                "line 7, column 8: `pick = \"best\"`: unknown variant",
            ),
        ];
        for (from, to, field) in cases {
            let e = EnvRecipe::parse(&UMAZE.replace(from, to), Path::new("m.toml")).unwrap_err().to_string();
            assert!(e.contains("m.toml") && e.contains(field), "{to}: {e}");
        }
    }
}
