//! Bad and unusual MCAP input: the mcap crate's own test files (ROS 1, no summary, truncated),
//! logs cassette writes then damages (cut short, a flipped chunk byte, an undecodable message),
//! and ROS 1 and protobuf logs whose schemas or messages are wrong. Each gives a clear error, or
//! a counted skip with `skip_bad`; none panics.
mod mcap_common;

use cassette::mcap::Error;
use cassette::mcap::encode::{Header, JointState, RosMessage};
use cassette::mcap::{Compression, LogReader, LogWriterOptions, ReadOptions};
use mcap_common::*;

fn crate_file(name: &str) -> std::path::PathBuf {
    mcap_crate_data().join(name)
}

#[test]
fn the_crate_s_ros1_files_decode_every_message() {
    for name in ["compressed.mcap", "uncompressed.mcap"] {
        let path = crate_file(name);
        let mut log = LogReader::open(&path).unwrap();
        assert_eq!(log.profile(), "ros1");
        let info = log.info().unwrap();
        let topics: Vec<&str> = info.topics.iter().map(|t| t.topic.as_str()).collect();
        assert!(topics.contains(&"/diagnostics") && topics.contains(&"/tf"), "{topics:?}");
        assert!(info.topics.iter().all(|t| t.unsupported.is_none() && !t.fields.is_empty()), "{:?}", info.topics);
        let tf = info.topics.iter().find(|t| t.topic == "/tf").unwrap();
        assert!(tf.fields.iter().any(|f| f == "transforms[].header.stamp: time"), "{:?}", tf.fields);
        let mut n = 0;
        for item in log.decoded() {
            let (m, v) = item.unwrap_or_else(|e| panic!("{e}"));
            if m.channel.topic == "/tf" {
                let stamp = v.get("transforms[0].header.stamp").and_then(|t| t.as_f64()).unwrap();
                assert!(stamp > 1e9, "{stamp}");
            }
            n += 1;
        }
        assert_eq!(n, info.messages);
    }
}

#[test]
fn a_file_without_summary_streams() {
    let path = crate_file("zstd_chunk_with_padding.mcap");
    let mut log = LogReader::open(&path).unwrap();
    assert!(!log.has_summary());
    let info = log.info().unwrap();
    assert!(!info.has_summary && info.messages > 0 && info.truncated.is_none(), "{info:?}");
    let mut n = 0;
    for m in log.messages() {
        m.unwrap();
        n += 1;
    }
    assert_eq!(n, info.messages);
    // The file has messages on channel 0 but no Channel record: listed, not decodable.
    assert_eq!(info.topics.len(), 1);
    assert_eq!(info.topics[0].messages, n);
    assert!(info.topics[0].unsupported.as_deref().unwrap().contains("no Channel record"), "{info:?}");
}

#[test]
fn a_truncated_crate_file_is_a_clear_error_or_a_recorded_stop() {
    let path = crate_file("chunk_not_closed.mcap");
    let mut log = LogReader::open(&path).unwrap();
    let items: Vec<_> = log.messages().collect();
    let err = items.last().unwrap().as_ref().unwrap_err().to_string();
    assert!(err.contains("chunk_not_closed.mcap") && err.contains("truncated"), "{err}");
    let mut log = ReadOptions::new().skip_bad(true).open(&path).unwrap();
    assert!(log.messages().all(|m| m.is_ok()));
    assert!(log.summary().truncated.is_some());
}

/// A log of `n` JointState messages in small uncompressed chunks (so bytes are easy to find).
fn small_log(dir: &std::path::Path, n: u64) -> (std::path::PathBuf, Vec<u8>) {
    let path = dir.join("log.mcap");
    let mut w = LogWriterOptions::new().compression(Compression::None).chunk_size(1024).create(&path).unwrap();
    for i in 0..n {
        let m = JointState {
            header: Header::new(i * 1000, &format!("frame-{i:04}")),
            name: vec!["a".into(), "b".into()],
            position: vec![i as f64, 1.0],
            velocity: vec![0.0; 2],
            effort: vec![],
        };
        w.write_msg("/joint_states", i * 1000, &m).unwrap();
    }
    w.finish().unwrap();
    let bytes = std::fs::read(&path).unwrap();
    (path, bytes)
}

#[test]
fn a_cut_log_fails_cleanly_at_every_length() {
    let dir = tempfile::tempdir().unwrap();
    let (path, bytes) = small_log(dir.path(), 40);
    let cut = dir.path().join("cut.mcap");
    for len in (0..bytes.len()).step_by(37) {
        std::fs::write(&cut, &bytes[..len]).unwrap();
        let Ok(mut log) = LogReader::open(&cut) else { continue }; // too short to be MCAP: an error
        let items: Vec<_> = log.decoded().collect();
        let ok = items.iter().filter(|r| r.is_ok()).count();
        if let Some(Err(e)) = items.last() {
            assert!(e.to_string().contains("cut.mcap"), "{e}");
        }
        let mut log = ReadOptions::new().skip_bad(true).open(&cut).unwrap();
        assert_eq!(log.decoded().filter(|r| r.is_ok()).count(), ok, "skip mode keeps the same messages");
    }
    let mut log = LogReader::open(&path).unwrap();
    assert_eq!(log.decoded().count(), 40);
}

#[test]
fn a_summary_that_fails_its_crc_or_disagrees_with_itself_is_not_used() {
    let dir = tempfile::tempdir().unwrap();
    let (path, mut bytes) = small_log(dir.path(), 40);
    assert!(!LogReader::open(&path).unwrap().info().unwrap().scanned);
    // The statistics record (opcode 0x0b) is made to claim 7 messages.
    let footer = bytes.len() - 37;
    let word = |b: &[u8], at: usize| u64::from_le_bytes(b[at..at + 8].try_into().unwrap()) as usize;
    let mut at = word(&bytes, footer + 9);
    while bytes[at] != 0x0b {
        at += 9 + word(&bytes, at + 1);
    }
    bytes[at + 9..at + 17].copy_from_slice(&7u64.to_le_bytes());
    // First the footer's CRC gives it away; then, with the CRC zeroed (none written), the
    // per-channel counts do.
    for (crc_zeroed, summary_read) in [(false, false), (true, true)] {
        if crc_zeroed {
            bytes[footer + 25..footer + 29].fill(0);
        }
        std::fs::write(&path, &bytes).unwrap();
        let info = LogReader::open(&path).unwrap().info().unwrap();
        assert!(info.scanned && info.has_summary == summary_read, "{info:?}");
        assert_eq!((info.messages, info.topics.len(), info.topics[0].messages), (40, 1, 40), "{info:?}");
    }
}

#[test]
fn a_corrupt_chunk_is_an_error_or_one_counted_skip() {
    let dir = tempfile::tempdir().unwrap();
    let (path, mut bytes) = small_log(dir.path(), 40);
    let at = bytes.windows(10).position(|w| w == b"frame-0020").unwrap();
    bytes[at + 6] = b'X';
    std::fs::write(&path, &bytes).unwrap();
    let mut log = LogReader::open(&path).unwrap();
    let items: Vec<_> = log.messages().collect();
    let err = items.last().unwrap().as_ref().unwrap_err();
    assert!(matches!(err, Error::Damaged { .. }), "skip_bad would step over it: {err:?}");
    let err = err.to_string();
    assert!(err.contains("log.mcap") && err.contains("chunk") && err.contains("CRC"), "{err}");
    let mut log = ReadOptions::new().skip_bad(true).open(&path).unwrap();
    let read: Vec<u64> = log.messages().map(|m| m.unwrap().index).collect();
    let s = log.summary();
    assert_eq!(s.bad_chunks, 1);
    assert_eq!(read.len() as u64 + s.skipped, 40, "{s:?}");
    assert!(s.skipped > 0 && s.topics["/joint_states"] == (read.len() as u64, s.skipped));
    assert!(s.problems[0].contains("CRC"), "{:?}", s.problems);
    // Indexes stay per-topic positions in the file, with a gap where the chunk was.
    assert!(read.windows(2).any(|w| w[1] > w[0] + 1));
}

#[test]
fn an_undecodable_message_names_topic_index_and_time() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.mcap");
    let mut w = cassette::mcap::LogWriter::create(&path).unwrap();
    let good = JointState { position: vec![1.0], ..Default::default() }.to_cdr();
    for i in 0..10u64 {
        let data = if i == 6 { good[..good.len() - 5].to_vec() } else { good.clone() };
        w.write("/joint_states", JointState::TYPE, 5_000 + i, &data).unwrap();
    }
    w.write("/junk", JointState::TYPE, 6_000, b"not cdr").unwrap();
    w.finish().unwrap();

    let mut log = LogReader::open(&path).unwrap();
    let err = log.decoded().find_map(|r| r.err()).unwrap();
    assert!(matches!(err, Error::BadMessage { index: 6, log_time_ns: 5_006, .. }), "{err}");
    let text = err.to_string();
    assert!(
        text.contains("bad.mcap: topic /joint_states: message 6 (log time 5006 ns)") && text.contains("field"),
        "{text}"
    );

    let mut log = ReadOptions::new().skip_bad(true).open(&path).unwrap();
    assert_eq!(log.decoded().filter(|r| r.is_ok()).count(), 9);
    let s = log.summary();
    assert_eq!((s.messages, s.skipped), (9, 2));
    assert_eq!(s.topics["/junk"], (0, 1));
    assert!(s.problems.iter().any(|p| p.contains("/junk")));
}

#[test]
fn not_an_mcap_file() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("x.mcap");
    std::fs::write(&p, b"this is not mcap at all, just text").unwrap();
    let e = LogReader::open(&p).err().unwrap().to_string();
    assert!(e.contains("x.mcap") && e.contains("not an MCAP file"), "{e}");
    let e = LogReader::open(dir.path().join("missing.mcap")).err().unwrap().to_string();
    assert!(e.contains("missing.mcap"), "{e}");
}

/// A log with one channel of the given schema and message encoding.
fn foreign_log(path: &std::path::Path, schema: (&str, &str, &[u8]), message_encoding: &str, messages: &[Vec<u8>]) {
    let mut w = mcap::Writer::new(std::io::BufWriter::new(std::fs::File::create(path).unwrap())).unwrap();
    let sid = w.add_schema(schema.0, schema.1, schema.2).unwrap();
    let cid = w.add_channel(sid, "/robot", message_encoding, &Default::default()).unwrap();
    for (i, data) in messages.iter().enumerate() {
        let header = mcap::records::MessageHeader {
            channel_id: cid,
            sequence: i as u32,
            log_time: 1000 + i as u64,
            publish_time: 1000 + i as u64,
        };
        w.write_to_known_channel(&header, data).unwrap();
    }
    w.finish().unwrap();
}

/// The first decode error of the log, as text.
fn first_error(path: &std::path::Path) -> (Error, String) {
    let err = LogReader::open(path).unwrap().decoded().find_map(|r| r.err()).expect("an error");
    let text = err.to_string();
    (err, text)
}

const ROS1_STATE: &str = "Header header\nfloat64[2] q\nstring note\n================================================================================\nMSG: std_msgs/Header\nuint32 seq\ntime stamp\nstring frame_id\n";

fn ros1_state(frame: &str) -> Vec<u8> {
    let mut b = Vec::new();
    b.extend(1u32.to_le_bytes());
    b.extend(5u32.to_le_bytes());
    b.extend(0u32.to_le_bytes());
    b.extend((frame.len() as u32).to_le_bytes());
    b.extend(frame.as_bytes());
    b.extend(1.0f64.to_le_bytes());
    b.extend(2.0f64.to_le_bytes());
    b.extend(2u32.to_le_bytes());
    b.extend(b"ok");
    b
}

#[test]
fn ros1_messages_that_do_not_match_their_schema_name_message_and_field() {
    let dir = tempfile::tempdir().unwrap();
    let good = ros1_state("base");
    let cases: [(&str, Vec<u8>, &str); 3] = [
        ("short", good[..good.len() - 1].to_vec(), "field note"),
        ("long", [good.clone(), vec![0]].concat(), "1 bytes are left after the last field"),
        (
            "lying",
            {
                let mut b = good.clone();
                b[12..16].copy_from_slice(&0x7fff_ffffu32.to_le_bytes());
                b
            },
            "field header.frame_id (byte 12): sequence length 2147483647 cannot fit",
        ),
    ];
    for (name, bad, want) in cases {
        let path = dir.path().join(format!("{name}.mcap"));
        foreign_log(
            &path,
            ("my_msgs/State", "ros1msg", ROS1_STATE.as_bytes()),
            "ros1",
            &[good.clone(), good.clone(), bad],
        );
        let (err, text) = first_error(&path);
        assert!(matches!(err, Error::BadMessage { index: 2, .. }), "{text}");
        assert!(text.contains(&format!("{name}.mcap: topic /robot: message 2")) && text.contains(want), "{text}");
        let mut log = ReadOptions::new().skip_bad(true).open(&path).unwrap();
        assert_eq!(log.decoded().filter(|r| r.is_ok()).count(), 2);
        assert_eq!(log.summary().skipped, 1);
        // The converter's field reader refuses the same message.
        let mut log = LogReader::open(&path).unwrap();
        let msgs: Vec<_> = log.messages().map(|m| m.unwrap()).collect();
        let fields = log.decoder(&msgs[0].channel).unwrap().fields(&["header.stamp"]).unwrap();
        assert!(fields.extract(&msgs[2].data, &mut [Vec::new()]).is_err(), "{name}");
    }
}

#[test]
fn ros1_and_protobuf_schemas_that_do_not_parse_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let chain: String = (0..80).map(|i| format!("p/M{} m\n===\nMSG: p/M{}\n", i + 1, i + 1)).collect();
    // Each type holding the next twice, 30 levels down to an empty one: 2^30 messages in one.
    let fanned: String = (0..30).map(|i| format!("p/M{0} a\np/M{0} b\n===\nMSG: p/M{0}\n", i + 1)).collect();
    // A nameless file that imports "" (itself) publicly: the descriptor library recursed until the
    // stack ran out.
    let self_import: &[u8] = &[0x0a, 0x04, 0x50, 0x00, 0x1a, 0x00];
    let cases: [(&str, (&str, &str, &[u8]), &str, &str); 7] = [
        (
            "syntax",
            ("p/Bad", "ros1msg", b"int32 ok\nfloat64[x] bad\n"),
            "ros1",
            "schema p/Bad: definition of p/Bad (schema line 2): bad array size",
        ),
        ("recursive", ("p/A", "ros1msg", b"B b\n===\nMSG: p/B\nA a\n"), "ros1", "p/A contains itself"),
        ("deep", ("p/M0", "ros1msg", chain.as_bytes()), "ros1", "nest deeper than 64 levels"),
        ("fanned", ("p/M0", "ros1msg", fanned.as_bytes()), "ros1", "more than 65536 fields once its nested types"),
        (
            "missing",
            ("t.Other", "protobuf", &node_descriptor_set()),
            "protobuf",
            "the FileDescriptorSet has no message t.Other (it has: t.Node)",
        ),
        ("garbage", ("t.Node", "protobuf", b"\x0a\xff"), "protobuf", "the FileDescriptorSet does not parse"),
        ("cycle", ("t.Node", "protobuf", self_import), "protobuf", "its files import each other in a cycle"),
    ];
    for (name, schema, enc, want) in cases {
        let path = dir.path().join(format!("{name}.mcap"));
        foreign_log(&path, schema, enc, &[vec![0; 8]]);
        let info = LogReader::open(&path).unwrap().info().unwrap();
        let why = info.topics[0].unsupported.as_deref().unwrap_or_default();
        assert!(why.contains(want), "{name}: {why}");
        let (err, text) = first_error(&path);
        assert!(matches!(err, Error::Invalid { .. }), "{text}");
        assert!(
            text.contains(&format!("{name}.mcap")) && text.contains("topic /robot") && text.contains(want),
            "{text}"
        );
    }
}

/// `t.Node { Node child = 1; int32 v = 2; string s = 3; }` as a FileDescriptorSet.
fn node_descriptor_set() -> Vec<u8> {
    use cassette::mcap::protobuf::build::{Type, field, file, message, set};
    let node = message(
        "Node",
        vec![
            field("child", 1, Type::Message, Some(".t.Node"), false),
            field("v", 2, Type::Int32, None, false),
            field("s", 3, Type::String, None, false),
        ],
    );
    set(vec![file("t.proto", "t", &[], vec![node])])
}

#[test]
fn protobuf_messages_that_do_not_match_their_schema_name_message_and_reason() {
    let dir = tempfile::tempdir().unwrap();
    // child { child { ... v = 1 } }, 200 levels: past the depth limit.
    let mut deep = vec![0x10, 0x01];
    for _ in 0..200 {
        let mut outer = vec![0x0a];
        let mut n = deep.len();
        while n >= 0x80 {
            outer.push(n as u8 | 0x80);
            n >>= 7;
        }
        outer.push(n as u8);
        deep = [outer, deep].concat();
    }
    let good = vec![0x10, 0x07, 0x1a, 0x02, b'h', b'i'];
    let cases: [(&str, Vec<u8>, &str); 3] = [
        ("cut", good[..good.len() - 1].to_vec(), "invalid protobuf"),
        ("string_past_end", vec![0x1a, 0xff, 0xff, 0x03, b'x'], "invalid protobuf"),
        ("deep", deep, "invalid protobuf"),
    ];
    for (name, bad, want) in cases {
        let path = dir.path().join(format!("{name}.mcap"));
        foreign_log(&path, ("t.Node", "protobuf", &node_descriptor_set()), "protobuf", &[good.clone(), bad]);
        let (err, text) = first_error(&path);
        assert!(matches!(err, Error::BadMessage { index: 1, .. }), "{text}");
        assert!(text.contains(&format!("{name}.mcap: topic /robot: message 1")) && text.contains(want), "{text}");
    }
    let path = dir.path().join("good.mcap");
    foreign_log(&path, ("t.Node", "protobuf", &node_descriptor_set()), "protobuf", &[good]);
    let (_, v) = LogReader::open(&path).unwrap().decoded().next().unwrap().unwrap();
    assert_eq!(v.get("v").and_then(|x| x.as_f64()), Some(7.0));
    assert_eq!(v.get("s").and_then(|x| x.as_str()), Some("hi"));
    // An unset recursive field reads as its default one level down, then stops.
    assert_eq!(v.get("child.v").and_then(|x| x.as_f64()), Some(0.0));
    assert_eq!(v.get("child.child"), Some(&cassette::mcap::Value::Struct(vec![])));
}
