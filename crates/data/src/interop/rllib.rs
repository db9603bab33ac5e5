//! Parquet for Ray RLlib's offline API (and anything reading plain Parquet: polars, DuckDB, pyarrow,
//! Spark). One row per transition with RLlib's column names: obs, actions, rewards, new_obs,
//! terminateds, truncateds, eps_id, t. Vectors are fixed-size lists of float32. No other columns are
//! written, since RLlib treats any extra column as model output; cassette's spec is in each file's
//! key-value metadata (`cassette.spec`). `out` is a folder of `part-NNNNN.parquet` files, which
//! `ray.data.read_parquet(out)` reads as one dataset.
use std::path::Path;
use std::sync::Arc;

use arrow_array::{ArrayRef, BooleanArray, Float32Array, Int64Array, RecordBatch};
use arrow_schema::{DataType, Field, Schema, SchemaRef};
use parquet::file::metadata::KeyValue;

use super::parquet_files::{RotatingWriter, fixed_list};
use super::{ExportOptions, ExportSummary, Format};
use crate::dataset::Dataset;
use crate::dataset::schema::{LIST_ITEM, META_SCHEMA_VERSION, META_SPEC, SCHEMA_VERSION};
use crate::error::{Error, Result};
use crate::output::{Kind, Staged};
use crate::record::{DatasetSpec, Episode};

pub const COLUMNS: [&str; 8] = ["obs", "actions", "rewards", "new_obs", "terminateds", "truncateds", "eps_id", "t"];

pub fn schema(spec: &DatasetSpec) -> SchemaRef {
    let list = |n: usize| DataType::FixedSizeList(Arc::new(Field::new(LIST_ITEM, DataType::Float32, false)), n as i32);
    let (od, ad) = (spec.obs_dim(), spec.act_dim());
    let types = [
        list(od),
        list(ad),
        DataType::Float32,
        list(od),
        DataType::Boolean,
        DataType::Boolean,
        DataType::Int64,
        DataType::Int64,
    ];
    Arc::new(Schema::new(COLUMNS.iter().zip(types).map(|(n, t)| Field::new(*n, t, false)).collect::<Vec<_>>()))
}

fn batch(schema: &SchemaRef, spec: &DatasetSpec, ep: &Episode, out: &Path) -> Result<RecordBatch> {
    let n = ep.len();
    let cols: Vec<ArrayRef> = vec![
        fixed_list(Float32Array::from(ep.observations.clone()), spec.obs_dim()),
        fixed_list(Float32Array::from(ep.actions.clone()), spec.act_dim()),
        Arc::new(Float32Array::from(ep.rewards.clone())),
        fixed_list(Float32Array::from(ep.next_observations.clone()), spec.obs_dim()),
        Arc::new(BooleanArray::from(ep.terminals.clone())),
        Arc::new(BooleanArray::from(ep.timeouts.clone())),
        Arc::new(Int64Array::from(vec![ep.episode_id as i64; n])),
        Arc::new(Int64Array::from((0..n as i64).collect::<Vec<_>>())),
    ];
    RecordBatch::try_new(schema.clone(), cols).map_err(|source| Error::Arrow { path: out.to_path_buf(), source })
}

pub fn export(dataset_dir: &Path, out: &Path, opts: &ExportOptions) -> Result<ExportSummary> {
    let ds = Dataset::open(dataset_dir)?;
    let spec = &ds.manifest.spec;
    let stage = Staged::begin(out, opts.force, Kind::RllibExport)?;
    let schema = schema(spec);
    let spec_json = serde_json::to_string(spec).map_err(|e| Error::json(out, e))?;
    let kv = vec![
        KeyValue::new(META_SCHEMA_VERSION.into(), SCHEMA_VERSION.to_string()),
        KeyValue::new(META_SPEC.into(), spec_json),
    ];
    let dir = stage.tmp().to_path_buf();
    let mut w =
        RotatingWriter::new(schema.clone(), opts.rows_per_file, kv, move |i| dir.join(format!("part-{i:05}.parquet")));
    let (mut episodes, mut transitions) = (0u64, 0u64);
    for ep in ds.episodes() {
        let ep = ep?;
        w.write(&batch(&schema, spec, &ep, out)?)?;
        episodes += 1;
        transitions += ep.len() as u64;
    }
    w.finish()?;
    if episodes == 0 {
        std::fs::create_dir_all(stage.tmp()).map_err(|e| Error::io(stage.tmp(), e))?;
    }
    let out = stage.commit()?;
    Ok(ExportSummary { format: Format::Rllib, bytes: super::disk_bytes(&out), out, episodes, transitions })
}
