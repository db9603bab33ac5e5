//! `cassette evaluate POLICY --dataset DS`: one policy scored on a Cassie dataset's commands under
//! each condition (clean, one push per episode, commands held out of the data, acting on the
//! estimated state), a row each.
use crate::cli::{Cli, EvaluateArgs};
use crate::printer::Printer;
use cassette::dataset::Dataset;
use cassette::evaluate::conditions::{self, Condition};
use cassette::evaluate::{EvalResult, EvalTargets, Evaluator, TargetScan};
use cassette::learnability::MAX_EVAL_COMMANDS;

#[derive(serde::Serialize)]
struct Row {
    condition: Condition,
    #[serde(flatten)]
    result: EvalResult,
}

pub fn run(printer: &Printer, cli: &Cli, a: &EvaluateArgs) -> anyhow::Result<i32> {
    let assets = cassette::assets::resolve_dir(cli.assets.as_deref());
    // The policy first: a missing or unreadable one fails before the dataset is read through.
    let info = cassette::policy::load(&a.policy)?.info;
    let ds = Dataset::open(&a.dataset)?;
    let mut scan = TargetScan::for_spec(&ds.manifest.spec);
    for ep in ds.episodes() {
        scan.add(&ep?);
    }
    let targets = EvalTargets::new(&ds, scan, MAX_EVAL_COMMANDS)?;
    let (od, ad) = (targets.layout.dim(), targets.action_low.len());
    if (info.obs_dim, info.act_dim) != (od, ad) {
        anyhow::bail!(
            "{}: policy dims: takes {} observations and gives {} actions, but {} is {} data ({od} and {ad})",
            a.policy.display(),
            info.obs_dim,
            info.act_dim,
            a.dataset.display(),
            targets.layout.name()
        );
    }
    let (mut rows, mut skipped) = (Vec::new(), Vec::new());
    for &flag in &a.conditions {
        let condition = Condition::from(flag);
        let t = match condition {
            Condition::HeldOutCommands => match conditions::held_out(&targets) {
                Some(t) => t,
                None => {
                    skipped
                        .push(format!("{}: the dataset has one command, so none lies between two", condition.name()));
                    continue;
                }
            },
            _ => targets.clone(),
        };
        let mut evaluator = Evaluator::under(&assets, t, a.seed, condition, a.state_estimate.into())?;
        // A fresh policy per condition: a recurrent one starts each from its initial state.
        let result = evaluator.evaluate(cassette::policy::load_policy(&a.policy)?)?;
        rows.push(Row { condition, result });
    }
    printer.summary(
        &serde_json::json!({ "policy": a.policy, "dataset": a.dataset, "results": rows, "skipped": skipped,
                             "state_estimate": cassette::hwlog::StateEstimator::from(a.state_estimate) }),
        || {
            println!("{} on the commands of {}", a.policy.display(), a.dataset.display());
            println!("{:<18} {:>9} {:>6} {:>12} {:>9}", "condition", "score", "falls", "speed error", "commands");
            for r in &rows {
                let e = &r.result;
                println!(
                    "{:<18} {:>9.1} {:>5.0}% {:>8.2} m/s {:>9}",
                    r.condition.name(),
                    e.normalized_score,
                    100.0 * e.fall_rate,
                    e.speed_error,
                    e.commands.len()
                );
            }
            for s in &skipped {
                println!("skipped {s}");
            }
        },
    )?;
    Ok(0)
}
