//! A dataset part as another tool (or a damaged disk) could leave it: a valid part written by
//! cassette with bytes patched and its tail cut, or arbitrary bytes. Decoding its episodes and
//! loading it into a replay buffer must return errors naming the part, never panic or allocate
//! without bound. The bytes are decoded in memory, through the checks and decoders the readers
//! of part files use (no file written per input).
#![no_main]
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use cassette::train::ReplayBuffer;
use cassette_data::dataset::reader::read_part_bytes;
use cassette_data::dataset::synthetic::{synthetic_episode, synthetic_spec};
use cassette_data::dataset::{DatasetSpec, DatasetWriter, ManifestMeta, WriteMode};
use libfuzzer_sys::fuzz_target;

fn scratch(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("cassette-fuzz-{}-{name}", std::process::id()))
}

/// A one-episode dataset's spec and part bytes (what the fuzzer patches).
fn base() -> (DatasetSpec, Vec<u8>) {
    let dir = scratch("part-ds");
    let _ = std::fs::remove_dir_all(&dir);
    let spec = synthetic_spec(4, 2, true);
    let w = DatasetWriter::create(&dir, spec.clone(), WriteMode::New).expect("scratch dataset");
    w.write_episode(&synthetic_episode(&spec, 0, 12)).expect("write");
    w.finish(ManifestMeta { name: "fuzz".into(), ..Default::default() }).expect("finish");
    let bytes = std::fs::read(dir.join("data/part-00000.parquet")).expect("part");
    let _ = std::fs::remove_dir_all(&dir);
    (spec, bytes)
}

static BASE: OnceLock<(DatasetSpec, Vec<u8>)> = OnceLock::new();

fuzz_target!(|data: &[u8]| {
    // libfuzzer-sys aborts in its panic hook; the reader catches the Parquet decoder's panics on
    // corrupt pages (as the CLI does), so the aborting hook is replaced by a silent one. A panic that escapes the
    // library still ends in libfuzzer-sys' catch_unwind, which aborts: a finding.
    static HOOK: std::sync::Once = std::sync::Once::new();
    HOOK.call_once(|| std::panic::set_hook(Box::new(|_| {})));
    let (spec, good) = BASE.get_or_init(base);
    let Some((&mode, rest)) = data.split_first() else { return };
    let bytes = if mode % 4 == 0 {
        rest.to_vec()
    } else {
        let mut b = good.clone();
        let mut rest = rest;
        if mode % 4 == 2 {
            if let Some((cut, r)) = rest.split_first_chunk::<2>() {
                b.truncate(usize::from(u16::from_le_bytes(*cut)) % (b.len() + 1));
                rest = r;
            }
        }
        for p in rest.chunks_exact(3) {
            if !b.is_empty() {
                // Patches near the footer too: offsets count from the end when the high bit is set.
                let off = usize::from(u16::from_le_bytes([p[0], p[1]]) & 0x7fff) % b.len();
                let at = if p[1] & 0x80 != 0 { b.len() - 1 - off } else { off };
                b[at] = p[2];
            }
        }
        b
    };
    let bytes = bytes::Bytes::from(bytes);
    let name = Path::new("data/part-00000.parquet");
    let _ = read_part_bytes(bytes.clone(), name, spec);
    let _ = ReplayBuffer::from_part_bytes(bytes, name, spec);
});
