//! `cassette envs`: every environment id with its dims, control rate, episode length and D4RL
//! score references. An environment that cannot be built (a missing or wrong model file) is
//! listed with its error, and the exit code is 1.
use crate::cli::Cli;
use crate::printer::Printer;
use cassette::assets;
use cassette::env::{EnvId, EnvSpec, ModelSource};

#[derive(serde::Serialize)]
struct Listing {
    id: EnvId,
    reference: &'static str,
    /// The model file, or "generated MJCF".
    model: String,
    obs_dim: usize,
    action_dim: usize,
    action_low: Vec<f64>,
    action_high: Vec<f64>,
    control_hz: f64,
    max_episode_steps: usize,
    /// D4RL's references; null where D4RL has no such task (Cassie).
    score_random: Option<f64>,
    score_expert: Option<f64>,
}

#[derive(serde::Serialize)]
#[serde(untagged)]
enum Row {
    Ok(Listing),
    Failed { id: EnvId, error: String },
}

fn listing(spec: &EnvSpec) -> Listing {
    Listing {
        id: spec.id,
        reference: spec.reference,
        model: match &spec.model {
            ModelSource::File(p) => p.display().to_string(),
            ModelSource::Generated => "generated MJCF".to_string(),
        },
        obs_dim: spec.observation.dim(),
        action_dim: spec.action.dim(),
        action_low: spec.action.low.clone(),
        action_high: spec.action.high.clone(),
        control_hz: spec.control_hz(),
        max_episode_steps: spec.max_episode_steps,
        score_random: spec.score.map(|s| s.random),
        score_expert: spec.score.map(|s| s.expert),
    }
}

fn shown(score: Option<f64>) -> String {
    score.map_or_else(|| "-".to_string(), |s| s.to_string())
}

pub fn run(printer: &Printer, cli: &Cli) -> anyhow::Result<i32> {
    let dir = assets::resolve_dir(cli.assets.as_deref());
    let rows: Vec<Row> = EnvId::ALL
        .into_iter()
        .map(|id| match id.make(&dir) {
            Ok(e) => Row::Ok(listing(e.spec())),
            Err(err) => Row::Failed { id, error: err.to_string() },
        })
        .collect();
    let failed = rows.iter().filter(|r| matches!(r, Row::Failed { .. })).count();
    printer.summary(&serde_json::json!({ "envs": rows, "ok": failed == 0 }), || {
        println!(
            "{:<14} {:>4} {:>4} {:>8} {:>6} {:>11} {:>11}  reproduces",
            "id", "obs", "act", "rate Hz", "steps", "random ref", "expert ref"
        );
        for r in &rows {
            match r {
                Row::Failed { id, error } => println!("{id:<14} error: {error}"),
                Row::Ok(l) => println!(
                    "{:<14} {:>4} {:>4} {:>8.1} {:>6} {:>11} {:>11}  {}",
                    l.id,
                    l.obs_dim,
                    l.action_dim,
                    l.control_hz,
                    l.max_episode_steps,
                    shown(l.score_random),
                    shown(l.score_expert),
                    l.reference
                ),
            }
        }
    })?;
    Ok(i32::from(failed > 0))
}
