//! Picks a decoder per channel from its message and schema encodings: ROS 2 CDR ("cdr" with a
//! "ros2msg" or "ros2idl" schema), ROS 1 ("ros1" with "ros1msg"), protobuf ("protobuf" with a
//! FileDescriptorSet) or JSON ("json", schema "jsonschema" or none). Anything else (flatbuffers,
//! an OMG IDL schema of another profile) is reported as unsupported with what to do instead.
use std::sync::Arc;

use super::cdr::{self, DecodeError};
use super::extract::Extractor;
use super::field_path::FieldPathError;
use super::msgdef::MsgSchema;
use super::protobuf::ProtoSchema;
use super::protobuf_wire::{self, PathPlan, Src};
use super::value::Value;

/// Why a channel has no decoder.
#[derive(Debug, Clone, PartialEq)]
pub enum ChannelError {
    Unsupported { what: String, hint: String },
    Schema(String),
}

#[derive(Debug, Clone)]
pub enum MessageDecoder {
    /// ROS 2 CDR, or ROS 1 when the schema's dialect is ROS 1.
    Cdr(Arc<MsgSchema>),
    Protobuf(Arc<ProtoSchema>),
    Json,
}

fn schema_text<'a>(name: &str, data: &'a [u8]) -> Result<&'a str, ChannelError> {
    std::str::from_utf8(data).map_err(|_| ChannelError::Schema(format!("schema {name} is not UTF-8 text")))
}

impl MessageDecoder {
    /// `schema` is (name, encoding, data); None when the channel has no schema (id 0).
    pub fn for_channel(message_encoding: &str, schema: Option<(&str, &str, &[u8])>) -> Result<Self, ChannelError> {
        let unsupported = |what: String, hint: &str| Err(ChannelError::Unsupported { what, hint: hint.into() });
        match (message_encoding, schema) {
            ("cdr", Some((name, "ros2msg", data))) => {
                let s = MsgSchema::parse(name, schema_text(name, data)?)
                    .map_err(|e| ChannelError::Schema(format!("schema {name}: {e}")))?;
                Ok(MessageDecoder::Cdr(Arc::new(s)))
            }
            ("cdr", Some((name, "ros2idl", data))) => {
                let s = super::idl::parse(name, schema_text(name, data)?)
                    .map_err(|e| ChannelError::Schema(format!("schema {name}: {e}")))?;
                Ok(MessageDecoder::Cdr(Arc::new(s)))
            }
            ("ros1", Some((name, "ros1msg", data))) => {
                let s = super::ros1::parse_schema(name, schema_text(name, data)?)
                    .map_err(|e| ChannelError::Schema(format!("schema {name}: {e}")))?;
                Ok(MessageDecoder::Cdr(Arc::new(s)))
            }
            ("protobuf", Some((name, "protobuf", data))) => {
                let s = ProtoSchema::parse(name, data)
                    .map_err(|e| ChannelError::Schema(format!("schema {name}: {}", e.reason)))?;
                Ok(MessageDecoder::Protobuf(Arc::new(s)))
            }
            ("cdr", Some((name, enc, _))) => unsupported(
                format!("CDR with a schema of encoding \"{enc}\" ({name})"),
                "only \"ros2msg\" and \"ros2idl\" schemas are understood; re-record with rosbag2's default .msg schemas",
            ),
            ("cdr", None) => unsupported("CDR without a schema".into(), "the file does not say how to decode it"),
            ("json", _) => Ok(MessageDecoder::Json),
            ("", None) => unsupported(
                "a channel with no Channel record".into(),
                "the file never declares this channel's topic or encoding; its messages can be read but not decoded",
            ),
            ("ros1" | "protobuf", Some((name, enc, _))) => unsupported(
                format!("{message_encoding} messages with a schema of encoding \"{enc}\" ({name})"),
                if message_encoding == "ros1" {
                    "ROS 1 messages need a \"ros1msg\" schema"
                } else {
                    "protobuf messages need a \"protobuf\" schema (a FileDescriptorSet)"
                },
            ),
            ("ros1" | "protobuf", None) => unsupported(
                format!("{message_encoding} messages without a schema"),
                "the file does not say how to decode them",
            ),
            ("flatbuffer" | "cbor" | "msgpack", _) => unsupported(
                format!("message encoding \"{message_encoding}\""),
                "cassette decodes ROS 2 CDR, ROS 1, protobuf and JSON only",
            ),
            (other, _) => unsupported(
                format!("message encoding \"{other}\""),
                "cassette decodes ROS 2 CDR (\"cdr\"), ROS 1 (\"ros1\"), protobuf (\"protobuf\") and JSON (\"json\") only",
            ),
        }
    }

    pub fn decode(&self, data: &[u8]) -> Result<Value, DecodeError> {
        match self {
            MessageDecoder::Cdr(s) => cdr::decode(s, data),
            MessageDecoder::Protobuf(s) => s.decode(data),
            MessageDecoder::Json => super::json::decode(data),
        }
    }

    /// A reader of numeric fields by path (see [`Extractor`]).
    pub fn fields(&self, paths: &[&str]) -> Result<FieldReader, FieldPathError> {
        match self {
            MessageDecoder::Cdr(s) => Ok(FieldReader::Cdr(Extractor::new(s, paths)?)),
            MessageDecoder::Protobuf(s) => {
                paths.iter().try_for_each(|p| s.check_path(p))?;
                // A type that decodes by plan has a plan for every checked path; others have none.
                let plans = s.decodes_by_plan().then(|| paths.iter().map(|p| s.plan(p)).collect()).flatten();
                Ok(FieldReader::Protobuf(s.clone(), paths.iter().map(|p| p.to_string()).collect(), plans))
            }
            MessageDecoder::Json => Ok(FieldReader::Json(paths.iter().map(|p| p.to_string()).collect())),
        }
    }

    /// The field paths a recipe can name, as `path: type`; empty for JSON (no schema to list).
    pub fn field_paths(&self) -> Vec<String> {
        match self {
            MessageDecoder::Cdr(s) => s.field_paths(),
            MessageDecoder::Protobuf(s) => s.field_paths(),
            MessageDecoder::Json => Vec::new(),
        }
    }

    pub fn schema(&self) -> Option<&MsgSchema> {
        match self {
            MessageDecoder::Cdr(s) => Some(s),
            MessageDecoder::Protobuf(_) | MessageDecoder::Json => None,
        }
    }
}

/// Numeric fields by path into f64 columns: a compiled plan for CDR, ROS 1 and protobuf (a
/// protobuf type with a map, a group or recursion walks the decoded tree), a walk over the
/// decoded tree for JSON.
pub enum FieldReader {
    Cdr(Extractor),
    /// The schema, the paths and their wire plans (None: the type walks the tree).
    Protobuf(Arc<ProtoSchema>, Vec<String>, Option<Vec<PathPlan>>),
    Json(Vec<String>),
}

impl FieldReader {
    /// How many paths (output columns) it reads.
    pub fn len(&self) -> usize {
        match self {
            FieldReader::Cdr(x) => x.paths().len(),
            FieldReader::Protobuf(_, p, _) | FieldReader::Json(p) => p.len(),
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Appends each path's numbers to `out[i]`; on error nothing is appended.
    pub fn extract(&self, data: &[u8], out: &mut [Vec<f64>]) -> Result<(), DecodeError> {
        match self {
            FieldReader::Cdr(x) => x.extract(data, out),
            FieldReader::Json(paths) => {
                let v = super::json::decode(data)?;
                let mut cols = Vec::with_capacity(paths.len());
                for p in paths {
                    let col = v.get(p).and_then(Value::to_f64s).ok_or_else(|| DecodeError {
                        field: p.clone(),
                        offset: 0,
                        reason: "missing or not numeric in this JSON message".into(),
                    })?;
                    cols.push(col);
                }
                out.iter_mut().zip(cols).for_each(|(o, c)| o.extend(c));
                Ok(())
            }
            FieldReader::Protobuf(s, paths, plans) => {
                // The column lengths before, to take back a failed message (on the stack for
                // the usual handful of paths).
                let (mut few, mut many) = ([0usize; 16], Vec::new());
                let lens: &mut [usize] = if out.len() <= few.len() {
                    &mut few[..out.len()]
                } else {
                    many.resize(out.len(), 0);
                    &mut many
                };
                lens.iter_mut().zip(out.iter()).for_each(|(n, o)| *n = o.len());
                let r = read_protobuf(s, paths, plans, data, out);
                if r.is_err() {
                    out.iter_mut().zip(lens.iter()).for_each(|(o, &n)| o.truncate(n));
                }
                r
            }
        }
    }
}

/// Each path by its wire plan (the top level split once for all of them), or from the tree.
fn read_protobuf(
    s: &ProtoSchema,
    paths: &[String],
    plans: &Option<Vec<PathPlan>>,
    data: &[u8],
    out: &mut [Vec<f64>],
) -> Result<(), DecodeError> {
    let at = |p: &String, mut e: DecodeError| {
        e.field = p.clone();
        e
    };
    if let Some(plans) = plans {
        return protobuf_wire::with_records(&[data], |records| {
            for ((p, plan), col) in paths.iter().zip(plans).zip(out.iter_mut()) {
                plan.read_from(Src::Records(records), col).map_err(|e| at(p, e))?;
            }
            Ok(())
        });
    }
    let tree = s.decode(data)?;
    for (p, col) in paths.iter().zip(out.iter_mut()) {
        // Checked paths exist (unset fields read as defaults) except an index past a repeated
        // field's end or a level below a recursive type's unset field.
        tree.get(p).ok_or_else(|| at(p, protobuf_wire::not_here()))?.numbers(col);
    }
    Ok(())
}
