//! Reading MCAP logs: [`LogReader`] streams the data section record by record from the file
//! (memory holds one chunk at a time, whatever the file size), in file order. The summary, when
//! the file has one, gives the channels and counts up front and is checked against what the
//! stream held at the end, so nothing is dropped silently. [`LogReader::info`] answers from the
//! summary when it is intact (its CRC holds) and complete (statistics, every channel, and an index
//! entry for every attachment and metadata record); otherwise it scans the data section.
//!
//! Bad input never panics. By default the first problem is an [`Error`] naming the file, the
//! topic, the message and the reason. With [`ReadOptions::skip_bad`], a corrupt chunk, an
//! undecodable message or an unsupported channel is skipped and counted in [`ReadSummary`], and a
//! truncated file ends the stream with the reason recorded there.
use std::collections::{BTreeMap, BTreeSet, HashMap, VecDeque};
use std::fs::File;
use std::io::{BufReader, Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use mcap::records::{Record, op};
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};

use super::decoder::{ChannelError, MessageDecoder};
use super::value::Value;
use crate::error::{Error, IoContext, Result};

/// A channel with its schema, as the file declares them.
#[derive(Debug, Clone, PartialEq)]
pub struct ChannelInfo {
    pub id: u16,
    pub topic: String,
    pub message_encoding: String,
    /// Schema name (the message type, `pkg/msg/Type`); empty without a schema.
    pub schema_name: String,
    pub schema_encoding: String,
    pub schema_data: Arc<[u8]>,
}

/// One message as stored.
#[derive(Debug, Clone)]
pub struct LogMessage {
    pub channel: Arc<ChannelInfo>,
    /// 0-based position among this topic's messages in the file.
    pub index: u64,
    pub sequence: u32,
    pub log_time_ns: u64,
    pub publish_time_ns: u64,
    pub data: Vec<u8>,
}

#[derive(Debug, Clone, Default)]
pub struct ReadOptions {
    skip_bad: bool,
}

impl ReadOptions {
    pub fn new() -> Self {
        Self::default()
    }
    /// Skip and count bad chunks, undecodable messages and unsupported channels instead of
    /// failing; a truncated file then ends the stream early (see [`ReadSummary::truncated`]).
    pub fn skip_bad(mut self, yes: bool) -> Self {
        self.skip_bad = yes;
        self
    }
    pub fn open(self, path: impl AsRef<Path>) -> Result<LogReader> {
        LogReader::open_with(path.as_ref(), self)
    }
}

/// Per-topic line of [`LogInfo`].
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct TopicInfo {
    pub topic: String,
    pub message_type: String,
    pub schema_encoding: String,
    pub message_encoding: String,
    pub messages: u64,
    /// Why cassette cannot decode this topic, if it cannot.
    pub unsupported: Option<String>,
    /// The field paths a recipe can name, as `path: type` (from the schema; empty for JSON and
    /// for a topic cassette cannot decode).
    pub fields: Vec<String>,
}

/// An attachment record, as its index (or the record itself) describes it.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct AttachmentInfo {
    pub name: String,
    pub media_type: String,
    pub log_time_ns: u64,
    pub create_time_ns: u64,
    pub bytes: u64,
}

/// What a log holds, from its summary (or from a scan when the summary is missing, damaged or
/// lacks what is needed).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct LogInfo {
    pub profile: String,
    pub library: String,
    /// Whether the file has a summary section that reads whole and passes its CRC.
    pub has_summary: bool,
    /// Whether the data section was read to answer (the summary could not).
    pub scanned: bool,
    pub messages: u64,
    pub start_ns: u64,
    pub end_ns: u64,
    pub topics: Vec<TopicInfo>,
    pub attachments: Vec<AttachmentInfo>,
    /// Names of the metadata records, in file order (read one with [`LogReader::metadata`]).
    pub metadata: Vec<String>,
    /// For a scanned file that ended early: why.
    pub truncated: Option<String>,
    /// For a scanned file: chunks that could not be read (bad CRC, bad compression) and were
    /// skipped, and the first reason.
    pub bad_chunks: u64,
    pub first_problem: Option<String>,
}

impl LogInfo {
    /// Why the file is damaged (truncated, or chunks unreadable), if it is.
    pub fn damage(&self) -> Option<String> {
        match (&self.truncated, self.bad_chunks) {
            (Some(why), _) => Some(why.clone()),
            (None, 0) => None,
            (None, n) => Some(format!(
                "{n} chunk(s) could not be read; the file is corrupt (first: {})",
                self.first_problem.as_deref().unwrap_or("?")
            )),
        }
    }
}

/// What a pass over the messages read and skipped.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ReadSummary {
    pub messages: u64,
    pub bytes: u64,
    /// Messages skipped (bad chunk, failed decode, unsupported channel).
    pub skipped: u64,
    pub bad_chunks: u64,
    /// Why the stream ended before the end of the data section.
    pub truncated: Option<String>,
    /// Per topic: (read, skipped).
    pub topics: BTreeMap<String, (u64, u64)>,
    /// The first reasons for skips, one line each (at most [`MAX_PROBLEMS`]).
    pub problems: Vec<String>,
}

pub const MAX_PROBLEMS: usize = 20;

/// Largest uncompressed chunk read (MCAP writers use chunks of a few MiB).
pub const MAX_CHUNK_BYTES: u64 = 256 << 20;

/// Reads messages from one MCAP file. See the module docs.
pub struct LogReader {
    path: PathBuf,
    opts: ReadOptions,
    profile: String,
    library: String,
    summary: Option<SummaryRecords>,
    /// Whether the summary listed every channel with its schema, so `channels` is complete.
    knows_all_channels: bool,
    file: BufReader<File>,
    linear: LinearReader,
    /// Reused copy of the current record (the linear reader lends it only until the next event).
    scratch: Vec<u8>,
    schemas: HashMap<u16, (String, String, Arc<[u8]>)>,
    channels: HashMap<u16, Arc<ChannelInfo>>,
    decoders: HashMap<u16, std::result::Result<MessageDecoder, ChannelError>>,
    /// Per channel: messages seen so far (the next message's index).
    seen: HashMap<u16, u64>,
    pending: VecDeque<LogMessage>,
    /// Attachment and metadata records met in the data section so far.
    attachments: Vec<AttachmentInfo>,
    metadata_names: Vec<String>,
    stats: ReadSummary,
    read_bytes: u64,
    done: bool,
}

type SchemaParts = (String, String, Arc<[u8]>);

/// The summary section's records as stored. Channels stay raw: a summary may repeat channels
/// without the schemas they name.
#[derive(Debug, Default)]
struct SummaryRecords {
    schemas: HashMap<u16, SchemaParts>,
    channels: BTreeMap<u16, mcap::records::Channel>,
    stats: Option<mcap::records::Statistics>,
    attachment_indexes: Vec<mcap::records::AttachmentIndex>,
    metadata_indexes: Vec<mcap::records::MetadataIndex>,
}

impl SummaryRecords {
    /// The statistics, when they agree with the summary's other records so that the summary
    /// alone answers [`LogReader::info`]: every channel, attachment and metadata record is listed.
    fn complete_stats(&self) -> Option<&mcap::records::Statistics> {
        let st = self.stats.as_ref()?;
        let counted: u64 = st.channel_message_counts.values().sum();
        // Some writers count only the channels that carry messages, so more may be listed.
        let channels_listed = self.channels.len() as u64 >= u64::from(st.channel_count)
            && st.channel_message_counts.iter().all(|(id, n)| *n == 0 || self.channels.contains_key(id));
        let consistent = counted == st.message_count
            && channels_listed
            && self.attachment_indexes.len() as u64 == u64::from(st.attachment_count)
            && self.indexes_all_metadata();
        consistent.then_some(st)
    }

    /// Whether the metadata index lists every metadata record of the file.
    fn indexes_all_metadata(&self) -> bool {
        self.stats.as_ref().is_some_and(|st| self.metadata_indexes.len() as u64 == u64::from(st.metadata_count))
    }
}

/// Reads the header record right after the magic: (profile, library).
fn read_header(path: &Path, file: &mut File) -> Result<(String, String)> {
    let mut head = [0u8; 17];
    file.read_exact(&mut head).map_err(|_| mcap_err(path, "shorter than an MCAP header; not an MCAP file"))?;
    if &head[..8] != mcap::MAGIC {
        return Err(mcap_err(path, "does not start with the MCAP magic bytes; not an MCAP file"));
    }
    let len = u64::from_le_bytes(head[9..17].try_into().expect("8 bytes"));
    if head[8] != op::HEADER || len > 1 << 20 {
        return Err(mcap_err(path, "the first record is not an MCAP header"));
    }
    let mut body = vec![0u8; len as usize];
    file.read_exact(&mut body).map_err(|_| mcap_err(path, "the file ends inside its header record (truncated)"))?;
    match mcap::parse_record(op::HEADER, &body) {
        Ok(Record::Header(h)) => Ok((h.profile, h.library)),
        _ => Err(mcap_err(path, "the header record is malformed")),
    }
}

fn mcap_err(path: &Path, reason: impl Into<String>) -> Error {
    Error::Mcap { path: path.to_path_buf(), reason: reason.into() }
}

/// Damage `ReadOptions::skip_bad` would step over.
fn damaged(path: &Path, reason: String) -> Error {
    Error::Damaged { path: path.to_path_buf(), reason }
}

/// Footer record (opcode, length, 20-byte body) and the closing magic.
const FOOTER_AND_MAGIC: u64 = 9 + 20 + 8;

/// The summary section, or None when the file has none or it cannot be trusted (the file is
/// truncated, the footer is damaged, the CRC fails, a record is malformed): the data section is
/// then scanned instead.
fn read_summary(file: &mut File, size: u64) -> Option<SummaryRecords> {
    let footer_start = size.checked_sub(FOOTER_AND_MAGIC)?;
    let mut tail = [0u8; FOOTER_AND_MAGIC as usize];
    file.seek(SeekFrom::Start(footer_start)).ok()?;
    file.read_exact(&mut tail).ok()?;
    if tail[0] != op::FOOTER || &tail[29..] != mcap::MAGIC {
        return None;
    }
    let word = |at: usize| u64::from_le_bytes(tail[at..at + 8].try_into().expect("8 bytes"));
    let (summary_start, crc) = (word(9), u32::from_le_bytes(tail[25..29].try_into().expect("4 bytes")));
    // The summary lies between the header (at least 8 + 9 + 8 bytes in) and the footer.
    if summary_start < 25 || summary_start >= footer_start || footer_start - summary_start > MAX_CHUNK_BYTES {
        return None;
    }
    let mut section = vec![0u8; (footer_start - summary_start) as usize];
    file.seek(SeekFrom::Start(summary_start)).ok()?;
    file.read_exact(&mut section).ok()?;
    // The CRC covers the summary and the footer up to the CRC itself; 0 means none was written.
    if crc != 0 {
        let mut hasher = crc32fast::Hasher::new();
        hasher.update(&section);
        hasher.update(&tail[..25]);
        if hasher.finalize() != crc {
            return None;
        }
    }
    let mut out = SummaryRecords::default();
    let mut rest = &section[..];
    while !rest.is_empty() {
        let (head, body) = rest.split_first_chunk::<9>()?;
        let len = usize::try_from(u64::from_le_bytes(head[1..9].try_into().expect("8 bytes"))).ok()?;
        let data = body.get(..len)?;
        rest = &body[len..];
        match head[0] {
            op::SCHEMA | op::CHANNEL | op::STATISTICS | op::ATTACHMENT_INDEX | op::METADATA_INDEX => {}
            // Chunk indexes and summary offsets: not needed to answer.
            _ => continue,
        }
        match mcap::parse_record(head[0], data).ok()? {
            // A schema with id 0 is invalid and ignored, as the specification says.
            Record::Schema { header, data } if header.id != 0 => {
                out.schemas.insert(header.id, (header.name, header.encoding, Arc::from(&*data)));
            }
            Record::Channel(ch) => {
                out.channels.insert(ch.id, ch);
            }
            Record::Statistics(st) => out.stats = Some(st),
            Record::AttachmentIndex(ix) => out.attachment_indexes.push(ix),
            Record::MetadataIndex(ix) => out.metadata_indexes.push(ix),
            _ => {}
        }
    }
    Some(out)
}

/// A channel with its schema looked up among `schemas`; None when the schema is not there.
fn channel_info(ch: &mcap::records::Channel, schemas: &HashMap<u16, SchemaParts>) -> Option<ChannelInfo> {
    let (name, enc, data) = match ch.schema_id {
        0 => (String::new(), String::new(), Arc::from(&[][..])),
        id => schemas.get(&id)?.clone(),
    };
    Some(ChannelInfo {
        id: ch.id,
        topic: ch.topic.clone(),
        message_encoding: ch.message_encoding.clone(),
        schema_name: name,
        schema_encoding: enc,
        schema_data: data,
    })
}

/// One line per channel, ordered by topic then channel id.
fn topic_list<'a>(channels: impl Iterator<Item = &'a Arc<ChannelInfo>>, counts: &BTreeMap<u16, u64>) -> Vec<TopicInfo> {
    let mut lines: Vec<(u16, TopicInfo)> = channels
        .map(|ch| {
            let dec = decoder_for(ch);
            let line = TopicInfo {
                topic: ch.topic.clone(),
                message_type: ch.schema_name.clone(),
                schema_encoding: ch.schema_encoding.clone(),
                message_encoding: ch.message_encoding.clone(),
                messages: counts.get(&ch.id).copied().unwrap_or(0),
                unsupported: dec.as_ref().err().map(describe),
                fields: dec.as_ref().map(MessageDecoder::field_paths).unwrap_or_default(),
            };
            (ch.id, line)
        })
        .collect();
    lines.sort_by(|(a, x), (b, y)| (&x.topic, a).cmp(&(&y.topic, b)));
    lines.into_iter().map(|(_, line)| line).collect()
}

/// The fixed fields of an attachment record, parsed with every length checked (the data and CRC
/// that follow are not needed).
fn attachment_info(body: &[u8]) -> Option<AttachmentInfo> {
    let mut at = 0usize;
    let mut take = |n: usize| {
        let part = body.get(at..at.checked_add(n)?)?;
        at += n;
        Some(part)
    };
    let u64_at = |b: &[u8]| u64::from_le_bytes(b.try_into().expect("8 bytes"));
    let log_time_ns = u64_at(take(8)?);
    let create_time_ns = u64_at(take(8)?);
    let mut string = || {
        let len = u32::from_le_bytes(take(4)?.try_into().expect("4 bytes"));
        String::from_utf8(take(len as usize)?.to_vec()).ok()
    };
    let (name, media_type) = (string()?, string()?);
    let bytes = u64_at(take(8)?);
    Some(AttachmentInfo { name, media_type, log_time_ns, create_time_ns, bytes })
}

impl LogReader {
    pub fn open(path: impl AsRef<Path>) -> Result<LogReader> {
        Self::open_with(path.as_ref(), ReadOptions::default())
    }

    fn open_with(path: &Path, opts: ReadOptions) -> Result<LogReader> {
        let mut file = File::open(path).at(path)?;
        let size = file.metadata().at(path)?.len();
        let (profile, library) = read_header(path, &mut file)?;
        let summary = read_summary(&mut file, size);
        let file = File::open(path).at(path)?;
        // No record can be longer than the file: this stops a corrupt length from reserving memory.
        let limit = usize::try_from(size).unwrap_or(usize::MAX);
        let linear = LinearReader::new_with_options(
            LinearReaderOptions::default().with_emit_chunks(true).with_record_length_limit(limit),
        );
        let mut r = LogReader {
            path: path.to_path_buf(),
            opts,
            profile,
            library,
            summary: None,
            knows_all_channels: false,
            file: BufReader::with_capacity(1 << 16, file),
            linear,
            scratch: Vec::new(),
            schemas: HashMap::new(),
            channels: HashMap::new(),
            decoders: HashMap::new(),
            seen: HashMap::new(),
            pending: VecDeque::new(),
            attachments: Vec::new(),
            metadata_names: Vec::new(),
            stats: ReadSummary::default(),
            read_bytes: 0,
            done: false,
        };
        if let Some(s) = summary {
            // A channel whose schema the summary does not repeat is learnt from the data section.
            let known: Vec<ChannelInfo> = s.channels.values().filter_map(|ch| channel_info(ch, &s.schemas)).collect();
            r.knows_all_channels = known.len() == s.channels.len() && s.complete_stats().is_some();
            r.channels.extend(known.into_iter().map(|ch| (ch.id, Arc::new(ch))));
            r.summary = Some(s);
        }
        Ok(r)
    }

    pub fn path(&self) -> &Path {
        &self.path
    }
    pub fn profile(&self) -> &str {
        &self.profile
    }
    pub fn has_summary(&self) -> bool {
        self.summary.is_some()
    }
    /// Channels known so far (all of them when [`knows_all_channels`](Self::knows_all_channels)).
    pub fn channels(&self) -> impl Iterator<Item = &Arc<ChannelInfo>> {
        self.channels.values()
    }
    /// Whether [`channels`](Self::channels) lists every channel of the file before any message
    /// is read: the summary repeats them all, with their schemas, and its statistics agree.
    pub fn knows_all_channels(&self) -> bool {
        self.knows_all_channels
    }
    /// Counts of what has been read and skipped so far.
    pub fn summary(&self) -> &ReadSummary {
        &self.stats
    }

    /// The string map of the metadata record called `name`, if the file has one: found through
    /// the summary's metadata index, or by a scan of the top-level records (chunks are skipped
    /// unopened) when the file has no summary or its index may not list every metadata record.
    pub fn metadata(&self, name: &str) -> Result<Option<BTreeMap<String, String>>> {
        let mut file = File::open(&self.path).at(&self.path)?;
        let parse = |body: &[u8]| match mcap::parse_record(op::METADATA, body) {
            Ok(Record::Metadata(m)) => Ok(m.metadata),
            _ => Err(mcap_err(&self.path, format!("metadata record {name:?} is malformed"))),
        };
        let indexed = self.summary.as_ref().and_then(|s| s.metadata_indexes.iter().find(|m| m.name == name));
        if indexed.is_none() && self.summary.as_ref().is_some_and(SummaryRecords::indexes_all_metadata) {
            return Ok(None);
        }
        if let Some(ix) = indexed {
            if ix.length < 9 || ix.length > 1 << 24 {
                return Err(mcap_err(
                    &self.path,
                    format!("metadata index for {name:?} has a bad length {}", ix.length),
                ));
            }
            let mut rec = vec![0u8; ix.length as usize];
            file.seek(std::io::SeekFrom::Start(ix.offset)).at(&self.path)?;
            file.read_exact(&mut rec)
                .map_err(|_| mcap_err(&self.path, format!("metadata record {name:?} lies past the end of the file")))?;
            if rec[0] != op::METADATA {
                return Err(mcap_err(
                    &self.path,
                    format!("metadata index for {name:?} points at a record of opcode {:#04x}, not metadata", rec[0]),
                ));
            }
            return parse(&rec[9..]).map(Some);
        }
        let size = file.metadata().at(&self.path)?.len();
        let mut linear = LinearReader::new_with_options(
            LinearReaderOptions::default()
                .with_emit_chunks(true)
                .with_record_length_limit(usize::try_from(size).unwrap_or(usize::MAX)),
        );
        let mut file = BufReader::with_capacity(1 << 16, file);
        while let Some(event) = linear.next_event() {
            match event {
                Ok(LinearReadEvent::ReadRequest(need)) => {
                    let n = file.read(linear.insert(need)).at(&self.path)?;
                    linear.notify_read(n);
                }
                Ok(LinearReadEvent::Record { opcode: op::METADATA, data }) => {
                    match mcap::parse_record(op::METADATA, data) {
                        Ok(Record::Metadata(md)) if md.name == name => return Ok(Some(md.metadata)),
                        Ok(_) => {}
                        Err(_) => return Err(mcap_err(&self.path, "a metadata record is malformed")),
                    }
                }
                Ok(LinearReadEvent::Record { opcode: op::DATA_END, .. }) => break,
                Ok(_) => {}
                // A damaged tail: report what the readable part held (none).
                Err(_) => break,
            }
        }
        Ok(None)
    }

    /// Topics, types, counts, attachments and metadata names: from the summary when it is intact
    /// and complete, else by scanning the file (skipping bad parts).
    pub fn info(&self) -> Result<LogInfo> {
        let base = LogInfo {
            profile: self.profile.clone(),
            library: self.library.clone(),
            has_summary: self.summary.is_some(),
            scanned: false,
            messages: 0,
            start_ns: 0,
            end_ns: 0,
            topics: Vec::new(),
            attachments: Vec::new(),
            metadata: Vec::new(),
            truncated: None,
            bad_chunks: 0,
            first_problem: None,
        };
        if let Some(s) = &self.summary
            && let Some(st) = s.complete_stats()
        {
            let channels = self.summary_channels(s)?;
            let attachments = s.attachment_indexes.iter().map(|ix| AttachmentInfo {
                name: ix.name.clone(),
                media_type: ix.media_type.clone(),
                log_time_ns: ix.log_time,
                create_time_ns: ix.create_time,
                bytes: ix.data_size,
            });
            return Ok(LogInfo {
                messages: st.message_count,
                start_ns: st.message_start_time,
                end_ns: st.message_end_time,
                topics: topic_list(channels.iter(), &st.channel_message_counts),
                attachments: attachments.collect(),
                metadata: s.metadata_indexes.iter().map(|ix| ix.name.clone()).collect(),
                ..base
            });
        }
        let mut scan = ReadOptions::new().skip_bad(true).open(&self.path)?;
        let (mut counts, mut lo, mut hi) = (BTreeMap::<u16, u64>::new(), u64::MAX, 0);
        while let Some(m) = scan.next_message() {
            let m = m?;
            *counts.entry(m.channel.id).or_default() += 1;
            (lo, hi) = (lo.min(m.log_time_ns), hi.max(m.log_time_ns));
        }
        let total: u64 = counts.values().sum();
        Ok(LogInfo {
            scanned: true,
            messages: total,
            start_ns: if total > 0 { lo } else { 0 },
            end_ns: hi,
            topics: topic_list(scan.channels.values(), &counts),
            attachments: std::mem::take(&mut scan.attachments),
            metadata: std::mem::take(&mut scan.metadata_names),
            truncated: scan.stats.truncated.clone(),
            bad_chunks: scan.stats.bad_chunks,
            first_problem: scan.stats.problems.first().cloned(),
            ..base
        })
    }

    /// Every channel the summary lists, with its schema: from the summary, or, for channels whose
    /// schema the summary does not repeat, from the first records of the data section that define
    /// them (the reading stops there; messages are not counted).
    fn summary_channels(&self, s: &SummaryRecords) -> Result<Vec<Arc<ChannelInfo>>> {
        let missing: BTreeSet<u16> =
            s.channels.values().filter(|ch| !self.channels.contains_key(&ch.id)).map(|ch| ch.schema_id).collect();
        let mut schemas = if missing.is_empty() { HashMap::new() } else { self.schemas_from_data(&missing)? };
        schemas.extend(s.schemas.iter().map(|(id, sc)| (*id, sc.clone())));
        s.channels
            .values()
            .map(|ch| match self.channels.get(&ch.id) {
                Some(known) => Ok(known.clone()),
                None => channel_info(ch, &schemas).map(Arc::new).ok_or_else(|| {
                    mcap_err(
                        &self.path,
                        format!(
                            "channel {} ({}) uses schema {}, which the file does not define",
                            ch.id, ch.topic, ch.schema_id
                        ),
                    )
                }),
            })
            .collect()
    }

    /// The schemas `wanted` as the data section defines them, read from its start until all are
    /// found (or it ends).
    fn schemas_from_data(&self, wanted: &BTreeSet<u16>) -> Result<HashMap<u16, SchemaParts>> {
        let mut scan = ReadOptions::new().skip_bad(true).open(&self.path)?;
        while !wanted.iter().all(|id| scan.schemas.contains_key(id)) {
            match scan.advance() {
                Ok(()) => scan.pending.clear(),
                Err(Ended::Clean) => break,
                Err(Ended::Err(e)) => return Err(e),
            }
        }
        Ok(scan.schemas)
    }

    /// Messages in file order, as stored (no decoding).
    pub fn messages(&mut self) -> impl Iterator<Item = Result<LogMessage>> + '_ {
        std::iter::from_fn(move || self.next_message())
    }

    /// Messages decoded into [`Value`] trees.
    pub fn decoded(&mut self) -> impl Iterator<Item = Result<(LogMessage, Value)>> + '_ {
        std::iter::from_fn(move || self.next_decoded())
    }

    /// The decoder for a channel (cached), or the reason there is none as an [`Error`].
    pub fn decoder(&mut self, channel: &ChannelInfo) -> Result<&MessageDecoder> {
        let path = self.path.clone();
        let entry = self.decoders.entry(channel.id).or_insert_with(|| decoder_for(channel));
        entry.as_ref().map_err(|e| channel_error(&path, &channel.topic, e))
    }

    pub fn next_decoded(&mut self) -> Option<Result<(LogMessage, Value)>> {
        loop {
            let m = match self.next_message()? {
                Ok(m) => m,
                Err(e) => return Some(Err(e)),
            };
            // Err(Ok(e)): no decoder; Err(Err(reason)): this message failed to decode.
            let outcome = match self.decoder(&m.channel) {
                Ok(d) => d.decode(&m.data).map_err(|e| Err(e.to_string())),
                Err(e) => Err(Ok(e)),
            };
            let value = outcome.map_err(|e| match e {
                Ok(err) => err,
                Err(reason) => self.bad_message(&m, reason),
            });
            match value {
                Ok(v) => return Some(Ok((m, v))),
                Err(e) if self.opts.skip_bad => {
                    self.count_skip(&m.channel.topic, 1, e.to_string());
                    let t = self.stats.topics.entry(m.channel.topic.clone()).or_default();
                    t.0 -= 1; // it was counted as read by next_message
                    self.stats.messages -= 1;
                    self.stats.bytes -= m.data.len() as u64;
                }
                Err(e) => {
                    self.done = true;
                    return Some(Err(e));
                }
            }
        }
    }

    /// An [`Error::BadMessage`] for `m`, for callers that decode messages themselves.
    pub fn bad_message(&self, m: &LogMessage, reason: String) -> Error {
        Error::BadMessage {
            path: self.path.clone(),
            topic: m.channel.topic.clone(),
            index: m.index,
            log_time_ns: m.log_time_ns,
            reason,
        }
    }

    fn count_skip(&mut self, topic: &str, n: u64, reason: String) {
        self.stats.skipped += n;
        self.stats.topics.entry(topic.to_string()).or_default().1 += n;
        if self.stats.problems.len() < MAX_PROBLEMS {
            self.stats.problems.push(reason);
        }
    }

    /// The next stored message, or the error that ends the stream.
    pub fn next_message(&mut self) -> Option<Result<LogMessage>> {
        loop {
            if let Some(m) = self.pending.pop_front() {
                self.stats.messages += 1;
                self.stats.bytes += m.data.len() as u64;
                self.stats.topics.entry(m.channel.topic.clone()).or_default().0 += 1;
                return Some(Ok(m));
            }
            if self.done {
                return None;
            }
            if let Err(e) = self.advance() {
                self.done = true;
                return match e {
                    Ended::Clean => None,
                    Ended::Err(e) => Some(Err(e)),
                };
            }
        }
    }

    /// Reads records until at least one message is pending or the stream ends.
    fn advance(&mut self) -> std::result::Result<(), Ended> {
        while self.pending.is_empty() {
            let event = match self.linear.next_event() {
                None => return Err(self.end_of_data()),
                Some(Ok(ev)) => ev,
                Some(Err(e)) => return Err(self.truncated(e.to_string())),
            };
            let (opcode, data) = match event {
                LinearReadEvent::ReadRequest(need) => {
                    let buf = self.linear.insert(need);
                    let n = self.file.read(buf).map_err(|e| Ended::Err(Error::io(&self.path, e)))?;
                    self.read_bytes += n as u64;
                    self.linear.notify_read(n);
                    continue;
                }
                LinearReadEvent::Record { opcode, data } => {
                    let mut rec = std::mem::take(&mut self.scratch);
                    rec.clear();
                    rec.extend_from_slice(data);
                    (opcode, rec)
                }
            };
            match opcode {
                op::DATA_END => return Err(self.end_of_data()),
                op::SCHEMA | op::CHANNEL | op::MESSAGE => {
                    let rec = mcap::parse_record(opcode, &data)
                        .map_err(|e| self.truncated(format!("malformed record: {e}")))?;
                    self.take_record(rec)?;
                }
                op::CHUNK => self.read_chunk(&data)?,
                op::ATTACHMENT => match attachment_info(&data) {
                    Some(a) => self.attachments.push(a),
                    None => return Err(self.truncated("malformed attachment record".into())),
                },
                op::METADATA => match mcap::parse_record(op::METADATA, &data) {
                    Ok(Record::Metadata(md)) => self.metadata_names.push(md.name),
                    _ => return Err(self.truncated("malformed metadata record".into())),
                },
                _ => {}
            }
            self.scratch = data;
        }
        Ok(())
    }

    /// Decompresses one chunk and queues its messages; a bad chunk is an error or a counted skip.
    fn read_chunk(&mut self, data: &[u8]) -> std::result::Result<(), Ended> {
        let (header, body) = match mcap::parse_record(op::CHUNK, data) {
            Ok(Record::Chunk { header, data }) => (header, data),
            Ok(_) | Err(_) => return Err(self.truncated("malformed chunk record".into())),
        };
        let where_ = format!(
            "chunk ending near byte {} (log times {}..{} ns, {} compression)",
            self.read_bytes,
            header.message_start_time,
            header.message_end_time,
            if header.compression.is_empty() { "no" } else { &header.compression }
        );
        let before = self.pending.len();
        let (raw, crc_ok) = match inflate_chunk(&header, &body) {
            Ok(r) => r,
            Err(why) => return self.bad_chunk(before, format!("{where_}: {why}")),
        };
        // The records inside: schemas, channels and messages (a chunk inside a chunk is corrupt).
        let mut rest = &raw[..];
        while !rest.is_empty() {
            let Some((op, len)) = rest
                .split_first_chunk::<9>()
                .map(|(h, _)| (h[0], u64::from_le_bytes(h[1..9].try_into().expect("8 bytes"))))
            else {
                return self.bad_chunk(before, format!("{where_}: a record header is cut short"));
            };
            let Some(data) = usize::try_from(len).ok().and_then(|l| rest.get(9..9usize.checked_add(l)?)) else {
                return self.bad_chunk(before, format!("{where_}: a record of {len} bytes runs past the chunk"));
            };
            // A chunk holds only these (mcap's parser can panic on a short attachment, say).
            if !matches!(op, op::SCHEMA | op::CHANNEL | op::MESSAGE) {
                let what = if op == op::CHUNK {
                    "a chunk record inside it".to_string()
                } else {
                    format!("a record of opcode {op:#04x}, not a schema, channel or message")
                };
                return self.bad_chunk(before, format!("{where_}: holds {what}"));
            }
            match mcap::parse_record(op, data) {
                Ok(rec) => self.take_record(rec)?,
                Err(e) => return self.bad_chunk(before, format!("{where_}: {e}")),
            }
            rest = &rest[9 + data.len()..];
        }
        // Read first so the messages a bad CRC loses are counted.
        if !crc_ok {
            return self.bad_chunk(before, format!("{where_}: the uncompressed data fails its CRC"));
        }
        Ok(())
    }

    fn bad_chunk(&mut self, keep: usize, reason: String) -> std::result::Result<(), Ended> {
        // Lost messages keep their indexes, so later indexes still count positions in the file.
        let dropped: Vec<LogMessage> = self.pending.drain(keep..).collect();
        if !self.opts.skip_bad {
            return Err(Ended::Err(damaged(&self.path, reason)));
        }
        self.stats.bad_chunks += 1;
        let mut per_topic: BTreeMap<String, u64> = BTreeMap::new();
        dropped.iter().for_each(|m| *per_topic.entry(m.channel.topic.clone()).or_default() += 1);
        self.stats.skipped += dropped.len() as u64;
        for (t, n) in per_topic {
            self.stats.topics.entry(t).or_default().1 += n;
        }
        if self.stats.problems.len() < MAX_PROBLEMS {
            self.stats.problems.push(format!("{reason} ({} messages lost)", dropped.len()));
        }
        Ok(())
    }

    fn take_record(&mut self, rec: Record<'_>) -> std::result::Result<(), Ended> {
        match rec {
            Record::Schema { header, data } if header.id != 0 => {
                self.schemas.insert(header.id, (header.name, header.encoding, Arc::from(&*data)));
            }
            Record::Channel(ch) => {
                if self.channels.get(&ch.id).is_some_and(|c| c.topic == ch.topic) {
                    return Ok(()); // already known from the summary or a repeat
                }
                let (name, enc, data) = match ch.schema_id {
                    0 => (String::new(), String::new(), Arc::from(&[][..])),
                    id => match self.schemas.get(&id) {
                        Some(s) => s.clone(),
                        None => {
                            return Err(Ended::Err(mcap_err(
                                &self.path,
                                format!(
                                    "channel {} ({}) uses schema {id}, which the file has not defined",
                                    ch.id, ch.topic
                                ),
                            )));
                        }
                    },
                };
                let info = ChannelInfo {
                    id: ch.id,
                    topic: ch.topic,
                    message_encoding: ch.message_encoding,
                    schema_name: name,
                    schema_encoding: enc,
                    schema_data: data,
                };
                self.channels.insert(ch.id, Arc::new(info));
            }
            Record::Message { header, data } => {
                // Some writers omit Channel records: keep the messages under a placeholder
                // channel whose decoder explains why it cannot decode them.
                let channel = self.channels.entry(header.channel_id).or_insert_with(|| {
                    Arc::new(ChannelInfo {
                        id: header.channel_id,
                        topic: format!("<undeclared channel {}>", header.channel_id),
                        message_encoding: String::new(),
                        schema_name: String::new(),
                        schema_encoding: String::new(),
                        schema_data: Arc::from(&[][..]),
                    })
                });
                let channel = channel.clone();
                let seen = self.seen.entry(channel.id).or_default();
                let index = *seen;
                *seen += 1;
                self.pending.push_back(LogMessage {
                    channel,
                    index,
                    sequence: header.sequence,
                    log_time_ns: header.log_time,
                    publish_time_ns: header.publish_time,
                    data: data.into_owned(),
                });
            }
            _ => {}
        }
        Ok(())
    }

    /// The data section ended: check the count against the summary.
    fn end_of_data(&mut self) -> Ended {
        let Some(stats) = self.summary.as_ref().and_then(|s| s.stats.as_ref()) else { return Ended::Clean };
        let got = self.stats.messages + self.stats.skipped + self.pending.len() as u64;
        if got >= stats.message_count || self.stats.bad_chunks > 0 {
            return Ended::Clean;
        }
        let reason = format!("the summary lists {} messages but the data section holds {got}", stats.message_count);
        if self.opts.skip_bad {
            self.stats.truncated = Some(reason);
            return Ended::Clean;
        }
        Ended::Err(damaged(&self.path, reason))
    }

    fn truncated(&mut self, why: String) -> Ended {
        let reason = format!(
            "{why} after byte {} ({} messages read); the file is truncated or corrupt",
            self.read_bytes,
            self.stats.messages + self.pending.len() as u64,
        );
        if self.opts.skip_bad {
            self.stats.truncated = Some(reason);
            return Ended::Clean;
        }
        Ended::Err(damaged(&self.path, reason))
    }
}

/// A chunk's records, inflated and checked against the header's size, and whether its CRC holds.
/// The size claim is bounded before anything is allocated for it (a corrupt header could claim
/// petabytes).
fn inflate_chunk(header: &mcap::records::ChunkHeader, body: &[u8]) -> std::result::Result<(Vec<u8>, bool), String> {
    let claimed = header.uncompressed_size;
    if claimed > MAX_CHUNK_BYTES {
        return Err(format!("the header claims {claimed} uncompressed bytes; at most {MAX_CHUNK_BYTES}"));
    }
    let raw = match header.compression.as_str() {
        "" => body.to_vec(),
        "zstd" => zstd::bulk::decompress(body, claimed as usize).map_err(|e| format!("zstd: {e}"))?,
        "lz4" => {
            let mut out = Vec::new();
            let d = lz4::Decoder::new(body).map_err(|e| format!("lz4: {e}"))?;
            std::io::Read::read_to_end(&mut std::io::Read::take(d, claimed + 1), &mut out)
                .map_err(|e| format!("lz4: {e}"))?;
            out
        }
        other => return Err(format!("compression {other:?} is not supported (zstd, lz4 or none)")),
    };
    if raw.len() as u64 != claimed {
        return Err(format!("the header claims {claimed} uncompressed bytes, the chunk holds {}", raw.len()));
    }
    let crc_ok = header.uncompressed_crc == 0 || crc32fast::hash(&raw) == header.uncompressed_crc;
    Ok((raw, crc_ok))
}

enum Ended {
    Clean,
    Err(Error),
}

pub(crate) fn decoder_for(ch: &ChannelInfo) -> std::result::Result<MessageDecoder, ChannelError> {
    let schema = (!ch.schema_name.is_empty() || !ch.schema_encoding.is_empty())
        .then(|| (ch.schema_name.as_str(), ch.schema_encoding.as_str(), &*ch.schema_data));
    MessageDecoder::for_channel(&ch.message_encoding, schema)
}

fn describe(e: &ChannelError) -> String {
    match e {
        ChannelError::Unsupported { what, hint } => format!("{what} is not supported: {hint}"),
        ChannelError::Schema(s) => s.clone(),
    }
}

fn channel_error(path: &Path, topic: &str, e: &ChannelError) -> Error {
    match e {
        ChannelError::Unsupported { what, hint } => {
            Error::Unsupported { path: path.to_path_buf(), topic: topic.into(), what: what.clone(), hint: hint.clone() }
        }
        ChannelError::Schema(s) => Error::invalid(path, format!("topic {topic}: schema"), s.clone()),
    }
}
