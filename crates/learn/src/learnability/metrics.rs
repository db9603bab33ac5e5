//! `metrics.parquet`: one row per logging window of a training run (step, seconds, window means of
//! the losses, Q and λ, and the evaluation when one ran). Nullable f64 columns: a value an update
//! did not compute (the actor loss between delayed updates, the score between evaluations) is null.
use std::path::Path;
use std::sync::Arc;

use arrow_array::{ArrayRef, Float64Array, RecordBatch, StringArray, UInt64Array};
use arrow_schema::{DataType, Field, Schema};
use parquet::arrow::ArrowWriter;

use crate::train::run::MetricsRow;
use cassette_data::error::{Error, Result};
use cassette_data::output::write_file;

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
    write_table(path, schema, cols)
}

/// One small table (`cols` under `schema`) as a Parquet file at `path`, atomically.
pub fn write_table(path: &Path, schema: Arc<Schema>, cols: Vec<ArrayRef>) -> Result<()> {
    let parquet_err = |source| Error::Parquet { path: path.to_path_buf(), source };
    let batch = RecordBatch::try_new(schema.clone(), cols)
        .map_err(|source| Error::Arrow { path: path.to_path_buf(), source })?;
    let mut buf = Vec::new();
    let mut w = ArrowWriter::try_new(&mut buf, schema, None).map_err(parquet_err)?;
    w.write(&batch).map_err(parquet_err)?;
    w.close().map_err(parquet_err)?;
    write_file(path, &buf)
}

/// One evaluation of a run, as metrics.parquet holds it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Evaluation {
    pub step: u64,
    pub seconds: f64,
    pub normalized_score: f64,
    pub mean_return: Option<f64>,
}

/// The evaluations in a metrics.parquet written by [`write_metrics`] (rows with a score), in order.
pub fn read_evaluations(path: &Path) -> Result<Vec<Evaluation>> {
    use arrow_array::Array;
    use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
    let parquet_err = |source| Error::Parquet { path: path.to_path_buf(), source };
    let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let reader = ParquetRecordBatchReaderBuilder::try_new(file).map_err(parquet_err)?.build().map_err(parquet_err)?;
    let mut out = Vec::new();
    for batch in reader {
        let batch = batch.map_err(|source| Error::Arrow { path: path.to_path_buf(), source })?;
        let column = |name: &str| {
            batch.column_by_name(name).ok_or_else(|| Error::missing(path, name, "not a cassette metrics file"))
        };
        let f64s = |name: &str| -> Result<Float64Array> {
            column(name)?
                .as_any()
                .downcast_ref::<Float64Array>()
                .cloned()
                .ok_or_else(|| Error::invalid(path, name, "is not float64"))
        };
        let step = column("step")?
            .as_any()
            .downcast_ref::<UInt64Array>()
            .cloned()
            .ok_or_else(|| Error::invalid(path, "step", "is not uint64"))?;
        let (seconds, score, ret) = (f64s("seconds")?, f64s("eval/normalized_score")?, f64s("eval/return")?);
        for i in (0..batch.num_rows()).filter(|&i| score.is_valid(i)) {
            out.push(Evaluation {
                step: step.value(i),
                seconds: seconds.value(i),
                normalized_score: score.value(i),
                mean_return: ret.is_valid(i).then(|| ret.value(i)),
            });
        }
    }
    Ok(out)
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
            MetricsRow {
                step: 200,
                seconds: 3.0,
                critic_loss: Some(1.0),
                eval_score: Some(42.0),
                ..Default::default()
            },
        ];
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("metrics.parquet");
        write_metrics(&path, &[("td3bc", &rows)]).unwrap();
        let f = std::fs::File::open(&path).unwrap();
        let batch = ParquetRecordBatchReaderBuilder::try_new(f).unwrap().build().unwrap().next().unwrap().unwrap();
        assert_eq!(batch.num_rows(), 2);
        let score =
            batch.column_by_name("eval/normalized_score").unwrap().as_any().downcast_ref::<Float64Array>().unwrap();
        assert!(score.is_null(0));
        assert_eq!(score.value(1), 42.0);
        let step = batch.column_by_name("step").unwrap().as_any().downcast_ref::<UInt64Array>().unwrap();
        assert_eq!(step.values().to_vec(), vec![100, 200]);
        let evals = read_evaluations(&path).unwrap();
        assert_eq!(evals, vec![Evaluation { step: 200, seconds: 3.0, normalized_score: 42.0, mean_return: None }]);
    }
}
