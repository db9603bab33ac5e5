//! Past one machine: a real local Ray cluster (a head and a second node joined to it, each one CPU,
//! on the loopback address 127.0.0.2) runs sharded collects through `python -m cassette_ray`.
//! The parts equal a single-process run of the same recipe and seed (sha256), a unit whose worker
//! is killed mid-run is retried and the dataset still completes identical, and bad input fails at
//! once saying which. A convert of several logs cut into batches gives the dataset one `cassette
//! convert` gives, and a quick study run through the driver trains the same policies and writes
//! the same table as `cassette study`. Uses the project venv (`make deps` installs ray); `ray stop` runs whatever happens.
mod common;
use common::{ROOT, assets, cassette, converted_files, quick_study_file, small_recipe, stderr, synthetic_log_recipe};
use sha2::{Digest, Sha256};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

/// Ray refuses 127.0.0.1 as a node address (it swaps in the host's address); 127.0.0.2 is loopback too.
const NODE_IP: &str = "127.0.0.2";
const PORT: &str = "26381";

fn venv_bin(name: &str) -> PathBuf {
    let p = Path::new(ROOT).join(".deps/venv/bin").join(name);
    assert!(p.exists(), "{} is missing; run `make deps` (it installs ray into the venv)", p.display());
    p
}

fn ray_command(args: &[&str]) -> Command {
    let mut c = Command::new(venv_bin("ray"));
    c.args(args).env("RAY_USAGE_STATS_ENABLED", "0");
    c
}

/// A two-node cluster; `ray stop` in Drop, so a failing test never leaves it running.
struct Cluster {
    _dir: tempfile::TempDir,
}

impl Cluster {
    fn start() -> Cluster {
        let dir = tempfile::tempdir().unwrap();
        let temp = dir.path().join("ray");
        let cluster = Cluster { _dir: dir };
        let head = ray_command(&["start", "--head", "--node-ip-address", NODE_IP, "--port", PORT, "--num-cpus", "1"])
            .args(["--include-dashboard=false", "--disable-usage-stats", "--temp-dir"])
            .arg(&temp)
            .output()
            .unwrap();
        assert!(head.status.success(), "ray start --head: {}", stderr(&head));
        let address = format!("{NODE_IP}:{PORT}");
        let second = ray_command(&[
            "start",
            "--address",
            &address,
            "--node-ip-address",
            NODE_IP,
            "--num-cpus",
            "1",
            "--disable-usage-stats",
        ])
        .output()
        .unwrap();
        assert!(second.status.success(), "ray start --address: {}", stderr(&second));
        cluster
    }
}

impl Drop for Cluster {
    fn drop(&mut self) {
        let _ = ray_command(&["stop", "--force"]).output();
    }
}

fn driver(args: &[&str]) -> std::process::Child {
    Command::new(venv_bin("python"))
        .args(["-m", "cassette_ray"])
        .args(args)
        .arg("--binary")
        .arg(env!("CARGO_BIN_EXE_cassette"))
        .env("PYTHONPATH", Path::new(ROOT).join("python"))
        .env("CASSETTE_ASSETS", assets())
        .env("RAY_USAGE_STATS_ENABLED", "0")
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap()
}

fn run_driver(args: &[&str]) -> Output {
    driver(args).wait_with_output().unwrap()
}

/// sha256 of every part file, by name.
fn part_hashes(dir: &Path) -> Vec<(String, String)> {
    common::parts(dir).into_iter().map(|(n, b)| (n, format!("{:x}", Sha256::digest(&b)))).collect()
}

fn manifest_counts(dir: &Path) -> (serde_json::Value, serde_json::Value) {
    let m: serde_json::Value = serde_json::from_slice(&std::fs::read(dir.join("manifest.json")).unwrap()).unwrap();
    (m["counts"].clone(), m["stats"].clone())
}

/// pid of the parent (the Ray worker) of the cassette unit process running shard `shard` into `out`.
fn unit_worker_pid(out: &Path, shard: &str) -> Option<u32> {
    let out = out.to_string_lossy().into_owned();
    for e in std::fs::read_dir("/proc").ok()?.flatten() {
        let Ok(cmd) = std::fs::read(e.path().join("cmdline")) else { continue };
        let args: Vec<String> = cmd.split(|b| *b == 0).map(|a| String::from_utf8_lossy(a).into_owned()).collect();
        if args.iter().any(|a| a == "--shard")
            && args.iter().any(|a| a == shard)
            && args.iter().any(|a| a.starts_with(&out))
        {
            let stat = std::fs::read_to_string(e.path().join("stat")).ok()?;
            let after = &stat[stat.rfind(')')? + 2..];
            return after.split(' ').nth(1)?.parse().ok();
        }
    }
    None
}

#[test]
fn sharded_collect_on_a_two_node_cluster_equals_one_process() {
    let dir = tempfile::tempdir().unwrap();
    let recipe = small_recipe(dir.path(), 7);
    let recipe_s = recipe.to_str().unwrap();

    // No cluster yet: fails at once naming the address.
    let started = Instant::now();
    let o = run_driver(&[
        "collect",
        recipe_s,
        "--out",
        dir.path().join("none").to_str().unwrap(),
        "--address",
        &format!("{NODE_IP}:{PORT}"),
    ]);
    assert!(!o.status.success(), "ran without a cluster");
    assert!(stderr(&o).contains(&format!("no Ray cluster at --address {NODE_IP}:{PORT}")), "{}", stderr(&o));
    assert!(started.elapsed() < Duration::from_secs(90), "took {:?} to notice there is no cluster", started.elapsed());

    let reference = dir.path().join("reference");
    let o = cassette(&["collect", recipe_s, "--out", reference.to_str().unwrap(), "-q"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let want = part_hashes(&reference);
    assert_eq!(want.len(), 6);

    let _cluster = Cluster::start();
    let address = format!("{NODE_IP}:{PORT}");

    // Three shards over two one-CPU nodes: identical parts, the same counts and stats.
    let out = dir.path().join("ray");
    let o = run_driver(&["collect", recipe_s, "--out", out.to_str().unwrap(), "--address", &address, "--shards", "3"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("3 units on 2 nodes"), "{}", stderr(&o));
    assert!(stderr(&o).contains("the units ran on 2 of 2 nodes; 0 needed a retry"), "{}", stderr(&o));
    assert!(stderr(&o).contains("completion: collected 0 episodes"), "{}", stderr(&o));
    assert_eq!(part_hashes(&out), want);
    assert_eq!(manifest_counts(&out), manifest_counts(&reference));
    assert!(!out.join(".units").exists(), "the units' folders are removed once gathered");

    // Reading at scale: Ray Data over DIR/data gives the totals `cassette inspect --json` gives.
    let inspect = dir.path().join("inspect.json");
    let o = cassette(&["--json", "inspect", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    std::fs::write(&inspect, &o.stdout).unwrap();
    let o = Command::new(venv_bin("python"))
        .arg(Path::new(ROOT).join("tests/py/ray_data_check.py"))
        .args([&address, out.to_str().unwrap(), inspect.to_str().unwrap()])
        .env("RAY_USAGE_STATS_ENABLED", "0")
        .output()
        .unwrap();
    assert!(o.status.success(), "ray data check: {}", stderr(&o));

    // A worker killed by pid mid-run: Ray runs its unit again; the dataset completes identical.
    let out = dir.path().join("killed");
    let child = driver(&["collect", recipe_s, "--out", out.to_str().unwrap(), "--address", &address, "--shards", "2"]);
    let deadline = Instant::now() + Duration::from_secs(120);
    let worker = loop {
        if let Some(pid) = unit_worker_pid(&out, "1/2") {
            break pid;
        }
        assert!(Instant::now() < deadline, "unit 1/2 never started");
        std::thread::sleep(Duration::from_millis(50));
    };
    std::thread::sleep(Duration::from_millis(300));
    assert!(Command::new("kill").args(["-9", &worker.to_string()]).status().unwrap().success());
    let o = child.wait_with_output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    // The completion step ran no episode itself: the killed unit's were written by its retry,
    // its second attempt; the other unit ran once.
    assert!(stderr(&o).contains("completion: collected 0 episodes"), "{}", stderr(&o));
    assert!(stderr(&o).contains("1 needed a retry"), "{}", stderr(&o));
    let attempts = |unit: &str| {
        stderr(&o)
            .lines()
            .find(|l| l.contains(&format!("unit {unit} on node")))
            .map(|l| l.rsplit("attempt ").next().unwrap().to_string())
    };
    let (killed, other) = (attempts("shard-0001-of-0002"), attempts("shard-0000-of-0002"));
    assert_eq!((killed.as_deref(), other.as_deref()), (Some("2"), Some("1")), "{}", stderr(&o));
    assert_eq!(part_hashes(&out), want);
    assert_eq!(manifest_counts(&out), manifest_counts(&reference));

    // A data error is reported with its command and stderr and not retried; the job exits 1.
    let bad = dir.path().join("bad.toml");
    std::fs::write(&bad, std::fs::read_to_string(&recipe).unwrap().replace("policies/apex/", "policies/none/"))
        .unwrap();
    let o = run_driver(&[
        "collect",
        bad.to_str().unwrap(),
        "--out",
        dir.path().join("bad").to_str().unwrap(),
        "--address",
        &address,
        "--shards",
        "2",
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let e = stderr(&o);
    assert!(e.contains("failed: exit 1:") && e.contains("collect") && e.contains("policies/none/"), "{e}");

    // A node without the binary or the assets: refused before any unit runs, naming the node.
    let missing = dir.path().join("no-such-cassette");
    let o = Command::new(venv_bin("python"))
        .args([
            "-m",
            "cassette_ray",
            "collect",
            recipe_s,
            "--out",
            dir.path().join("nobin").to_str().unwrap(),
            "--address",
            &address,
        ])
        .arg("--binary")
        .arg(&missing)
        .env("PYTHONPATH", Path::new(ROOT).join("python"))
        .env("CASSETTE_ASSETS", assets())
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("cassette binary") && stderr(&o).contains("no-such-cassette"), "{}", stderr(&o));
    let o = run_driver(&[
        "collect",
        recipe_s,
        "--out",
        dir.path().join("noassets").to_str().unwrap(),
        "--address",
        &address,
        "--assets",
        "/nonexistent/assets",
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("asset directory /nonexistent/assets is missing"), "{}", stderr(&o));
    assert!(!dir.path().join("noassets/data").exists(), "no unit ran");

    // A convert of five logs in three batches through the driver: the dataset one convert gives.
    let mut logs = Vec::new();
    for (i, seconds) in [1.5, 2.0, 2.5, 1.8, 3.0].into_iter().enumerate() {
        let log = dir.path().join(format!("log{i}.mcap"));
        cassette::convert::synthetic::write_log(&log, seconds, cassette::mcap::Compression::Zstd).unwrap();
        logs.push(log.display().to_string());
    }
    let converter = synthetic_log_recipe(dir.path(), "");
    let convert_args = |out: &Path| {
        let mut a: Vec<String> = logs.clone();
        a.extend(["--recipe".into(), converter.display().to_string(), "--out".into(), out.display().to_string()]);
        a
    };
    let local = dir.path().join("converted-local");
    let mut a = vec!["convert".to_string()];
    a.extend(convert_args(&local));
    let o = cassette(&a.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(o.status.success(), "{}", stderr(&o));
    let on_ray = dir.path().join("converted-ray");
    let mut a = vec!["convert".to_string()];
    a.extend(convert_args(&on_ray));
    a.extend(["--address".into(), address.clone(), "--batches".into(), "3".into()]);
    let o = run_driver(&a.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("3 units on 2 nodes") && stderr(&o).contains("took 5 files from the --reuse batches"),
        "{}",
        stderr(&o)
    );
    assert_eq!(converted_files(&on_ray), converted_files(&local), "the Ray convert wrote another dataset");
    assert!(!dir.path().join(".converted-ray.units").exists(), "the batches are removed once taken");

    // A quick study through the driver: one `train` task per run, then the completion step; the
    // same policies and table as the study run by cassette alone.
    let file = quick_study_file(dir.path(), &[0]);
    let local = dir.path().join("study-local");
    let o = cassette(&["study", file.to_str().unwrap(), "--out", local.to_str().unwrap(), "-q"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let on_ray = dir.path().join("study-ray");
    let o = run_driver(&["study", file.to_str().unwrap(), "--out", on_ray.to_str().unwrap(), "--address", &address]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("6 units on 2 nodes"), "{}", stderr(&o));
    for run in [
        "maze2d-umaze/bc-seed0",
        "maze2d-umaze/td3-seed0",
        "maze2d-umaze/td3bc-seed0",
        "hopper-random/bc-seed0",
        "hopper-random/td3bc-seed0",
    ] {
        let policy = |d: &Path| std::fs::read(d.join("runs").join(run).join("policy.safetensors")).unwrap();
        assert!(policy(&local) == policy(&on_ray), "{run}: the Ray run trained another policy");
    }
    let scores = |d: &Path| {
        let s: serde_json::Value = serde_json::from_slice(&std::fs::read(d.join("summary.json")).unwrap()).unwrap();
        s["cells"]
            .as_array()
            .unwrap()
            .iter()
            .map(|c| (c["dataset"].clone(), c["algo"].clone(), c["final_score"].clone(), c["best_score"].clone()))
            .collect::<Vec<_>>()
    };
    assert_eq!(scores(&on_ray), scores(&local));
    assert!(on_ray.join("results.parquet").is_file() && on_ray.join("figures/maze2d.png").is_file());
}

/// The node check a worker runs first: an output folder it cannot see is named as not shared
/// (one machine cannot unshare a folder, so the check runs here as a node would run it).
#[test]
fn a_node_that_cannot_see_the_output_folder_says_it_is_not_shared() {
    let dir = tempfile::tempdir().unwrap();
    let probe = dir.path().join("out/.units/.probe-1");
    let code = format!(
        "from cassette_ray.driver import check_node\nprint('\\n'.join(check_node({:?}, {:?}, {:?}, {:?})))",
        env!("CARGO_BIN_EXE_cassette"),
        assets().display().to_string(),
        probe.display().to_string(),
        dir.path().join("out").display().to_string()
    );
    let o = Command::new(venv_bin("python"))
        .args(["-c", &code])
        .env("PYTHONPATH", Path::new(ROOT).join("python"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let said = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(said.contains(&format!("output directory {} is not shared", dir.path().join("out").display())), "{said}");
    assert_eq!(said.lines().count(), 1, "only the output folder is wrong: {said}");
}
