//! cassette-mcap: MCAP log I/O for robot recordings: schema parsing ("ros2msg", "ros2idl", "ros1msg", protobuf
//! FileDescriptorSets), dynamic decoding of ROS 2 CDR, ROS 1, protobuf and JSON messages,
//! a fast field extractor for conversion, CDR encoding of the messages cassette records, and a
//! log reader and writer.
//!
//! Reading (streams one chunk at a time; bad input is an error naming file, topic and message):
//! ```no_run
//! use cassette_mcap::LogReader;
//! let mut log = LogReader::open("run.mcap")?;
//! for topic in log.info()?.topics {
//!     println!("{} {} {}", topic.topic, topic.message_type, topic.messages);
//! }
//! for item in log.decoded() {
//!     let (msg, value) = item?;
//!     println!("{} {:?}", msg.channel.topic, value.get("header.stamp"));
//! }
//! # Ok::<(), cassette_mcap::Error>(())
//! ```
//! Writing (profile "ros2", CDR messages, zstd chunks, renamed into place by `finish`):
//! ```no_run
//! use cassette_mcap::{LogWriter, encode::{Command, Header}};
//! let mut w = LogWriter::create("run.mcap")?;
//! let cmd = Command { header: Header::new(1_000, "pelvis"), speed: 0.5, turn_rate: 0.0 };
//! w.write_msg("/command", 1_000, &cmd)?;
//! let summary = w.finish()?;
//! # Ok::<(), cassette_mcap::Error>(())
//! ```
//! Not supported: flatbuffers and other encodings (listed as unsupported with a reason), XCDR
//! parameter lists (mutable/appendable types), ".idl" schemas.
pub mod cdr;
pub mod decoder;
pub mod encode;
pub mod error;
pub mod extract;
pub mod field_path;
pub mod idl;
pub mod json;
pub mod msgdef;
pub mod protobuf;
pub mod protobuf_wire;
pub mod reader;
pub mod ros1;
pub mod schemas;
pub mod value;
pub mod writer;

pub use cdr::DecodeError;
pub use decoder::{FieldReader, MessageDecoder};
pub use error::{Error, Result};
pub use extract::Extractor;
pub use field_path::{FieldPathError, PathProblem};
pub use msgdef::{MsgSchema, SchemaError};
pub use protobuf::ProtoSchema;
pub use reader::{ChannelInfo, LogInfo, LogMessage, LogReader, ReadOptions, ReadSummary, TopicInfo};
pub use value::Value;
pub use writer::{Compression, LogWriter, LogWriterOptions, WriteSummary};

/// The crate version, written into every log as the MCAP header's library.
pub const VERSION: &str = env!("CARGO_PKG_VERSION");
