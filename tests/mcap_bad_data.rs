//! Bad and unusual MCAP input: the mcap crate's own test files (ROS 1, no summary, truncated),
//! and logs cassette writes then damages (cut short, a flipped chunk byte, an undecodable
//! message). Each gives a clear error, or a counted skip with `skip_bad`; none panics.
mod mcap_common;

use cassette::Error;
use cassette::mcap::encode::{Header, JointState, RosMessage};
use cassette::mcap::{Compression, LogReader, LogWriterOptions, ReadOptions};
use mcap_common::*;

fn crate_file(name: &str) -> Option<std::path::PathBuf> {
    match mcap_crate_data() {
        Some(d) => Some(d.join(name)),
        None => {
            println!("skipped: the mcap-0.26.0 package is not in cargo's registry (CARGO_HOME)");
            None
        }
    }
}

#[test]
fn ros1_files_list_topics_and_refuse_to_decode_clearly() {
    for name in ["compressed.mcap", "uncompressed.mcap"] {
        let Some(path) = crate_file(name) else { return };
        let mut log = LogReader::open(&path).unwrap();
        assert_eq!(log.profile(), "ros1");
        let info = log.info().unwrap();
        let topics: Vec<&str> = info.topics.iter().map(|t| t.topic.as_str()).collect();
        assert!(topics.contains(&"/diagnostics") && topics.contains(&"/tf"), "{topics:?}");
        assert!(info.topics.iter().all(|t| t.unsupported.as_deref().is_some_and(|u| u.contains("ROS 1"))));
        // Raw messages still stream, and their count matches the summary.
        let n = log.messages().map(|m| m.unwrap()).count() as u64;
        assert_eq!(n, info.messages);
        let err = LogReader::open(&path).unwrap().decoded().next().unwrap().unwrap_err();
        assert!(matches!(err, Error::Unsupported { .. }));
        let text = err.to_string();
        assert!(text.contains(name) && text.contains("ROS 1") && text.contains("convert"), "{text}");
        let mut log = ReadOptions::new().skip_bad(true).open(&path).unwrap();
        assert_eq!(log.decoded().count(), 0);
        assert_eq!(log.summary().skipped, n);
        assert!(log.summary().problems[0].contains("ROS 1"));
    }
}

#[test]
fn a_file_without_summary_streams() {
    let Some(path) = crate_file("zstd_chunk_with_padding.mcap") else { return };
    let mut log = LogReader::open(&path).unwrap();
    assert!(!log.has_summary());
    let info = log.info().unwrap();
    assert!(!info.has_summary && info.messages > 0 && info.truncated.is_none(), "{info:?}");
    let n = log.messages().map(|m| m.unwrap()).count() as u64;
    assert_eq!(n, info.messages);
    // The file has messages on channel 0 but no Channel record: listed, not decodable.
    assert_eq!(info.topics.len(), 1);
    assert_eq!(info.topics[0].messages, n);
    assert!(info.topics[0].unsupported.as_deref().unwrap().contains("no Channel record"), "{info:?}");
}

#[test]
fn a_truncated_crate_file_is_a_clear_error_or_a_recorded_stop() {
    let Some(path) = crate_file("chunk_not_closed.mcap") else { return };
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
    let err = items.last().unwrap().as_ref().unwrap_err().to_string();
    assert!(err.contains("log.mcap") && err.contains("chunk") && err.contains("CRC") && err.contains("--skip-bad"), "{err}");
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
    assert!(text.contains("bad.mcap: topic /joint_states: message 6 (log time 5006 ns)") && text.contains("field"), "{text}");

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
