//! A study's datasets before any training: every source checked, the missing ones collected
//! (recipes), collected as hardware-style logs and converted back (hardware), or merged (mixes,
//! last, since they are made of the others), then each one opened to find the environment it is scored in and
//! its place in the figures.
use std::collections::BTreeSet;
use std::path::Path;

use serde::Serialize;

use super::plan::{Source, Study, StudyDataset};
use super::progress::{Forward, StudyProgress, StudyReporter};
use crate::collect::{self, CollectOptions, recipe::CollectRecipe};
use crate::convert::{ConvertOptions, recipe::ConvertRecipe};
use cassette_data::dataset::Dataset;
use cassette_data::dataset::merge::{self, MergeOptions};
use cassette_data::dataset::reader::is_dataset_dir;
use cassette_data::error::{IoContext, Result};
use cassette_data::output::WriteMode;
use cassette_data::progress::{EpisodeProgress, Reporter};
use cassette_learn::evaluate::EvalTargets;
use cassette_learn::learnability;
use cassette_sim::env::EnvId;
use cassette_sim::hwlog::{HardwareLogOptions, StateEstimator};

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
    /// A Cassie dataset's evaluation targets, kept so `check_evaluate_on` reads no file again.
    #[serde(skip)]
    pub targets: Option<EvalTargets>,
}

/// Fails on the first needed dataset that is neither there nor buildable, before building any.
pub fn check_sources(study: &Study, needed: &BTreeSet<String>) -> Result<()> {
    for d in study.datasets.iter().filter(|d| needed.contains(&d.name)) {
        match &d.source {
            Source::Path if !is_dataset_dir(&d.path) => {
                return Err(study.dataset_error(
                    d,
                    "path",
                    format!(
                        "{} holds no dataset (no manifest.json); collect it first or give a recipe",
                        d.path.display()
                    ),
                ));
            }
            Source::Recipe(recipe) if !is_dataset_dir(&d.path) => {
                CollectRecipe::load(recipe).map_err(|e| study.dataset_error(d, "recipe", e.to_string()))?;
            }
            Source::Hardware { recipe, converter, .. } if !is_dataset_dir(&d.path) => {
                let (r, _) = CollectRecipe::load(recipe)
                    .map_err(|e| study.dataset_error(d, "hardware.recipe", e.to_string()))?;
                if !matches!(r, CollectRecipe::Cassie(_)) {
                    return Err(study.dataset_error(
                        d,
                        "hardware.recipe",
                        format!("{} is not a Cassie recipe; hardware-style logs are Cassie's", recipe.display()),
                    ));
                }
                ConvertRecipe::load(converter)
                    .map_err(|e| study.dataset_error(d, "hardware.converter", e.to_string()))?;
            }
            _ => {}
        }
    }
    Ok(())
}

/// Collects, converts, then merges every dataset whose folder has none yet; returns the names built.
/// Builds the `needed` datasets that are not there yet.
pub fn build_missing(
    study: &Study,
    needed: &BTreeSet<String>,
    assets: &Path,
    workers: usize,
    progress: &StudyReporter,
) -> Result<Vec<String>> {
    // The collector's and converter's events, as the study's.
    let reporter = &Forward { to: progress, wrap: StudyProgress::Collect };
    let mut built = Vec::new();
    let needed = || study.datasets.iter().filter(|d| needed.contains(&d.name));
    // Recipes first: a mix may be made of them.
    for d in needed() {
        if let Source::Recipe(recipe) = &d.source
            && !is_dataset_dir(&d.path)
        {
            progress.report(StudyProgress::Building(&d.name));
            let (recipe_parsed, recipe_text) = CollectRecipe::load(recipe)?;
            let diverged = collect_into(recipe, recipe_parsed, recipe_text, &d.path, assets, workers, None, reporter)?;
            if diverged > 0 {
                // Counted and reported by collect; the dataset holds only the episodes that ran clean.
                progress.report(StudyProgress::Diverged { dataset: &d.name, episodes: diverged });
            }
            built.push(d.name.clone());
        }
    }
    for d in needed() {
        if let Source::Hardware { recipe, converter, state_estimate } = &d.source
            && !is_dataset_dir(&d.path)
        {
            progress.report(StudyProgress::Building(&d.name));
            hardware(d, recipe, converter, *state_estimate, assets, workers, reporter)?;
            built.push(d.name.clone());
        }
    }
    for d in needed() {
        if let Source::Mix { parts, by, seed } = &d.source
            && !is_dataset_dir(&d.path)
        {
            progress.report(StudyProgress::Building(&d.name));
            let inputs: Vec<_> = parts
                .iter()
                .map(|(name, share)| (study.dataset(name).expect("checked by the parser").path.clone(), *share))
                .collect();
            merge::merge(&inputs, &d.path, &MergeOptions::new().by(*by).seed(*seed).name(d.name.clone()))?;
            built.push(d.name.clone());
        }
    }
    Ok(built)
}

/// `recipe` collected with hardware-style logs (NAME-sim, NAME-logs beside the dataset), the logs
/// converted into `d.path` with the simulation as the truth the relabelled rewards are scored on.
fn hardware(
    d: &StudyDataset,
    recipe: &Path,
    converter: &Path,
    state_estimate: Option<StateEstimator>,
    assets: &Path,
    workers: usize,
    reporter: &dyn Reporter<EpisodeProgress>,
) -> Result<()> {
    let sibling = |suffix: &str| {
        let mut name = d.path.file_name().unwrap_or_default().to_owned();
        name.push(format!("-{suffix}"));
        d.path.with_file_name(name)
    };
    let (sim, logs) = (sibling("sim"), sibling("logs"));
    let (recipe_parsed, recipe_text) = CollectRecipe::load(recipe)?;
    let mut noise = recipe_parsed.hardware_log().cloned().unwrap_or_default();
    if let Some(estimator) = state_estimate {
        noise.state_estimate = estimator;
    }
    collect_into(
        recipe,
        recipe_parsed,
        recipe_text,
        &sim,
        assets,
        workers,
        Some(HardwareLogOptions { dir: logs.clone(), noise }),
        reporter,
    )?;
    let mut mcaps: Vec<_> = std::fs::read_dir(&logs)
        .at(&logs)?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
        .collect();
    mcaps.sort();
    let (convert_recipe, convert_text) = ConvertRecipe::load(converter)?;
    let opts = ConvertOptions {
        logs: mcaps,
        recipe: convert_recipe,
        recipe_text: convert_text,
        recipe_path: converter.to_path_buf(),
        out: d.path.clone(),
        assets: assets.to_path_buf(),
        mode: WriteMode::Resume,
        skip_bad: false,
        truth: Some(sim),
        reuse: Vec::new(),
    };
    crate::convert::convert(&opts, reporter)?;
    Ok(())
}

/// Collects `recipe` into `out` (continuing an interrupted build); returns the diverged episodes.
#[allow(clippy::too_many_arguments)]
fn collect_into(
    recipe_path: &Path,
    recipe: CollectRecipe,
    recipe_text: String,
    out: &Path,
    assets: &Path,
    workers: usize,
    hardware_log: Option<HardwareLogOptions>,
    reporter: &dyn Reporter<EpisodeProgress>,
) -> Result<usize> {
    let opts = CollectOptions {
        recipe,
        recipe_text,
        recipe_path: recipe_path.to_path_buf(),
        out: out.to_path_buf(),
        assets: assets.to_path_buf(),
        workers,
        max_episodes: None,
        shard: None,
        mode: WriteMode::Resume,
        hardware_log,
    };
    Ok(collect::collect(&opts, reporter)?.diverged_episodes.len())
}

/// Opens `d` and finds its evaluation environment; a dataset no environment can score fails here.
pub fn ready(study: &Study, d: &StudyDataset) -> Result<Ready> {
    let dataset = Dataset::open(&d.path)?;
    let (env, targets) = match cassette_learn::evaluate::in_env::env_of(&dataset.manifest.spec) {
        Some(id) => (id.to_string(), None),
        None => match EvalTargets::new(&dataset, learnability::target_scan(&dataset)?, learnability::MAX_EVAL_COMMANDS)
        {
            Ok(targets) => (EnvId::Cassie.to_string(), Some(targets)),
            Err(why) => {
                return Err(study.dataset_error(
                    d,
                    "env",
                    format!("{} cannot be evaluated in any environment: {why}", d.path.display()),
                ));
            }
        },
    };
    if let Some(want) = &d.env
        && *want != env
    {
        return Err(study.dataset_error(
            d,
            "env",
            format!("is {want:?}, but {} is evaluated in {env:?} (its spec)", d.path.display()),
        ));
    }
    Ok(Ready { targets, ..placed(d, env) })
}

/// A dataset known by the environment its runs are scored in (recorded by an earlier check), placed
/// in the figures by the study file.
pub fn placed(d: &StudyDataset, env: String) -> Ready {
    let (figure, row, column) = default_layout(&d.name, &env);
    Ready {
        name: d.name.clone(),
        env,
        figure: d.figure.clone().unwrap_or(figure),
        row: d.row.clone().unwrap_or(row),
        column: d.column.clone().unwrap_or(column),
        targets: None,
    }
}

/// Every `evaluate_on` of a dataset with runs to train pairs two Cassie datasets whose policies one
/// evaluator can score.
pub fn check_evaluate_on(study: &Study, ready: &[Ready], training: &BTreeSet<String>) -> Result<()> {
    let find = |name: &str| ready.iter().find(|r| r.name == name);
    let env = |name: &str| find(name).map_or("none", |r| r.env.as_str());
    let targets = |name: &str| find(name).and_then(|r| r.targets.as_ref());
    for d in study.datasets.iter().filter(|d| training.contains(&d.name)) {
        let Some(on) = &d.evaluate_on else { continue };
        let (Some(own), Some(theirs)) = (targets(&d.name), targets(on)) else {
            let why = format!(
                "scores a Cassie dataset's runs on another's commands; {} is evaluated in {}, {on} in {}",
                d.name,
                env(&d.name),
                env(on)
            );
            return Err(study.dataset_error(d, "evaluate_on", why));
        };
        if let Some(why) = cassette_learn::learnability::cannot_score_on(own, theirs) {
            return Err(study.dataset_error(d, "evaluate_on", format!("{on}: {why}")));
        }
    }
    Ok(())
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
