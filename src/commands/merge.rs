//! merge: flags → MergeOptions → library call → summary (text, or one JSON line with --json).
use crate::cli::MergeArgs;
use crate::printer::Printer;
use cassette::dataset::merge::{MergeOptions, merge};

pub fn run(printer: &Printer, a: &MergeArgs) -> anyhow::Result<i32> {
    if a.weights.len() != a.datasets.len() {
        let why = format!(
            "--weights has {} values for {} datasets; give one weight per dataset, e.g. --weights 0.7,0.3",
            a.weights.len(),
            a.datasets.len()
        );
        return Err(crate::commands::Usage(why).into());
    }
    let mut opts = MergeOptions::new().by(a.by.into()).seed(a.seed).size(a.size).force(a.force);
    if let Some(n) = &a.name {
        opts = opts.name(n);
    }
    let inputs: Vec<_> = a.datasets.iter().cloned().zip(a.weights.iter().copied()).collect();
    let s = merge(&inputs, &a.out, &opts)?;
    printer.summary(&s, || {
        println!("merged {} episodes ({} transitions) into {}", s.episodes, s.transitions, s.out.display());
        for i in &s.inputs {
            let cut =
                if i.truncated_episodes > 0 { format!(", {} cut short", i.truncated_episodes) } else { String::new() };
            println!(
                "  {}: {} episodes, {} transitions{cut}; share {:.2}% (asked {:.2}%)",
                i.path.display(),
                i.episodes,
                i.transitions,
                100.0 * i.share,
                100.0 * i.weight
            );
        }
        for n in &s.notes {
            println!("note: {n}");
        }
    })?;
    Ok(0)
}
