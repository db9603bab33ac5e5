//! Parquet output for the RLlib and LeRobot exports: record batches appended to a sequence of files,
//! a new file every `rows_per_file` rows (an episode is never split across files), row groups of at
//! most 64Ki rows so memory stays bounded.
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow_array::{Array, ArrayRef, FixedSizeListArray, RecordBatch};
use arrow_schema::{Field, SchemaRef};
use parquet::arrow::ArrowWriter;
use parquet::basic::{Compression, ZstdLevel};
use parquet::file::metadata::KeyValue;
use parquet::file::properties::WriterProperties;

use crate::dataset::schema::LIST_ITEM;
use crate::error::{Error, IoContext, Result};

pub(crate) struct RotatingWriter {
    schema: SchemaRef,
    props: WriterProperties,
    name: Box<dyn Fn(usize) -> PathBuf>,
    rows_per_file: usize,
    current: Option<(ArrowWriter<BufWriter<File>>, PathBuf)>,
    rows_in_file: usize,
    /// (path, rows) of every file started.
    pub files: Vec<(PathBuf, usize)>,
}

impl RotatingWriter {
    /// `name(i)` is the path of file `i`; `kv` goes into every file's key-value metadata.
    pub fn new(
        schema: SchemaRef,
        rows_per_file: usize,
        kv: Vec<KeyValue>,
        name: impl Fn(usize) -> PathBuf + 'static,
    ) -> Self {
        let props = WriterProperties::builder()
            .set_compression(Compression::ZSTD(ZstdLevel::try_new(3).unwrap_or_default()))
            .set_max_row_group_row_count(Some(64 * 1024))
            .set_dictionary_enabled(false)
            .set_key_value_metadata(Some(kv))
            .build();
        RotatingWriter {
            schema,
            props,
            name: Box::new(name),
            rows_per_file,
            current: None,
            rows_in_file: 0,
            files: Vec::new(),
        }
    }

    /// Index of the file the last batch went to.
    pub fn file_index(&self) -> usize {
        self.files.len().saturating_sub(1)
    }

    pub fn write(&mut self, batch: &RecordBatch) -> Result<()> {
        let rows = batch.num_rows();
        if self.current.is_some() && self.rows_in_file > 0 && self.rows_in_file + rows > self.rows_per_file {
            self.close_current()?;
        }
        if self.current.is_none() {
            let path = (self.name)(self.files.len());
            if let Some(dir) = path.parent() {
                std::fs::create_dir_all(dir).at(dir)?;
            }
            let f = File::create(&path).at(&path)?;
            let w = ArrowWriter::try_new(BufWriter::new(f), self.schema.clone(), Some(self.props.clone()))
                .map_err(|source| Error::Parquet { path: path.clone(), source })?;
            self.files.push((path.clone(), 0));
            self.current = Some((w, path));
            self.rows_in_file = 0;
        }
        if let Some((w, path)) = self.current.as_mut() {
            w.write(batch).map_err(|source| Error::Parquet { path: path.clone(), source })?;
        }
        self.rows_in_file += rows;
        if let Some(last) = self.files.last_mut() {
            last.1 += rows;
        }
        Ok(())
    }

    fn close_current(&mut self) -> Result<()> {
        if let Some((w, path)) = self.current.take() {
            w.close().map_err(|source| Error::Parquet { path: path.clone(), source })?;
        }
        Ok(())
    }

    pub fn finish(mut self) -> Result<Vec<(PathBuf, usize)>> {
        self.close_current()?;
        Ok(self.files)
    }
}

/// A fixed-size list column from flat values.
pub(crate) fn fixed_list<T: Array + 'static>(values: T, size: usize) -> ArrayRef {
    let item = Arc::new(Field::new(LIST_ITEM, values.data_type().clone(), false));
    Arc::new(FixedSizeListArray::new(item, size as i32, Arc::new(values), None))
}

/// Writes one small table (LeRobot's meta parquet files) in one go.
pub(crate) fn write_table(path: &Path, batch: &RecordBatch) -> Result<()> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).at(dir)?;
    }
    let f = File::create(path).at(path)?;
    let pq = |source| Error::Parquet { path: path.to_path_buf(), source };
    let mut w = ArrowWriter::try_new(BufWriter::new(f), batch.schema(), None).map_err(pq)?;
    w.write(batch).map_err(pq)?;
    w.close().map_err(pq)?;
    Ok(())
}
