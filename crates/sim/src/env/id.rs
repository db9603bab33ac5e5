//! The environments cassette knows, by id: the one list `cassette envs`, recipes, `import --env`,
//! `train --online` and the evaluator resolve names against.
use cassette_data::error::{Error, Result};
use cassette_data::score::ScoreRef;
use std::fmt;
use std::path::Path;

use super::Env;

/// An environment id as recipes, flags and dataset layouts spell it (e.g. `"maze2d-umaze"`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize, serde::Deserialize)]
pub enum EnvId {
    #[serde(rename = "maze2d-open")]
    Maze2dOpen,
    #[serde(rename = "maze2d-umaze")]
    Maze2dUmaze,
    #[serde(rename = "maze2d-medium")]
    Maze2dMedium,
    #[serde(rename = "maze2d-large")]
    Maze2dLarge,
    #[serde(rename = "hopper")]
    Hopper,
    #[serde(rename = "walker2d")]
    Walker2d,
    #[serde(rename = "halfcheetah")]
    HalfCheetah,
    #[serde(rename = "cassie")]
    Cassie,
}

impl EnvId {
    /// Every environment, in the order `cassette envs` lists them.
    pub const ALL: [EnvId; 8] = [
        EnvId::Maze2dOpen,
        EnvId::Maze2dUmaze,
        EnvId::Maze2dMedium,
        EnvId::Maze2dLarge,
        EnvId::Hopper,
        EnvId::Walker2d,
        EnvId::HalfCheetah,
        EnvId::Cassie,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            EnvId::Maze2dOpen => "maze2d-open",
            EnvId::Maze2dUmaze => "maze2d-umaze",
            EnvId::Maze2dMedium => "maze2d-medium",
            EnvId::Maze2dLarge => "maze2d-large",
            EnvId::Hopper => "hopper",
            EnvId::Walker2d => "walker2d",
            EnvId::HalfCheetah => "halfcheetah",
            EnvId::Cassie => "cassie",
        }
    }

    /// The id spelled `id`, if cassette knows it.
    pub fn find(id: &str) -> Option<EnvId> {
        EnvId::ALL.into_iter().find(|e| e.as_str() == id)
    }

    /// The id spelled `id`, or an error listing the known ones.
    pub fn parse(id: &str) -> Result<EnvId> {
        EnvId::find(id).ok_or_else(|| Error::UnknownEnv { id: id.to_string(), known: EnvId::list(EnvId::ALL) })
    }

    /// The environments with D4RL's references (all but Cassie): those run recipes, `import
    /// --env` and `train --online` name, and whose layout the evaluator rebuilds the environment by.
    pub fn d4rl() -> impl Iterator<Item = EnvId> {
        EnvId::ALL.into_iter().filter(|e| *e != EnvId::Cassie)
    }

    /// The D4RL-style environment whose observation layout is `layout`; `None` for Cassie's
    /// layouts (scored on a dataset's commands) and any other.
    pub fn of_d4rl_layout(layout: &str) -> Option<EnvId> {
        EnvId::d4rl().find(|e| e.as_str() == layout)
    }

    /// The ids, comma-separated, for an error that lists what is known.
    pub fn list(ids: impl IntoIterator<Item = EnvId>) -> String {
        ids.into_iter().map(EnvId::as_str).collect::<Vec<_>>().join(", ")
    }

    pub fn is_maze2d(self) -> bool {
        matches!(self, EnvId::Maze2dOpen | EnvId::Maze2dUmaze | EnvId::Maze2dMedium | EnvId::Maze2dLarge)
    }

    /// D4RL's score references, without building the environment (no assets needed); `None` for
    /// Cassie, whose scores are against its dataset's expert.
    pub fn score_ref(self) -> Option<ScoreRef> {
        cassette_data::score::d4rl_reference(self.as_str())
    }

    /// Builds the environment; model files are read from the asset directory `assets`.
    pub fn make(self, assets: &Path) -> Result<Box<dyn Env>> {
        use super::cassie::Cassie;
        use super::locomotion::{Locomotion, Robot};
        use super::maze2d::{Layout, Maze2d};
        Ok(match self {
            EnvId::Cassie => Box::new(Cassie::standard(assets)?),
            EnvId::Maze2dOpen => Box::new(Maze2d::new(Layout::Open)?),
            EnvId::Maze2dUmaze => Box::new(Maze2d::new(Layout::Umaze)?),
            EnvId::Maze2dMedium => Box::new(Maze2d::new(Layout::Medium)?),
            EnvId::Maze2dLarge => Box::new(Maze2d::new(Layout::Large)?),
            EnvId::Hopper => Box::new(Locomotion::new(Robot::Hopper, assets)?),
            EnvId::Walker2d => Box::new(Locomotion::new(Robot::Walker2d, assets)?),
            EnvId::HalfCheetah => Box::new(Locomotion::new(Robot::HalfCheetah, assets)?),
        })
    }
}

impl fmt::Display for EnvId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_round_trip_through_their_spelling_and_serde() {
        for id in EnvId::ALL {
            assert_eq!(EnvId::parse(id.as_str()).unwrap(), id);
            assert_eq!(serde_json::to_string(&id).unwrap(), format!("\"{id}\""));
            assert_eq!(serde_json::from_str::<EnvId>(&format!("\"{id}\"")).unwrap(), id);
        }
        assert_eq!(EnvId::d4rl().count(), 7);
        assert_eq!(EnvId::of_d4rl_layout("cassie"), None);
        assert_eq!(EnvId::of_d4rl_layout("walker2d"), Some(EnvId::Walker2d));
        assert!(EnvId::score_ref(EnvId::Hopper).is_some() && EnvId::Cassie.score_ref().is_none());
    }
}
