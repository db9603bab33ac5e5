//! Folders, files and situations cassette did not make: `--force` onto a user's folder, two
//! writers on one output, resume after the inputs changed, a recipe naming what a log lacks, parts
//! whose rows are out of order, and a copied dataset merged with itself.
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use cassette::convert::synthetic::write_log;
use cassette::dataset::Dataset;
use cassette::mcap::Compression;

use super::convert::recipe as converter;
use super::fixtures;
use super::run::{ROOT, assets, cassette, names, snapshot};

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// A user's project folder that happens to have a `data/` subfolder.
fn user_folder(dir: &Path) -> PathBuf {
    let p = dir.join("project");
    std::fs::create_dir_all(p.join("data")).unwrap();
    std::fs::write(p.join("data").join("results.csv"), "run,score\n1,0.5\n").unwrap();
    std::fs::write(p.join("notes.txt"), "mine").unwrap();
    p
}

#[test]
fn force_replaces_only_what_cassette_made() {
    let dir = tempfile::tempdir().unwrap();
    let ds = fixtures::dataset(&dir.path().join("ds"), 3);
    let other = fixtures::dataset(&dir.path().join("other"), 2);
    let d4rl = fixtures::d4rl(&dir.path().join("in.hdf5"), 30, &[]);
    let log = dir.path().join("log.mcap");
    write_log(&log, 1.0, Compression::Zstd).unwrap();
    let recipe = converter(dir.path(), "recipe.toml", &[]);
    let collect_recipe = fixtures::recipe(dir.path(), "collect.toml", &[]);
    let minari = fixtures::minari(&dir.path().join("minari-ds"), 2, &[]);
    let user = user_folder(dir.path());
    // Every writer, each pointed with --force at a folder cassette did not make.
    let writers = |out: &str| -> Vec<Vec<String>> {
        let v = |a: &[&str]| a.iter().map(|x| x.to_string()).collect::<Vec<_>>();
        vec![
            v(&["collect", s(&collect_recipe), "--out", out, "--max-episodes", "1", "--force"]),
            v(&["convert", s(&log), "--recipe", s(&recipe), "--out", out, "--force"]),
            v(&["merge", s(&ds), s(&other), "--weights", "0.5,0.5", "--out", out, "--force"]),
            v(&["split", s(&ds), "--train", "0.5", "--out", &format!("{out},{out}-b"), "--force"]),
            v(&["import", s(&d4rl), "--format", "d4rl", "--out", out, "--force"]),
            v(&["export", s(&ds), "--format", "minari", "--out", out, "--force"]),
            v(&["export", s(&ds), "--format", "rllib", "--out", out, "--force"]),
            v(&["export", s(&ds), "--format", "lerobot", "--out", out, "--force"]),
            v(&["train", s(&ds), "--algo", "bc", "--steps", "10", "--eval-every", "0", "--out", out, "--force"]),
            v(&["validate", s(&ds), "--steps", "10", "--out", out, "--force"]),
        ]
    };
    for target in [&user, &minari, &ds.join("data")] {
        let before = snapshot(&[&user, &minari, &ds]);
        for args in writers(s(target)) {
            let args: Vec<&str> = args.iter().map(String::as_str).collect();
            let r = cassette(&args);
            r.fails(1, &["was not made by cassette", "--force replaces only cassette's own outputs", s(target)]);
            assert_eq!(snapshot(&[&user, &minari, &ds]), before, "{args:?} changed a folder it did not make");
        }
        let r = cassette(&["--json", "export", s(&ds), "--format", "rllib", "--out", s(target), "--force"]);
        assert_eq!(r.json_error()["kind"], "not_ours");
    }
    assert!(cassette(&["inspect", s(&ds)]).code == Some(0), "the dataset whose data/ was the target is intact");
    // A file that is not of the kind being written is not replaced either.
    let notes = user.join("notes.txt");
    cassette(&["export", s(&ds), "--format", "d4rl", "--out", s(&notes), "--force"])
        .fails(1, &["was not made by cassette", "a file of 4 bytes"]);
    assert_eq!(std::fs::read_to_string(&notes).unwrap(), "mine");
    // What cassette made is replaced, by any writer: a dataset by a newer dataset, an export by an export.
    let out = dir.path().join("mine");
    for args in [writers(s(&out))[2].clone(), writers(s(&out))[5].clone(), writers(s(&out))[2].clone()] {
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        assert_eq!(cassette(&args).code, Some(0), "{args:?}");
        let marker: serde_json::Value =
            serde_json::from_slice(&std::fs::read(out.join(".cassette-output.json")).unwrap()).unwrap();
        assert_eq!(marker["made_by"], "cassette");
        assert_eq!(marker["command"], format!("cassette {}", args[0]));
    }
    // An empty folder is anyone's.
    let empty = dir.path().join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    assert_eq!(cassette(&["merge", s(&ds), s(&other), "--weights", "0.5,0.5", "--out", s(&empty)]).code, Some(0));
    assert!(!names(dir.path()).iter().any(|n| n.ends_with(".lock")), "no lock file left: {:?}", names(dir.path()));
}

/// A collect run in the background, with the path of its lock file.
fn start_collect(recipe: &Path, out: &Path) -> std::process::Child {
    let child = Command::new(env!("CARGO_BIN_EXE_cassette"))
        .arg("--assets")
        .arg(assets())
        .args(["-q", "collect", s(recipe), "--out", s(out), "--force"])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let lock = out.with_file_name(format!(".{}.lock", out.file_name().unwrap().to_str().unwrap()));
    let start = Instant::now();
    while !lock.exists() {
        assert!(start.elapsed() < Duration::from_secs(60), "the first collect never took its lock");
        std::thread::sleep(Duration::from_millis(10));
    }
    child
}

#[test]
fn a_second_writer_is_refused_at_once_naming_the_first() {
    let dir = tempfile::tempdir().unwrap();
    let recipe = fixtures::recipe(dir.path(), "collect.toml", &[]);
    let out = dir.path().join("ds");
    let mut first = start_collect(&recipe, &out);
    let pid = first.id();
    for extra in [&["--force"][..], &["--resume"], &["--max-episodes", "1"]] {
        let mut args = vec!["collect", s(&recipe), "--out", s(&out)];
        args.extend_from_slice(extra);
        let started = Instant::now();
        let r = cassette(&args);
        r.fails(1, &["is being written by another cassette", &format!("pid {pid}"), "collect"]);
        assert!(started.elapsed() < Duration::from_secs(10), "refused at once, not after a wait");
    }
    let r = cassette(&["--json", "collect", s(&recipe), "--out", s(&out), "--force"]);
    assert_eq!(r.json_error()["kind"], "busy");
    assert!(first.wait().unwrap().success(), "the first run is not disturbed");
    let d = Dataset::open(&out).unwrap();
    assert_eq!(d.manifest.counts.episodes, 14, "one run's episodes, whole");
    assert_eq!(cassette(&["inspect", s(&out)]).code, Some(0));
    assert_eq!(names(dir.path()), ["collect.toml", "ds"], "no lock or staging left");
}

#[test]
fn a_killed_writer_leaves_no_lock_behind() {
    let dir = tempfile::tempdir().unwrap();
    let recipe = fixtures::recipe(dir.path(), "collect.toml", &[]);
    let out = dir.path().join("ds");
    let mut first = start_collect(&recipe, &out);
    // SAFETY: kill(2) on our own child.
    unsafe { libc::kill(first.id() as i32, libc::SIGKILL) };
    first.wait().unwrap();
    // The lock file is still there, but the kernel dropped the lock with the process.
    let r = cassette(&["collect", s(&recipe), "--out", s(&out), "--max-episodes", "2", "--force"]);
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    assert_eq!(Dataset::open(&out).unwrap().manifest.counts.episodes, 2);
    assert_eq!(names(dir.path()), ["collect.toml", "ds"]);
}

#[test]
fn convert_resume_refuses_work_made_under_another_recipe() {
    let dir = tempfile::tempdir().unwrap();
    let good = dir.path().join("a.mcap");
    write_log(&good, 2.0, Compression::Zstd).unwrap();
    let bad = dir.path().join("b.mcap");
    std::fs::write(&bad, b"not an mcap file").unwrap();
    let recipe = converter(dir.path(), "recipe.toml", &[]);
    let out = dir.path().join("ds");
    // An interrupted run: the good log converted, then the bad one stops it; --resume keeps the partial.
    cassette(&["convert", s(&good), s(&bad), "--recipe", s(&recipe), "--out", s(&out), "--resume"])
        .fails(1, &["b.mcap"]);
    assert!(names(dir.path()).contains(&".ds.partial".to_string()));
    let edited = converter(dir.path(), "edited.toml", &[("min_steps = 2", "min_steps = 3")]);
    let r = cassette(&["convert", s(&good), "--recipe", s(&edited), "--out", s(&out), "--resume"]);
    r.fails(1, &["convert-state.json", "other inputs than this run", "the converter recipe", "--force"]);
    let r = cassette(&["convert", s(&good), "--recipe", s(&recipe), "--out", s(&out), "--resume", "--skip-bad"]);
    r.fails(1, &["--skip-bad (off then)"]);
    // The same inputs resume, keeping the converted log.
    let r = cassette(&["--json", "convert", s(&good), "--recipe", s(&recipe), "--out", s(&out), "--resume"]);
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    let summary: serde_json::Value = serde_json::from_str(r.stdout.lines().last().unwrap()).unwrap();
    assert_eq!(summary["files_kept"], 1);
    let m = Dataset::open(&out).unwrap().manifest;
    assert_eq!(m.recipe_text, std::fs::read_to_string(&recipe).unwrap());
    assert!(
        m.assets.keys().any(|k| k.ends_with("scene.xml")),
        "the model the kinematics read is recorded: {:?}",
        m.assets
    );
}

#[test]
fn a_topic_the_log_lacks_is_an_error_unless_the_recipe_gives_a_default() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("log.mcap");
    write_log(&log, 2.0, Compression::Zstd).unwrap();
    let out = dir.path().join("ds");
    let renamed = converter(dir.path(), "cmd.toml", &[("topic = \"/command\"", "topic = \"/cmd_vel\"")]);
    let r = cassette(&["convert", s(&log), "--recipe", s(&renamed), "--out", s(&out)]);
    r.fails(
        1,
        &[
            "log.mcap",
            "topics.command.topic",
            "/cmd_vel",
            "it holds:",
            "/command (cassette_msgs/msg/Command)",
            "topics.command.default",
        ],
    );
    assert!(!out.exists());
    for (key, from, to) in [
        ("topics.imu.topic", "topic = \"/imu\"", "topic = \"/imu_raw\""),
        ("topics.action.topic", "topic = \"/action\"", "topic = \"/pd\""),
    ] {
        let r = converter(dir.path(), "t.toml", &[(from, to)]);
        cassette(&["convert", s(&log), "--recipe", s(&r), "--out", s(&out)]).fails(1, &[key, "it holds:"]);
    }
    // An explicit default converts such a log, with that command.
    let defaulted = converter(
        dir.path(),
        "default.toml",
        &[("topic = \"/command\"", "topic = \"/cmd_vel\"\ndefault = [0.5, 0.1]")],
    );
    let r = cassette(&["convert", s(&log), "--recipe", s(&defaulted), "--out", s(&out)]);
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    let ep = Dataset::open(&out).unwrap().episodes().next().unwrap().unwrap();
    assert!(ep.command_speed.iter().all(|&v| v == 0.5) && ep.command_turn_rate.iter().all(|&v| v == 0.1));
    // A topic given two roles: the second would never see a message.
    let twice = converter(dir.path(), "twice.toml", &[("topic = \"/state_estimate\"", "topic = \"/imu\"")]);
    let r = cassette(&["convert", s(&log), "--recipe", s(&twice), "--out", s(&dir.path().join("ds2"))]);
    r.fails(1, &["twice.toml", "topics.state.topic", "topics.imu.topic names too"]);
}

/// Swaps two rows of the first part with pyarrow (a user's edit): the rows are then out of step order.
fn swap_rows(ds: &Path) {
    let part = ds.join("data/part-00000.parquet");
    let code = "import sys, pyarrow.parquet as pq\nt = pq.read_table(sys.argv[1])\nidx = list(range(t.num_rows)); idx[3], idx[4] = idx[4], idx[3]\npq.write_table(t.take(idx), sys.argv[1])";
    let python = format!("{ROOT}/.deps/venv/bin/python");
    let out = Command::new(python).args(["-c", code, s(&part)]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
}

#[test]
fn rows_out_of_step_order_are_refused_by_every_reader() {
    let dir = tempfile::tempdir().unwrap();
    let ds = fixtures::dataset(&dir.path().join("ds"), 3);
    let other = fixtures::dataset(&dir.path().join("other"), 2);
    swap_rows(&ds);
    let out = |n: &str| dir.path().join(n).to_str().unwrap().to_string();
    let cases: Vec<Vec<String>> = [
        vec!["inspect", s(&ds)],
        vec!["export", s(&ds), "--format", "d4rl", "--out", &out("x.hdf5")],
        vec!["export", s(&ds), "--format", "minari", "--out", &out("m")],
        vec!["export", s(&ds), "--format", "rllib", "--out", &out("r")],
        vec!["export", s(&ds), "--format", "lerobot", "--out", &out("l")],
        vec!["split", s(&ds), "--train", "0.5", "--out", &format!("{},{}", out("a"), out("b"))],
        vec!["merge", s(&ds), s(&other), "--weights", "0.5,0.5", "--out", &out("mix")],
        vec!["train", s(&ds), "--algo", "bc", "--steps", "10", "--eval-every", "0", "--out", &out("run")],
    ]
    .into_iter()
    .map(|a| a.into_iter().map(String::from).collect())
    .collect();
    for args in cases {
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let r = cassette(&args);
        r.fails(1, &["part-00000.parquet", "episode 0", "step is 4, expected 3"]);
    }
    assert_eq!(names(dir.path()), ["ds", "other"], "nothing written from rows out of order");
}

#[test]
fn merge_knows_a_copy_by_its_content_not_its_manifest_bytes() {
    let dir = tempfile::tempdir().unwrap();
    let a = fixtures::dataset(&dir.path().join("a"), 10);
    let b = dir.path().join("b");
    std::fs::create_dir_all(b.join("data")).unwrap();
    for e in std::fs::read_dir(a.join("data")).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), b.join("data").join(e.file_name())).unwrap();
    }
    // The copy's manifest re-formatted (compact JSON) and renamed: other bytes, the same episodes.
    let mut m: serde_json::Value = serde_json::from_slice(&std::fs::read(a.join("manifest.json")).unwrap()).unwrap();
    m["name"] = "my-copy".into();
    std::fs::write(b.join("manifest.json"), serde_json::to_vec(&m).unwrap()).unwrap();
    let out = dir.path().join("mix");
    cassette(&["merge", s(&a), s(&b), "--weights", "0.5,0.5", "--out", s(&out)])
        .fails(1, &["is the same dataset as", s(&a)]);
    assert!(!out.exists());
    // Part of a dataset merged back with it: allowed, and the shared episodes are named.
    let (half, rest) = (dir.path().join("half"), dir.path().join("rest"));
    assert_eq!(
        cassette(&["split", s(&a), "--train", "0.5", "--out", &format!("{},{}", s(&half), s(&rest))]).code,
        Some(0)
    );
    // Weights 2:1 by episodes take every episode of both, so all of `half` repeats `a`.
    let r = cassette(&["--json", "merge", s(&a), s(&half), "--weights", "2,1", "--by", "episodes", "--out", s(&out)]);
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    let notes = r.stdout.lines().last().unwrap().to_string();
    assert!(
        notes.contains("5 episodes taken from")
            && notes.contains("hold the same observations, actions and rewards as episodes of"),
        "{notes}"
    );
}
