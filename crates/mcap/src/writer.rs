//! Writing ROS 2-style MCAP logs: profile "ros2", message encoding "cdr", schema encoding
//! "ros2msg", zstd chunks. The file is written beside its destination under a temporary name
//! and renamed by [`LogWriter::finish`], so a crash or an error never leaves a half-written log
//! at `path`. A failed write poisons the writer: later calls return the first error.
//!
//! Memory: one chunk (`chunk_size`, default 4 MiB uncompressed) plus the indexes.
use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use super::encode::RosMessage;
use super::schemas;
use crate::error::{Error, IoContext, Result, describe};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Compression {
    None,
    Zstd,
    Lz4,
}

#[derive(Debug, Clone)]
pub struct LogWriterOptions {
    compression: Compression,
    chunk_size: u64,
}

impl Default for LogWriterOptions {
    fn default() -> Self {
        LogWriterOptions { compression: Compression::Zstd, chunk_size: 4 << 20 }
    }
}

impl LogWriterOptions {
    pub fn new() -> Self {
        Self::default()
    }
    pub fn compression(mut self, c: Compression) -> Self {
        self.compression = c;
        self
    }
    /// Uncompressed bytes per chunk.
    pub fn chunk_size(mut self, bytes: u64) -> Self {
        self.chunk_size = bytes.max(1024);
        self
    }
    pub fn create(self, path: impl AsRef<Path>) -> Result<LogWriter> {
        LogWriter::create_with(path.as_ref(), self)
    }
}

/// What [`LogWriter::finish`] wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct WriteSummary {
    pub path: PathBuf,
    pub messages: u64,
    /// File size.
    pub bytes: u64,
    /// Messages per topic.
    pub topics: BTreeMap<String, u64>,
}

struct Topic {
    channel: u16,
    type_name: String,
    sequence: u32,
}

pub struct LogWriter {
    path: PathBuf,
    tmp: PathBuf,
    out: Option<mcap::Writer<BufWriter<File>>>,
    extra_types: HashMap<String, String>,
    schemas: HashMap<String, u16>,
    topics: HashMap<String, Topic>,
    counts: BTreeMap<String, u64>,
    messages: u64,
    failed: Option<String>,
}

impl LogWriter {
    /// A writer with the default options (zstd, 4 MiB chunks).
    pub fn create(path: impl AsRef<Path>) -> Result<LogWriter> {
        Self::create_with(path.as_ref(), LogWriterOptions::default())
    }

    fn create_with(path: &Path, opts: LogWriterOptions) -> Result<LogWriter> {
        let name = path.file_name().ok_or_else(|| Error::invalid(path, "path", "names a directory, not a file"))?;
        let mut hidden = std::ffi::OsString::from(".");
        hidden.push(name);
        hidden.push(".partial");
        let tmp = path.with_file_name(hidden);
        let file = File::create(&tmp).at(&tmp)?;
        let compression = match opts.compression {
            Compression::None => None,
            Compression::Zstd => Some(mcap::Compression::Zstd),
            Compression::Lz4 => Some(mcap::Compression::Lz4),
        };
        let out = mcap::WriteOptions::new()
            .profile("ros2")
            .library(format!("cassette {}", crate::VERSION))
            .compression(compression)
            .chunk_size(Some(opts.chunk_size))
            .create(BufWriter::new(file))
            .map_err(|e| Error::Mcap {
                path: path.to_path_buf(),
                reason: format!("cannot start the log: {}", describe(&e)),
            })?;
        Ok(LogWriter {
            path: path.to_path_buf(),
            tmp,
            out: Some(out),
            extra_types: HashMap::new(),
            schemas: HashMap::new(),
            topics: HashMap::new(),
            counts: BTreeMap::new(),
            messages: 0,
            failed: None,
        })
    }

    /// Registers the full "ros2msg" text of a type that [`schemas::ros2msg`] does not know.
    pub fn add_type(&mut self, type_name: &str, ros2msg: &str) {
        self.extra_types.insert(type_name.to_string(), ros2msg.to_string());
    }

    /// Writes one CDR payload on `topic`, declaring its channel and schema on first use.
    pub fn write(&mut self, topic: &str, type_name: &str, log_time_ns: u64, cdr: &[u8]) -> Result<()> {
        if let Some(e) = &self.failed {
            return Err(self.err(format!("an earlier write failed ({e}); the log is abandoned")));
        }
        let r = self.write_inner(topic, type_name, log_time_ns, cdr);
        if let Err(Error::Mcap { reason, .. }) = &r {
            self.failed = Some(reason.clone());
        }
        r
    }

    /// Encodes and writes a message cassette knows.
    pub fn write_msg<M: RosMessage>(&mut self, topic: &str, log_time_ns: u64, msg: &M) -> Result<()> {
        self.write(topic, M::TYPE, log_time_ns, &msg.to_cdr())
    }

    fn err(&self, reason: String) -> Error {
        Error::Mcap { path: self.path.clone(), reason }
    }

    fn write_inner(&mut self, topic: &str, type_name: &str, log_time_ns: u64, cdr: &[u8]) -> Result<()> {
        if !self.topics.contains_key(topic) {
            let channel = self.declare(topic, type_name)?;
            self.topics.insert(topic.to_string(), Topic { channel, type_name: type_name.to_string(), sequence: 0 });
        }
        let t = self.topics.get_mut(topic).expect("declared above");
        if t.type_name != type_name {
            let reason = format!("topic {topic} carries {}, not {type_name}; use one type per topic", t.type_name);
            return Err(Error::invalid(&self.path, topic, reason));
        }
        let header = mcap::records::MessageHeader {
            channel_id: t.channel,
            sequence: t.sequence,
            log_time: log_time_ns,
            publish_time: log_time_ns,
        };
        t.sequence = t.sequence.wrapping_add(1);
        let out = self.out.as_mut().expect("writer present until finish");
        out.write_to_known_channel(&header, cdr).map_err(|e| Error::Mcap {
            path: self.path.clone(),
            reason: format!("writing {topic}: {}", describe(&e)),
        })?;
        *self.counts.entry(topic.to_string()).or_default() += 1;
        self.messages += 1;
        Ok(())
    }

    fn declare(&mut self, topic: &str, type_name: &str) -> Result<u16> {
        let schema = match self.schemas.get(type_name) {
            Some(id) => *id,
            None => {
                let text =
                    self.extra_types.get(type_name).cloned().or_else(|| schemas::ros2msg(type_name)).ok_or_else(
                        || {
                            Error::invalid(
                                &self.path,
                                topic,
                                format!("no message definition for {type_name}; register it with LogWriter::add_type"),
                            )
                        },
                    )?;
                let out = self.out.as_mut().expect("writer present until finish");
                let id = out.add_schema(type_name, "ros2msg", text.as_bytes()).map_err(|e| Error::Mcap {
                    path: self.path.clone(),
                    reason: format!("schema {type_name}: {}", describe(&e)),
                })?;
                self.schemas.insert(type_name.to_string(), id);
                id
            }
        };
        let out = self.out.as_mut().expect("writer present until finish");
        out.add_channel(schema, topic, "cdr", &BTreeMap::new())
            .map_err(|e| Error::Mcap { path: self.path.clone(), reason: format!("channel {topic}: {}", describe(&e)) })
    }

    /// Writes a metadata record (a named string map, e.g. the run's settings).
    pub fn write_metadata(&mut self, name: &str, entries: BTreeMap<String, String>) -> Result<()> {
        if let Some(e) = &self.failed {
            return Err(self.err(format!("an earlier write failed ({e}); the log is abandoned")));
        }
        let out = self.out.as_mut().expect("writer present until finish");
        let record = mcap::records::Metadata { name: name.to_string(), metadata: entries };
        out.write_metadata(&record)
            .map_err(|e| Error::Mcap { path: self.path.clone(), reason: format!("metadata {name}: {}", describe(&e)) })
    }

    /// Writes the summary and footer, syncs, and renames the file into place.
    pub fn finish(mut self) -> Result<WriteSummary> {
        if let Some(e) = self.failed.take() {
            return Err(self.err(format!("not finished: an earlier write failed ({e})")));
        }
        let out = self.out.take().expect("writer present until finish");
        let r = self.close(out);
        if r.is_err() {
            let _ = std::fs::remove_file(&self.tmp);
        }
        r
    }

    fn close(&mut self, mut out: mcap::Writer<BufWriter<File>>) -> Result<WriteSummary> {
        out.finish().map_err(|e| self.err(format!("finishing the log: {}", describe(&e))))?;
        let file = out.into_inner().into_inner().map_err(|e| Error::io(&self.tmp, e.into_error()))?;
        file.sync_all().at(&self.tmp)?;
        let bytes = file.metadata().at(&self.tmp)?.len();
        drop(file);
        std::fs::rename(&self.tmp, &self.path).at(&self.path)?;
        Ok(WriteSummary {
            path: self.path.clone(),
            messages: self.messages,
            bytes,
            topics: std::mem::take(&mut self.counts),
        })
    }
}

impl Drop for LogWriter {
    /// An unfinished log is removed rather than left half-written.
    fn drop(&mut self) {
        if let Some(out) = self.out.take() {
            drop(out);
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}
