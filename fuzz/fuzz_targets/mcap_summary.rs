//! MCAP files as a hostile tool could leave them: arbitrary bytes, or a valid cassette log with
//! bytes patched and its tail cut. Opening, `info` (the summary, or a scan), the metadata lookup
//! and a full decode pass must return errors, never panic, hang or allocate without bound.
#![no_main]
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::OnceLock;

use cassette_mcap::reader::{LogReader, ReadOptions};
use cassette_mcap::writer::{Compression, LogWriterOptions};
use libfuzzer_sys::fuzz_target;

fn scratch(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("cassette-fuzz-{}-{name}", std::process::id()))
}

/// A small valid log: two topics, a metadata record, chunks of 1 KiB, with or without zstd.
fn base(compression: Compression) -> Vec<u8> {
    let path = scratch("base.mcap");
    let mut w = LogWriterOptions::new().compression(compression).chunk_size(1024).create(&path).expect("scratch log");
    let mut cdr = vec![0u8, 1, 0, 0];
    cdr.extend((0..120u8).map(|i| i.wrapping_mul(37)));
    for i in 0..40u64 {
        let topic = if i % 3 == 0 { "/joint_states" } else { "/imu" };
        let ty = if i % 3 == 0 { "sensor_msgs/msg/JointState" } else { "sensor_msgs/msg/Imu" };
        w.write(topic, ty, 1_000_000 * i, &cdr).expect("write");
    }
    let meta = BTreeMap::from([
        ("control_hz".to_string(), "33.3".to_string()),
        ("observation_layout".into(), "apex49".into()),
    ]);
    w.write_metadata("cassette", meta).expect("metadata");
    w.finish().expect("finish");
    let bytes = std::fs::read(&path).expect("read back");
    let _ = std::fs::remove_file(&path);
    bytes
}

static BASES: OnceLock<[Vec<u8>; 2]> = OnceLock::new();

fuzz_target!(|data: &[u8]| {
    let Some((&mode, rest)) = data.split_first() else { return };
    let bytes = match mode % 3 {
        0 => rest.to_vec(),
        m => {
            // A valid log, optionally cut at a fuzzed length, then patched at fuzzed offsets.
            let bases = BASES.get_or_init(|| [base(Compression::Zstd), base(Compression::None)]);
            let mut b = bases[usize::from(mode & 0x10 != 0)].clone();
            let mut rest = rest;
            if m == 2 {
                if let Some((cut, r)) = rest.split_first_chunk::<2>() {
                    b.truncate(usize::from(u16::from_le_bytes(*cut)) % (b.len() + 1));
                    rest = r;
                }
            }
            for p in rest.chunks_exact(3) {
                if !b.is_empty() {
                    let at = usize::from(u16::from_le_bytes([p[0], p[1]])) % b.len();
                    b[at] = p[2];
                }
            }
            b
        }
    };
    let path = scratch("input.mcap");
    std::fs::write(&path, &bytes).expect("scratch file");
    if let Ok(r) = LogReader::open(&path) {
        let _ = r.info();
        let _ = r.metadata("cassette");
    }
    for skip in [false, true] {
        if let Ok(mut r) = ReadOptions::new().skip_bad(skip).open(&path) {
            for m in r.decoded().take(10_000) {
                if m.is_err() && !skip {
                    break;
                }
            }
        }
    }
});
