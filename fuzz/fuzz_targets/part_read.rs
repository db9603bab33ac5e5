//! A dataset part as another tool (or a damaged disk) could leave it: a valid part written by
//! cassette with bytes patched and its tail cut, or arbitrary bytes. Reading the dataset's
//! episodes must return errors naming the part, never panic or allocate without bound.
#![no_main]
use std::path::PathBuf;
use std::sync::OnceLock;

use cassette::dataset::synthetic::{synthetic_episode, synthetic_spec};
use cassette::dataset::{Dataset, DatasetWriter, ManifestMeta, WriteMode};
use libfuzzer_sys::fuzz_target;

fn scratch(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("cassette-fuzz-{}-{name}", std::process::id()))
}

/// A one-episode dataset; its part's bytes are what the fuzzer patches.
fn base() -> (PathBuf, Vec<u8>) {
    let dir = scratch("part-ds");
    let _ = std::fs::remove_dir_all(&dir);
    let spec = synthetic_spec(4, 2, true);
    let w = DatasetWriter::create(&dir, spec.clone(), WriteMode::New).expect("scratch dataset");
    w.write_episode(&synthetic_episode(&spec, 0, 12)).expect("write");
    w.finish(ManifestMeta { name: "fuzz".into(), ..Default::default() }).expect("finish");
    let bytes = std::fs::read(dir.join("data/part-00000.parquet")).expect("part");
    (dir, bytes)
}

static BASE: OnceLock<(PathBuf, Vec<u8>)> = OnceLock::new();

fuzz_target!(|data: &[u8]| {
    // libfuzzer-sys aborts in its panic hook; the reader catches the Parquet decoder's panics on
    // corrupt pages (as the CLI does), so the aborting hook is replaced by a silent one. A panic that escapes the
    // library still ends in libfuzzer-sys' catch_unwind, which aborts: a finding.
    static HOOK: std::sync::Once = std::sync::Once::new();
    HOOK.call_once(|| std::panic::set_hook(Box::new(|_| {})));
    let (dir, good) = BASE.get_or_init(base);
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
                let off = usize::from(u16::from_le_bytes([p[0], p[1]] ) & 0x7fff) % b.len();
                let at = if p[1] & 0x80 != 0 { b.len() - 1 - off } else { off };
                b[at] = p[2];
            }
        }
        b
    };
    std::fs::write(dir.join("data/part-00000.parquet"), &bytes).expect("scratch part");
    let ds = Dataset::open(dir).expect("the manifest is not fuzzed");
    for ep in ds.episodes() {
        let _ = ep;
    }
    let _ = cassette::train::ReplayBuffer::from_dataset(&ds, 1);
});
