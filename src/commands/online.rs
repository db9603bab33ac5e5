//! `cassette train --online ENV`: online TD3 in an environment, with checkpoints and resume.
use crate::cli::{Cli, TrainArgs};
use crate::commands::progress::TrainBar;
use crate::printer::Printer;
use cassette::error::Error;
use cassette::output::{Claim, Kind};
use cassette::progress::Reporter;
use cassette::train::online::{OnlineConfig, OnlineRun, OnlineSummary};
use cassette::train::online_files::{self, OnlineReport, RESUME_FILE, RunFolder};
use cassette::train::run::{Algo, TrainProgress};
use cassette::train::td3;
use indicatif::ProgressStyle;

pub fn run(printer: &Printer, cli: &Cli, args: &TrainArgs) -> anyhow::Result<i32> {
    let id = args.online.expect("train without a dataset is online");
    let assets = cassette::assets::resolve_dir(cli.assets.as_deref());
    let (mut env, mut eval_env) = (id.make(&assets)?, id.make(&assets)?);
    let cfg = OnlineConfig {
        steps: args.steps,
        start_steps: args.start_steps,
        eval_every: args.eval_every,
        checkpoint_every: args.checkpoint_every,
        seed: args.seed,
        td3: cassette::train::td3_bc::Td3BcConfig { threads: args.threads, ..td3::config() },
        ..OnlineConfig::default()
    };
    let out = &args.out;
    // One writer per run folder, a resumed one included.
    let _claim = Claim::take(out)?;
    let (mut run, report) = if args.resume {
        resume(out, id, &cfg, &*env)?
    } else {
        // The output policy's check: refused without --force, and --force only replaces a run folder.
        cassette::output::check_target(out, args.force, Kind::OnlineRun)?;
        cassette::output::remove_any(out)?;
        std::fs::create_dir_all(out)?;
        cassette::output::mark(out, Kind::OnlineRun)?;
        let report = OnlineReport {
            env: id.to_string(),
            config: cfg.clone(),
            summary: OnlineSummary::default(),
            checkpoints: vec![],
            finished: false,
            tool_version: cassette::VERSION.into(),
        };
        (OnlineRun::new(&*env, &cfg)?, report)
    };
    let bar = printer.progress_bar(cfg.steps);
    bar.set_style(
        ProgressStyle::with_template("online td3 [{elapsed_precise}] {bar:30} {pos}/{len} steps {msg} (eta {eta})")
            .unwrap()
            .progress_chars("=> "),
    );
    let bar = TrainBar(bar);
    // A resumed run's bar starts where the run stands.
    bar.report(TrainProgress::Updates { algo: Algo::Td3, n: run.steps_done() });
    if let Some(e) = report.summary.evaluations.last() {
        bar.report(TrainProgress::Returned { step: e.step, mean_return: e.mean_return });
    }
    let mut folder = RunFolder::new(out, &*env, report, &bar)?;
    run.run(&mut *env, &mut *eval_env, &mut folder)?;
    folder.finish(&run)?;
    bar.0.finish_and_clear();
    let r = &folder.report;
    printer.summary(r, || {
        let s = &r.summary;
        println!(
            "online TD3 in {id}: {} steps, {} episodes in {:.0} s ({:.0}% in updates)",
            s.steps,
            s.episodes,
            s.seconds,
            100.0 * s.update_seconds / s.seconds.max(1e-9)
        );
        for e in &s.evaluations {
            let norm = e.normalised.map_or(String::new(), |n| format!(" (normalised {n:.1})"));
            println!("  step {:>9}: return {:>8.1}{norm}", e.step, e.mean_return);
        }
        println!(
            "  wrote {} checkpoints in {}, {}",
            r.checkpoints.len(),
            out.join(online_files::CHECKPOINTS_DIR).display(),
            out.join(online_files::POLICY_FILE).display()
        );
    })?;
    Ok(0)
}

/// The saved run in `out`, checked against the asked settings (only `steps` may differ).
fn resume(
    out: &std::path::Path,
    id: cassette::env::EnvId,
    cfg: &OnlineConfig,
    env: &dyn cassette::env::Env,
) -> anyhow::Result<(OnlineRun, OnlineReport)> {
    let path = out.join(RESUME_FILE);
    if !path.exists() {
        return Err(Error::invalid(
            &path,
            "--resume",
            "there is no saved run here (it is written at the first episode end after --checkpoint-every steps)",
        )
        .into());
    }
    let (saved_env, saved_cfg, saved) = online_files::load_state(&path)?;
    if saved_env != id.as_str() {
        return Err(Error::invalid(&path, "env", format!("the saved run trained in {saved_env}, not {id}")).into());
    }
    // Threads do not change the numbers (and are not saved).
    let td3 = cassette::train::td3_bc::Td3BcConfig { threads: cfg.td3.threads, ..saved_cfg.td3.clone() };
    if (OnlineConfig { steps: cfg.steps, td3, ..saved_cfg.clone() }) != *cfg {
        let (a, b) = (serde_json::to_string(&saved_cfg)?, serde_json::to_string(cfg)?);
        return Err(Error::invalid(
            &path,
            "config",
            format!("the saved run's settings {a} differ from these {b}; only --steps may change"),
        )
        .into());
    }
    let mut report = OnlineReport::read(out)?;
    let reached = if report.finished { report.summary.steps } else { saved.progress.t };
    if reached >= cfg.steps {
        return Err(Error::invalid(
            &path,
            "--steps",
            format!("the saved run is at step {reached}; give more steps to continue it"),
        )
        .into());
    }
    // What happened after the save point is done again: drop its evaluations and checkpoints.
    let t = saved.progress.t;
    report.checkpoints.retain(|c| c.step <= t);
    report.summary = saved.progress.summary.clone();
    report.config = cfg.clone();
    report.finished = false;
    Ok((OnlineRun::resume(env, cfg, saved, &path)?, report))
}
