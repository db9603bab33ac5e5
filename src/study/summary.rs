//! The study's table: per dataset and algorithm, the final and best normalised scores as mean ±
//! std over seeds, the diverged runs, and the published numbers for that dataset; then the seed
//! study's findings, each checked against this study's numbers where its datasets are present.
use std::collections::BTreeMap;

use serde::Serialize;

use super::build::Ready;
use super::results::RunRecord;
pub use super::stats::MeanStd;
use super::stats::{distinct, mean_std};
use cassette_sim::env::EnvId;

/// Published scores: dataset → source → algorithm → normalised score (studies/published.toml).
type Published = BTreeMap<String, BTreeMap<String, BTreeMap<String, f64>>>;

fn published() -> Published {
    toml::from_str(include_str!("../../studies/published.toml"))
        .expect("studies/published.toml parses (a unit test checks it)")
}

#[derive(Debug, Clone, Serialize)]
pub struct PublishedScore {
    pub source: String,
    pub score: f64,
}

/// One dataset × algorithm over its seeds.
#[derive(Debug, Clone, Serialize)]
pub struct Cell {
    pub dataset: String,
    pub env: String,
    pub algo: String,
    pub seeds: usize,
    pub diverged: usize,
    /// Over the runs that did not diverge.
    pub final_score: Option<MeanStd>,
    pub best_score: Option<MeanStd>,
    pub updates_per_s: f64,
    pub published: Vec<PublishedScore>,
}

/// One of the seed study's findings, checked on this study's numbers.
#[derive(Debug, Clone, Serialize)]
pub struct Finding {
    pub claim: &'static str,
    pub reproduced: bool,
    /// The numbers it was judged on (mean final scores).
    pub evidence: String,
}

#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    pub study: String,
    pub runs: usize,
    pub trained: usize,
    pub reused: usize,
    /// Runs of the study not finished yet (a `--report` while it runs); 0 for a finished study.
    pub pending: usize,
    pub jobs: usize,
    pub threads_per_run: usize,
    pub cells: Vec<Cell>,
    pub findings: Vec<Finding>,
}

/// Groups `runs` into cells (study order: dataset, then algorithm) and checks the findings.
pub fn summarise(datasets: &[Ready], algos: &[&str], runs: &[RunRecord]) -> (Vec<Cell>, Vec<Finding>) {
    let published = published();
    let mut cells = Vec::new();
    for d in datasets {
        for &algo in algos {
            let these: Vec<&RunRecord> = runs.iter().filter(|r| r.dataset == d.name && r.algo == algo).collect();
            if these.is_empty() {
                continue;
            }
            let finals: Vec<f64> =
                these.iter().filter(|r| r.diverged_at.is_none()).filter_map(|r| r.final_score).collect();
            let bests: Vec<f64> = these.iter().filter_map(|r| r.best_score).collect();
            let pubs = published.get(&d.name).map(|by_source| {
                by_source
                    .iter()
                    .filter_map(|(source, by_algo)| {
                        by_algo.get(algo).map(|&score| PublishedScore { source: source.clone(), score })
                    })
                    .collect()
            });
            cells.push(Cell {
                dataset: d.name.clone(),
                env: d.env.clone(),
                algo: algo.to_string(),
                seeds: these.len(),
                diverged: these.iter().filter(|r| r.diverged_at.is_some()).count(),
                final_score: mean_std(&finals),
                best_score: mean_std(&bests),
                updates_per_s: these.iter().map(|r| r.updates_per_s).sum::<f64>() / these.len() as f64,
                published: pubs.unwrap_or_default(),
            });
        }
    }
    let findings = findings(datasets, &cells, runs);
    (cells, findings)
}

/// A cell's mean final score; a cell whose every run diverged scores nothing (a failure).
fn final_of(cells: &[Cell], dataset: &str, algo: &str) -> Option<Option<f64>> {
    cells.iter().find(|c| c.dataset == dataset && c.algo == algo).map(|c| c.final_score.map(|m| m.mean))
}

fn show(v: Option<f64>) -> String {
    v.map_or("diverged".into(), |v| format!("{v:.1}"))
}

/// The first evaluation at which the mean over seeds of `algo`'s curve on `dataset` reaches `target`.
fn reaches(runs: &[RunRecord], dataset: &str, algo: &str, target: f64) -> Option<u64> {
    let these: Vec<&RunRecord> = runs.iter().filter(|r| r.dataset == dataset && r.algo == algo).collect();
    super::stats::mean_curve(&these).into_iter().find(|&(_, mean, _)| mean >= target).map(|(step, _, _)| step as u64)
}

/// A claim judged dataset by dataset (whether it holds, and the numbers), reproduced when it holds
/// on most of them; none when no dataset could be judged.
fn on_most(claim: &'static str, per_dataset: Vec<(bool, String)>) -> Option<Finding> {
    if per_dataset.is_empty() {
        return None;
    }
    let held = per_dataset.iter().filter(|(h, _)| *h).count();
    let evidence = format!(
        "holds on {held} of {}: {}",
        per_dataset.len(),
        per_dataset.iter().map(|(_, e)| e.as_str()).collect::<Vec<_>>().join("; ")
    );
    Some(Finding { claim, reproduced: 2 * held > per_dataset.len(), evidence })
}

fn findings(datasets: &[Ready], cells: &[Cell], runs: &[RunRecord]) -> Vec<Finding> {
    let names = |pred: &dyn Fn(&Ready) -> bool| -> Vec<&str> {
        datasets.iter().filter(|d| pred(d)).map(|d| d.name.as_str()).collect()
    };
    let key = |v: Option<f64>| v.unwrap_or(f64::NEG_INFINITY);
    let mut out = Vec::new();
    // An ordering claim (best first), judged dataset by dataset on the datasets that have every
    // algorithm's cell, and reproduced when it holds on most of them. (A mean over datasets would
    // let one dataset's scale decide: maze2d-open's normalisation gives scores in the hundreds.)
    let mut order = |claim: &'static str, group: Vec<&str>, algos: &[&str], strict: &[bool]| {
        let mut per_dataset = Vec::new();
        for name in group {
            let Some(finals) = algos.iter().map(|a| final_of(cells, name, a)).collect::<Option<Vec<_>>>() else {
                continue;
            };
            let holds = finals
                .windows(2)
                .zip(strict)
                .all(|(w, &s)| if s { key(w[0]) > key(w[1]) } else { key(w[0]) >= key(w[1]) });
            let values =
                algos.iter().zip(&finals).map(|(a, m)| format!("{a} {}", show(*m))).collect::<Vec<_>>().join(", ");
            per_dataset.push((holds, format!("{name}: {values} ({})", if holds { "holds" } else { "does not" })));
        }
        out.extend(on_most(claim, per_dataset));
    };
    let maze = names(&|d| d.env.starts_with("maze2d-"));
    order("Maze2D: TD3 > TD3+BC > BC", maze, &["td3", "td3bc", "bc"], &[true, true]);
    let expert = names(&|d| d.figure == "gym-mujoco" && d.column == "expert");
    order(
        "Gym-MuJoCo expert: BC ≥ TD3+BC > TD3 (offline TD3 fails)",
        expert.clone(),
        &["bc", "td3bc", "td3"],
        &[false, true],
    );
    let replay = names(&|d| d.figure == "gym-mujoco" && d.column == "medium-replay");
    order("Gym-MuJoCo medium-replay: TD3+BC > BC", replay, &["td3bc", "bc"], &[true]);

    // "BC converges fastest, TD3+BC reaches it more slowly": the updates each needs for its mean
    // curve to reach 90% of BC's final score, per expert dataset.
    let mut per_dataset = Vec::new();
    for name in &expert {
        let (Some(Some(bc)), Some(_)) = (final_of(cells, name, "bc"), final_of(cells, name, "td3bc")) else { continue };
        let target = 0.9 * bc;
        let (at_bc, at_td3bc) = (reaches(runs, name, "bc", target), reaches(runs, name, "td3bc", target));
        let holds = matches!((at_bc, at_td3bc), (Some(b), Some(t)) if b < t);
        let at = |s: Option<u64>| s.map_or("never".into(), |s| format!("at {s}"));
        per_dataset.push((
            holds,
            format!(
                "{name}: 90% of BC's {bc:.1}: bc {}, td3bc {} ({})",
                at(at_bc),
                at(at_td3bc),
                if holds { "holds" } else { "does not" }
            ),
        ));
    }
    out.extend(on_most("Gym-MuJoCo expert: BC converges fastest, TD3+BC reaches it more slowly", per_dataset));

    // Threshold claims, per dataset.
    let mut every = |claim: &'static str, group: Vec<&str>, algos: &[&str], ok: &dyn Fn(Option<f64>) -> bool| {
        let vals: Vec<(String, Option<f64>)> = group
            .iter()
            .flat_map(|n| algos.iter().filter_map(move |a| final_of(cells, n, a).map(|v| (format!("{a} on {n}"), v))))
            .collect();
        if vals.is_empty() {
            return;
        }
        let holds = vals.iter().all(|(_, v)| ok(*v));
        let evidence = vals.iter().map(|(k, v)| format!("{k} {}", show(*v))).collect::<Vec<_>>().join(", ");
        out.push(Finding { claim, reproduced: holds, evidence });
    };
    let random = names(&|d| d.figure == "gym-mujoco" && d.column == "random");
    every("Gym-MuJoCo random: all three poor (< 30)", random, &["bc", "td3", "td3bc"], &|v| v.is_none_or(|v| v < 30.0));
    let cassie_good = names(&|d| {
        d.env == EnvId::Cassie.as_str() && ["expert", "speed-only", "sweep-half"].contains(&d.column.as_str())
    });
    every("Cassie: BC works on expert, speed-only and sweep-half (≥ 80)", cassie_good, &["bc"], &|v| {
        v.is_some_and(|v| v >= 80.0)
    });
    let cassie = names(&|d| d.env == EnvId::Cassie.as_str());
    every("Cassie: TD3 and TD3+BC fail on every dataset (< 50)", cassie.clone(), &["td3", "td3bc"], &|v| {
        v.is_none_or(|v| v < 50.0)
    });
    // BC weakest on turn-only among the Cassie simulation datasets.
    if cassie.contains(&"turn-only") && cassie.len() > 1 {
        let bc = |n: &str| final_of(cells, n, "bc").flatten();
        if let Some(turn) = final_of(cells, "turn-only", "bc") {
            let others: Vec<(&str, Option<f64>)> =
                cassie.iter().filter(|n| **n != "turn-only").map(|n| (*n, bc(n))).collect();
            let holds = others.iter().all(|(_, v)| key(*v) > key(turn));
            let evidence = format!(
                "bc on turn-only {}, others: {}",
                show(turn),
                others.iter().map(|(n, v)| format!("{n} {}", show(*v))).collect::<Vec<_>>().join(", ")
            );
            out.push(Finding { claim: "Cassie: BC is weakest on turn-only", reproduced: holds, evidence });
        }
    }
    out
}

fn pm(m: Option<MeanStd>) -> String {
    m.map_or("—".into(), |m| format!("{:.1} ± {:.1}", m.mean, m.std))
}

/// The same cells as the seed's table: one row per dataset, one column per algorithm (final score,
/// mean ± std and the number of seeds), then the published numbers.
fn grid(s: &Summary) -> String {
    let algos = distinct(s.cells.iter().map(|c| c.algo.as_str()));
    let datasets = distinct(s.cells.iter().map(|c| c.dataset.as_str()));
    let mut md = format!(
        "\n## By dataset: final score, mean ± std (seeds)\n\n| dataset | {} | published |\n|---|{}---|\n",
        algos.join(" | "),
        "---|".repeat(algos.len())
    );
    for d in datasets {
        let these: Vec<&Cell> = s.cells.iter().filter(|c| c.dataset == d).collect();
        let cols: Vec<String> = algos
            .iter()
            .map(|a| match these.iter().find(|c| c.algo == *a) {
                None => "—".into(),
                Some(c) if c.final_score.is_none() => format!("diverged ({})", c.seeds),
                Some(c) => {
                    let diverged = if c.diverged > 0 { format!(", {} diverged", c.diverged) } else { String::new() };
                    let score = match c.final_score {
                        Some(m) if c.seeds - c.diverged == 1 => format!("{:.1}", m.mean), // no spread from one run
                        m => pm(m),
                    };
                    format!("{score} ({}{diverged})", c.seeds)
                }
            })
            .collect();
        let published: Vec<String> = these
            .iter()
            .filter(|c| !c.published.is_empty())
            .map(|c| {
                format!(
                    "{}: {}",
                    c.algo,
                    c.published.iter().map(|p| format!("{} {:.1}", p.source, p.score)).collect::<Vec<_>>().join(", ")
                )
            })
            .collect();
        md.push_str(&format!(
            "| {d} | {} | {} |\n",
            cols.join(" | "),
            if published.is_empty() { "—".into() } else { published.join("; ") }
        ));
    }
    md
}

/// summary.md: the table, the same cells by dataset, and the findings.
pub fn markdown(s: &Summary) -> String {
    let runs = if s.pending > 0 {
        format!(
            "**Partial**: {} of {} runs finished, {} not yet (a cell counts the seeds finished so far).",
            s.runs - s.pending,
            s.runs,
            s.pending
        )
    } else if s.trained == 0 {
        // `--report`, or `--resume` of a finished study: no jobs ran.
        format!("{} runs, all finished earlier; none trained now.", s.runs)
    } else {
        format!(
            "{} runs ({} trained now, {} finished earlier); {} jobs × {} threads per run.",
            s.runs, s.trained, s.reused, s.jobs, s.threads_per_run
        )
    };
    let mut md = format!(
        "# Study `{}`\n\n{runs}\n\
         Scores are D4RL-normalised (Cassie: 100 = the dataset's expert), mean ± std over seeds; \
         `final` is the last evaluation, `best` the best one during training.\n\n\
         | dataset | env | algo | seeds | final | best | diverged | updates/s | published |\n\
         |---|---|---|---|---|---|---|---|---|\n",
        s.study
    );
    for c in &s.cells {
        let published =
            c.published.iter().map(|p| format!("{} {:.1}", p.source, p.score)).collect::<Vec<_>>().join("; ");
        md.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} | {} | {:.0} | {} |\n",
            c.dataset,
            c.env,
            c.algo,
            c.seeds,
            pm(c.final_score),
            pm(c.best_score),
            c.diverged,
            c.updates_per_s,
            if published.is_empty() { "—".into() } else { published }
        ));
    }
    md.push_str(&grid(s));
    if !s.findings.is_empty() {
        md.push_str("\n## The seed study's findings, on these numbers\n\n");
        for f in &s.findings {
            md.push_str(&format!(
                "- **{}**: {} ({})\n",
                f.claim,
                if f.reproduced { "reproduced" } else { "not reproduced" },
                f.evidence
            ));
        }
    }
    md
}

#[cfg(test)]
mod tests {
    use super::*;
    use cassette_learn::learnability::metrics::Evaluation;

    fn run(dataset: &str, algo: &str, seed: u64, score: Option<f64>) -> RunRecord {
        RunRecord {
            id: format!("{dataset}/{algo}-seed{seed}"),
            dataset: dataset.into(),
            env: "maze2d-umaze".into(),
            algo: algo.into(),
            seed,
            steps: 10,
            final_score: score,
            best_score: score,
            diverged_at: score.is_none().then_some(7),
            divergence: score.is_none().then(|| "Q blew up".into()),
            updates_per_s: 100.0,
            seconds: 1.0,
            evaluations: vec![],
        }
    }

    #[test]
    fn an_ordering_finding_is_judged_maze_by_maze_not_on_a_mean_one_scale_decides() {
        let maze = |name: &str| Ready {
            name: name.into(),
            env: name.into(),
            figure: "maze2d".into(),
            row: "maze2d".into(),
            column: name.into(),
            targets: None,
        };
        let ready = vec![maze("maze2d-open"), maze("maze2d-umaze"), maze("maze2d-medium")];
        let scores = [
            ("maze2d-open", [60.0, 570.0, 340.0]),
            ("maze2d-umaze", [-6.0, -14.0, 7.0]),
            ("maze2d-medium", [4.0, -2.0, 3.0]),
        ];
        let runs: Vec<RunRecord> = scores
            .iter()
            .flat_map(|(d, s)| ["bc", "td3", "td3bc"].iter().zip(s).map(|(a, &v)| run(d, a, 0, Some(v))))
            .collect();
        let (cells, findings) = summarise(&ready, &["bc", "td3", "td3bc"], &runs);
        assert_eq!(cells.len(), 9);
        let f = &findings[0];
        assert!(!f.reproduced, "the mean (td3 184.7 > td3bc 116.7 > bc 19.3) would say reproduced: {f:?}");
        assert!(
            f.evidence
                .starts_with("holds on 1 of 3: maze2d-open: td3 570.0, td3bc 340.0, bc 60.0 (holds); maze2d-umaze"),
            "{}",
            f.evidence
        );
    }

    #[test]
    fn bc_converging_first_is_judged_on_the_mean_curves_against_90_percent_of_bc_final() {
        let expert = |name: &str| Ready {
            name: name.into(),
            env: name.into(),
            figure: "gym-mujoco".into(),
            row: name.into(),
            column: "expert".into(),
            targets: None,
        };
        let ready = vec![expert("hopper-expert"), expert("walker2d-expert")];
        let curve = |d: &str, a: &str, seed: u64, scores: &[f64]| RunRecord {
            evaluations: scores
                .iter()
                .enumerate()
                .map(|(i, &v)| Evaluation {
                    step: 5000 * (i as u64 + 1),
                    seconds: 0.0,
                    normalized_score: v,
                    mean_return: None,
                })
                .collect(),
            ..run(d, a, seed, scores.last().copied())
        };
        let runs = vec![
            // hopper: BC's mean reaches 90% of its final 100 at 5k; TD3+BC's mean (seeds 80/100 → 90) at 10k.
            curve("hopper-expert", "bc", 0, &[95.0, 100.0, 100.0]),
            curve("hopper-expert", "td3bc", 0, &[40.0, 80.0, 99.0]),
            curve("hopper-expert", "td3bc", 1, &[60.0, 100.0, 99.0]),
            curve("hopper-expert", "td3", 0, &[1.0, 2.0, 3.0]),
            // walker2d: TD3+BC never gets there.
            curve("walker2d-expert", "bc", 0, &[50.0, 108.0, 110.0]),
            curve("walker2d-expert", "td3bc", 0, &[20.0, 60.0, 70.0]),
        ];
        let (_, findings) = summarise(&ready, &["bc", "td3", "td3bc"], &runs);
        let f = findings.iter().find(|f| f.claim.contains("converges fastest")).expect("judged");
        assert!(!f.reproduced, "holds on 1 of 2 is not most: {f:?}");
        assert_eq!(
            f.evidence,
            "holds on 1 of 2: hopper-expert: 90% of BC's 100.0: bc at 5000, td3bc at 10000 (holds); \
             walker2d-expert: 90% of BC's 110.0: bc at 10000, td3bc never (does not)"
        );
    }

    #[test]
    fn the_published_numbers_parse() {
        let p = published();
        assert_eq!(p["maze2d-umaze"]["CORL (v2, final)"]["td3bc"], 29.4);
        assert_eq!(p.len(), 18, "3 mazes and 15 Gym-MuJoCo datasets");
    }

    #[test]
    fn cells_average_seeds_and_count_divergence() {
        let ready = vec![Ready {
            name: "maze2d-umaze".into(),
            env: "maze2d-umaze".into(),
            figure: "maze2d".into(),
            row: "maze2d".into(),
            column: "umaze".into(),
            targets: None,
        }];
        let runs = vec![
            run("maze2d-umaze", "bc", 0, Some(10.0)),
            run("maze2d-umaze", "bc", 1, Some(20.0)),
            run("maze2d-umaze", "td3", 0, None),
            run("maze2d-umaze", "td3bc", 0, Some(40.0)),
        ];
        let (cells, findings) = summarise(&ready, &["bc", "td3", "td3bc"], &runs);
        assert_eq!(cells[0].final_score, Some(MeanStd { mean: 15.0, std: 50f64.sqrt() }));
        assert_eq!((cells[1].diverged, cells[1].final_score), (1, None));
        assert_eq!(cells[0].published[0].source, "CORL (v2, final)");
        assert_eq!(cells[0].published[0].score, 0.4);
        assert_eq!(findings.len(), 1);
        assert!(!findings[0].reproduced, "TD3 diverged, so TD3 > TD3+BC does not hold: {findings:?}");
        assert!(
            findings[0]
                .evidence
                .contains("holds on 0 of 1: maze2d-umaze: td3 diverged, td3bc 40.0, bc 15.0 (does not)"),
            "{}",
            findings[0].evidence
        );
        let summary = Summary {
            study: "t".into(),
            runs: 5,
            trained: 4,
            reused: 0,
            pending: 1,
            jobs: 2,
            threads_per_run: 1,
            cells,
            findings,
        };
        let md = markdown(&summary);
        assert!(md.contains("**Partial**: 4 of 5 runs finished, 1 not yet"), "{md}");
        assert!(md.contains("| dataset | bc | td3 | td3bc | published |"), "{md}");
        assert!(md.contains("| maze2d-umaze | 15.0 ± 7.1 (2) | diverged (1) | 40.0 (1) | bc: CORL (v2, final) 0.4; td3bc: CORL (v2, best) 99.3, CORL (v2, final) 29.4 |"), "{md}");
        // `--report` of a finished study ran no jobs, and says so rather than "0 jobs".
        let md =
            markdown(&Summary { trained: 0, reused: 5, pending: 0, jobs: 0, threads_per_run: 0, ..summary.clone() });
        assert!(md.contains("5 runs, all finished earlier; none trained now."), "{md}");
        let md = markdown(&Summary { trained: 3, reused: 2, pending: 0, ..summary });
        assert!(md.contains("5 runs (3 trained now, 2 finished earlier); 2 jobs × 1 threads per run."), "{md}");
    }
}
