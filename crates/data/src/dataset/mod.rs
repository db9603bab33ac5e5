//! Datasets on disk: a directory with `manifest.json` and `data/part-NNNNN.parquet`.
//!
//! Write: `DatasetWriter::create(dir, spec, WriteMode::New)?`, then `write_episode(&ep)?` per episode
//! (from any thread), then `finish(meta)? -> Manifest`. Read: `Dataset::open(dir)?.episodes()`, an
//! iterator of `Result<Episode>` holding one part at a time. Check: `inspect(dir)? -> InspectReport`.
pub mod action_coverage;
pub mod batch;
pub mod inspect;
pub mod limits;
pub mod manifest;
pub mod merge;
pub mod reader;
pub mod schema;
pub mod split;
pub mod stats;
pub mod synthetic;
pub mod writer;

pub use crate::output::WriteMode;
pub use crate::record::{DatasetSpec, Dim, Episode, Source};
pub use inspect::{InspectReport, Violation, inspect};
pub use manifest::{Manifest, ManifestMeta};
pub use reader::{Dataset, read_part};
pub use schema::{SCHEMA_VERSION, arrow_schema};
pub use writer::{DatasetWriter, ParquetOptions, PartSummary};
