//! export, import and split: flags → options → library call → summary.
use crate::cli::{Cli, ExportArgs, ImportArgs, SplitArgs};
use crate::commands::Usage;
use crate::printer::Printer;
use cassette::dataset::split::split as split_dataset;
use cassette::env::EnvId;
use cassette::interop::{self, EnvTag, ExportOptions, Format, ImportOptions};
use cassette::output::WriteMode;

fn mode(force: bool) -> WriteMode {
    if force { WriteMode::Force } else { WriteMode::New }
}

pub fn export(printer: &Printer, a: &ExportArgs) -> anyhow::Result<i32> {
    let format = cassette::interop::Format::from(a.format);
    let mut opts = ExportOptions::new().force(a.force).gzip(a.gzip);
    if let Some(id) = &a.dataset_id {
        opts = opts.dataset_id(id);
    }
    if let (Some(lo), Some(hi)) = (a.ref_min_score, a.ref_max_score) {
        opts = opts.ref_scores(lo, hi);
    }
    let s = interop::export(&a.dataset, format, &a.out, &opts)?;
    printer.summary(&s, || {
        println!(
            "exported {} episodes ({} transitions) as {:?} to {} ({:.1} MB)",
            s.episodes,
            s.transitions,
            s.format,
            s.out.display(),
            s.bytes as f64 / 1e6
        );
    })?;
    Ok(0)
}

/// An environment's dims and rate, from the environment itself.
fn env_tag(id: EnvId, assets: &std::path::Path) -> cassette::Result<EnvTag> {
    let e = id.make(assets)?;
    let spec = e.spec();
    Ok(EnvTag {
        id: id.as_str(),
        obs_dim: spec.observation.dim(),
        act_dim: spec.action.dim(),
        control_hz: spec.control_hz(),
    })
}

pub fn import(printer: &Printer, cli: &Cli, a: &ImportArgs) -> anyhow::Result<i32> {
    let format = Format::from(a.format);
    let mut opts = ImportOptions::new().mode(mode(a.force)).source(a.source.into());
    if let Some(hz) = a.control_hz {
        opts.control_hz = hz;
    }
    if let Some(n) = a.max_episode_steps {
        opts.max_episode_steps = n;
    }
    let assets = cassette::assets::resolve_dir(cli.assets.as_deref());
    if let Some(id) = &a.env {
        let Some(id) = EnvId::of_d4rl_layout(id) else {
            let known = EnvId::list(EnvId::d4rl());
            return Err(Usage(format!(
                "--env: {id:?} is not an environment imported data can be scored in; give one of {known}"
            ))
            .into());
        };
        opts.env = Some(env_tag(id, &assets).map_err(|e| anyhow::anyhow!("{}: --env: {e}", a.file.display()))?);
    } else if format == Format::Minari {
        // What a Minari env_spec may name (D4RL files name none); a missing model leaves one out.
        opts.known_envs = [EnvId::Hopper, EnvId::Walker2d, EnvId::HalfCheetah]
            .into_iter()
            .filter_map(|id| env_tag(id, &assets).ok())
            .collect();
    }
    let s = interop::import(&a.file, format, &a.out, &opts)?;
    printer.summary(&s, || {
        println!(
            "imported {} episodes ({} transitions) from {} into {}",
            s.episodes,
            s.transitions,
            s.file.display(),
            s.out.display()
        );
        for n in &s.notes {
            println!("note: {n}");
        }
    })?;
    Ok(0)
}

pub fn split(printer: &Printer, a: &SplitArgs) -> anyhow::Result<i32> {
    let [out_a, out_b] = a.out.as_slice() else {
        return Err(Usage(format!("--out takes two folders, A,B; got {}", a.out.len())).into());
    };
    let s = split_dataset(&a.dataset, a.train, a.by.into(), a.seed, out_a, out_b, mode(a.force))?;
    printer.summary(&s, || {
        println!(
            "{}: {} episodes ({} transitions); {}: {} episodes ({} transitions)",
            s.a.out.display(),
            s.a.episodes,
            s.a.transitions,
            s.b.out.display(),
            s.b.episodes,
            s.b.transitions
        );
    })?;
    Ok(0)
}
