//! Process hygiene: a closed stdout, non-UTF-8 paths, counts that would do nothing, and storage
//! failures (full disk, read-only file system, no permission) named in words with the path.
use std::ffi::OsStr;
use std::os::unix::ffi::OsStrExt;
use std::path::{Path, PathBuf};

use super::fixtures;
use super::run::{Limit, Tmpfs, cassette, cassette_with, names, skip};

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// `cassette … | head -0`: the process ends by SIGPIPE (141 in a shell), never with a panic,
/// and a dataset collected before the print is complete. Stdout or stderr on a full disk
/// (`> /dev/full`) is exit 1.
#[test]
fn closed_stdout_ends_quietly() {
    let dir = tempfile::tempdir().unwrap();
    let recipe = fixtures::recipe(dir.path(), "r.toml", &[]);
    let ds = dir.path().join("ds");
    let log = fixtures::mcap(&dir.path().join("run.mcap"));
    let data = fixtures::dataset(&dir.path().join("small"), 2);
    let cases: Vec<Vec<&str>> = vec![
        vec!["envs"],
        vec!["envs", "--json"],
        vec!["log-info", s(&log)],
        vec!["inspect", s(&data)],
        vec!["inspect", s(&data), "--json"],
        vec!["collect", s(&recipe), "--out", s(&ds), "--max-episodes", "1", "-q"],
    ];
    for args in &cases {
        let r = cassette_with(args, Limit::ClosedStdout);
        // Each case prints, so each meets the closed pipe.
        assert_eq!(r.signal, Some(libc::SIGPIPE), "{args:?}: exit code {:?}\n{}", r.code, r.stderr);
        assert!(!r.stderr.contains("panicked") && !r.stderr.contains("Broken pipe"), "{args:?}: {}", r.stderr);
    }
    cassette(&["inspect", s(&ds)]).fails(0, &["1 episodes"]);
    // Stdout on a full disk is an error said once (exit 1), not a panic.
    for args in [vec!["envs"], vec!["inspect", s(&data), "--json"]] {
        cassette_with(&args, Limit::FullStdout)
            .fails(1, &["cannot write to standard output", "no space left on device"]);
    }
    // Stderr there too: exit 1 with nowhere to say why, not a panic (101).
    cassette_with(&["inspect", s(&dir.path().join("nope"))], Limit::FullStderr).fails(1, &[]);
}

/// A path that is not UTF-8 cannot be written into a manifest or a JSON report: it is refused
/// as a usage error naming the argument before any work, and nothing is created.
#[test]
fn non_utf8_paths_work_or_fail_before_work() {
    let dir = tempfile::tempdir().unwrap();
    let recipe = fixtures::recipe(dir.path(), "r.toml", &[]);
    let ds = fixtures::dataset(&dir.path().join("ds"), 2);
    let log = fixtures::mcap(&dir.path().join("run.mcap"));
    let bad = |name: &str| -> PathBuf {
        let mut b = dir.path().as_os_str().as_bytes().to_vec();
        b.extend(b"/");
        b.extend(name.as_bytes());
        b.push(0xff);
        PathBuf::from(OsStr::from_bytes(&b))
    };
    let odd_log = bad("log");
    std::fs::copy(&log, &odd_log).unwrap();
    let before = names(dir.path());
    let os = |p: &Path| p.as_os_str().to_owned();
    let o = |v: &str| OsStr::new(v).to_owned();
    let cases: Vec<(&str, Vec<std::ffi::OsString>)> = vec![
        (
            "--hardware-log",
            vec![
                o("collect"),
                os(&recipe),
                o("--out"),
                os(&dir.path().join("c")),
                o("--max-episodes"),
                o("1"),
                o("--hardware-log"),
                os(&bad("logs")),
            ],
        ),
        ("--out", vec![o("collect"), os(&recipe), o("--out"), os(&bad("c")), o("--max-episodes"), o("1")]),
        ("<LOGS>", vec![o("log-info"), os(&odd_log), o("--json")]),
        ("<LOGS>", vec![o("log-info"), os(&odd_log)]),
        (
            "--out",
            vec![
                o("train"),
                os(&ds),
                o("--algo"),
                o("bc"),
                o("--steps"),
                o("20"),
                o("--threads"),
                o("1"),
                o("--out"),
                os(&bad("run")),
            ],
        ),
        (
            "--out",
            vec![o("validate"), os(&ds), o("--steps"), o("20"), o("--workers"), o("1"), o("--out"), os(&bad("v"))],
        ),
        ("--out", vec![o("export"), os(&ds), o("--format"), o("rllib"), o("--out"), os(&bad("x"))]),
        ("<DATASET>", vec![o("inspect"), os(&bad("ds"))]),
        ("--out", vec![o("split"), os(&ds), o("--train"), o("0.5"), o("--out"), os(&bad("a")), o("--json")]),
    ];
    for (arg, argv) in &cases {
        let r = cassette_with(argv, Limit::None);
        r.fails(2, &[arg, "not valid UTF-8"]);
        if argv.iter().any(|a| a == "--json") {
            assert_eq!(r.json_error()["kind"], "usage", "{argv:?}");
        }
        assert_eq!(names(dir.path()), before, "{argv:?}: a refused run created files");
    }
}

/// Counts that would do nothing and flag values the command cannot use are clap usage errors
/// (exit 2, kind "usage") before any work: nothing is trained, collected or written.
#[test]
fn zero_counts_are_usage_errors() {
    let dir = tempfile::tempdir().unwrap();
    let recipe = fixtures::recipe(dir.path(), "r.toml", &[]);
    let conv = fixtures::converter(dir.path(), "c.toml", &[]);
    let log = fixtures::mcap(&dir.path().join("run.mcap"));
    let ds = fixtures::dataset(&dir.path().join("ds"), 2);
    let other = fixtures::dataset(&dir.path().join("other"), 2);
    let file = fixtures::d4rl(&dir.path().join("d.hdf5"), 30, &[]);
    let out = dir.path().join("out");
    let (r, c, l, d, e, f, o) = (s(&recipe), s(&conv), s(&log), s(&ds), s(&other), s(&file), s(&out));
    let before = names(dir.path());
    let cases: Vec<Vec<&str>> = vec![
        vec!["train", d, "--out", o, "--steps", "0"],
        vec!["train", "--online", "hopper", "--out", o, "--steps", "0"],
        vec!["validate", d, "--out", o, "--steps", "0"],
        vec!["validate", d, "--out", o, "--eval-every", "0"],
        vec!["collect", r, "--out", o, "--plan", "0"],
        vec!["convert", l, "--recipe", c, "--out", o, "--plan", "0"],
        vec!["import", f, "--format", "d4rl", "--out", o, "--max-episode-steps", "0"],
        vec!["import", f, "--format", "d4rl", "--out", o, "--control-hz", "0"],
        vec!["import", f, "--format", "d4rl", "--out", o, "--control-hz", "nan"],
        vec!["import", f, "--format", "d4rl", "--out", o, "--env", "hoper"],
        vec!["merge", d, e, "--weights", "1,1", "--out", o, "--size", "0"],
        vec!["merge", d, e, "--weights", "1,-1", "--out", o],
        vec!["merge", d, e, "--weights", "1,1,1", "--out", o],
        vec!["export", d, "--format", "d4rl", "--out", o, "--gzip", "10"],
        vec!["split", d, "--train", "1.5", "--out", o],
        vec!["split", d, "--train", "0.5", "--out", o],
        vec!["study", "studies/quick.toml", "--out", o, "--jobs", "0"],
    ];
    for args in cases {
        cassette(&args).fails(2, &[]);
        let mut json = args.clone();
        json.push("--json");
        assert_eq!(cassette(&json).fails(2, &[]).json_error()["kind"], "usage", "{args:?}");
        assert_eq!(names(dir.path()), before, "{args:?}: a usage error created files");
    }
}

/// The commands that write each kind of file, with every output under `root`.
fn writers(root: &Path, inputs: &Path) -> Vec<(&'static str, Vec<String>)> {
    let i = |n: &str| inputs.join(n).to_str().unwrap().to_string();
    let o = |n: &str| root.join(n).to_str().unwrap().to_string();
    vec![
        (
            "mcap",
            vec![
                "collect".into(),
                i("r.toml"),
                "--out".into(),
                i("sim"),
                "--max-episodes".into(),
                "1".into(),
                "--hardware-log".into(),
                o("logs"),
            ],
        ),
        ("hdf5", vec!["export".into(), i("ds"), "--format".into(), "d4rl".into(), "--out".into(), o("x.hdf5")]),
        ("minari", vec!["export".into(), i("ds"), "--format".into(), "minari".into(), "--out".into(), o("m")]),
        (
            "parquet",
            vec!["import".into(), i("d.hdf5"), "--format".into(), "d4rl".into(), "--out".into(), o("imported")],
        ),
        ("rllib", vec!["export".into(), i("ds"), "--format".into(), "rllib".into(), "--out".into(), o("rllib")]),
        (
            "train",
            vec![
                "train".into(),
                i("ds"),
                "--algo".into(),
                "bc".into(),
                "--steps".into(),
                "20".into(),
                "--threads".into(),
                "1".into(),
                "--out".into(),
                o("run"),
            ],
        ),
    ]
}

fn inputs(dir: &Path) {
    fixtures::recipe(dir, "r.toml", &[]);
    fixtures::dataset(&dir.join("ds"), 40);
    fixtures::d4rl(&dir.join("d.hdf5"), 20_000, &[]);
}

/// Each writer onto a real full disk (a small tmpfs): exit 1 naming "no space left on device"
/// and the file, whichever library wrote it (the mcap crate alone said "I/O error from writing,
/// or reading a compression stream").
#[test]
fn enospc_is_named_with_the_path() {
    let Some(disk) = Tmpfs::mount("enospc_is_named_with_the_path", 32 << 10) else { return };
    let dir = tempfile::tempdir().unwrap();
    inputs(dir.path());
    for (what, args) in writers(disk.path(), dir.path()) {
        let r = cassette_with(&args, Limit::None);
        r.fails(1, &[s(disk.path())]);
        let text = r.stderr.to_lowercase();
        assert!(
            text.contains("no space left on device"),
            "{what}: the message should say the disk is full:\n{}",
            r.stderr
        );
        // Room again for the next writer.
        for e in std::fs::read_dir(disk.path()).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() { std::fs::remove_dir_all(&p).unwrap() } else { std::fs::remove_file(&p).unwrap() }
        }
    }
}

/// A read-only file system, and a folder the user may not write (as user nobody: root ignores
/// permission bits): named as such, with the path.
#[test]
fn erofs_and_eacces_are_named() {
    let dir = tempfile::tempdir().unwrap();
    inputs(dir.path());
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } != 0 {
        skip("erofs_and_eacces_are_named", "not root: cannot run a child as user nobody nor mount a tmpfs");
        return;
    }
    // The inputs are readable by nobody; the output folder is root's, 0755.
    let open = |p: &Path| std::fs::set_permissions(p, std::os::unix::fs::PermissionsExt::from_mode(0o755)).unwrap();
    open(dir.path());
    let locked = dir.path().join("locked");
    std::fs::create_dir(&locked).unwrap();
    open(&locked);
    for (what, args) in writers(&locked, dir.path()) {
        let args: Vec<String> = args
            .into_iter()
            .map(|a| if a.ends_with("/sim") { locked.join("sim").to_str().unwrap().into() } else { a })
            .collect();
        let r = cassette_with(&args, Limit::Nobody);
        r.fails(1, &[s(&locked)]);
        assert!(r.stderr.to_lowercase().contains("permission denied"), "{what}: {}", r.stderr);
    }
    let Some(disk) = Tmpfs::mount("erofs_and_eacces_are_named", 1 << 20) else { return };
    disk.read_only();
    for (what, args) in writers(disk.path(), dir.path()) {
        let r = cassette_with(&args, Limit::None);
        r.fails(1, &[s(disk.path())]);
        assert!(r.stderr.to_lowercase().contains("read-only file system"), "{what}: {}", r.stderr);
    }
}

/// A Minari `data/metadata.json` that is there but is not Minari's metadata is refused, naming the
/// file and the key; it was read as "no metadata" and the data imported (exit 0).
#[test]
fn minari_garbage_metadata_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let cases: &[(&str, &[u8], &str)] = &[
        ("binary", b"\x89PNG\r\n\x1a\n\xff\xfe garbage", "not UTF-8"),
        ("number", b"42", "metadata.json"),
        ("list", b"[1, 2, 3]", "metadata.json"),
        ("format", br#"{"data_format": 7}"#, "data_format"),
        ("space", br#"{"observation_space": 3}"#, "observation_space"),
        ("shape", br#"{"observation_space": "{\"type\": \"Box\", \"shape\": [x]}"}"#, "observation_space"),
        ("episodes", br#"{"total_episodes": "many"}"#, "total_episodes"),
        ("spec", br#"{"cassette_schema_version": 1, "cassette_spec": {"a": 1}}"#, "cassette_spec"),
        ("env", br#"{"env_spec": 5}"#, "env_spec"),
    ];
    for (name, bytes, key) in cases {
        let src = fixtures::minari(&dir.path().join(name), 2, &[]);
        std::fs::write(src.join("data/metadata.json"), bytes).unwrap();
        let out = dir.path().join(format!("{name}-out"));
        cassette(&["import", s(&src), "--format", "minari", "--out", s(&out)]).fails(1, &["metadata.json", key]);
        assert!(!out.exists(), "{name}: a refused import left output");
    }
    // The fixture's own metadata still imports.
    let good = fixtures::minari(&dir.path().join("good"), 2, &[]);
    cassette(&["import", s(&good), "--format", "minari", "--out", s(&dir.path().join("good-out"))]).fails(0, &[]);
}

/// `evaluate` reads the policy before the dataset: a missing policy is the error, not whatever
/// the dataset scan meets first (here a missing part).
#[test]
fn evaluate_checks_the_policy_before_reading_the_dataset() {
    let dir = tempfile::tempdir().unwrap();
    let ds = fixtures::dataset(&dir.path().join("ds"), 3);
    std::fs::remove_file(ds.join("data/part-00001.parquet")).unwrap();
    let policy = dir.path().join("nope.safetensors");
    let r = cassette(&["evaluate", s(&policy), "--dataset", s(&ds)]);
    r.fails(1, &["nope.safetensors"]);
    assert!(!r.stderr.contains("part-00001"), "{}", r.stderr);
}
