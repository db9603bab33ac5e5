//! `cassette collect --hardware-log`: the logs open in the Python peers (mcap + mcap-ros2-support,
//! rosbags) and follow schemas/hardware-log.md, the noise matches the recipe, the dataset is the
//! same with and without the flag, logs are the same whatever the workers, and resume completes
//! missing logs.
use common::*;
use std::path::{Path, PathBuf};

mod common;

const TEST_NOISE: &str = r#"
[hardware_log]
joint_states_hz = 1000.0
state_estimate_hz = 500.0
gyro_noise = 0.01
[hardware_log.drop_probability]
imu = 0.0
joint_states = 0.05
"#;

/// The small test recipe cut to `episodes`, with a `[hardware_log]` section appended.
fn recipe(dir: &Path, seed: u64, extra: &str) -> PathBuf {
    std::fs::create_dir_all(dir).unwrap();
    let path = small_recipe(dir, seed);
    let text = std::fs::read_to_string(&path).unwrap() + extra;
    std::fs::write(&path, text).unwrap();
    path
}

fn collect(recipe: &Path, out: &Path, extra: &[&str]) -> std::process::Output {
    let mut args = vec!["collect", recipe.to_str().unwrap(), "--out", out.to_str().unwrap(), "-q"];
    args.extend_from_slice(extra);
    let o = cassette(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    o
}

/// Every episode-*.mcap in `dir`, with its bytes.
fn logs(dir: &Path) -> Vec<(String, Vec<u8>)> {
    files_with_extension(dir, "mcap")
}

#[test]
fn logs_read_back_with_the_python_peers_and_follow_the_contract() {
    let tmp = tempfile::tempdir().unwrap();
    let r = recipe(tmp.path(), 5, TEST_NOISE);
    let (out, logdir) = (tmp.path().join("ds"), tmp.path().join("logs"));
    let o = collect(&r, &out, &["--max-episodes", "2", "--hardware-log", logdir.to_str().unwrap(), "--json"]);
    let summary: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(summary["hardware_log"]["files"], 2, "{summary}");
    assert!(summary["hardware_log"]["bytes"].as_u64().unwrap() > 10_000);
    let manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("manifest.json")).unwrap()).unwrap();
    assert_eq!(manifest["extra"]["hardware_log"]["noise"]["gyro_noise"], 0.01, "noise model in the manifest");

    let py = std::process::Command::new(python())
        .arg(format!("{ROOT}/tests/py/hwlog_check.py"))
        .args([&logdir, &out])
        .output()
        .expect("run `make deps` to create the test venv");
    assert!(py.status.success(), "hwlog_check.py: {}", String::from_utf8_lossy(&py.stderr));
    let report: serde_json::Value = serde_json::from_slice(&py.stdout).unwrap();
    let files = report["files"].as_array().unwrap();
    assert_eq!(files.len(), 2);
    let joint_names: Vec<&str> = cassette::hwlog::JOINT_NAMES.to_vec();
    let (motor_bits, joint_bits) = (13, 18);
    for (i, f) in files.iter().enumerate() {
        let name = f["name"].as_str().unwrap();
        assert_eq!(name, format!("episode-{i:06}.mcap"));
        assert_eq!(f["profile"], "ros2");
        assert_eq!(f["has_statistics"], true);
        assert_eq!(f["compressions"], serde_json::json!(["zstd"]));
        let meta = &f["metadata"]["cassette"];
        for key in [
            "episode",
            "seed",
            "recipe",
            "observation_layout",
            "control_hz",
            "sim_hz",
            "phase_add",
            "phase_period",
            "noise",
            "tool_version",
        ] {
            assert!(meta.get(key).is_some(), "{name}: metadata lacks {key}: {meta}");
        }
        assert_eq!(meta["seed"], "5");
        assert_eq!(meta["observation_layout"], "apex49");
        let noise: serde_json::Value = serde_json::from_str(meta["noise"].as_str().unwrap()).unwrap();
        assert_eq!(noise["gyro_noise"], 0.01);

        // Exactly the five contract topics: no ground truth (contact forces, foot or pelvis velocity).
        let topics = f["topics"].as_object().unwrap();
        let types: Vec<(&str, &str)> = topics.iter().map(|(k, v)| (k.as_str(), v["type"].as_str().unwrap())).collect();
        assert_eq!(
            types,
            [
                ("/action", "cassette_msgs/msg/Action"),
                ("/command", "cassette_msgs/msg/Command"),
                ("/imu", "sensor_msgs/msg/Imu"),
                ("/joint_states", "sensor_msgs/msg/JointState"),
                ("/state_estimate", "nav_msgs/msg/Odometry"),
            ]
        );
        for (topic, t) in topics {
            assert_eq!(
                (t["schema_encoding"].as_str(), t["message_encoding"].as_str()),
                (Some("ros2msg"), Some("cdr")),
                "{topic}"
            );
            assert!(t["late_ns_min"].as_i64().unwrap() >= 0, "{topic}: received before measured");
            assert_eq!(f["rosbags_counts"][topic], t["count"], "{topic}: rosbags reads as many messages");
            assert_eq!(f["rosbags_types"][topic], t["type"], "{topic}");
        }
        assert_eq!(topics["/imu"]["frame"], "pelvis");
        assert_eq!(
            (topics["/state_estimate"]["frame"].as_str(), topics["/state_estimate"]["child_frame"].as_str()),
            (Some("world"), Some("pelvis"))
        );
        assert_eq!(topics["/action"]["width"], 10);
        assert!(topics["/imu"]["max_quat_norm_error"].as_f64().unwrap() < 1e-9);
        let g = topics["/imu"]["accel_z_mean"].as_f64().unwrap();
        assert!((8.0..11.5).contains(&g), "specific force ~ +g on z: {g}");

        // Counts and rates: one /action and /command per dataset row; /imu every physics step
        // (2 kHz, no drops here), /state_estimate at 500 Hz, /joint_states at 1 kHz with 5 % lost.
        let rows = f["dataset_rows"].as_u64().unwrap();
        let sim_steps = rows * 60;
        assert_eq!(topics["/action"]["count"].as_u64(), Some(rows));
        assert_eq!(topics["/command"]["count"].as_u64(), Some(rows));
        assert_eq!(topics["/imu"]["count"].as_u64(), Some(sim_steps));
        let est = topics["/state_estimate"]["count"].as_u64().unwrap();
        assert!(est <= sim_steps / 4 && est as f64 > sim_steps as f64 / 4.0 * 0.97, "{est}");
        let js = topics["/joint_states"]["count"].as_u64().unwrap() as f64;
        let want = sim_steps as f64 / 2.0;
        assert!(js < want * 0.99 && js > want * 0.90, "joint states {js} of {want}: 5 % drops");
        let steps = &f["stamp_steps_ns"];
        assert_eq!(steps["/imu"], serde_json::json!([500_000, 500_000]), "2 kHz stamps");
        assert_eq!(steps["/state_estimate"][0], 2_000_000, "500 Hz stamps");
        assert_eq!(steps["/action"], serde_json::json!([30_000_000, 30_000_000]), "33.3 Hz control stamps");

        // Joint names in contract order, positions on the encoder grid.
        let names: Vec<&str> = f["joint_names"].as_array().unwrap().iter().map(|n| n.as_str().unwrap()).collect();
        assert_eq!(names, joint_names);
        let gear = [25.0, 25.0, 16.0, 16.0, 50.0];
        for row in f["positions"].as_array().unwrap() {
            for (j, p) in row.as_array().unwrap().iter().enumerate() {
                let step = if j < 10 {
                    std::f64::consts::TAU / f64::powi(2.0, motor_bits) / gear[j % 5]
                } else {
                    std::f64::consts::TAU / f64::powi(2.0, joint_bits)
                };
                let k = p.as_f64().unwrap() / step;
                assert!((k - k.round()).abs() < 1e-6, "{name}: joint {j} position {p} is not on its {step:e} rad grid");
            }
        }
    }
    // Gyro minus truth (the dataset's qvel at the control rows), episode bias removed.
    let std = report["gyro_residual_std"].as_f64().unwrap();
    let pairs = report["gyro_pairs"].as_u64().unwrap();
    assert!(pairs > 60, "{pairs}");
    assert!((std - 0.01).abs() < 0.001, "gyro noise std {std}, recipe 0.01 ({pairs} samples × 3 axes)");
}

#[test]
fn dataset_unchanged_by_the_flag_and_logs_identical_whatever_the_workers() {
    let tmp = tempfile::tempdir().unwrap();
    let r = recipe(tmp.path(), 9, "");
    let d = |n: &str| tmp.path().join(n);
    collect(&r, &d("plain"), &["--max-episodes", "3"]);
    collect(&r, &d("one"), &["--max-episodes", "3", "--hardware-log", d("logs1").to_str().unwrap()]);
    collect(&r, &d("two"), &["--max-episodes", "3", "--workers", "2", "--hardware-log", d("logs2").to_str().unwrap()]);
    assert_eq!(parts(&d("plain")).len(), 3);
    assert_eq!(parts(&d("plain")), parts(&d("one")), "the dataset is byte-identical with and without --hardware-log");
    assert_eq!(parts(&d("one")), parts(&d("two")));
    let (a, b) = (logs(&d("logs1")), logs(&d("logs2")));
    assert_eq!(a.len(), 3);
    assert!(a == b, "1 and 2 workers write the same log bytes");

    // Another seed draws other noise.
    let r2 = recipe(&d("other"), 10, "");
    collect(&r2, &d("three"), &["--max-episodes", "1", "--hardware-log", d("logs3").to_str().unwrap()]);
    assert_ne!(logs(&d("logs3"))[0], a[0]);
}

#[test]
fn resume_completes_missing_logs_and_never_keeps_partials() {
    let tmp = tempfile::tempdir().unwrap();
    let r = recipe(tmp.path(), 4, "");
    let d = |n: &str| tmp.path().join(n);
    let logdir = d("logs");
    let flag = ["--max-episodes", "3", "--hardware-log", logdir.to_str().unwrap()];
    collect(&r, &d("ds"), &flag);
    let full = logs(&logdir);
    let full_parts = parts(&d("ds"));

    // As after an interruption: one log missing (its episode in the dataset), one dataset part
    // missing (its log present), a temporary of an unfinished log, no manifest.
    std::fs::remove_file(logdir.join("episode-000001.mcap")).unwrap();
    let part = std::fs::read_dir(d("ds").join("data"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.to_string_lossy().ends_with(".parquet"))
        .max()
        .unwrap();
    std::fs::remove_file(&part).unwrap();
    std::fs::remove_file(d("ds").join("manifest.json")).unwrap();
    std::fs::write(logdir.join(".episode-000002.mcap.partial"), b"cut short").unwrap();

    let refused = cassette(&[
        "collect",
        r.to_str().unwrap(),
        "--out",
        d("ds2").to_str().unwrap(),
        "-q",
        "--hardware-log",
        logdir.to_str().unwrap(),
    ]);
    assert!(
        !refused.status.success() && stderr(&refused).contains("--force"),
        "a new run refuses a folder of logs: {}",
        stderr(&refused)
    );

    let mut args = flag.to_vec();
    args.extend(["--resume", "--json"]);
    let o = collect(&r, &d("ds"), &args);
    let summary: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(summary["complete"], true);
    assert_eq!(summary["collected_episodes"], 1, "only the missing part is written again");
    assert_eq!(summary["hardware_log"]["kept"], 2);
    assert!(logs(&logdir) == full, "the resumed logs equal the uninterrupted ones");
    assert_eq!(parts(&d("ds")), full_parts);
    let names: Vec<String> =
        std::fs::read_dir(&logdir).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    assert!(!names.iter().any(|n| n.ends_with(".partial")), "{names:?}");

    // A log rate that does not divide 2 kHz is refused before anything is written.
    let r4 = recipe(&d("r4"), 4, "[hardware_log]\nimu_hz = 300.0\n");
    let o = cassette(&[
        "collect",
        r4.to_str().unwrap(),
        "--out",
        d("ds4").to_str().unwrap(),
        "-q",
        "--hardware-log",
        d("logs4").to_str().unwrap(),
    ]);
    assert!(!o.status.success() && stderr(&o).contains("hardware_log.imu_hz"), "{}", stderr(&o));
    assert!(!d("ds4").exists(), "nothing written");

    // Another noise model in the same folder is refused on resume.
    let r3 = recipe(&d("r3"), 4, "[hardware_log]\ngyro_noise = 0.5\n");
    let ds = d("ds");
    let mut args = vec!["collect", r3.to_str().unwrap(), "--out", ds.to_str().unwrap(), "-q", "--resume"];
    args.extend(flag);
    let o = cassette(&args);
    assert!(!o.status.success(), "{}", stdout(&o));
}

#[test]
fn a_killed_run_leaves_only_valid_logs_and_resumes_to_the_same_bytes() {
    let tmp = tempfile::tempdir().unwrap();
    let r = recipe(tmp.path(), 6, "");
    let d = |n: &str| tmp.path().join(n);
    let (full_logs, killed_logs) = (d("full-logs"), d("killed-logs"));
    collect(&r, &d("full"), &["--hardware-log", full_logs.to_str().unwrap()]);

    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_cassette"))
        .args([
            "--assets",
            assets().to_str().unwrap(),
            "collect",
            r.to_str().unwrap(),
            "--out",
            d("killed").to_str().unwrap(),
            "-q",
        ])
        .args(["--hardware-log", killed_logs.to_str().unwrap()])
        .spawn()
        .unwrap();
    let start = std::time::Instant::now();
    let count = |dir: &Path| {
        std::fs::read_dir(dir)
            .map(|d| d.filter(|e| e.as_ref().unwrap().path().extension().is_some_and(|x| x == "mcap")).count())
            .unwrap_or(0)
    };
    while count(&killed_logs) < 2 && start.elapsed() < std::time::Duration::from_secs(60) {
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let kept = logs(&killed_logs);
    assert!(kept.len() >= 2 && kept.len() < 6, "killed after {} logs", kept.len());
    // Every final-named log is complete: it opens with its summary and matches the full run's.
    let full = logs(&full_logs);
    for (name, bytes) in &kept {
        let info = cassette::mcap::LogReader::open(killed_logs.join(name)).unwrap().info().unwrap();
        assert!(info.topics.len() == 5, "{name}");
        assert!(full.iter().any(|(n, b)| n == name && b == bytes), "{name} equals the uninterrupted run's");
    }
    collect(&r, &d("killed"), &["--resume", "--hardware-log", killed_logs.to_str().unwrap()]);
    assert!(logs(&killed_logs) == full, "the resumed logs equal the uninterrupted ones");
    assert_eq!(parts(&d("killed")), parts(&d("full")));
}

/// `--force` with `--hardware-log` writes the new logs in a hidden folder beside the old ones and
/// swaps it in only when the run has finished: a killed run leaves the old logs byte for byte. A
/// folder holding anything besides logs is never replaced.
#[test]
fn a_killed_force_run_keeps_the_old_logs_and_foreign_folders_are_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let d = |n: &str| tmp.path().join(n);
    let r = recipe(tmp.path(), 4, "");
    let logdir = d("logs");
    let flag = ["--max-episodes", "3", "--workers", "1", "--hardware-log", logdir.to_str().unwrap()];
    collect(&r, &d("ds"), &flag);
    let old = logs(&logdir);
    assert_eq!(old.len(), 3);

    let staged = d(".logs.tmp");
    let staged_logs = || {
        std::fs::read_dir(&staged)
            .map(|d| d.flatten().filter(|e| e.file_name().to_string_lossy().ends_with(".mcap")).count())
            .unwrap_or(0)
    };
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_cassette"))
        .args([
            "--assets",
            assets().to_str().unwrap(),
            "collect",
            r.to_str().unwrap(),
            "--out",
            d("ds").to_str().unwrap(),
            "-q",
            "--force",
            "--seed",
            "5",
        ])
        .args(flag)
        .spawn()
        .unwrap();
    let start = std::time::Instant::now();
    while staged_logs() == 0 && start.elapsed() < std::time::Duration::from_secs(60) {
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(staged_logs() > 0, "the --force run staged no log within 60 s");
    assert!(logs(&logdir) == old, "a killed --force run changed the old logs");

    let mut args = flag.to_vec();
    args.extend(["--force", "--seed", "5"]);
    collect(&r, &d("ds"), &args);
    let new = logs(&logdir);
    assert_eq!(new.len(), 3);
    assert!(new != old, "another seed, other noise");
    assert!(!staged.exists(), "no stage left behind");

    std::fs::write(logdir.join("notes.txt"), "mine").unwrap();
    let ds = d("ds");
    let mut refused = vec!["collect", r.to_str().unwrap(), "--out", ds.to_str().unwrap(), "-q"];
    refused.extend(args);
    let o = cassette(&refused);
    assert!(!o.status.success() && stderr(&o).contains("--force") && stderr(&o).contains("logs"), "{}", stderr(&o));
    assert!(logdir.join("notes.txt").exists() && logs(&logdir) == new, "a refused --force touched the folder");
}

/// `[hardware_log] state_estimate = "inekf"`: `/state_estimate` is the on-board invariant EKF's,
/// run on the log's own noisy messages. The log's metadata and the manifest say which, the logs are
/// the same bytes whatever the workers, the converter reads them with no estimator lag, and a
/// misspelt value is refused naming the field.
#[test]
fn logs_estimated_on_board_say_so_and_convert_against_the_truth() {
    let tmp = tempfile::tempdir().unwrap();
    let d = |n: &str| tmp.path().join(n);
    let r = recipe(&d("r"), 9, "\n[hardware_log]\nstate_estimate = \"inekf\"\n");
    collect(&r, &d("one"), &["--max-episodes", "2", "--hardware-log", d("logs1").to_str().unwrap()]);
    collect(&r, &d("two"), &["--max-episodes", "2", "--workers", "2", "--hardware-log", d("logs2").to_str().unwrap()]);
    let (a, b) = (logs(&d("logs1")), logs(&d("logs2")));
    assert_eq!(a.len(), 2);
    assert!(a == b, "the filter runs the same whatever the workers");
    let manifest = std::fs::read_to_string(d("one").join("manifest.json")).unwrap();
    assert!(manifest.contains("\"state_estimate\": \"inekf\""), "{manifest}");
    let meta = cassette::hwlog::read_metadata(&d("logs1").join("episode-000000.mcap")).unwrap();
    assert_eq!(meta.noise.state_estimate, cassette::hwlog::StateEstimator::Inekf);

    let recipe = format!("{}/converters/cassie-ros2.toml", ROOT);
    let logs_glob: Vec<String> = files_with_extension(&d("logs1"), "mcap")
        .into_iter()
        .map(|(n, _)| d("logs1").join(n).display().to_string())
        .collect();
    let mut args = vec!["convert"];
    args.extend(logs_glob.iter().map(String::as_str));
    let (out, truth) = (d("converted").display().to_string(), d("one").display().to_string());
    args.extend(["--recipe", &recipe, "--out", &out, "--truth", &truth, "--json", "-q"]);
    let o = cassette(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let total = v["fidelity"]["total"]["correlation"].as_f64().unwrap();
    let forward = v["fidelity"]["terms"]["forward_velocity"]["correlation"].as_f64().unwrap();
    assert!(
        total > 0.93 && forward > 0.93,
        "relabelled from the filter's estimate: total {total}, forward {forward}\n{v}"
    );
    // converters/cassie-imu.toml ignores the state topic and runs the filter over /imu and /joint_states.
    let imu_recipe = format!("{}/converters/cassie-imu.toml", ROOT);
    let out2 = d("imu-only").display().to_string();
    let mut args2 = vec!["convert"];
    args2.extend(logs_glob.iter().map(String::as_str));
    args2.extend(["--recipe", &imu_recipe, "--out", &out2, "--truth", &truth, "--json", "-q"]);
    let o = cassette(&args2);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["inputs"][0]["pelvis"], "inekf", "{v}");
    let total = v["fidelity"]["total"]["correlation"].as_f64().unwrap();
    assert!(total > 0.93, "relabelled without the state topic: total {total}\n{v}");

    // Without the key the filter runs too (the default); noisy-truth is said as such.
    let default = self::recipe(&d("rd"), 9, "");
    collect(&default, &d("three"), &["--max-episodes", "1", "--hardware-log", d("logs3").to_str().unwrap()]);
    let meta = cassette::hwlog::read_metadata(&d("logs3").join("episode-000000.mcap")).unwrap();
    assert_eq!(meta.noise.state_estimate, cassette::hwlog::StateEstimator::Inekf);
    let nt = recipe_text_with(&r, "state_estimate = \"inekf\"", "state_estimate = \"noisy-truth\"");
    collect(&nt, &d("four"), &["--max-episodes", "1", "--hardware-log", d("logs4").to_str().unwrap()]);
    let meta = cassette::hwlog::read_metadata(&d("logs4").join("episode-000000.mcap")).unwrap();
    assert_eq!(meta.noise.state_estimate, cassette::hwlog::StateEstimator::NoisyTruth);
    assert!(
        std::fs::read_to_string(d("four").join("manifest.json"))
            .unwrap()
            .contains("\"state_estimate\": \"noisy-truth\"")
    );
    assert_ne!(logs(&d("logs3"))[0].1, logs(&d("logs4"))[0].1, "another estimate, another log");

    let bad = recipe_text_with(&r, "state_estimate = \"inekf\"", "state_estimate = \"ekf\"");
    let o = cassette(&[
        "collect",
        bad.to_str().unwrap(),
        "--out",
        d("bad").to_str().unwrap(),
        "--hardware-log",
        d("badlogs").to_str().unwrap(),
        "-q",
    ]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("state_estimate") && stderr(&o).contains("ekf"), "{}", stderr(&o));
}

/// A copy of the recipe at `path` with `from` replaced by `to`.
fn recipe_text_with(path: &Path, from: &str, to: &str) -> PathBuf {
    let text = std::fs::read_to_string(path).unwrap().replace(from, to);
    let copy = path.with_file_name("changed.toml");
    std::fs::write(&copy, text).unwrap();
    copy
}

/// An IMU link that loses almost every message leaves the on-board filter intervals longer than
/// its 20 ms step: it propagates over them and counts them, and collect reports the count (the
/// logs and the dataset still written); a clean link reports nothing.
#[test]
fn the_on_board_filter_s_gaps_are_counted_and_reported() {
    let tmp = tempfile::tempdir().unwrap();
    let d = |n: &str| tmp.path().join(n);
    let lossy = recipe(&d("r"), 4, "\n[hardware_log.drop_probability]\nimu = 0.99\n");
    let o =
        collect(&lossy, &d("ds"), &["--max-episodes", "1", "--hardware-log", d("logs").to_str().unwrap(), "--json"]);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let gaps = v["hardware_log"]["filter"]["gaps"].as_u64().unwrap();
    assert!(gaps > 10, "{v}");
    assert_eq!(v["hardware_log"]["files"], 1, "{v}");
    let o = collect(&lossy, &d("ds2"), &["--max-episodes", "1", "--hardware-log", d("logs2").to_str().unwrap()]);
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains(&format!("on-board filter: {gaps} gaps in the IMU stream\n")), "{text}");
    // A log lost and the run resumed: the count is the log written again, and the line says so.
    let logs4 = d("logs4");
    collect(&lossy, &d("ds4"), &["--hardware-log", logs4.to_str().unwrap()]);
    std::fs::remove_file(logs4.join("episode-000001.mcap")).unwrap();
    let o = collect(&lossy, &d("ds4"), &["--resume", "--hardware-log", logs4.to_str().unwrap()]);
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("wrote 1 hardware logs") && text.contains("already there"), "{text}");
    assert!(text.contains("on-board filter (in the logs written now): "), "{text}");
    let clean = recipe(&d("c"), 4, "");
    let o = collect(&clean, &d("ds3"), &["--max-episodes", "1", "--hardware-log", d("logs3").to_str().unwrap()]);
    assert!(!String::from_utf8_lossy(&o.stdout).contains("on-board filter"));
}
