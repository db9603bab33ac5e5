//! Fault injection against the release binary: each case builds one bad input (or a fault such as
//! a full disk) and checks that cassette ends in time without a panic or abort, with the exit code
//! docs/reliability.md promises, a message naming the file and the field, and no input or output changed.
//! Each class has more than the one reproduction it was found with.
mod faults {
    pub mod convert;
    pub mod fixtures;
    pub mod foreign;
    pub mod hygiene;
    pub mod replace;
    pub mod run;
}

use faults::fixtures::{self, Key};
use faults::run::{Limit, cassette, cassette_with, names, snapshot};
use std::path::Path;

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

// ---- Foreign HDF5: shapes are checked before any index is taken ----

#[test]
fn d4rl_import_refuses_bad_shapes_naming_the_key() {
    let dir = tempfile::tempdir().unwrap();
    let cases: Vec<(&str, Vec<(&str, Key)>, &str)> = vec![
        ("scalar-rewards", vec![("rewards", Key::Scalar)], "rewards"),
        ("scalar-terminals", vec![("terminals", Key::Scalar)], "terminals"),
        ("scalar-observations", vec![("observations", Key::Scalar)], "observations"),
        ("wide-rewards", vec![("rewards", Key::Array(vec![30, 2]))], "rewards"),
        ("short-rewards", vec![("rewards", Key::Array(vec![29]))], "rewards"),
        ("short-timeouts", vec![("timeouts", Key::Array(vec![7]))], "timeouts"),
        ("cube-actions", vec![("actions", Key::Array(vec![30, 2, 2]))], "actions"),
        ("group-observations", vec![("observations", Key::Group)], "observations"),
        ("empty-width", vec![("observations", Key::Array(vec![30, 0]))], "observations"),
        ("huge-declared", vec![("observations", Key::Declared(vec![1 << 30, 4]))], "observations"),
        ("short-next", vec![("next_observations", Key::Array(vec![12, 3]))], "next_observations"),
        ("short-info-time", vec![("infos", Key::Group)], ""),
    ];
    for (name, over, key) in cases {
        let file = fixtures::d4rl(&dir.path().join(format!("{name}.hdf5")), 30, &over);
        if name == "short-info-time" {
            // infos/time shorter than the transitions it describes.
            // Without the lock: a child spawned by a test alongside may hold this fixture's
            // inherited descriptor, and its lock with it (see `cassette_with`).
            let f = hdf5::File::with_options().with_fapl(|p| p.file_locking(false)).open_rw(&file).unwrap();
            f.group("infos")
                .unwrap()
                .new_dataset::<f64>()
                .shape(4)
                .create("time")
                .unwrap()
                .write_raw(&[0.0f64; 4])
                .unwrap();
        }
        let out = dir.path().join(format!("{name}-out"));
        let before = snapshot(&[&file]);
        let r = cassette(&["import", s(&file), "--format", "d4rl", "--out", s(&out)]);
        r.fails(1, &[&format!("{name}.hdf5"), if key.is_empty() { "infos/time" } else { key }]);
        assert_eq!(snapshot(&[&file]), before, "{name}: the input changed");
        assert!(!out.exists(), "{name}: a failed import left {}", out.display());
    }
    assert!(names(dir.path()).iter().all(|n| !n.starts_with('.')), "temporaries left: {:?}", names(dir.path()));
}

#[test]
fn minari_import_refuses_bad_episode_shapes() {
    let dir = tempfile::tempdir().unwrap();
    let cases: Vec<(&str, Vec<(&str, Key)>, &str)> = vec![
        ("scalar-rewards", vec![("rewards", Key::Scalar)], "episode_0/rewards"),
        ("wide-rewards", vec![("rewards", Key::Array(vec![5, 3]))], "episode_0/rewards"),
        ("short-terminations", vec![("terminations", Key::Array(vec![4]))], "episode_0/terminations"),
        ("scalar-truncations", vec![("truncations", Key::Scalar)], "episode_0/truncations"),
        ("short-actions", vec![("actions", Key::Array(vec![3, 2]))], "episode_0/actions"),
        ("group-actions", vec![("actions", Key::Group)], "actions"),
    ];
    for (name, over, key) in cases {
        let src = fixtures::minari(&dir.path().join(name), 3, &over);
        let out = dir.path().join(format!("{name}-out"));
        let before = snapshot(&[&src]);
        cassette(&["import", s(&src), "--format", "minari", "--out", s(&out)]).fails(1, &["main_data.hdf5", key]);
        assert_eq!(snapshot(&[&src]), before, "{name}: the input changed");
        assert!(!out.exists(), "{name}: a failed import left output");
    }
}

/// A full disk under an import with writer threads: the writers fail, and the import must end
/// (it used to block forever in the reader's send) with exit 1 naming the file, leaving nothing.
#[test]
fn import_onto_a_full_disk_ends_with_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let file = fixtures::d4rl(&dir.path().join("big.hdf5"), 2000, &[]);
    let out = dir.path().join("out");
    let r = cassette_with(&["import", s(&file), "--format", "d4rl", "--out", s(&out)], Limit::FileSize(2048));
    r.fails(1, &["part-", "File too large"]);
    assert_eq!(names(dir.path()), ["big.hdf5"], "a failed import left files behind");
}

// ---- Recipes: absurd sizes and non-finite numbers name the key and the limit ----

#[test]
fn collect_refuses_absurd_and_non_finite_recipes_before_allocating() {
    let dir = tempfile::tempdir().unwrap();
    let cases: &[(&str, &[(&str, &str)], &str)] = &[
        ("cycles", &[("gait_cycles = 5", "gait_cycles = 1000000000000")], "episode.gait_cycles"),
        ("warmup", &[("warmup_seconds = 2.0", "warmup_seconds = 1e9")], "episode.warmup_seconds"),
        ("warmup-nan", &[("warmup_seconds = 2.0", "warmup_seconds = nan")], "episode.warmup_seconds"),
        ("count", &[("count = 7", "count = 1000000000")], "grid.speeds"),
        (
            "per-command",
            &[("episodes_per_command = 2", "episodes_per_command = 9223372036854775807")],
            "grid.episodes_per_command",
        ),
        ("duration-nan", &[("duration = 0.2", "duration = nan")], "push.duration"),
        ("duration-inf", &[("duration = 0.2", "duration = inf")], "push.duration"),
        ("start-inf", &[("start = [1.0, 3.0]", "start = [1.0, inf]")], "push.start"),
        ("start-nan", &[("start = [1.0, 3.0]", "start = [nan, 3.0]")], "push.start"),
        ("force-nan", &[("force = [40.0, 90.0]", "force = [nan, 90.0]")], "push.force"),
        ("force-inf", &[("force = [40.0, 90.0]", "force = [40.0, inf]")], "push.force"),
        ("imu-rate", &[("[push]", "[hardware_log]\nimu_hz = 1e12\n\n[push]")], "hardware_log.imu_hz"),
        ("lag", &[("[push]", "[hardware_log]\nestimator_lag_ms = 1e300\n\n[push]")], "hardware_log.estimator_lag_ms"),
    ];
    for (name, edits, key) in cases {
        let recipe = fixtures::recipe(dir.path(), &format!("{name}.toml"), edits);
        let out = dir.path().join(format!("{name}-out"));
        cassette(&["collect", s(&recipe), "--out", s(&out)]).fails(1, &[&format!("{name}.toml"), key]);
        assert!(!out.exists(), "{name}: a refused recipe created its output");
    }
}

/// A tiny `phase_add` makes gait cycles of billions of steps; refused once the expert is known.
#[test]
fn collect_refuses_episodes_too_long_for_memory() {
    let dir = tempfile::tempdir().unwrap();
    let recipe = fixtures::recipe(dir.path(), "phase.toml", &[("phase_add = 2.0", "phase_add = 1e-300")]);
    let out = dir.path().join("out");
    cassette(&["collect", s(&recipe), "--out", s(&out)]).fails(1, &["phase.toml", "episode.gait_cycles", "200000"]);
    assert!(!out.exists());
}

#[test]
fn convert_refuses_non_finite_and_unbounded_recipe_keys() {
    let dir = tempfile::tempdir().unwrap();
    let log = fixtures::mcap(&dir.path().join("run.mcap"));
    let cases: &[(&str, &[(&str, &str)], &str)] = &[
        ("hz-nan", &[("# control_hz = 33.333333333333336", "control_hz = nan")], "control_hz"),
        ("hz-inf", &[("# control_hz = 33.333333333333336", "control_hz = inf")], "control_hz"),
        ("phase", &[("# phase_add = 2.0", "phase_add = nan")], "phase_add"),
        ("gap", &[("max_gap_s = 0.01", "max_gap_s = inf")], "resample.max_gap_s"),
        ("window", &[("window = 256", "window = 1000000000000")], "resample.window"),
    ];
    for (name, edits, key) in cases {
        let recipe = fixtures::converter(dir.path(), &format!("{name}.toml"), edits);
        let out = dir.path().join(format!("{name}-out"));
        cassette(&["convert", s(&log), "--recipe", s(&recipe), "--out", s(&out)])
            .fails(1, &[&format!("{name}.toml"), key]);
        assert!(!out.exists());
    }
}

// ---- Logs: damage is an error, as docs/reliability.md says ----

#[test]
fn log_info_fails_on_truncated_and_foreign_files() {
    let dir = tempfile::tempdir().unwrap();
    let good = fixtures::mcap(&dir.path().join("good.mcap"));
    let bytes = std::fs::read(&good).unwrap();
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let text = dir.path().join("notes.mcap");
    std::fs::write(&text, "not a log\n").unwrap();
    let empty = dir.path().join("empty.mcap");
    std::fs::write(&empty, b"").unwrap();
    cassette(&["log-info", s(&good)]).fails(0, &["/imu"]);
    cassette(&["log-info", s(&cut)]).fails(1, &["cut.mcap", "truncated"]);
    cassette(&["log-info", s(&text)]).fails(1, &["notes.mcap", "not an MCAP file"]);
    cassette(&["log-info", s(&empty)]).fails(1, &["empty.mcap"]);
    // The good file is still reported when a bad one follows it.
    let r = cassette(&["log-info", s(&good), s(&cut)]);
    r.fails(1, &["cut.mcap"]);
    assert!(r.stdout.contains("good.mcap"), "{}", r.stdout);
    let j = cassette(&["log-info", s(&cut), "--json"]).json_error();
    assert_eq!(j["kind"], "mcap");
    assert!(j["path"].as_str().unwrap().ends_with("cut.mcap"), "{j}");
}

// ---- Usage and the JSON contract ----

#[test]
fn bad_counts_and_shards_are_usage_errors_everywhere() {
    let dir = tempfile::tempdir().unwrap();
    let recipe = fixtures::recipe(dir.path(), "r.toml", &[]);
    let out = dir.path().join("out");
    let ds = fixtures::dataset(&dir.path().join("ds"), 2);
    let (r, o, d) = (s(&recipe), s(&out), s(&ds));
    let cases: Vec<Vec<&str>> = vec![
        vec!["collect", r, "--out", o, "--workers", "0"],
        vec!["collect", r, "--out", o, "--max-episodes", "0"],
        vec!["collect", r, "--out", o, "--shard", "3/2"],
        vec!["collect", r, "--out", o, "--shard", "1/0"],
        vec!["collect", r, "--out", o, "--shard", "x"],
        vec!["collect", r, "--out", o, "--workers", "-1"],
        vec!["validate", d, "--workers", "0"],
        vec!["train", d, "--out", o, "--threads", "0"],
    ];
    for args in cases {
        cassette(&args).fails(2, &[]);
        let mut json = args.clone();
        json.push("--json");
        assert_eq!(cassette(&json).fails(2, &[]).json_error()["kind"], "usage");
    }
    assert!(!out.exists());
}

#[test]
fn errors_print_one_json_object_with_kind_and_path() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("nope");
    let j = cassette(&["inspect", s(&missing), "--json"]).fails(1, &["nope"]).json_error();
    assert_eq!(j["kind"], "io");
    assert!(j["path"].as_str().unwrap().contains("nope"), "{j}");
    let file = fixtures::d4rl(&dir.path().join("bad.hdf5"), 30, &[("rewards", Key::Scalar)]);
    let j = cassette(&["import", s(&file), "--format", "d4rl", "--out", s(&dir.path().join("o")), "--json"])
        .fails(1, &[])
        .json_error();
    assert_eq!(j["kind"], "invalid");
    assert!(j["error"].as_str().unwrap().contains("rewards"), "{j}");
}

// ---- Datasets: readers trust only what the manifest promises ----

#[test]
fn manifests_naming_files_outside_the_dataset_or_twice_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    for (name, edit, words) in [
        (
            "escape",
            ("part", serde_json::json!("../../elsewhere/part-00000.parquet")),
            ["episodes[0].part", "data/ folder"],
        ),
        ("absolute", ("part", serde_json::json!("/etc/passwd")), ["episodes[0].part", "data/ folder"]),
    ] {
        let ds = fixtures::dataset(&dir.path().join(name), 3);
        fixtures::edit_manifest(&ds, |m| m["episodes"][0][edit.0] = edit.1.clone());
        let before = snapshot(&[&ds]);
        for cmd in [
            vec!["inspect", s(&ds)],
            vec!["export", s(&ds), "--format", "rllib", "--out", s(&dir.path().join(format!("{name}-x")))],
        ] {
            cassette(&cmd).fails(1, &["manifest.json", words[0], words[1]]);
        }
        let merged = dir.path().join(format!("{name}-merged"));
        let other = fixtures::dataset(&dir.path().join(format!("{name}-other")), 2);
        cassette(&["merge", s(&ds), s(&other), "--weights", "1,1", "--out", s(&merged)]).fails(1, &[words[0]]);
        assert!(!merged.exists());
        assert_eq!(snapshot(&[&ds]), before);
    }
    let ds = fixtures::dataset(&dir.path().join("twice"), 3);
    fixtures::edit_manifest(&ds, |m| {
        let first = m["episodes"][0].clone();
        m["episodes"].as_array_mut().unwrap().push(first);
    });
    cassette(&["inspect", s(&ds)]).fails(1, &["manifest.json", "a second time"]);
}

#[test]
fn exports_and_split_check_the_parts_the_manifest_promises() {
    let dir = tempfile::tempdir().unwrap();
    let make = |name: &str, f: &dyn Fn(&Path)| {
        let ds = fixtures::dataset(&dir.path().join(name), 4);
        f(&ds);
        ds
    };
    let cases: Vec<(&str, std::path::PathBuf, &str)> = vec![
        (
            "missing",
            make("missing", &|d| std::fs::remove_file(d.join("data/part-00002.parquet")).unwrap()),
            "is missing",
        ),
        (
            "extra",
            make("extra", &|d| {
                std::fs::copy(d.join("data/part-00001.parquet"), d.join("data/part-00009.parquet")).map(drop).unwrap()
            }),
            "part-00009.parquet",
        ),
        (
            "empty",
            make("empty", &|d| std::fs::write(d.join("data/part-00003.parquet"), b"").unwrap()),
            "part-00003.parquet",
        ),
        (
            "swapped",
            make("swapped", &|d| {
                std::fs::copy(d.join("data/part-00001.parquet"), d.join("data/part-00002.parquet")).map(drop).unwrap()
            }),
            "part-00002.parquet",
        ),
    ];
    for (name, ds, words) in &cases {
        let before = snapshot(&[ds]);
        for format in ["rllib", "minari", "lerobot", "d4rl"] {
            let out = dir.path().join(format!("{name}-{format}"));
            let out = if format == "d4rl" { out.with_extension("hdf5") } else { out };
            cassette(&["export", s(ds), "--format", format, "--out", s(&out)]).fails(1, &[words]);
            assert!(!out.exists(), "{name}: export {format} left output");
        }
        let (a, b) = (dir.path().join(format!("{name}-a")), dir.path().join(format!("{name}-b")));
        let outs = format!("{},{}", s(&a), s(&b));
        cassette(&["split", s(ds), "--train", "0.5", "--out", &outs]).fails(1, &[words]);
        assert!(!a.exists() && !b.exists());
        assert_eq!(&snapshot(&[ds]), &before, "{name}: the input changed");
    }
}

#[test]
fn merge_refuses_repeated_data() {
    let dir = tempfile::tempdir().unwrap();
    let a = fixtures::dataset(&dir.path().join("a"), 3);
    let b = dir.path().join("b");
    std::fs::create_dir_all(b.join("data")).unwrap();
    for f in ["manifest.json", "data/part-00000.parquet", "data/part-00001.parquet", "data/part-00002.parquet"] {
        std::fs::copy(a.join(f), b.join(f)).unwrap();
    }
    let out = dir.path().join("out");
    // The same dataset twice, by path and as a copy.
    cassette(&["merge", s(&a), s(&a), "--weights", "1,1", "--out", s(&out)]).fails(1, &["same dataset", "a"]);
    cassette(&["merge", s(&a), s(&b), "--weights", "1,1", "--out", s(&out)]).fails(1, &["same dataset"]);
    // A part copied over another: its episode would be read twice.
    let c = fixtures::dataset(&dir.path().join("c"), 4);
    fixtures::edit_manifest(&c, |m| m["name"] = "c".into());
    std::fs::copy(c.join("data/part-00001.parquet"), c.join("data/part-00002.parquet")).unwrap();
    cassette(&["merge", s(&a), s(&c), "--weights", "1,1", "--by", "episodes", "--out", s(&out)])
        .fails(1, &["part-00002.parquet", "episode"]);
    assert!(!out.exists(), "a refused merge left output");
}

/// The heat map on a full disk: the drawing library reports success on a short file, so the PNG
/// is checked before it is moved into place; the run fails and leaves no PNG, not a 0-byte one.
#[test]
fn heatmap_on_a_full_disk_fails_and_leaves_no_png() {
    let dir = tempfile::tempdir().unwrap();
    let ds = fixtures::dataset(&dir.path().join("ds"), 3);
    let png = dir.path().join("cov.png");
    cassette_with(&["inspect", s(&ds), "--deep", "--heatmap", s(&png)], Limit::FileSize(64)).fails(1, &["cov.png"]);
    assert_eq!(names(dir.path()), ["ds"], "a failed heat map left files");
    let r = cassette(&["inspect", s(&ds), "--deep", "--heatmap", s(&png)]);
    assert_eq!(r.code, Some(0), "the fixture is clean: {}", r.stderr);
    assert!(std::fs::read(&png).unwrap().ends_with(b"IEND\xaeB`\x82"), "with room the PNG is complete");
}

// ---- Regressions found by the fuzz targets (fuzz/) ----

/// fuzz/mcap_summary: a chunk header claiming 1.4 PB uncompressed made the decompressor reserve it
/// (abort). The claim is now checked against a bound before anything is allocated.
#[test]
fn a_chunk_claiming_petabytes_is_a_bad_chunk_not_an_abort() {
    let dir = tempfile::tempdir().unwrap();
    let log = fixtures::mcap_with(&dir.path().join("z.mcap"), cassette::mcap::writer::Compression::Zstd);
    let mut b = std::fs::read(&log).unwrap();
    let at = fixtures::first_chunk(&b) + 9 + 16;
    b[at..at + 8].copy_from_slice(&(1u64 << 50).to_le_bytes());
    b.truncate(b.len() * 3 / 4); // no summary: log-info scans the chunks
    std::fs::write(&log, &b).unwrap();
    cassette(&["log-info", s(&log)]).fails(1, &["z.mcap", "uncompressed bytes"]);
}

/// fuzz/part_read: one zeroed byte in a byte-stream-split page made parquet 60 index out of
/// bounds (exit 101). The reader catches the decoder's panic and names the damaged part.
#[test]
fn a_corrupt_page_is_a_damaged_part_not_a_panic() {
    let dir = tempfile::tempdir().unwrap();
    let ds = dir.path().join("ds");
    let spec = cassette::dataset::synthetic::synthetic_spec(4, 2, true);
    let w = cassette::dataset::DatasetWriter::create(&ds, spec.clone(), cassette::dataset::WriteMode::New).unwrap();
    w.write_episode(&cassette::dataset::synthetic::synthetic_episode(&spec, 0, 12)).unwrap();
    w.finish(cassette::dataset::ManifestMeta { name: "fuzz".into(), ..Default::default() }).unwrap();
    let part = ds.join("data/part-00000.parquet");
    let mut b = std::fs::read(&part).unwrap();
    let n = b.len();
    b[1155 % n] = 0;
    std::fs::write(&part, &b).unwrap();
    for cmd in [vec!["inspect", s(&ds)], vec!["export", s(&ds), "--format", "rllib", "--out", s(&dir.path().join("x"))]]
    {
        cassette(&cmd).fails(1, &["part-00000.parquet"]);
    }
}

/// fuzz/mcap_summary: a chunk nested inside a chunk, claiming 2⁶⁰ bytes, made the chunk reader
/// reserve them (abort). Chunks are now inflated by cassette, which reads only the records a chunk
/// may hold.
#[test]
fn a_chunk_inside_a_chunk_is_a_bad_chunk_not_an_abort() {
    fn record(op: u8, body: &[u8]) -> Vec<u8> {
        let mut r = vec![op];
        r.extend((body.len() as u64).to_le_bytes());
        r.extend(body);
        r
    }
    fn string(s: &str) -> Vec<u8> {
        let mut r = (s.len() as u32).to_le_bytes().to_vec();
        r.extend(s.as_bytes());
        r
    }
    fn chunk(uncompressed: u64, compression: &str, records: &[u8]) -> Vec<u8> {
        let mut b = [0u64.to_le_bytes(), 0u64.to_le_bytes(), uncompressed.to_le_bytes()].concat();
        b.extend(0u32.to_le_bytes());
        b.extend(string(compression));
        b.extend((records.len() as u64).to_le_bytes());
        b.extend(records);
        record(0x06, &b)
    }
    let log_of = |name: &str, inner: &[u8]| {
        let mut file = b"\x89MCAP0\r\n".to_vec();
        file.extend(record(0x01, &[string("ros2"), string("faults")].concat()));
        file.extend(chunk(inner.len() as u64, "", inner));
        file.extend(record(0x0F, &0u32.to_le_bytes()));
        file.extend(record(
            0x02,
            &[0u64.to_le_bytes().to_vec(), 0u64.to_le_bytes().to_vec(), 0u32.to_le_bytes().to_vec()].concat(),
        ));
        file.extend(b"\x89MCAP0\r\n");
        let log = std::env::temp_dir().join(format!("cassette-faults-{}-{name}", std::process::id()));
        std::fs::write(&log, &file).unwrap();
        log
    };
    let log = log_of("nested.mcap", &chunk(1 << 60, "zstd", &[0; 4]));
    cassette(&["log-info", s(&log)]).fails(1, &["nested.mcap", "chunk record inside it"]);
    // Found next: a 3-byte attachment inside a chunk made mcap's record parser slice out of bounds.
    let short = log_of("attachment.mcap", &record(0x09, &[0; 3]));
    cassette(&["log-info", s(&short)]).fails(1, &["attachment.mcap", "opcode 0x09"]);
    let _ = (std::fs::remove_file(&log), std::fs::remove_file(&short));
}
