//! A study's datasets before any training: every source checked, the missing ones collected
//! (recipes) or merged (mixes), then each one opened to find the environment it is scored in and
//! its place in the figures.
use std::path::Path;

use serde::Serialize;

use super::plan::{Source, Study, StudyDataset};
use crate::collect::{self, recipe::CollectRecipe, CollectOptions};
use crate::dataset::merge::{self, MergeOptions};
use crate::dataset::reader::is_dataset_dir;
use crate::dataset::Dataset;
use crate::error::Result;
use crate::output::WriteMode;
use crate::progress::Reporter;

/// The Gym-MuJoCo tasks, whose datasets share one figure (rows by task, columns by quality).
const LOCOMOTION: [&str; 3] = ["hopper", "walker2d", "halfcheetah"];

/// A dataset ready to train on: where it is scored and where it is drawn.
#[derive(Debug, Clone, Serialize)]
pub struct Ready {
    pub name: String,
    /// The environment id the runs are evaluated in (`cassette envs`).
    pub env: String,
    pub figure: String,
    pub row: String,
    pub column: String,
}

/// Fails on the first dataset that is neither there nor buildable, before building any.
pub fn check_sources(study: &Study) -> Result<()> {
    for d in &study.datasets {
        match &d.source {
            Source::Path if !is_dataset_dir(&d.path) => {
                return Err(study.dataset_error(d, "path", format!("{} holds no dataset (no manifest.json); collect it first or give a recipe", d.path.display())));
            }
            Source::Recipe(recipe) if !is_dataset_dir(&d.path) => {
                CollectRecipe::load(recipe).map_err(|e| study.dataset_error(d, "recipe", e.to_string()))?;
            }
            _ => {}
        }
    }
    Ok(())
}

/// Collects, then merges, every dataset whose folder has none yet; returns the names built.
pub fn build_missing(study: &Study, assets: &Path, workers: usize, on_build: &dyn Fn(&str), reporter: &dyn Reporter) -> Result<Vec<String>> {
    let mut built = Vec::new();
    // Recipes first: a mix may be made of them.
    for d in study.datasets.iter().filter(|d| matches!(d.source, Source::Recipe(_))) {
        if let Source::Recipe(recipe) = &d.source
            && !is_dataset_dir(&d.path)
        {
            on_build(&d.name);
            let (recipe_parsed, recipe_text) = CollectRecipe::load(recipe)?;
            let opts = CollectOptions {
                recipe: recipe_parsed,
                recipe_text,
                recipe_path: recipe.clone(),
                out: d.path.clone(),
                assets: assets.to_path_buf(),
                workers,
                max_episodes: None,
                shard: None,
                // An interrupted build continues from its finished parts.
                mode: WriteMode::Resume,
                hardware_log: None,
            };
            let summary = collect::collect(&opts, reporter)?;
            if !summary.diverged_episodes.is_empty() {
                // Counted and reported by collect; the dataset holds only the episodes that ran clean.
                on_build(&format!("{}: {} episode(s) diverged and were left out", d.name, summary.diverged_episodes.len()));
            }
            built.push(d.name.clone());
        }
    }
    for d in &study.datasets {
        if let Source::Mix { parts, by, seed } = &d.source
            && !is_dataset_dir(&d.path)
        {
            on_build(&d.name);
            let inputs: Vec<_> = parts
                .iter()
                .map(|(name, share)| (study.datasets.iter().find(|x| &x.name == name).expect("checked by the parser").path.clone(), *share))
                .collect();
            merge::merge(&inputs, &d.path, &MergeOptions::new().by(*by).seed(*seed).name(d.name.clone()))?;
            built.push(d.name.clone());
        }
    }
    Ok(built)
}

/// Opens `d` and finds its evaluation environment; a dataset no environment can score fails here.
pub fn ready(study: &Study, d: &StudyDataset) -> Result<Ready> {
    let dataset = Dataset::open(&d.path)?;
    let env = match crate::evaluate::in_env::env_of(&dataset.manifest.spec) {
        Some(id) => id.to_string(),
        None => match crate::sanity::load(&d.path)? {
            crate::sanity::Loaded { targets: Some(_), .. } => "cassie".to_string(),
            crate::sanity::Loaded { no_eval_reason, .. } => {
                let why = no_eval_reason.unwrap_or_else(|| "its spec names no environment".into());
                return Err(study.dataset_error(d, "env", format!("{} cannot be evaluated in any environment: {why}", d.path.display())));
            }
        },
    };
    if let Some(want) = &d.env
        && *want != env
    {
        return Err(study.dataset_error(d, "env", format!("is {want:?}, but {} is evaluated in {env:?} (its spec)", d.path.display())));
    }
    let (figure, row, column) = default_layout(&d.name, &env);
    Ok(Ready {
        name: d.name.clone(),
        env,
        figure: d.figure.clone().unwrap_or(figure),
        row: d.row.clone().unwrap_or(row),
        column: d.column.clone().unwrap_or(column),
    })
}

/// The seed's layout: Maze2D in one figure (a column per maze), Gym-MuJoCo in one (a row per
/// task, a column per quality), Cassie in one (a column per dataset).
fn default_layout(name: &str, env: &str) -> (String, String, String) {
    let family = env.split('-').next().unwrap_or(env);
    let column = name.strip_prefix(&format!("{family}-")).unwrap_or(name).to_string();
    match family {
        "maze2d" => ("maze2d".into(), "maze2d".into(), column),
        f if LOCOMOTION.contains(&f) => ("gym-mujoco".into(), f.into(), column),
        _ => (family.into(), family.into(), column),
    }
}

#[cfg(test)]
mod tests {
    use super::default_layout;

    #[test]
    fn datasets_fall_into_the_seed_figures() {
        let l = |n, e| default_layout(n, e);
        assert_eq!(l("maze2d-umaze", "maze2d-umaze"), ("maze2d".into(), "maze2d".into(), "umaze".into()));
        assert_eq!(l("hopper-medium-replay", "hopper"), ("gym-mujoco".into(), "hopper".into(), "medium-replay".into()));
        assert_eq!(l("speed-only", "cassie"), ("cassie".into(), "cassie".into(), "speed-only".into()));
    }
}
