//! Datasets on disk: a directory with `manifest.json` and `data/part-NNNNN.parquet`.
pub mod record;
pub use record::{DatasetSpec, Dim, Episode, Source};
