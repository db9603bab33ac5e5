//! Round trip: simulated episodes → hardware-style MCAP logs (`collect --hardware-log`, default
//! noise) → `convert --truth`: observations come back within the noise model's bounds, and the
//! fidelity summary has its keys; converted in batches (`convert --plan`, then `--reuse`), the
//! same dataset and fidelity come out. Skipped (with a note) on a build without `--hardware-log`.
mod common;

use cassette::dataset::Dataset;
use common::{ROOT, cassette, converted_files, small_recipe, stderr, stdout};

#[test]
fn sim_to_log_to_dataset_reproduces_observations_and_scores_rewards() {
    let help = stdout(&cassette(&["collect", "--help"]));
    if !help.contains("--hardware-log") {
        println!("skipped: this build's collect has no --hardware-log");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let recipe = small_recipe(dir.path(), 7);
    let (sim, logs, hw) = (dir.path().join("sim"), dir.path().join("logs"), dir.path().join("hw"));
    let o = cassette(&[
        "collect",
        recipe.to_str().unwrap(),
        "--out",
        sim.to_str().unwrap(),
        "--hardware-log",
        logs.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let mut files: Vec<String> = std::fs::read_dir(&logs)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
        .map(|p| p.display().to_string())
        .collect();
    files.sort();
    let mut args = vec!["--json", "convert"];
    args.extend(files.iter().map(String::as_str));
    let recipe = format!("{ROOT}/converters/cassie-ros2.toml");
    args.extend(["--recipe", &recipe, "--out", hw.to_str().unwrap(), "--truth", sim.to_str().unwrap()]);
    let o = cassette(&args);
    assert!(matches!(o.status.code(), Some(0 | 3)), "{}", stderr(&o));
    let s: serde_json::Value = serde_json::from_str(stdout(&o).trim()).unwrap();
    let f = &s["fidelity"];
    let total = f["total"]["correlation"].as_f64().expect("fidelity.total.correlation");
    eprintln!("fidelity: total r = {total:.3}, bias {}, MAE {}", f["total"]["bias"], f["total"]["mae"]);
    for t in cassette::reward::TERM_NAMES {
        let e = &f["terms"][t];
        assert!(e["mae"].as_f64().is_some(), "term {t}: {e}");
        eprintln!("  {t}: r = {} bias {} MAE {}", e["correlation"], e["bias"], e["mae"]);
    }
    assert!(hw.join("fidelity.json").exists() && hw.join("fidelity.png").exists());
    assert!(total >= 0.9, "total reward correlation {total} (target 0.9)");

    // In two batches: each converted alone, then the completion takes their episodes (the logs
    // name their episodes, so pairing with the truth works the same) and scores them.
    let batched = dir.path().join("hw-batched");
    let planned: Vec<&str> = args
        .iter()
        .map(|a| if *a == hw.to_str().unwrap() { batched.to_str().unwrap() } else { a })
        .skip(1)
        .chain(["--plan", "2"])
        .collect();
    let o = cassette(&planned);
    assert!(o.status.success(), "{}", stderr(&o));
    for line in stdout(&o).lines() {
        let line: serde_json::Value = serde_json::from_str(line).unwrap();
        let argv: Vec<&str> = line["argv"].as_array().unwrap().iter().map(|a| a.as_str().unwrap()).collect();
        let o = cassette(&argv[3..]);
        assert!(matches!(o.status.code(), Some(0 | 3)), "{}", stderr(&o));
    }
    assert_eq!(converted_files(&batched), converted_files(&hw));
    let fidelity = |d: &std::path::Path| std::fs::read(d.join("fidelity.json")).unwrap();
    assert!(fidelity(&batched) == fidelity(&hw), "another fidelity from batches");

    // Observations: per dimension, the mean absolute difference stays within a bound from the
    // default noise model (white noise of 5e-2 m/s on the estimated velocity and its 5 ms lag,
    // encoder noise, IMU tilt noise); the finite-difference acceleration amplifies the velocity
    // noise by 1/dt, so its bound is loose.
    let truth = Dataset::open(&sim).unwrap();
    let conv = Dataset::open(&hw).unwrap();
    let dims = &conv.manifest.spec.observations;
    let truth_eps: Vec<_> = truth.episodes().map(|e| e.unwrap()).collect();
    for ep in conv.episodes() {
        let ep = ep.unwrap();
        let te = truth_eps.iter().find(|t| t.episode_id == ep.episode_id).expect("paired episode");
        let n = ep.len().min(te.len());
        assert!(n + 1 >= te.len(), "converted {} of {} steps", ep.len(), te.len());
        for (d, dim) in dims.iter().enumerate() {
            let mae: f64 = (0..n)
                .map(|t| (ep.observations[t * dims.len() + d] - te.observations[t * dims.len() + d]).abs() as f64)
                .sum::<f64>()
                / n as f64;
            let bound = match dim.name.as_str() {
                n if n.contains("acc") => 5.0,
                n if n.contains("lin_vel") => 0.15,
                n if n.ends_with("_vel") || n.contains("ang_vel") => 0.2,
                "pelvis_height" => 0.05,
                _ => 0.02,
            };
            assert!(mae <= bound, "episode {} {}: MAE {mae:.4} > {bound}", ep.episode_id, dim.name);
        }
    }
}
