//! A study file: datasets × algorithms × seeds under one update budget, cut into units (one
//! training run each). Every value is parsed with its position, so a mistake is reported with
//! the line it is on, before anything is built or trained.
//!
//! Paths in a study file are relative to the working directory (run from the repository root).
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use toml::Spanned;

use cassette_data::dataset::merge::By;
use cassette_data::error::{Error, IoContext, Result};
use cassette_learn::train::run::Algo;
use cassette_sim::env::EnvId;
use cassette_sim::hwlog::StateEstimator;

/// Largest update budget per run a study accepts (10M: days of a core).
pub const MAX_STEPS: u64 = 10_000_000;
/// Most seeds per dataset and algorithm.
pub const MAX_SEEDS: usize = 100;
/// Largest TD3+BC α a study accepts (λ = α / mean|Q| then makes the BC term vanish).
pub const MAX_ALPHA: f64 = 1000.0;
pub use cassette_learn::train::run::{AlgoAlpha, PAPER_ALPHA};

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct StudyToml {
    name: Option<String>,
    algos: Spanned<Vec<Spanned<String>>>,
    alphas: Option<Spanned<Vec<f64>>>,
    seeds: Spanned<Vec<u64>>,
    steps: Spanned<u64>,
    eval_every: Spanned<u64>,
    #[serde(rename = "dataset", default)]
    datasets: Vec<DatasetToml>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct DatasetToml {
    name: Spanned<String>,
    path: Option<String>,
    recipe: Option<Spanned<String>>,
    mix: Option<Spanned<Vec<MixToml>>>,
    hardware: Option<Spanned<HardwareToml>>,
    by: Option<Spanned<String>>,
    mix_seed: Option<u64>,
    env: Option<Spanned<String>>,
    steps: Option<Spanned<u64>>,
    eval_every: Option<Spanned<u64>>,
    seeds: Option<Spanned<Vec<u64>>>,
    evaluate_on: Option<Spanned<String>>,
    figure: Option<String>,
    row: Option<String>,
    column: Option<String>,
    known: Option<Known>,
}

/// A dataset's long-run outcome, which `study --calibrate` holds validate's quick verdicts
/// against: final normalised scores from a committed study's results.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Known {
    /// BC's final score (`nan` when it diverged).
    pub bc: f64,
    /// TD3+BC's final score, the best over the α values the long run tried (`nan` when every
    /// long run diverged and none has a final score).
    pub td3bc: f64,
    /// Where the numbers are (a results folder or file).
    pub source: Option<String>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct HardwareToml {
    recipe: String,
    converter: String,
    #[serde(default)]
    state_estimate: Option<StateEstimator>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct MixToml {
    dataset: String,
    share: f64,
}

/// Where a study dataset comes from.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Source {
    /// A dataset folder that must exist.
    Path,
    /// Collected from this recipe when its folder has no dataset yet.
    Recipe(PathBuf),
    /// Merged from other study datasets (name, share) when its folder has no dataset yet.
    Mix { parts: Vec<(String, f64)>, by: By, seed: u64 },
    /// What a robot would have logged of a recipe's episodes: collected with hardware-style MCAP
    /// logs (beside `path`, as NAME-sim and NAME-logs), then converted back by `converter`;
    /// `state_estimate`, when given, replaces what the recipe's `[hardware_log]` says publishes
    /// `/state_estimate` (the same episodes, another estimator).
    Hardware { recipe: PathBuf, converter: PathBuf, state_estimate: Option<StateEstimator> },
}

/// One dataset of the study, as the file gives it (layout defaults are filled in by the study
/// once the dataset is open, see `StudyDataset::layout`).
#[derive(Debug, Clone, Serialize)]
pub struct StudyDataset {
    pub name: String,
    pub path: PathBuf,
    pub source: Source,
    /// The environment the file says it is evaluated in (checked against the dataset).
    pub env: Option<String>,
    pub steps: u64,
    pub eval_every: u64,
    /// The study's seeds unless the dataset names its own.
    pub seeds: Vec<u64>,
    /// Another dataset of the study whose commands the runs are scored on (Cassie: the seed
    /// scored every dataset's policy on the same walking task).
    pub evaluate_on: Option<String>,
    pub figure: Option<String>,
    pub row: Option<String>,
    pub column: Option<String>,
    /// The long-run outcome (`study --calibrate`; a plain study ignores it).
    pub known: Option<Known>,
    /// Line of `name` in the study file, for errors found later (a dataset that cannot be evaluated).
    pub line: usize,
}

/// One training run: a dataset, an algorithm and a seed under the dataset's budget.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Unit {
    /// `DATASET/ALGO-seedS`, also the run's folder under `runs/`.
    pub id: String,
    pub dataset: String,
    pub dataset_path: PathBuf,
    /// The learner's label (`AlgoAlpha::label`).
    pub algo: String,
    /// TD3+BC's α when the study sets one.
    #[serde(default)]
    pub alpha: Option<f64>,
    pub seed: u64,
    pub steps: u64,
    pub eval_every: u64,
    /// The Cassie dataset the run is scored on, when not its own (`evaluate_on`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub eval_on: Option<PathBuf>,
}

impl Unit {
    /// Its budget and data in words, for an error about a changed unit.
    pub fn describe(&self) -> String {
        let on = self.eval_on.as_ref().map_or(String::new(), |p| format!(", scored on {}", p.display()));
        format!("{} updates, evaluation every {} on {}{on}", self.steps, self.eval_every, self.dataset_path.display())
    }

    pub fn algo(&self) -> Algo {
        if self.alpha.is_some() {
            return Algo::Td3Bc;
        }
        Algo::ALL.into_iter().find(|a| a.name() == self.algo).expect("units are made from known algorithms")
    }
}

#[derive(Debug, Clone, Serialize)]
pub struct Study {
    pub name: String,
    pub file: PathBuf,
    /// One per algorithm, TD3+BC once per α.
    pub algos: Vec<AlgoAlpha>,
    /// Each with its seeds (the study's `seeds` unless it names its own).
    pub datasets: Vec<StudyDataset>,
}

impl Study {
    /// Reads and checks a study file; datasets without a `path` live in `default_dir/NAME`.
    pub fn load(file: &Path, default_dir: &Path) -> Result<Study> {
        let text = std::fs::read_to_string(file).at(file)?;
        Study::parse(&text, file, default_dir)
    }

    pub fn parse(text: &str, file: &Path, default_dir: &Path) -> Result<Study> {
        let at = |span: std::ops::Range<usize>, key: &str, reason: String| {
            Error::invalid(file, format!("line {}: {key}", line_of(text, span.start)), reason)
        };
        let raw: StudyToml = toml::from_str(text).map_err(|e| {
            let line = e.span().map(|s| format!("line {}", line_of(text, s.start))).unwrap_or_else(|| "study".into());
            Error::invalid(file, line, e.message().trim().to_string())
        })?;
        let mut algos = Vec::new();
        for a in raw.algos.get_ref() {
            let algo = Algo::ALL
                .into_iter()
                .find(|x| x.name() == a.get_ref() || (a.get_ref() == "td3+bc" && *x == Algo::Td3Bc));
            match algo {
                Some(x) if !algos.contains(&x) => algos.push(x),
                Some(_) => return Err(at(a.span(), "algos", format!("names {:?} twice", a.get_ref()))),
                None => {
                    return Err(at(
                        a.span(),
                        "algos",
                        format!("{:?} is not an algorithm; use bc, td3 or td3bc", a.get_ref()),
                    ));
                }
            }
        }
        if algos.is_empty() {
            return Err(at(raw.algos.span(), "algos", "is empty; name at least one of bc, td3, td3bc".into()));
        }
        let algos = learners(&algos, raw.alphas.as_ref(), &at)?;
        let seed_list = |s: &Spanned<Vec<u64>>| -> Result<Vec<u64>> {
            let seeds = s.get_ref().clone();
            if seeds.is_empty() || seeds.len() > MAX_SEEDS || seeds.iter().collect::<BTreeSet<_>>().len() != seeds.len()
            {
                return Err(at(s.span(), "seeds", format!("must be 1 to {MAX_SEEDS} distinct seeds, e.g. [0, 1, 2]")));
            }
            Ok(seeds)
        };
        let seeds = seed_list(&raw.seeds)?;
        let budget = |s: &Spanned<u64>, key: &str| -> Result<u64> {
            match *s.get_ref() {
                0 => Err(at(s.span(), key, "is 0; a run needs at least one update".into())),
                n if n > MAX_STEPS => Err(at(s.span(), key, format!("is {n}, more than {MAX_STEPS}"))),
                n => Ok(n),
            }
        };
        let steps = budget(&raw.steps, "steps")?;
        let eval_every = *raw.eval_every.get_ref();
        if raw.datasets.is_empty() {
            return Err(Error::invalid(file, "dataset", "the study names no [[dataset]]"));
        }
        let mut datasets: Vec<StudyDataset> = Vec::new();
        let mut evaluate_on = Vec::new();
        for d in raw.datasets {
            let name = d.name.get_ref().clone();
            let line = line_of(text, d.name.span().start);
            let named = |key: &str, reason: String| {
                Error::invalid(file, format!("line {line}: dataset {name:?}: {key}"), reason)
            };
            if name.is_empty()
                || !name.chars().all(|c| c.is_ascii_alphanumeric() || "._-".contains(c))
                || name.starts_with('.')
            {
                return Err(at(
                    d.name.span(),
                    "name",
                    format!("{name:?} must be letters, digits, '.', '_' or '-' (it names the run folders)"),
                ));
            }
            if datasets.iter().any(|x| x.name == name) {
                return Err(at(d.name.span(), "name", format!("{name:?} is used by two datasets")));
            }
            let kinds = [
                d.recipe.as_ref().map(|r| r.span()),
                d.mix.as_ref().map(|m| m.span()),
                d.hardware.as_ref().map(|h| h.span()),
            ];
            if let Some(second) = kinds.iter().flatten().nth(1) {
                return Err(at(
                    second.clone(),
                    "source",
                    "a dataset is built from one of recipe, mix or hardware, not several".into(),
                ));
            }
            let source = match (&d.recipe, &d.mix, &d.hardware) {
                (_, _, Some(h)) => Source::Hardware {
                    recipe: PathBuf::from(&h.get_ref().recipe),
                    converter: PathBuf::from(&h.get_ref().converter),
                    state_estimate: h.get_ref().state_estimate,
                },
                (Some(r), _, None) => Source::Recipe(PathBuf::from(r.get_ref())),
                (None, Some(m), None) => {
                    let mut parts = Vec::new();
                    for p in m.get_ref() {
                        let Some(src) = datasets.iter().find(|x| x.name == p.dataset) else {
                            return Err(at(
                                m.span(),
                                "mix",
                                format!("names {:?}, which is not a dataset listed above it", p.dataset),
                            ));
                        };
                        if matches!(src.source, Source::Mix { .. }) {
                            return Err(at(
                                m.span(),
                                "mix",
                                format!("{:?} is itself a mix; mix the datasets it is made of", p.dataset),
                            ));
                        }
                        if !(p.share.is_finite() && p.share > 0.0) {
                            return Err(at(
                                m.span(),
                                "mix",
                                format!("share of {:?} is {}; shares must be positive", p.dataset, p.share),
                            ));
                        }
                        parts.push((p.dataset.clone(), p.share));
                    }
                    if parts.len() < 2 {
                        return Err(at(m.span(), "mix", "needs at least two datasets".into()));
                    }
                    let by = match &d.by {
                        None => By::Transitions,
                        Some(b) => match b.get_ref().as_str() {
                            "transitions" => By::Transitions,
                            "episodes" => By::Episodes,
                            other => {
                                return Err(at(b.span(), "by", format!("is {other:?}; use transitions or episodes")));
                            }
                        },
                    };
                    Source::Mix { parts, by, seed: d.mix_seed.unwrap_or(0) }
                }
                (None, None, None) if d.path.is_none() => {
                    return Err(named(
                        "path",
                        "is missing: give the dataset's folder, a recipe to collect it or a mix to merge it".into(),
                    ));
                }
                (None, None, None) => Source::Path,
            };
            if let Some(by) = &d.by
                && !matches!(source, Source::Mix { .. })
            {
                return Err(at(by.span(), "by", "applies to a mix only".into()));
            }
            if let Some(env) = &d.env
                && EnvId::find(env.get_ref()).is_none()
            {
                return Err(at(
                    env.span(),
                    "env",
                    format!("{:?} is not an environment; known: {}", env.get_ref(), EnvId::list(EnvId::ALL)),
                ));
            }
            let steps = d.steps.as_ref().map(|s| budget(s, "steps")).transpose()?.unwrap_or(steps);
            let eval_every = d.eval_every.map(|e| *e.get_ref()).unwrap_or(eval_every);
            let own_seeds = d.seeds.as_ref().map(seed_list).transpose()?.unwrap_or_else(|| seeds.clone());
            let path = d.path.map(PathBuf::from).unwrap_or_else(|| default_dir.join(&name));
            if let Some(other) = datasets.iter().find(|x| x.path == path) {
                return Err(named(
                    "path",
                    format!("{} is also the folder of dataset {:?}", path.display(), other.name),
                ));
            }
            evaluate_on.extend(d.evaluate_on.clone().map(|e| (name.clone(), e)));
            datasets.push(StudyDataset {
                name,
                path,
                source,
                env: d.env.map(|e| e.into_inner()),
                steps,
                eval_every,
                seeds: own_seeds,
                evaluate_on: d.evaluate_on.map(|e| e.into_inner()),
                figure: d.figure,
                row: d.row,
                column: d.column,
                known: d.known,
                line,
            });
        }
        for (name, on) in evaluate_on {
            if !datasets.iter().any(|x| x.name == *on.get_ref() && x.name != name) {
                return Err(at(
                    on.span(),
                    "evaluate_on",
                    format!("names {:?}, which is not another dataset of this study", on.get_ref()),
                ));
            }
        }
        let name = raw.name.unwrap_or_else(|| {
            file.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "study".into())
        });
        Ok(Study { name, file: file.to_path_buf(), algos, datasets })
    }

    /// Every run, dataset by dataset, then algorithm, then seed (`seed_by_seed` gives the order
    /// they are trained in).
    pub fn units(&self) -> Vec<Unit> {
        let mut units = Vec::new();
        for d in &self.datasets {
            for algo in &self.algos {
                let label = algo.label();
                for &seed in &d.seeds {
                    units.push(Unit {
                        id: format!("{}/{label}-seed{seed}", d.name),
                        dataset: d.name.clone(),
                        dataset_path: d.path.clone(),
                        algo: label.clone(),
                        alpha: algo.alpha,
                        seed,
                        steps: d.steps,
                        eval_every: d.eval_every,
                        eval_on: d
                            .evaluate_on
                            .as_ref()
                            .map(|on| self.dataset(on).expect("checked by the parser").path.clone()),
                    });
                }
            }
        }
        units
    }

    /// `units` in the order they are trained: each dataset's first seed (every dataset and
    /// algorithm), then its second, and so on. A study stopped part-way then has one seed of every
    /// cell before three of a few.
    pub fn seed_by_seed(&self, mut units: Vec<Unit>) -> Vec<Unit> {
        let rank = |u: &Unit| self.dataset(&u.dataset).and_then(|d| d.seeds.iter().position(|&s| s == u.seed));
        units.sort_by_key(rank); // stable: dataset, then algorithm, within a rank
        units
    }

    /// Every dataset's name.
    pub fn names(&self) -> BTreeSet<String> {
        self.datasets.iter().map(|d| d.name.clone()).collect()
    }

    /// The datasets `--datasets` names: each pattern a name, or a name with `*` standing for any
    /// run of characters (`maze2d-*`). A pattern that matches no dataset is an error.
    pub fn select(&self, patterns: &[String]) -> Result<BTreeSet<String>> {
        if patterns.is_empty() {
            return Ok(self.names());
        }
        let mut chosen = BTreeSet::new();
        for p in patterns {
            let matched: Vec<String> =
                self.datasets.iter().filter(|d| wildcard(p, &d.name)).map(|d| d.name.clone()).collect();
            if matched.is_empty() {
                let names: Vec<&str> = self.datasets.iter().map(|d| d.name.as_str()).collect();
                return Err(Error::invalid(
                    &self.file,
                    "--datasets",
                    format!("{p:?} matches no dataset of this study (it has {})", names.join(", ")),
                ));
            }
            chosen.extend(matched);
        }
        Ok(chosen)
    }

    /// The datasets that training `training`'s runs reads: those, the datasets their runs are scored
    /// on, and what each mix is merged from (and so on down).
    pub fn needed_for(&self, training: &BTreeSet<String>) -> BTreeSet<String> {
        let mut needed = BTreeSet::new();
        let mut stack: Vec<String> = training.iter().cloned().collect();
        while let Some(name) = stack.pop() {
            let Some(d) = self.dataset(&name) else { continue };
            if !needed.insert(name) {
                continue;
            }
            stack.extend(d.evaluate_on.iter().cloned());
            if let Source::Mix { parts, .. } = &d.source {
                stack.extend(parts.iter().map(|(part, _)| part.clone()));
            }
        }
        needed
    }

    /// The dataset called `name`.
    pub fn dataset(&self, name: &str) -> Option<&StudyDataset> {
        self.datasets.iter().find(|d| d.name == name)
    }

    /// The error for dataset `d`, naming its line in the study file.
    pub fn dataset_error(&self, d: &StudyDataset, key: &str, reason: impl Into<String>) -> Error {
        Error::invalid(&self.file, format!("line {}: dataset {:?}: {key}", d.line, d.name), reason)
    }
}

/// The study's learners: each algorithm in order, TD3+BC once per value of `alphas` (checked:
/// distinct, finite, above 0 and at most `MAX_ALPHA`, and only with td3bc among the algorithms).
fn learners(
    algos: &[Algo],
    alphas: Option<&Spanned<Vec<f64>>>,
    at: &dyn Fn(std::ops::Range<usize>, &str, String) -> Error,
) -> Result<Vec<AlgoAlpha>> {
    let Some(alphas) = alphas else { return Ok(algos.iter().map(|&algo| AlgoAlpha { algo, alpha: None }).collect()) };
    let values = alphas.get_ref();
    if !algos.contains(&Algo::Td3Bc) {
        return Err(at(alphas.span(), "alphas", "are TD3+BC's; add td3bc to algos".into()));
    }
    if values.is_empty() {
        return Err(at(alphas.span(), "alphas", "is empty; leave it out for the paper's 2.5".into()));
    }
    if let Some(a) = values.iter().find(|a| !(a.is_finite() && **a > 0.0 && **a <= MAX_ALPHA)) {
        return Err(at(alphas.span(), "alphas", format!("{a} must be above 0 and at most {MAX_ALPHA}")));
    }
    if values.iter().enumerate().any(|(i, a)| values[..i].contains(a)) {
        return Err(at(alphas.span(), "alphas", "must be distinct values".into()));
    }
    let mut out = Vec::new();
    for &algo in algos {
        match algo {
            Algo::Td3Bc => out.extend(values.iter().map(|&a| AlgoAlpha { algo, alpha: Some(a) })),
            _ => out.push(AlgoAlpha { algo, alpha: None }),
        }
    }
    Ok(out)
}

/// 1-based line of byte `offset` in `text`.
fn line_of(text: &str, offset: usize) -> usize {
    text.as_bytes()[..offset.min(text.len())].iter().filter(|&&b| b == b'\n').count() + 1
}

/// `pattern` with each `*` standing for any run of characters, matched against the whole of `name`.
fn wildcard(pattern: &str, name: &str) -> bool {
    let parts: Vec<&str> = pattern.split('*').collect();
    if parts.len() == 1 {
        return pattern == name;
    }
    let (first, last) = (parts[0], parts[parts.len() - 1]);
    if name.len() < first.len() + last.len() || !name.starts_with(first) || !name.ends_with(last) {
        return false;
    }
    let mut rest = &name[first.len()..name.len() - last.len()];
    for mid in &parts[1..parts.len() - 1] {
        match rest.find(mid) {
            Some(at) => rest = &rest[at + mid.len()..],
            None => return false,
        }
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = r#"
name = "t"
algos = ["bc", "td3bc"]
seeds = [0, 1]
steps = 300
eval_every = 100

[[dataset]]
name = "a"
path = "ds/a"

[[dataset]]
name = "b"
recipe = "collectors/b.toml"
steps = 50

[[dataset]]
name = "ab"
mix = [{ dataset = "a", share = 0.25 }, { dataset = "b", share = 0.75 }]
by = "episodes"
"#;

    fn parse(text: &str) -> Result<Study> {
        Study::parse(text, Path::new("s.toml"), Path::new("out/datasets"))
    }

    #[test]
    fn datasets_are_chosen_by_name_or_wildcard_and_a_mix_needs_its_parts() {
        for (pattern, name, matches) in [
            ("maze2d-*", "maze2d-umaze", true),
            ("maze2d-*", "hopper-random", false),
            ("*-random", "hopper-random", true),
            ("*", "anything", true),
            ("h*m*y", "hopper-medium-replay", true),
            ("h*m*y", "hopper-medium", false),
            ("a*a", "a", false),
            ("a", "ab", false),
        ] {
            assert_eq!(wildcard(pattern, name), matches, "{pattern} against {name}");
        }
        let s = parse(GOOD).unwrap();
        let set = |names: &[&str]| names.iter().map(|n| n.to_string()).collect::<BTreeSet<_>>();
        assert_eq!(s.select(&[]).unwrap(), set(&["a", "ab", "b"]));
        assert_eq!(s.select(&["a*".into()]).unwrap(), set(&["a", "ab"]));
        assert_eq!(s.needed_for(&set(&["ab"])), set(&["a", "ab", "b"]));
        assert_eq!(s.needed_for(&set(&["b"])), set(&["b"]));
        let e = s.select(&["c*".into()]).unwrap_err().to_string();
        assert!(e.contains("--datasets") && e.contains("\"c*\" matches no dataset") && e.contains("a, b, ab"), "{e}");
    }

    #[test]
    fn a_study_becomes_one_unit_per_dataset_algo_and_seed() {
        let s = parse(GOOD).unwrap();
        let units = s.units();
        assert_eq!(units.len(), 3 * 2 * 2);
        assert_eq!(units[0].id, "a/bc-seed0");
        assert_eq!(units[1].id, "a/bc-seed1");
        assert_eq!(units[2].id, "a/td3bc-seed0");
        assert_eq!(s.datasets[1].path, PathBuf::from("out/datasets/b"));
        assert_eq!(s.datasets[1].steps, 50, "a dataset's own budget wins");
        assert_eq!(s.datasets[2].steps, 300);
        assert_eq!(
            s.datasets[2].source,
            Source::Mix { parts: vec![("a".into(), 0.25), ("b".into(), 0.75)], by: By::Episodes, seed: 0 }
        );
    }

    #[test]
    fn a_hardware_dataset_may_name_its_estimator() {
        let hw = |extra: &str| {
            parse(&GOOD.replace(
                "recipe = \"collectors/b.toml\"\n",
                &format!("hardware = {{ recipe = \"r.toml\", converter = \"c.toml\"{extra} }}\n"),
            ))
        };
        let source = |s: Study| s.datasets[1].source.clone();
        let estimator = |s: Study| match source(s) {
            Source::Hardware { state_estimate, .. } => state_estimate,
            other => panic!("{other:?}"),
        };
        assert_eq!(estimator(hw("").unwrap()), None, "the recipe's own");
        assert_eq!(estimator(hw(", state_estimate = \"inekf\"").unwrap()), Some(StateEstimator::Inekf));
        assert_eq!(estimator(hw(", state_estimate = \"noisy-truth\"").unwrap()), Some(StateEstimator::NoisyTruth));
        let e = hw(", state_estimate = \"truth\"").unwrap_err().to_string();
        assert!(e.contains("s.toml") && e.contains("unknown variant `truth`"), "{e}");
    }

    #[test]
    fn a_dataset_may_name_its_own_seeds() {
        let s = parse(&GOOD.replace("steps = 50", "steps = 50\nseeds = [0, 1, 2]")).unwrap();
        assert_eq!(s.datasets[1].seeds, [0, 1, 2]);
        assert_eq!(s.datasets[0].seeds, [0, 1], "the study's seeds otherwise");
        let b: Vec<String> = s.units().into_iter().filter(|u| u.dataset == "b").map(|u| u.id).collect();
        assert_eq!(b, ["b/bc-seed0", "b/bc-seed1", "b/bc-seed2", "b/td3bc-seed0", "b/td3bc-seed1", "b/td3bc-seed2"]);
        assert_eq!(s.units().len(), 2 * 2 * 2 + 3 * 2);
        let order: Vec<String> = s.seed_by_seed(s.units()).into_iter().map(|u| u.id).take(7).collect();
        assert_eq!(
            order,
            [
                "a/bc-seed0",
                "a/td3bc-seed0",
                "b/bc-seed0",
                "b/td3bc-seed0",
                "ab/bc-seed0",
                "ab/td3bc-seed0",
                "a/bc-seed1"
            ],
            "seed by seed"
        );
        let e = parse(&GOOD.replace("steps = 50", "steps = 50\nseeds = []")).expect_err("empty").to_string();
        assert!(e.starts_with("s.toml: line 16: seeds") && e.contains("distinct seeds"), "{e}");
    }

    #[test]
    fn evaluate_on_scores_a_datasets_runs_on_anothers_and_leaves_other_units_as_recorded_before() {
        let s = parse(&GOOD.replace("steps = 50", "steps = 50\nevaluate_on = \"a\"")).unwrap();
        assert_eq!(s.datasets[1].evaluate_on.as_deref(), Some("a"));
        let units = s.units();
        assert!(
            units.iter().filter(|u| u.dataset == "b").all(|u| u.eval_on.as_deref() == Some(Path::new("ds/a"))),
            "{units:?}"
        );
        assert!(units.iter().filter(|u| u.dataset != "b").all(|u| u.eval_on.is_none()));
        // A unit without it is written as before the key existed, so older units.json files still match.
        let a = serde_json::to_string(&units[0]).unwrap();
        assert!(!a.contains("eval_on"), "{a}");
        let b = units.iter().find(|u| u.dataset == "b").unwrap();
        let back: Unit = serde_json::from_str(&serde_json::to_string(b).unwrap()).unwrap();
        assert_eq!(&back, b);
        assert!(b.describe().ends_with("on out/datasets/b, scored on ds/a"), "{}", b.describe());
    }

    #[test]
    fn alphas_give_one_td3bc_learner_each_and_keep_the_papers_label() {
        let s = parse(&GOOD.replace("seeds = [0, 1]", "alphas = [0.5, 2.5, 10]\nseeds = [0]")).unwrap();
        let labels: Vec<String> = s.algos.iter().map(|l| l.label()).collect();
        assert_eq!(labels, ["bc", "td3bc-a0.5", "td3bc", "td3bc-a10"]);
        let units = s.units();
        assert_eq!(units.len(), 3 * 4);
        assert_eq!(
            (units[1].id.as_str(), units[1].alpha, units[1].algo()),
            ("a/td3bc-a0.5-seed0", Some(0.5), Algo::Td3Bc)
        );
        assert_eq!((units[2].algo.as_str(), units[2].alpha), ("td3bc", Some(2.5)));
        assert_eq!((units[0].alpha, units[0].algo()), (None, Algo::Bc));
        let cases = [
            ("alphas = [0.5]\nalgos", r#"algos = ["bc"]"#, "add td3bc"),
            ("alphas = []\nalgos", r#"algos = ["bc", "td3bc"]"#, "is empty"),
            ("alphas = [0]\nalgos", r#"algos = ["bc", "td3bc"]"#, "above 0"),
            ("alphas = [2, 2]\nalgos", r#"algos = ["bc", "td3bc"]"#, "distinct"),
        ];
        for (alphas, algos, reason) in cases {
            let text = GOOD.replace(r#"algos = ["bc", "td3bc"]"#, algos).replacen("algos", alphas, 1);
            let e = parse(&text).expect_err(reason).to_string();
            assert!(e.starts_with("s.toml: line 3: alphas") && e.contains(reason), "{e}");
        }
    }

    #[test]
    fn the_shipped_study_files_parse() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("studies");
        for name in [
            "quick.toml",
            "known-answer.toml",
            "seed.toml",
            "cassie-offline-rl.toml",
            "cassie-suboptimal.toml",
            "calibration.toml",
            "calibration-cassie.toml",
        ] {
            let s = Study::load(&dir.join(name), Path::new("out")).unwrap();
            assert!(!s.units().is_empty(), "{name}");
            if name.starts_with("calibration") {
                assert!(s.datasets.iter().all(|d| d.known.is_some()), "{name}: every dataset has its outcome");
            }
        }
        let calibration = Study::load(&dir.join("calibration.toml"), Path::new("out")).unwrap();
        assert_eq!(calibration.datasets.len(), 27 + 5, "the seed grid's datasets and the Cassie grid's other five");
        let seed = Study::load(&dir.join("seed.toml"), Path::new("out")).unwrap();
        assert_eq!(
            seed.datasets.len(),
            4 + 3 + 3 * 4 + 4 + 4,
            "mazes, random Gym-MuJoCo, the other four of each robot, Cassie simulation, hardware and its mixes"
        );
        let three = [
            "maze2d-umaze",
            "hopper-medium",
            "walker2d-medium",
            "walker2d-medium-replay",
            "halfcheetah-medium",
            "expert",
        ];
        for d in &seed.datasets {
            assert_eq!(d.seeds.len(), if three.contains(&d.name.as_str()) { 3 } else { 1 }, "{}", d.name);
        }
        assert_eq!(seed.units().len(), (seed.datasets.len() + 2 * three.len()) * 3);
        let grid = Study::load(&dir.join("cassie-offline-rl.toml"), Path::new("out")).unwrap();
        assert_eq!(grid.units().len(), 6 * (1 + 4), "6 datasets × (BC + TD3+BC at 4 α)");
        let suboptimal = Study::load(&dir.join("cassie-suboptimal.toml"), Path::new("out")).unwrap();
        assert_eq!(suboptimal.units().len(), 3 * 2, "3 seeds × (BC + TD3+BC at α 0.25)");
    }

    #[test]
    fn mistakes_name_their_line() {
        let cases = [
            (GOOD.replace(r#""bc", "td3bc""#, r#""bc", "cql""#), "line 3: algos", "\"cql\" is not an algorithm"),
            (GOOD.replace("steps = 300", "steps = 0"), "line 5: steps", "is 0"),
            (GOOD.replace("steps = 50", "steps = 0"), "line 15: steps", "is 0"),
            (GOOD.replace("seeds = [0, 1]", "seeds = [1, 1]"), "line 4: seeds", "distinct"),
            (
                GOOD.replace("dataset = \"b\", share", "dataset = \"c\", share"),
                "line 19: mix",
                "\"c\", which is not a dataset",
            ),
            (GOOD.replace("name = \"b\"", "name = \"a\""), "line 13: name", "used by two"),
            (GOOD.replace("path = \"ds/a\"", "path = \"ds/a\"\nenv = \"pong\""), "line 11: env", "not an environment"),
            (GOOD.replace("path = \"ds/a\"", "pth = \"ds/a\""), "line 10", "unknown field `pth`"),
            (GOOD.replace("path = \"ds/a\"\n", ""), "line 9: dataset \"a\": path", "is missing"),
            (
                GOOD.replace("steps = 50", "hardware = { recipe = \"r.toml\", converter = \"c.toml\" }"),
                "line 15: source",
                "not several",
            ),
            (
                GOOD.replace("steps = 50", "evaluate_on = \"c\""),
                "line 15: evaluate_on",
                "\"c\", which is not another dataset",
            ),
            (
                GOOD.replace("steps = 50", "evaluate_on = \"b\""),
                "line 15: evaluate_on",
                "\"b\", which is not another dataset",
            ),
        ];
        for (text, field, reason) in cases {
            let e = parse(&text).expect_err(field).to_string();
            assert!(e.starts_with(&format!("s.toml: {field}")), "{e}");
            assert!(e.contains(reason), "{e}");
        }
    }
}
