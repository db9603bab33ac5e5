//! `cassette train --online ENV`: online TD3 with checkpoints and exact resume. A run SIGKILLed
//! after its first save and resumed writes the same final policy, byte for byte, and the same
//! evaluations as a run left alone; bad input is refused naming the file and field. Its
//! checkpoints then act in run recipes (`kind = "policy"`): D4RL's expert and medium datasets.
mod common;
use common::{cassette, stderr, stdout};
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

const RUN: [&str; 12] = [
    "--steps",
    "3000",
    "--start-steps",
    "1000",
    "--eval-every",
    "1000",
    "--checkpoint-every",
    "1000",
    "--seed",
    "4",
    "--threads",
    "1",
];

fn online(out: &Path, extra: &[&str]) -> std::process::Output {
    let mut a = vec!["train", "--online", "hopper", "--out", out.to_str().unwrap()];
    a.extend(RUN);
    a.extend(extra);
    cassette(&a)
}

fn report(dir: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(dir.join("online.json")).unwrap()).unwrap()
}

#[test]
fn online_td3_checkpoints_and_resumes_exactly() {
    let dir = tempfile::tempdir().unwrap();
    let whole = dir.path().join("whole");
    let o = online(&whole, &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("online TD3 in hopper: 3000 steps"), "{}", stdout(&o));
    let r = report(&whole);
    assert_eq!(r["finished"], true);
    let checkpoints = r["checkpoints"].as_array().unwrap();
    assert!(checkpoints.len() >= 3, "{r}");
    for c in checkpoints {
        assert!(whole.join(c["file"].as_str().unwrap()).is_file(), "{c}");
        assert!(
            c["mean_return"].as_f64().is_some()
                && c["normalised"].as_f64().is_some()
                && c["buffer_len"].as_u64() == c["step"].as_u64(),
            "{c}"
        );
    }
    // The checkpoints are policies: `inspect`-free check that the policy loader reads one.
    let policy = std::fs::read(whole.join("policy.safetensors")).unwrap();
    assert!(cassette::policy::checkpoint::read(whole.join("policy.safetensors")).is_ok());

    // Killed after its first save point, then resumed: the same policy and evaluations.
    let killed = dir.path().join("killed");
    let mut a = vec![
        "--assets".to_string(),
        common::assets().display().to_string(),
        "-q".into(),
        "train".into(),
        "--online".into(),
        "hopper".into(),
        "--out".into(),
        killed.display().to_string(),
    ];
    a.extend(RUN.iter().map(|s| s.to_string()));
    let mut child = Command::new(env!("CARGO_BIN_EXE_cassette")).args(&a).spawn().unwrap();
    let deadline = Instant::now() + Duration::from_secs(300);
    while !killed.join("resume.safetensors").exists() {
        assert!(Instant::now() < deadline && child.try_wait().unwrap().is_none(), "no save point before the run ended");
        std::thread::sleep(Duration::from_millis(20));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    assert_ne!(report(&killed)["finished"], true);
    // A stopped run is no behaviour policy: its last checkpoint is not its final policy.
    let early = dir.path().join("early.toml");
    std::fs::write(
        &early,
        format!(
            "name = \"early\"\nenv = \"hopper\"\nseed = 3\n[behaviour]\nkind = \"policy\"\npolicy = {:?}\n[run]\nsteps = 100\n",
            killed.display().to_string()
        ),
    )
    .unwrap();
    let o = cassette(&["collect", early.to_str().unwrap(), "--out", dir.path().join("early").to_str().unwrap(), "-q"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains("online.json: finished: is not true: the run is at step")
            && stderr(&o).contains("resume it to its end"),
        "{}",
        stderr(&o)
    );
    assert!(!dir.path().join("early").exists(), "a refused collect leaves no folder");
    let o = online(&killed, &["--resume"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        std::fs::read(killed.join("policy.safetensors")).unwrap() == policy,
        "the resumed run trained another policy"
    );
    assert_eq!(report(&killed)["summary"]["evaluations"], r["summary"]["evaluations"]);
    assert_eq!(report(&killed)["checkpoints"], r["checkpoints"]);

    // Bad input: each refusal names what is wrong.
    let o = online(&whole, &[]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("--force"), "{}", stderr(&o));
    let stranger = dir.path().join("stranger");
    std::fs::create_dir_all(&stranger).unwrap();
    std::fs::write(stranger.join("notes.txt"), "mine").unwrap();
    let o = online(&stranger, &["--force"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("was not made by cassette") && stranger.join("notes.txt").exists(), "{}", stderr(&o));
    let o = online(&killed, &["--resume"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("resume.safetensors: --steps: the saved run is at step"), "{}", stderr(&o));
    let o = cassette(&[
        "train",
        "--online",
        "hopper",
        "--out",
        killed.to_str().unwrap(),
        "--resume",
        "--steps",
        "5000",
        "--seed",
        "9",
        "--start-steps",
        "1000",
        "--eval-every",
        "1000",
        "--checkpoint-every",
        "1000",
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains("resume.safetensors: config:") && stderr(&o).contains("only --steps may change"),
        "{}",
        stderr(&o)
    );
    let o =
        cassette(&["train", "--online", "walker2d", "--out", killed.to_str().unwrap(), "--resume", "--steps", "5000"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("env: the saved run trained in hopper, not walker2d"), "{}", stderr(&o));
    // An unknown environment is a usage error that lists the known ones.
    let o = cassette(&["train", "--online", "no-such-env", "--out", dir.path().join("x").to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("unknown environment 'no-such-env'; known environments: maze2d-open,")
            && stderr(&o).contains("halfcheetah, cassie"),
        "{}",
        stderr(&o)
    );
    let o = cassette(&["train", "--online", "hopper", "--algo", "bc", "--out", dir.path().join("y").to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));

    // The run's checkpoints as behaviour policies.
    let recipe = |name: &str, env: &str, behaviour: &str| {
        let p = dir.path().join(format!("{name}.toml"));
        let text = format!(
            "name = \"{name}\"\nenv = \"{env}\"\nseed = 3\n[behaviour]\nkind = \"policy\"\npolicy = {:?}\n{behaviour}\n[run]\nsteps = 1500\nchunk_steps = 500\n",
            whole.display().to_string()
        );
        std::fs::write(&p, text).unwrap();
        p
    };
    let collect = |recipe: &Path, out: &Path| {
        cassette(&["collect", recipe.to_str().unwrap(), "--out", out.to_str().unwrap(), "-q"])
    };
    let expert = recipe("expert", "hopper", "action_noise = 0.1");
    let (e1, e2) = (dir.path().join("expert1"), dir.path().join("expert2"));
    for out in [&e1, &e2] {
        let o = collect(&expert, out);
        assert!(o.status.success(), "{}", stderr(&o));
    }
    assert!(common::parts(&e1) == common::parts(&e2), "the same recipe and seed gave another dataset");
    let m: serde_json::Value = serde_json::from_slice(&std::fs::read(e1.join("manifest.json")).unwrap()).unwrap();
    let picked = &m["extra"]["behaviour"]["policy"];
    let last = checkpoints.last().unwrap();
    assert_eq!(picked["step"], last["step"], "{picked}");
    assert_eq!(picked["sha256"].as_str().unwrap().len(), 64);
    assert_eq!(m["counts"]["transitions"], 1500);
    // medium: the candidate checkpoint (up to the first evaluation past two thirds of the final)
    // whose noisy behaviour scores closest to a third of the final evaluation.
    let medium = recipe("medium", "hopper", "pick = \"medium\"");
    let out = dir.path().join("medium");
    let o = collect(&medium, &out);
    assert!(o.status.success(), "{}", stderr(&o));
    let m: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("manifest.json")).unwrap()).unwrap();
    let pick = &m["extra"]["behaviour"]["policy"]["medium"];
    let ret = |c: &serde_json::Value| c["mean_return"].as_f64().unwrap();
    let evaluations: Vec<f64> = checkpoints.iter().map(ret).collect();
    let candidates = pick["candidates"].as_array().unwrap();
    assert_eq!(candidates.len(), cassette::collect::medium_pick::window(&evaluations), "{pick}");
    assert_eq!(pick["target"].as_f64().unwrap(), ret(last) / 3.0);
    assert_eq!(pick["action_noise"].as_f64().unwrap(), 0.1, "the run's exploration noise");
    let behaviour: Vec<f64> = candidates.iter().map(|c| c["behaviour"].as_f64().unwrap()).collect();
    assert!(behaviour.iter().all(|b| b.is_finite() && *b != 0.0), "{pick}");
    for (c, e) in candidates.iter().zip(checkpoints) {
        assert_eq!((&c["step"], &c["evaluation"]), (&e["step"], &e["mean_return"]));
    }
    let chosen = cassette::collect::medium_pick::closest(&behaviour, ret(last) / 3.0);
    assert_eq!(pick["chosen"], chosen);
    let want = &checkpoints[chosen];
    assert_eq!(m["extra"]["behaviour"]["policy"]["step"], want["step"]);
    // medium-expert: the two recipes end to end, each part's rows as its own recipe writes them.
    let concat = dir.path().join("medium-expert.toml");
    std::fs::write(
        &concat,
        "name = \"medium-expert\"\nenv = \"hopper\"\nconcat = [\"medium.toml\", \"expert.toml\"]\n",
    )
    .unwrap();
    let me = dir.path().join("medium-expert");
    let o = collect(&concat, &me);
    assert!(o.status.success(), "{}", stderr(&o));
    let episodes =
        |d: &Path| cassette::dataset::Dataset::open(d).unwrap().episodes().map(|e| e.unwrap()).collect::<Vec<_>>();
    let mut parts = episodes(&out);
    parts.extend(episodes(&e1).into_iter().map(|mut e| {
        e.episode_id += 1500;
        e
    }));
    assert!(episodes(&me) == parts, "medium-expert is not medium then expert");
    let m: serde_json::Value = serde_json::from_slice(&std::fs::read(me.join("manifest.json")).unwrap()).unwrap();
    assert_eq!(m["counts"]["transitions"], 3000);
    assert_eq!(m["extra"]["concat"][1]["offset"], 1500);
    assert_eq!(m["extra"]["concat"][0]["extra"]["behaviour"]["policy"]["step"], want["step"]);
    std::fs::write(&concat, "name = \"x\"\nenv = \"walker2d\"\nconcat = [\"medium.toml\"]\n").unwrap();
    let o = collect(&concat, &dir.path().join("x"));
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains("medium-expert.toml: concat[0]") && stderr(&o).contains("runs in 'hopper', not 'walker2d'"),
        "{}",
        stderr(&o)
    );
    // medium-replay: the replay buffer up to the medium checkpoint, episodes as they ended.
    let replay = dir.path().join("replay.toml");
    std::fs::write(&replay, format!("name = \"replay\"\nenv = \"hopper\"\nseed = 0\n[behaviour]\nkind = \"replay\"\npolicy = {:?}\n[run]\nsteps = 1000000\nchunk_steps = 700\n", whole.display().to_string())).unwrap();
    let out = dir.path().join("replay");
    let o = collect(&replay, &out);
    assert!(o.status.success(), "{}", stderr(&o));
    let m: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("manifest.json")).unwrap()).unwrap();
    assert_eq!(m["counts"]["transitions"], want["buffer_len"], "{}", m["counts"]);
    // The same pick from another recipe and seed: medium-replay stops where medium acts.
    assert_eq!(m["extra"]["behaviour"]["policy"]["step"], want["step"]);
    assert_eq!(&m["extra"]["behaviour"]["policy"]["medium"], pick);
    let ds = cassette::dataset::Dataset::open(&out).unwrap();
    let eps: Vec<_> = ds.episodes().map(|e| e.unwrap()).collect();
    assert!(
        eps.len() > 3
            && eps.iter().all(|e| e.terminals[..e.len() - 1].iter().all(|t| !t)
                && (e.terminals[e.len() - 1] ^ e.timeouts[e.len() - 1]))
    );
    // Rows continue inside an episode: each next observation is the following row's observation.
    for e in &eps {
        let od = e.observations.len() / e.len();
        assert_eq!(&e.next_observations[..(e.len() - 1) * od], &e.observations[od..]);
        assert!(e.actions.iter().all(|a| (-1.0..=1.0).contains(a)));
    }
    assert_eq!(eps.iter().map(|e| e.len()).sum::<usize>() as u64, want["buffer_len"].as_u64().unwrap());
    // The recorded actions are the ones the run executed: its [-1, 1] buffer scaled as its steps were.
    let (_, buffer) =
        cassette::train::online_run::replay_buffer(&whole.join(cassette::train::online_run::RESUME_FILE)).unwrap();
    let hopper = cassette::env::EnvId::Hopper.make(&common::assets()).unwrap();
    let scale = cassette::train::ActionScale::of_env(&hopper.spec().action);
    let n = eps.iter().map(|e| e.actions.len()).sum::<usize>();
    let mut executed = vec![0.0f32; n];
    scale.from_unit(&buffer[1][..n], &mut executed);
    assert_eq!(eps.iter().flat_map(|e| e.actions.iter().copied()).collect::<Vec<f32>>(), executed);
    let o = cassette(&[
        "train",
        out.to_str().unwrap(),
        "--algo",
        "bc",
        "--steps",
        "200",
        "--eval-every",
        "0",
        "--threads",
        "1",
        "--out",
        dir.path().join("bc").to_str().unwrap(),
    ]);
    assert!(o.status.success(), "a replay dataset trains and scores in its env: {}", stderr(&o));

    // A checkpoint of another environment is refused naming the file and the field.
    let wrong = recipe("wrong", "walker2d", "");
    let o = collect(&wrong, &dir.path().join("wrong"));
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains("policy.safetensors") || stderr(&o).contains(".safetensors: observation_layout"),
        "{}",
        stderr(&o)
    );
    assert!(stderr(&o).contains("observation_layout: is 'hopper'"), "{}", stderr(&o));
}
