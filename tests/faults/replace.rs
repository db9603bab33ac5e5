//! Outputs on a full disk (`RLIMIT_FSIZE`: writes past the limit fail with EFBIG): `train` leaves
//! no lone file, and a `--force` replacement that fails midway leaves the old output as it was.
use std::path::Path;

use super::fixtures;
use super::run::{Limit, cassette, cassette_with, names, snapshot};

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// The largest file under `dir` (a limit below it makes a rerun fail partway through).
fn largest_file(dir: &Path) -> u64 {
    snapshot(&[dir]).values().map(|b| b.len() as u64).max().unwrap()
}

/// A limit that lets metrics.parquet through and stops the policy: the disk fills between the
/// files, and no folder (nor a lone metrics.parquet) may be left.
#[test]
fn train_onto_a_nearly_full_disk_leaves_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let ds = fixtures::dataset(&dir.path().join("ds"), 3);
    let run = dir.path().join("run");
    let args = ["train", s(&ds), "--algo", "bc", "--steps", "20", "--threads", "1", "--out", s(&run)];
    cassette(&args).fails(0, &[]);
    let metrics = std::fs::metadata(run.join("metrics.parquet")).unwrap().len();
    let policy = std::fs::metadata(run.join("policy.safetensors")).unwrap().len();
    assert!(metrics < policy, "the limit must fall between the two files ({metrics} / {policy} bytes)");
    std::fs::remove_dir_all(&run).unwrap();
    cassette_with(&args, Limit::FileSize(metrics + 1)).fails(1, &["policy.safetensors", "File too large"]);
    assert_eq!(names(dir.path()), ["ds"], "a failed train left files");
}

/// Each command's output, written once, then replaced with `--force` under a file-size limit
/// below its largest file: the replacement fails (exit 1) and the old output is byte for byte
/// what it was, with no temporary beside it.
#[test]
fn a_failed_force_replacement_keeps_the_old_output() {
    let dir = tempfile::tempdir().unwrap();
    let ds = fixtures::dataset(&dir.path().join("ds"), 3);
    let other = fixtures::dataset(&dir.path().join("other"), 4);
    let convert_log = dir.path().join("log.mcap");
    cassette::convert::synthetic::write_log(&convert_log, 1.0, cassette::mcap::Compression::Zstd).unwrap();
    let recipe = fixtures::converter(
        dir.path(),
        "r.toml",
        &[
            ("# observation_layout = \"apex49\"", "observation_layout = \"apex49\""),
            ("# control_hz = 33.333333333333336", "control_hz = 33.333333333333336"),
        ],
    );
    let out = |n: &str| dir.path().join(n).to_str().unwrap().to_string();
    let (train, validate, export, merge, convert) =
        (out("train"), out("validate"), out("x.hdf5"), out("merged"), out("converted"));
    let cases: Vec<(&str, Vec<&str>)> = vec![
        (
            train.as_str(),
            vec!["train", s(&ds), "--algo", "bc", "--steps", "20", "--threads", "1", "--out", train.as_str()],
        ),
        (validate.as_str(), vec!["validate", s(&ds), "--steps", "20", "--workers", "1", "--out", validate.as_str()]),
        (export.as_str(), vec!["export", s(&ds), "--format", "d4rl", "--out", export.as_str()]),
        (merge.as_str(), vec!["merge", s(&ds), s(&other), "--weights", "1,1", "--out", merge.as_str()]),
        (convert.as_str(), vec!["convert", s(&convert_log), "--recipe", s(&recipe), "--out", convert.as_str()]),
    ];
    for (target, args) in &cases {
        let target = Path::new(target);
        // Validate's verdict on synthetic data may be "broken" (exit 1); its report is written all the same.
        let first = cassette(args);
        assert!(target.exists(), "{args:?} wrote no output: {}", first.stderr);
        let old = snapshot(&[target]);
        let before = names(dir.path());
        let mut again = args.clone();
        again.push("--force");
        let r = cassette_with(&again, Limit::FileSize(largest_file(target) / 2));
        // HDF5 reports a failed chunk write without the errno; the message names the file.
        let reason = if target.extension().is_some_and(|e| e == "hdf5") { "x.hdf5" } else { "File too large" };
        r.fails(1, &[reason]);
        assert_eq!(snapshot(&[target]), old, "{args:?}: the failed --force run changed the old output");
        assert_eq!(names(dir.path()), before, "{args:?}: the failed --force run left files");
    }
}
