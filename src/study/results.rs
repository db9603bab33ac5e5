//! The finished runs read back from their folders (train.json, metrics.parquet), and
//! results.parquet: one row per run and evaluation. A run that diverged keeps its evaluations up
//! to the divergence and gets one more row at the update it diverged on, with no score.
use std::path::Path;
use std::sync::Arc;

use arrow_array::{ArrayRef, BooleanArray, Float64Array, StringArray, UInt64Array};
use arrow_schema::{DataType, Field, Schema};
use serde::Serialize;

use super::plan::Unit;
use super::schedule::run_dir;
use cassette_data::error::{Error, IoContext, Result};
use cassette_learn::learnability::metrics::{Evaluation, read_evaluations};

/// One finished run.
#[derive(Debug, Clone, Serialize)]
pub struct RunRecord {
    pub id: String,
    pub dataset: String,
    pub env: String,
    pub algo: String,
    pub seed: u64,
    pub steps: u64,
    pub final_score: Option<f64>,
    pub best_score: Option<f64>,
    /// The update it diverged on and why (a NaN loss or a Q blow-up).
    pub diverged_at: Option<u64>,
    pub divergence: Option<String>,
    pub updates_per_s: f64,
    pub seconds: f64,
    #[serde(skip)]
    pub evaluations: Vec<Evaluation>,
}

/// Reads the run of `unit` from `study_out`.
pub fn read_run(study_out: &Path, unit: &Unit, env: &str) -> Result<RunRecord> {
    let dir = run_dir(study_out, unit);
    let path = dir.join("train.json");
    let bytes = std::fs::read(&path).at(&path)?;
    let v: serde_json::Value = serde_json::from_slice(&bytes).map_err(|e| Error::json(&path, e))?;
    let num = |k: &str| v.get(k).and_then(serde_json::Value::as_f64);
    let divergence = v.get("divergence").filter(|d| !d.is_null());
    Ok(RunRecord {
        id: unit.id.clone(),
        dataset: unit.dataset.clone(),
        env: env.to_string(),
        algo: unit.algo.clone(),
        seed: unit.seed,
        steps: v.get("steps").and_then(serde_json::Value::as_u64).unwrap_or(0),
        final_score: num("normalized_score"),
        best_score: num("best_score"),
        diverged_at: divergence.and_then(|d| d.get("step")).and_then(serde_json::Value::as_u64),
        divergence: divergence.and_then(|d| d.get("what")).and_then(|w| w.as_str()).map(str::to_string),
        updates_per_s: num("updates_per_s").unwrap_or(0.0),
        seconds: num("seconds").unwrap_or(0.0),
        evaluations: read_evaluations(&dir.join("metrics.parquet"))?,
    })
}

/// Writes results.parquet (atomically): dataset, env, algo, seed, step, normalized_score,
/// return, seconds (wall time into the run), diverged (the run diverged).
pub fn write_results(path: &Path, runs: &[RunRecord]) -> Result<()> {
    struct Row<'a> {
        run: &'a RunRecord,
        step: u64,
        score: Option<f64>,
        ret: Option<f64>,
        seconds: f64,
    }
    let mut rows = Vec::new();
    for run in runs {
        rows.extend(run.evaluations.iter().map(|e| Row {
            run,
            step: e.step,
            score: Some(e.normalized_score),
            ret: e.mean_return,
            seconds: e.seconds,
        }));
        if let Some(step) = run.diverged_at {
            rows.push(Row { run, step, score: None, ret: None, seconds: run.seconds });
        }
    }
    let text = |name: &str| Field::new(name, DataType::Utf8, false);
    let schema = Arc::new(Schema::new(vec![
        text("dataset"),
        text("env"),
        text("algo"),
        Field::new("seed", DataType::UInt64, false),
        Field::new("step", DataType::UInt64, false),
        Field::new("normalized_score", DataType::Float64, true),
        Field::new("return", DataType::Float64, true),
        Field::new("seconds", DataType::Float64, false),
        Field::new("diverged", DataType::Boolean, false),
    ]));
    let cols: Vec<ArrayRef> = vec![
        Arc::new(StringArray::from_iter_values(rows.iter().map(|r| r.run.dataset.as_str()))),
        Arc::new(StringArray::from_iter_values(rows.iter().map(|r| r.run.env.as_str()))),
        Arc::new(StringArray::from_iter_values(rows.iter().map(|r| r.run.algo.as_str()))),
        Arc::new(UInt64Array::from_iter_values(rows.iter().map(|r| r.run.seed))),
        Arc::new(UInt64Array::from_iter_values(rows.iter().map(|r| r.step))),
        Arc::new(Float64Array::from_iter(rows.iter().map(|r| r.score))),
        Arc::new(Float64Array::from_iter(rows.iter().map(|r| r.ret))),
        Arc::new(Float64Array::from_iter_values(rows.iter().map(|r| r.seconds))),
        Arc::new(BooleanArray::from_iter(rows.iter().map(|r| Some(r.run.diverged_at.is_some())))),
    ];
    cassette_learn::learnability::metrics::write_table(path, schema, cols)
}
