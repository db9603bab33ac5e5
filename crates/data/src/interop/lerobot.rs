//! LeRobot v3.0 layout, for teams that train with LeRobot:
//! `meta/info.json` (codebase_version, fps, features, totals, path templates), `meta/stats.json`,
//! `meta/tasks.parquet`, `meta/episodes/chunk-000/file-000.parquet` (one row per episode with its row
//! range and file), and `data/chunk-XXX/file-YYY.parquet` holding many episodes with columns
//! observation.state, action, timestamp, frame_index, episode_index, index, task_index, next.reward,
//! next.done. Episodes are numbered 0.. in dataset order; cassette's id is kept in the episodes table
//! (`cassette_episode_id`). There are no videos.
use std::path::Path;
use std::sync::Arc;

use arrow_array::{ArrayRef, BooleanArray, Float32Array, Int64Array, ListArray, RecordBatch, StringArray};
use arrow_schema::{DataType, Field, Schema, SchemaRef};
use serde_json::{Value, json};

use super::parquet_files::{RotatingWriter, fixed_list, write_table};
use super::{ExportOptions, ExportSummary, Format};
use crate::dataset::Dataset;
use crate::dataset::schema::LIST_ITEM;
use crate::dataset::stats::VectorStats;
use crate::error::{Error, Result};
use crate::output::write_file;
use crate::output::{Kind, Staged};
use crate::record::{DatasetSpec, Episode};

pub const CODEBASE_VERSION: &str = "v3.0";
/// Files per chunk folder (LeRobot's default).
const CHUNKS_SIZE: usize = 1000;
pub const DATA_PATH: &str = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet";

/// `meta/tasks.parquet` as LeRobot writes it with pandas: the task string is the DataFrame's index
/// (LeRobot looks a frame's task up as `tasks.iloc[task_index].name`), so the schema carries the
/// pandas metadata that marks `task` as the index column.
fn tasks_table(task: &str, root: &Path) -> Result<RecordBatch> {
    let pandas = json!({
        "index_columns": ["task"],
        "column_indexes": [{"name": null, "field_name": null, "pandas_type": "unicode", "numpy_type": "object", "metadata": {"encoding": "UTF-8"}}],
        "columns": [
            {"name": "task_index", "field_name": "task_index", "pandas_type": "int64", "numpy_type": "int64", "metadata": null},
            {"name": "task", "field_name": "task", "pandas_type": "unicode", "numpy_type": "object", "metadata": null},
        ],
        "attributes": {},
        "creator": {"library": "cassette", "version": env!("CARGO_PKG_VERSION")},
        "pandas_version": "2.2.0",
    });
    let schema =
        Schema::new(vec![Field::new("task_index", DataType::Int64, false), Field::new("task", DataType::Utf8, false)])
            .with_metadata(
                [("pandas".to_string(), pandas.to_string())].into_iter().collect::<std::collections::HashMap<_, _>>(),
            );
    RecordBatch::try_new(
        Arc::new(schema),
        vec![Arc::new(Int64Array::from(vec![0i64])) as ArrayRef, Arc::new(StringArray::from(vec![task])) as ArrayRef],
    )
    .map_err(|source| Error::Arrow { path: root.join("meta/tasks.parquet"), source })
}

fn data_schema(spec: &DatasetSpec) -> SchemaRef {
    let list = |n: usize| DataType::FixedSizeList(Arc::new(Field::new(LIST_ITEM, DataType::Float32, false)), n as i32);
    let f = |n: &str, t| Field::new(n, t, false);
    Arc::new(Schema::new(vec![
        f("observation.state", list(spec.obs_dim())),
        f("action", list(spec.act_dim())),
        f("timestamp", DataType::Float32),
        f("frame_index", DataType::Int64),
        f("episode_index", DataType::Int64),
        f("index", DataType::Int64),
        f("task_index", DataType::Int64),
        f("next.reward", DataType::Float32),
        f("next.done", DataType::Boolean),
    ]))
}

fn data_batch(
    schema: &SchemaRef,
    spec: &DatasetSpec,
    ep: &Episode,
    episode_index: i64,
    first_index: i64,
    out: &Path,
) -> Result<RecordBatch> {
    let n = ep.len() as i64;
    let done: Vec<bool> = ep.terminals.iter().zip(&ep.timeouts).map(|(a, b)| *a || *b).collect();
    let cols: Vec<ArrayRef> = vec![
        fixed_list(Float32Array::from(ep.observations.clone()), spec.obs_dim()),
        fixed_list(Float32Array::from(ep.actions.clone()), spec.act_dim()),
        Arc::new(Float32Array::from((0..n).map(|t| t as f32 / spec.control_hz as f32).collect::<Vec<_>>())),
        Arc::new(Int64Array::from((0..n).collect::<Vec<_>>())),
        Arc::new(Int64Array::from(vec![episode_index; n as usize])),
        Arc::new(Int64Array::from((first_index..first_index + n).collect::<Vec<_>>())),
        Arc::new(Int64Array::from(vec![0i64; n as usize])),
        Arc::new(Float32Array::from(ep.rewards.clone())),
        Arc::new(BooleanArray::from(done)),
    ];
    RecordBatch::try_new(schema.clone(), cols).map_err(|source| Error::Arrow { path: out.join("data"), source })
}

/// One row of meta/episodes.
struct EpisodeRow {
    index: i64,
    cassette_id: u64,
    length: i64,
    chunk: i64,
    file: i64,
    from: i64,
}

fn feature(dtype: &str, names: Option<Vec<String>>, width: usize) -> Value {
    json!({ "dtype": dtype, "shape": [width], "names": names })
}

fn vector_stats(v: &VectorStats, count: u64) -> Value {
    json!({ "min": v.min, "max": v.max, "mean": v.mean, "std": v.std, "count": [count] })
}

pub fn export(dataset_dir: &Path, out: &Path, opts: &ExportOptions) -> Result<ExportSummary> {
    let ds = Dataset::open(dataset_dir)?;
    let spec = &ds.manifest.spec;
    let stage = Staged::begin(out, opts.force, Kind::LeRobotExport)?;
    let root = stage.tmp().to_path_buf();
    let schema = data_schema(spec);
    let dir = root.clone();
    let mut w = RotatingWriter::new(schema.clone(), opts.rows_per_file, Vec::new(), move |i| {
        dir.join(format!("data/chunk-{:03}/file-{:03}.parquet", i / CHUNKS_SIZE, i % CHUNKS_SIZE))
    });
    let mut rows: Vec<EpisodeRow> = Vec::new();
    let mut index = 0i64;
    for ep in ds.episodes() {
        let ep = ep?;
        let e = rows.len() as i64;
        w.write(&data_batch(&schema, spec, &ep, e, index, out)?)?;
        let f = w.file_index();
        rows.push(EpisodeRow {
            index: e,
            cassette_id: ep.episode_id,
            length: ep.len() as i64,
            chunk: (f / CHUNKS_SIZE) as i64,
            file: (f % CHUNKS_SIZE) as i64,
            from: index,
        });
        index += ep.len() as i64;
    }
    w.finish()?;
    write_episodes_table(&root, &rows, &opts.task)?;
    write_table(&root.join("meta/tasks.parquet"), &tasks_table(&opts.task, &root)?)?;

    let names = |dims: &[crate::dataset::Dim]| Some(dims.iter().map(|d| d.name.clone()).collect());
    let info = json!({
        "codebase_version": CODEBASE_VERSION,
        "robot_type": "cassie",
        "total_episodes": rows.len(),
        "total_frames": index,
        "total_tasks": 1,
        "chunks_size": CHUNKS_SIZE,
        "data_files_size_in_mb": 100,
        "video_files_size_in_mb": 500,
        "fps": spec.control_hz,
        "splits": { "train": format!("0:{}", rows.len()) },
        "data_path": DATA_PATH,
        "video_path": null,
        "features": {
            "observation.state": feature("float32", names(&spec.observations), spec.obs_dim()),
            "action": feature("float32", names(&spec.actions), spec.act_dim()),
            "timestamp": feature("float32", None, 1),
            "frame_index": feature("int64", None, 1),
            "episode_index": feature("int64", None, 1),
            "index": feature("int64", None, 1),
            "task_index": feature("int64", None, 1),
            "next.reward": feature("float32", None, 1),
            "next.done": feature("bool", None, 1),
        },
        "cassette": { "name": ds.manifest.name, "observation_layout": spec.observation_layout },
    });
    let st = &ds.manifest.stats;
    let n = index as u64;
    let r = &st.rewards;
    let stats = json!({
        "observation.state": vector_stats(&st.observations, n),
        "action": vector_stats(&st.actions, n),
        "next.reward": { "min": [r.min], "max": [r.max], "mean": [r.mean], "std": [r.std], "count": [n] },
    });
    for (name, v) in [("info.json", &info), ("stats.json", &stats)] {
        let p = root.join("meta").join(name);
        let text = serde_json::to_string_pretty(v).map_err(|e| Error::json(&p, e))?;
        std::fs::create_dir_all(root.join("meta")).map_err(|e| Error::io(&p, e))?;
        write_file(&p, text.as_bytes())?;
    }
    let out = stage.commit()?;
    Ok(ExportSummary {
        format: Format::Lerobot,
        bytes: super::disk_bytes(&out),
        out,
        episodes: rows.len() as u64,
        transitions: n,
    })
}

fn write_episodes_table(root: &Path, rows: &[EpisodeRow], task: &str) -> Result<()> {
    let path = root.join("meta/episodes/chunk-000/file-000.parquet");
    let col =
        |f: fn(&EpisodeRow) -> i64| Arc::new(Int64Array::from(rows.iter().map(f).collect::<Vec<_>>())) as ArrayRef;
    let tasks = {
        let values = StringArray::from(vec![task; rows.len()]);
        let offsets = arrow_buffer::OffsetBuffer::from_lengths(vec![1; rows.len()]);
        Arc::new(ListArray::new(Arc::new(Field::new(LIST_ITEM, DataType::Utf8, true)), offsets, Arc::new(values), None))
            as ArrayRef
    };
    let batch = RecordBatch::try_from_iter([
        ("episode_index", col(|r| r.index)),
        ("tasks", tasks),
        ("length", col(|r| r.length)),
        ("data/chunk_index", col(|r| r.chunk)),
        ("data/file_index", col(|r| r.file)),
        ("dataset_from_index", col(|r| r.from)),
        ("dataset_to_index", col(|r| r.from + r.length)),
        ("meta/episodes/chunk_index", col(|_| 0)),
        ("meta/episodes/file_index", col(|_| 0)),
        (
            "cassette_episode_id",
            Arc::new(Int64Array::from(rows.iter().map(|r| r.cassette_id as i64).collect::<Vec<_>>())) as ArrayRef,
        ),
    ])
    .map_err(|source| Error::Arrow { path: path.clone(), source })?;
    write_table(&path, &batch)
}
