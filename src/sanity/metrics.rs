//! `metrics.parquet`: one row per logging window of a training run (step, seconds, window means of
//! the losses, Q and λ, and the evaluation when one ran). Nullable f64 columns: a value an update
//! did not compute (the actor loss between delayed updates, the score between evaluations) is null.
use std::path::Path;
use std::sync::Arc;

use arrow_array::{ArrayRef, Float64Array, RecordBatch, StringArray, UInt64Array};
use arrow_schema::{DataType, Field, Schema};
use parquet::arrow::ArrowWriter;

use crate::output::write_file;
use crate::error::{Error, Result};
use crate::train::run::MetricsRow;

/// Column names, in order, after `algo` and `step`.
pub const VALUE_COLUMNS: [&str; 12] = [
    "seconds",
    "losses/critic",
    "losses/actor",
    "losses/bc",
    "q/mean",
    "q/target_mean",
    "lambda",
    "eval/normalized_score",
    "eval/return",
    "eval/speed_error",
    "eval/fall_rate",
    "heldout/action_r2",
];

fn values(r: &MetricsRow) -> [Option<f64>; 12] {
    [
        Some(r.seconds),
        r.critic_loss,
        r.actor_loss,
        r.bc_loss,
        r.q_mean,
        r.target_q_mean,
        r.lambda,
        r.eval_score,
        r.eval_return,
        r.eval_speed_error,
        r.eval_fall_rate,
        r.heldout_r2,
    ]
}

/// Writes the rows of one or more runs (`(algo, rows)`) to `path`, atomically.
pub fn write_metrics(path: &Path, runs: &[(&str, &[MetricsRow])]) -> Result<()> {
    let mut fields = vec![Field::new("algo", DataType::Utf8, false), Field::new("step", DataType::UInt64, false)];
    fields.extend(VALUE_COLUMNS.iter().map(|c| Field::new(*c, DataType::Float64, true)));
    let schema = Arc::new(Schema::new(fields));
    let all: Vec<(&str, &MetricsRow)> = runs.iter().flat_map(|(a, rows)| rows.iter().map(move |r| (*a, r))).collect();
    let mut cols: Vec<ArrayRef> = vec![
        Arc::new(StringArray::from_iter_values(all.iter().map(|(a, _)| *a))),
        Arc::new(UInt64Array::from_iter_values(all.iter().map(|(_, r)| r.step))),
    ];
    for c in 0..VALUE_COLUMNS.len() {
        cols.push(Arc::new(Float64Array::from_iter(all.iter().map(|(_, r)| values(r)[c]))));
    }
    let parquet_err = |source| Error::Parquet { path: path.to_path_buf(), source };
    let batch = RecordBatch::try_new(schema.clone(), cols).map_err(|source| Error::Arrow { path: path.to_path_buf(), source })?;
    let mut buf = Vec::new();
    let mut w = ArrowWriter::try_new(&mut buf, schema, None).map_err(parquet_err)?;
    w.write(&batch).map_err(parquet_err)?;
    w.close().map_err(parquet_err)?;
    write_file(path, &buf)
}

#[cfg(test)]
mod tests {
    use super::*;
    use arrow_array::Array;
    use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;

    #[test]
    fn rows_round_trip_with_nulls() {
        let rows = vec![
            MetricsRow { step: 100, seconds: 1.5, critic_loss: Some(2.0), ..Default::default() },
            MetricsRow { step: 200, seconds: 3.0, critic_loss: Some(1.0), eval_score: Some(42.0), ..Default::default() },
        ];
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("metrics.parquet");
        write_metrics(&path, &[("td3bc", &rows)]).unwrap();
        let f = std::fs::File::open(&path).unwrap();
        let batch = ParquetRecordBatchReaderBuilder::try_new(f).unwrap().build().unwrap().next().unwrap().unwrap();
        assert_eq!(batch.num_rows(), 2);
        let score = batch.column_by_name("eval/normalized_score").unwrap().as_any().downcast_ref::<Float64Array>().unwrap();
        assert!(score.is_null(0));
        assert_eq!(score.value(1), 42.0);
        let step = batch.column_by_name("step").unwrap().as_any().downcast_ref::<UInt64Array>().unwrap();
        assert_eq!(step.values().to_vec(), vec![100, 200]);
    }
}
