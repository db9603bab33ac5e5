use crate::cli::{Cli, CollectArgs};
use crate::printer::Printer;
use cassette::collect::{self, CollectOptions, recipe::CollectRecipe};
use cassette::hwlog::HardwareLogOptions;
use cassette::output::WriteMode;

pub fn run(printer: &Printer, cli: &Cli, args: &CollectArgs) -> anyhow::Result<i32> {
    if let Some(n) = args.plan {
        return crate::commands::plan::collect(cli, args, n);
    }
    let (mut recipe, recipe_text) = CollectRecipe::load(&args.recipe)?;
    if let Some(seed) = args.seed {
        recipe.set_seed(seed);
    }
    let shard = args.shard;
    let mode = WriteMode::from_flags(args.force, args.resume);
    let hardware_log = args
        .hardware_log
        .as_ref()
        .map(|dir| HardwareLogOptions { dir: dir.clone(), noise: recipe.hardware_log().cloned().unwrap_or_default() });
    let opts = CollectOptions {
        recipe,
        recipe_text,
        recipe_path: args.recipe.clone(),
        out: args.out.clone(),
        assets: cassette::assets::resolve_dir(cli.assets.as_deref()),
        workers: args.workers,
        max_episodes: args.max_episodes,
        shard,
        mode,
        hardware_log,
    };
    let bar = printer.bar("collect");
    let summary = collect::collect(&opts, &bar)?;
    bar.finish();
    printer.summary(&summary, || {
        println!(
            "collected {} episodes ({} steps, {} fell) into {} in {:.1} s ({:.0} sim steps/s)",
            summary.collected_episodes,
            summary.collected_steps,
            summary.fallen_episodes,
            summary.out.display(),
            summary.seconds,
            summary.sim_steps_per_second
        );
        if let Some(h) = &summary.hardware_log {
            println!(
                "wrote {} hardware logs ({:.1} MB, {} messages) into {}{}",
                h.files,
                h.bytes as f64 / 1e6,
                h.messages,
                h.dir.display(),
                if h.kept > 0 { format!("; kept {} already there", h.kept) } else { String::new() }
            );
            if !h.filter.is_clean() {
                // Logs kept from an earlier run are not read again.
                let scope = if h.kept > 0 { " (in the logs written now)" } else { "" };
                println!("on-board filter{scope}: {}", h.filter);
            }
        }
        for d in &summary.damaged_parts {
            eprintln!("warning: damaged part collected again: {d}");
        }
        if summary.skipped_existing > 0 {
            println!("kept {} {}s already on disk", summary.skipped_existing, summary.unit);
        }
        if summary.complete {
            println!("dataset complete: {} {}s; manifest written", summary.planned_units, summary.unit);
        } else {
            println!("shard done; the dataset completes when every shard has run (then manifest.json is written)");
        }
    })?;
    if !summary.diverged_episodes.is_empty() {
        eprintln!(
            "warning: {} episode(s) diverged in the physics and were not written: {:?}",
            summary.diverged_episodes.len(),
            summary.diverged_episodes
        );
        return Ok(3);
    }
    Ok(0)
}
