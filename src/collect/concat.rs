//! Concatenation recipes: one dataset that is other run recipes' datasets one after another, as
//! D4RL's medium-expert is its medium and expert runs end to end (`collectors/d4rl/*-medium-expert.toml`).
//!
//! ```toml
//! name = "hopper-medium-expert"
//! env = "hopper"
//! concat = ["hopper-medium.toml", "hopper-expert.toml"]   # relative to this file
//! ```
//!
//! Each part runs exactly as its own recipe would (same seed, same units, same bytes per row); its
//! units and episode ids are shifted by the `run.steps` of the parts before it, so ids stay unique
//! and rising. Resuming, sharding and `--plan` work per unit as for any run recipe.
use super::env_recipe::EnvRecipe;
use super::env_run::EnvRunSource;
use super::{Ran, Source, Worker};
use cassette_data::error::{Error, IoContext, Result};
use cassette_data::record::DatasetSpec;
use cassette_sim::hwlog::HardwareLogOptions;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ConcatRecipe {
    pub name: String,
    #[serde(default)]
    pub description: String,
    /// Every part's environment.
    pub env: cassette_sim::env::EnvId,
    /// Run recipes, relative to this file, in order.
    pub concat: Vec<PathBuf>,
    /// The parts as read (recorded whole in the manifest).
    #[serde(default, skip_deserializing)]
    pub parts: Vec<Part>,
}

#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Part {
    pub path: PathBuf,
    /// Where its episode ids start: the `run.steps` of the parts before it.
    pub offset: u64,
    pub recipe: EnvRecipe,
}

impl ConcatRecipe {
    pub fn parse(text: &str, path: &Path) -> Result<ConcatRecipe> {
        let mut recipe: ConcatRecipe = toml::from_str(text).map_err(|e| crate::toml_error::toml_error(&e, path))?;
        if recipe.concat.is_empty() {
            return Err(Error::invalid(path, "concat", "is empty; list the run recipes to put one after another"));
        }
        let dir = path.parent().unwrap_or(Path::new(""));
        let mut offset = 0u64;
        for (i, rel) in recipe.concat.iter().enumerate() {
            let part_path = dir.join(rel);
            let text = std::fs::read_to_string(&part_path).at(&part_path)?;
            let table: toml::Table =
                toml::from_str(&text).map_err(|e| crate::toml_error::toml_error(&e, &part_path))?;
            if table.contains_key("concat") {
                return Err(Error::invalid(
                    path,
                    format!("concat[{i}]"),
                    format!("{} is itself a concatenation; list run recipes", part_path.display()),
                ));
            }
            let part = EnvRecipe::parse(&text, &part_path)?;
            if part.env != recipe.env {
                return Err(Error::invalid(
                    path,
                    format!("concat[{i}]"),
                    format!("{} runs in '{}', not '{}'", part_path.display(), part.env, recipe.env),
                ));
            }
            let steps = part.run.steps as u64;
            recipe.parts.push(Part { path: part_path, offset, recipe: part });
            offset += steps;
        }
        Ok(recipe)
    }

    /// The first part's seed: `--seed S` shifts every part's seed by S minus it, so giving the
    /// recipe's own seed changes nothing.
    pub fn seed(&self) -> u64 {
        self.parts[0].recipe.seed
    }

    pub fn set_seed(&mut self, seed: u64) {
        let shift = seed.wrapping_sub(self.seed());
        for p in &mut self.parts {
            p.recipe.seed = p.recipe.seed.wrapping_add(shift);
        }
    }
}

pub struct ConcatSource {
    parts: Vec<(u64, EnvRunSource)>,
}

impl ConcatSource {
    pub fn new(recipe: &ConcatRecipe, recipe_path: &Path, assets: &Path) -> Result<Self> {
        let mut parts = Vec::new();
        for (i, p) in recipe.parts.iter().enumerate() {
            let source = EnvRunSource::new(&p.recipe, &p.path, assets)?;
            if let Some((_, first)) = parts.first()
                && Source::dataset_spec(first) != source.dataset_spec()
            {
                let why = format!(
                    "{} records other columns than the first part (a replay buffer has no qpos/qvel)",
                    p.path.display()
                );
                return Err(Error::invalid(recipe_path, format!("concat[{i}]"), why));
            }
            parts.push((p.offset, source));
        }
        Ok(ConcatSource { parts })
    }

    fn first(&self) -> &EnvRunSource {
        &self.parts[0].1
    }
}

impl Source for ConcatSource {
    fn dataset_spec(&self) -> &DatasetSpec {
        self.first().dataset_spec()
    }

    fn unit(&self) -> &'static str {
        "chunk"
    }

    fn unit_ids(&self) -> Vec<u64> {
        self.parts.iter().flat_map(|(offset, s)| s.unit_ids().into_iter().map(move |id| id + offset)).collect()
    }

    fn seed_stream(&self) -> &'static str {
        "each part's own (its recipe's seed and its chunks' first steps), its episode ids shifted by the steps of the parts before it"
    }

    fn worker(&self) -> Result<Box<dyn Worker + '_>> {
        let workers = self.parts.iter().map(|(offset, s)| Ok((*offset, s.worker()?))).collect::<Result<Vec<_>>>()?;
        Ok(Box::new(ConcatWorker { workers }))
    }

    fn frames_per_step(&self) -> usize {
        self.first().frames_per_step()
    }

    fn check_hardware_log(&self, h: &HardwareLogOptions) -> Result<()> {
        self.first().check_hardware_log(h)
    }

    fn manifest_files(&self) -> Result<Vec<PathBuf>> {
        let mut files = Vec::new();
        for (_, s) in &self.parts {
            for f in s.manifest_files()? {
                if !files.contains(&f) {
                    files.push(f);
                }
            }
        }
        Ok(files)
    }

    fn manifest_extra(&self) -> serde_json::Value {
        let parts: Vec<_> = self
            .parts
            .iter()
            .map(|(offset, s)| serde_json::json!({ "offset": offset, "extra": s.manifest_extra() }))
            .collect();
        serde_json::json!({ "concat": parts })
    }
}

struct ConcatWorker<'a> {
    workers: Vec<(u64, Box<dyn Worker + 'a>)>,
}

impl Worker for ConcatWorker<'_> {
    fn run(&mut self, unit_id: u64, log: Option<(&Path, &HardwareLogOptions)>) -> Result<Ran> {
        let (offset, worker) =
            self.workers.iter_mut().rev().find(|(offset, _)| *offset <= unit_id).expect("the first part starts at 0");
        let mut ran = worker.run(unit_id - *offset, log)?;
        for ep in &mut ran.episodes {
            ep.episode_id += *offset;
        }
        for id in &mut ran.diverged {
            *id += *offset;
        }
        Ok(ran)
    }
}
