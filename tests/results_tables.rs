//! The results in docs/ are the raw results: every `docs/results/*/results.parquet` (as
//! `cassette study` wrote it) is read here, each run's final score taken from its rows, and the
//! "By dataset" table of the README beside it must hold exactly those cells (mean ± std over the
//! seeds that did not diverge, the number of seeds, the diverged runs). A table edited by hand, or
//! results replaced without the table, fails this test.
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use arrow_array::{Array, BooleanArray, Float64Array, StringArray, UInt64Array};
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

/// One run's rows: (step, score) of its evaluations, and whether it diverged.
#[derive(Default)]
struct Run {
    evaluations: Vec<(u64, f64)>,
    diverged: bool,
}

/// (dataset, algo) → seed → run, in the order the parquet lists them.
fn runs(path: &Path) -> (Vec<(String, String)>, BTreeMap<(String, String), BTreeMap<u64, Run>>) {
    let file = std::fs::File::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let reader = ParquetRecordBatchReaderBuilder::try_new(file).unwrap().build().unwrap();
    let (mut order, mut cells) = (Vec::new(), BTreeMap::<(String, String), BTreeMap<u64, Run>>::new());
    for batch in reader {
        let batch = batch.unwrap();
        let col =
            |name: &str| batch.column_by_name(name).unwrap_or_else(|| panic!("{}: no column {name}", path.display()));
        let text = |name| col(name).as_any().downcast_ref::<StringArray>().unwrap().clone();
        let (dataset, algo) = (text("dataset"), text("algo"));
        let seed = col("seed").as_any().downcast_ref::<UInt64Array>().unwrap().clone();
        let step = col("step").as_any().downcast_ref::<UInt64Array>().unwrap().clone();
        let score = col("normalized_score").as_any().downcast_ref::<Float64Array>().unwrap().clone();
        let diverged = col("diverged").as_any().downcast_ref::<BooleanArray>().unwrap().clone();
        for i in 0..batch.num_rows() {
            let key = (dataset.value(i).to_string(), algo.value(i).to_string());
            if !cells.contains_key(&key) {
                order.push(key.clone());
            }
            let run = cells.entry(key).or_default().entry(seed.value(i)).or_default();
            run.diverged |= diverged.value(i);
            if score.is_valid(i) {
                run.evaluations.push((step.value(i), score.value(i)));
            }
        }
    }
    (order, cells)
}

/// The cell as `cassette study` writes it in summary.md's "By dataset" table.
fn cell(runs: &BTreeMap<u64, Run>) -> String {
    let seeds = runs.len();
    let diverged = runs.values().filter(|r| r.diverged).count();
    let finals: Vec<f64> = runs
        .values()
        .filter(|r| !r.diverged)
        .filter_map(|r| r.evaluations.iter().max_by_key(|(step, _)| *step).map(|(_, s)| *s))
        .collect();
    if finals.is_empty() {
        return format!("diverged ({seeds})");
    }
    let n = finals.len() as f64;
    let mean = finals.iter().sum::<f64>() / n;
    let score = if finals.len() == 1 {
        format!("{mean:.1}")
    } else {
        let var = finals.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0);
        format!("{mean:.1} ± {:.1}", var.sqrt())
    };
    let diverged = if diverged > 0 { format!(", {diverged} diverged") } else { String::new() };
    format!("{score} ({seeds}{diverged})")
}

/// The rows of the markdown table whose header starts `| dataset | ALGO... |`: dataset → cells.
fn table(page: &Path, algos: &[String]) -> BTreeMap<String, Vec<String>> {
    let text = std::fs::read_to_string(page).unwrap_or_else(|e| panic!("{}: {e}", page.display()));
    let header = format!("| dataset | {} |", algos.join(" | "));
    let start = text.find(&header).unwrap_or_else(|| panic!("{}: no table headed {header:?}", page.display()));
    text[start..]
        .lines()
        .skip(2)
        .take_while(|l| l.starts_with('|'))
        .map(|l| {
            let cells: Vec<String> = l.trim_matches('|').split(" | ").map(|c| c.trim().replace('−', "-")).collect();
            (cells[0].clone(), cells[1..=algos.len()].to_vec())
        })
        .collect()
}

fn result_folders() -> Vec<PathBuf> {
    let mut out: Vec<PathBuf> = std::fs::read_dir(Path::new(ROOT).join("docs/results"))
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.join("results.parquet").is_file())
        .collect();
    out.sort();
    out
}

#[test]
fn every_results_table_is_its_results_parquet() {
    let folders = result_folders();
    assert!(!folders.is_empty(), "no docs/results/*/results.parquet");
    for dir in folders {
        let (order, cells) = runs(&dir.join("results.parquet"));
        let mut algos: Vec<String> = Vec::new();
        for (_, algo) in &order {
            if !algos.contains(algo) {
                algos.push(algo.clone());
            }
        }
        let page = dir.join("README.md");
        let rows = table(&page, &algos);
        let datasets: Vec<&String> = order.iter().map(|(d, _)| d).fold(Vec::new(), |mut v, d| {
            if !v.contains(&d) {
                v.push(d);
            }
            v
        });
        assert_eq!(rows.len(), datasets.len(), "{}: the table's rows are the parquet's datasets", page.display());
        for dataset in datasets {
            let row = rows.get(dataset).unwrap_or_else(|| panic!("{}: no row for {dataset}", page.display()));
            for (algo, shown) in algos.iter().zip(row) {
                let want = cells.get(&(dataset.clone(), algo.clone())).map_or("—".to_string(), cell);
                assert_eq!(shown, &want, "{}: {dataset} / {algo}", page.display());
            }
        }
        let summary: serde_json::Value =
            serde_json::from_slice(&std::fs::read(dir.join("summary.json")).unwrap()).expect("summary.json parses");
        let runs_in_parquet: usize = cells.values().map(BTreeMap::len).sum();
        // A study still being trained (part by part) counts its pending runs apart.
        let finished = summary["runs"].as_u64().unwrap() - summary["pending"].as_u64().unwrap_or(0);
        assert_eq!(finished, runs_in_parquet as u64, "{}: summary.json's finished runs", dir.display());
    }
}

/// The mean final score of a cell's runs that did not diverge (`None`: all diverged).
fn final_mean(runs: &BTreeMap<u64, Run>) -> Option<f64> {
    let finals: Vec<f64> = runs
        .values()
        .filter(|r| !r.diverged)
        .filter_map(|r| r.evaluations.iter().max_by_key(|(step, _)| *step).map(|(_, s)| *s))
        .collect();
    (!finals.is_empty()).then(|| finals.iter().sum::<f64>() / finals.len() as f64)
}

/// The seed grid's per-algorithm table in summary.md: (dataset, algo) → final mean (`None`: "—").
fn seed_grid_finals() -> BTreeMap<(String, String), Option<f64>> {
    let text = std::fs::read_to_string(Path::new(ROOT).join("docs/results/seed-grid-2026-12-18/summary.md")).unwrap();
    let mut out = BTreeMap::new();
    for line in text.lines().filter(|l| l.starts_with("| ")) {
        let cells: Vec<&str> = line.trim_matches('|').split(" | ").map(str::trim).collect();
        if cells.len() < 5 || !["bc", "td3", "td3bc"].contains(&cells[2]) {
            continue;
        }
        let final_score = cells[4].split(" ± ").next().unwrap().parse::<f64>().ok();
        out.insert((cells[0].to_string(), cells[2].to_string()), final_score);
    }
    out
}

#[test]
fn the_calibration_files_known_outcomes_are_the_committed_results() {
    let seed = seed_grid_finals();
    let (_, grid) = runs(&Path::new(ROOT).join("docs/results/cassie-offline-rl/results.parquet"));
    let grid_final = |d: &str, a: &str| grid.get(&(d.to_string(), a.to_string())).and_then(final_mean);
    let same = |got: f64, want: Option<f64>| match want {
        Some(w) => (got - (w * 10.0).round() / 10.0).abs() < 1e-9,
        None => got.is_nan(),
    };
    for file in ["studies/calibration.toml", "studies/calibration-cassie.toml"] {
        let text = std::fs::read_to_string(Path::new(ROOT).join(file)).unwrap();
        let study: toml::Value = toml::from_str(&text).unwrap();
        let datasets = study["dataset"].as_array().unwrap();
        assert!(!datasets.is_empty(), "{file}");
        for d in datasets {
            let name = d["name"].as_str().unwrap();
            let known = &d["known"];
            let (bc, td3bc) = (known["bc"].as_float().unwrap(), known["td3bc"].as_float().unwrap());
            let (want_bc, want_td3bc) = match known["source"].as_str().unwrap() {
                "docs/results/seed-grid-2026-12-18" => {
                    (seed[&(name.to_string(), "bc".to_string())], seed[&(name.to_string(), "td3bc".to_string())])
                }
                // The best over the α values validate tries.
                "docs/results/cassie-offline-rl" => (
                    grid_final(name, "bc"),
                    ["td3bc-a0.25", "td3bc-a1", "td3bc"].iter().filter_map(|a| grid_final(name, a)).reduce(f64::max),
                ),
                other => panic!("{file}: {name}: unknown source {other}"),
            };
            assert!(same(bc, want_bc), "{file}: {name}: known.bc {bc}, the results say {want_bc:?}");
            assert!(same(td3bc, want_td3bc), "{file}: {name}: known.td3bc {td3bc}, the results say {want_td3bc:?}");
        }
    }
}
