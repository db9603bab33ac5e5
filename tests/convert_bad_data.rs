//! `cassette convert` on bad input: a truncated file, a file with no summary, an undecodable
//! message. Each is a clear error (and leaves no dataset, not even a partial one) or, with
//! skip_bad, a counted skip; none panics.
mod common;

use std::path::{Path, PathBuf};

use cassette::convert::{self, ConvertOptions, ConvertSummary, recipe::ConvertRecipe, synthetic};
use cassette::mcap::{Compression, LogReader, LogWriterOptions};
use cassette::output::WriteMode;
use cassette::progress::Silent;
use common::{ROOT, assets};

fn recipe() -> (ConvertRecipe, String) {
    let text = std::fs::read_to_string(format!("{ROOT}/converters/cassie-ros2.toml")).unwrap();
    let text = format!("observation_layout = \"apex49\"\ncontrol_hz = 33.333333333333336\n{text}");
    (ConvertRecipe::parse(Path::new("cassie-ros2.toml"), &text).unwrap(), text)
}

fn run(logs: &[PathBuf], out: &Path, skip_bad: bool, mode: WriteMode) -> cassette::Result<ConvertSummary> {
    let (recipe, recipe_text) = recipe();
    let opts = ConvertOptions {
        logs: logs.to_vec(),
        recipe,
        recipe_text,
        recipe_path: "cassie-ros2.toml".into(),
        out: out.to_path_buf(),
        assets: assets(),
        mode,
        skip_bad,
        truth: None,
        reuse: Vec::new(),
    };
    convert::convert(&opts, &Silent)
}

/// Nothing under the output name, and no hidden partial folder either.
fn assert_nothing_written(out: &Path) {
    assert!(!out.exists(), "{} exists", out.display());
    assert!(!convert::partial_dir(out).exists(), "partial folder left behind");
}

#[test]
fn a_truncated_file_fails_cleanly_or_converts_its_readable_part_with_skip_bad() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("cut.mcap");
    synthetic::write_log(&log, 3.0, Compression::Zstd).unwrap();
    let bytes = std::fs::read(&log).unwrap();
    std::fs::write(&log, &bytes[..bytes.len() * 6 / 10]).unwrap();
    let out = dir.path().join("ds");
    let err = run(std::slice::from_ref(&log), &out, false, WriteMode::New).unwrap_err();
    assert!(matches!(err, cassette::Error::Damaged { .. }), "skip_bad would step over it: {err:?}");
    let err = err.to_string();
    assert!(err.contains("cut.mcap") && err.contains("truncated"), "{err}");
    assert_nothing_written(&out);

    let s = run(&[log], &out, true, WriteMode::New).unwrap();
    assert_eq!(s.truncated.len(), 1, "{s:?}");
    assert!(s.dropped_data() && s.episodes == 1 && s.transitions > 20, "{s:?}");
    assert!(out.join("manifest.json").exists());
}

#[test]
fn a_file_without_summary_converts() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("nosummary.mcap");
    synthetic::write_log(&log, 2.0, Compression::Zstd).unwrap();
    let full = run(std::slice::from_ref(&log), &dir.path().join("a"), false, WriteMode::New).unwrap();
    // Drop the footer and closing magic (37 bytes): the summary can no longer be found.
    let bytes = std::fs::read(&log).unwrap();
    std::fs::write(&log, &bytes[..bytes.len() - 37]).unwrap();
    assert!(!LogReader::open(&log).unwrap().has_summary());
    let s = run(&[log], &dir.path().join("b"), false, WriteMode::New).unwrap();
    assert_eq!((s.episodes, s.transitions, s.messages), (full.episodes, full.transitions, full.messages));
    assert!(!s.dropped_data());
}

/// Copies `src` into `dst`, replacing the payload of /imu message `bad` with garbage.
fn with_bad_imu(src: &Path, dst: &Path, bad: u64) {
    let mut r = LogReader::open(src).unwrap();
    let mut w = LogWriterOptions::new().create(dst).unwrap();
    for m in r.messages() {
        let m = m.unwrap();
        let data = if m.channel.topic == "/imu" && m.index == bad { vec![0, 1, 0, 0, 7, 7] } else { m.data.clone() };
        w.write(&m.channel.topic, &m.channel.schema_name, m.log_time_ns, &data).unwrap();
    }
    w.finish().unwrap();
}

#[test]
fn an_undecodable_message_is_an_error_naming_it_or_a_counted_skip() {
    let dir = tempfile::tempdir().unwrap();
    let good = dir.path().join("good.mcap");
    synthetic::write_log(&good, 2.0, Compression::Zstd).unwrap();
    let bad = dir.path().join("bad.mcap");
    with_bad_imu(&good, &bad, 1000);
    let out = dir.path().join("ds");
    let err = run(std::slice::from_ref(&bad), &out, false, WriteMode::New).unwrap_err();
    assert!(matches!(err, cassette::Error::BadMessage { .. }), "{err}");
    let text = err.to_string();
    assert!(text.contains("bad.mcap") && text.contains("/imu") && text.contains("message 1000"), "{text}");
    assert_nothing_written(&out);

    let s = run(&[bad], &out, true, WriteMode::New).unwrap();
    assert_eq!(s.skipped_messages, 1, "{s:?}");
    assert!(s.problems[0].contains("/imu"), "{:?}", s.problems);
    assert!(s.dropped_data());
}

#[test]
fn a_failed_file_leaves_no_dataset_and_resume_keeps_the_finished_files() {
    let dir = tempfile::tempdir().unwrap();
    let a = dir.path().join("a.mcap");
    let b = dir.path().join("b.mcap");
    synthetic::write_log(&a, 1.5, Compression::Zstd).unwrap();
    synthetic::write_log(&b, 1.5, Compression::Zstd).unwrap();
    let bytes = std::fs::read(&b).unwrap();
    std::fs::write(&b, &bytes[..bytes.len() / 2]).unwrap();
    let out = dir.path().join("ds");
    assert!(run(&[a.clone(), b.clone()], &out, false, WriteMode::New).is_err());
    assert_nothing_written(&out);
    // With --resume the partial folder survives the failure, and a rerun keeps file a.
    assert!(run(&[a.clone(), b.clone()], &out, false, WriteMode::Resume).is_err());
    assert!(!out.exists() && convert::partial_dir(&out).exists());
    synthetic::write_log(&b, 1.5, Compression::Zstd).unwrap();
    let s = run(&[a.clone(), b.clone()], &out, false, WriteMode::Resume).unwrap();
    assert_eq!((s.files_kept, s.inputs.len()), (1, 2), "{s:?}");
    let m = cassette::dataset::Manifest::read(&out).unwrap();
    assert_eq!(m.counts.episodes, 2);
    assert!(!convert::partial_dir(&out).exists());
    // The resumed dataset is the one an uninterrupted run writes (the kept file's counts included).
    let fresh = dir.path().join("fresh");
    run(&[a, b], &fresh, false, WriteMode::New).unwrap();
    assert_eq!(common::converted_files(&out), common::converted_files(&fresh));
    // An existing dataset is never overwritten without --force.
    let (logs, e) =
        (vec![dir.path().join("a.mcap")], run(&[dir.path().join("a.mcap")], &out, false, WriteMode::New).unwrap_err());
    assert!(matches!(e, cassette::Error::OutputExists { .. }), "{e}");
    assert!(run(&logs, &out, false, WriteMode::Force).is_ok());
}
