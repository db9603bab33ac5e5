//! Picks a decoder per channel from its message and schema encodings: ROS 2 CDR ("cdr" with a
//! "ros2msg" schema) or JSON ("json", schema "jsonschema" or none). Anything else (ROS 1,
//! protobuf, flatbuffers, an IDL schema) is reported as unsupported with what to do instead.
use std::sync::Arc;

use super::cdr::{self, DecodeError};
use super::extract::Extractor;
use super::msgdef::MsgSchema;
use super::value::Value;

/// Why a channel has no decoder.
#[derive(Debug, Clone, PartialEq)]
pub enum ChannelError {
    Unsupported { what: String, hint: String },
    Schema(String),
}

#[derive(Debug, Clone)]
pub enum MessageDecoder {
    Cdr(Arc<MsgSchema>),
    Json,
}

impl MessageDecoder {
    /// `schema` is (name, encoding, data); None when the channel has no schema (id 0).
    pub fn for_channel(message_encoding: &str, schema: Option<(&str, &str, &[u8])>) -> Result<Self, ChannelError> {
        let unsupported = |what: String, hint: &str| Err(ChannelError::Unsupported { what, hint: hint.into() });
        match (message_encoding, schema) {
            ("cdr", Some((name, "ros2msg", data))) => {
                let text = std::str::from_utf8(data).map_err(|_| ChannelError::Schema(format!("schema {name} is not UTF-8 text")))?;
                let s = MsgSchema::parse(name, text).map_err(|e| ChannelError::Schema(format!("schema {name}: {e}")))?;
                Ok(MessageDecoder::Cdr(Arc::new(s)))
            }
            ("cdr", Some((name, enc, _))) => unsupported(
                format!("CDR with a schema of encoding \"{enc}\" ({name})"),
                "only \"ros2msg\" schemas are understood; re-record with rosbag2's default .msg schemas",
            ),
            ("cdr", None) => unsupported("CDR without a schema".into(), "the file does not say how to decode it"),
            ("json", _) => Ok(MessageDecoder::Json),
            ("", None) => unsupported(
                "a channel with no Channel record".into(),
                "the file never declares this channel's topic or encoding; its messages can be read but not decoded",
            ),
            ("ros1", _) => unsupported(
                "ROS 1 message encoding \"ros1\" (schema \"ros1msg\")".into(),
                "convert the recording to ROS 2 CDR first (rosbags-convert does this for ROS 1 .bag files)",
            ),
            ("protobuf" | "flatbuffer" | "cbor" | "msgpack", _) => {
                unsupported(format!("message encoding \"{message_encoding}\""), "cassette decodes ROS 2 CDR and JSON only")
            }
            (other, _) => unsupported(format!("message encoding \"{other}\""), "cassette decodes ROS 2 CDR (\"cdr\") and JSON (\"json\") only"),
        }
    }

    pub fn decode(&self, data: &[u8]) -> Result<Value, DecodeError> {
        match self {
            MessageDecoder::Cdr(s) => cdr::decode(s, data),
            MessageDecoder::Json => super::json::decode(data),
        }
    }

    /// A reader of numeric fields by path (see [`Extractor`]).
    pub fn fields(&self, paths: &[&str]) -> Result<FieldReader, String> {
        match self {
            MessageDecoder::Cdr(s) => Ok(FieldReader::Cdr(Extractor::new(s, paths)?)),
            MessageDecoder::Json => Ok(FieldReader::Json(paths.iter().map(|p| p.to_string()).collect())),
        }
    }

    pub fn schema(&self) -> Option<&MsgSchema> {
        match self {
            MessageDecoder::Cdr(s) => Some(s),
            MessageDecoder::Json => None,
        }
    }
}

/// Numeric fields by path into f64 columns: a compiled plan for CDR, a tree walk for JSON.
pub enum FieldReader {
    Cdr(Extractor),
    Json(Vec<String>),
}

impl FieldReader {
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
        }
    }
}
