//! The one place a command's output takes its shape. Built once from the global flags: `--json`
//! prints each summary as one JSON line on stdout and draws no bars; `-q` draws no bars; otherwise
//! summaries are text and long work draws progress bars on stderr. Commands hand it their
//! summary and a way to say it in words; none of them looks at the flags itself.
use indicatif::ProgressBar;
use serde::Serialize;

use crate::cli::Cli;
use crate::commands::progress::Bar;

pub struct Printer {
    json: bool,
    progress: bool,
}

impl Printer {
    pub fn new(cli: &Cli) -> Self {
        Printer { json: cli.json, progress: !(cli.quiet || cli.json) }
    }

    /// Prints `value` as one JSON line (`--json`), or runs `text`, which says it in words.
    pub fn summary<T: Serialize + ?Sized>(&self, value: &T, text: impl FnOnce()) -> anyhow::Result<()> {
        if self.json {
            println!("{}", serde_json::to_string(value)?);
        } else {
            text();
        }
        Ok(())
    }

    /// Runs `text` unless the output is JSON: words that have no place in the JSON line.
    pub fn text(&self, text: impl FnOnce()) {
        if !self.json {
            text();
        }
    }

    /// Whether progress is drawn.
    pub fn shows_progress(&self) -> bool {
        self.progress
    }

    /// A bar for the library's per-episode progress, hidden unless progress is drawn.
    pub fn bar(&self, what: &str) -> Bar {
        Bar::new(!self.progress, what)
    }

    /// A bar of `len` steps, hidden unless progress is drawn.
    pub fn progress_bar(&self, len: u64) -> ProgressBar {
        if self.progress { ProgressBar::new(len) } else { ProgressBar::hidden() }
    }

    /// The error a run ends with: in words on stderr, and with `--json` also as one JSON object
    /// on stdout (`kind` is the stable name scripts branch on).
    pub fn error(&self, err: &anyhow::Error, usage: bool) {
        // The causes a message does not already quote (cassette's errors quote their source).
        let lib_error = err.chain().find_map(|c| c.downcast_ref::<cassette::Error>());
        let mcap_error = err.chain().find_map(|c| c.downcast_ref::<cassette::mcap::Error>());
        // A library error about an argument is said with its flag, wherever in the chain it is.
        let flagged = lib_error.and_then(|e| Some((e.to_string(), in_flags(e)?)));
        let said = |text: String| match &flagged {
            Some((lib, words)) => text.replace(lib.as_str(), words),
            None => text,
        };
        let mut top = said(err.to_string());
        if let Some(r) = lib_error.and_then(remedy).or_else(|| mcap_error.and_then(mcap_remedy)) {
            top = format!("{top}; {r}");
        }
        let causes: Vec<String> =
            err.chain().skip(1).map(|c| said(c.to_string())).filter(|c| !top.contains(c.as_str())).collect();
        if self.json {
            let lib = err.chain().find_map(|c| {
                let mcap = || c.downcast_ref::<cassette::mcap::Error>().map(|e| (e.kind(), Some(e.path())));
                c.downcast_ref::<cassette::Error>().map(|e| (e.kind(), e.path())).or_else(mcap)
            });
            let kind = if usage { "usage" } else { lib.map_or("other", |(kind, _)| kind) };
            let message = std::iter::once(top.clone()).chain(causes.iter().cloned()).collect::<Vec<_>>().join(": ");
            print_error_json(&message, kind, lib.and_then(|(_, path)| path));
        }
        eprintln!("error: {top}");
        for cause in &causes {
            eprintln!("  caused by: {cause}");
        }
    }
}

/// A library error about a call's argument, said with the flag that argument came from.
fn in_flags(err: &cassette::Error) -> Option<String> {
    use cassette::error::Arg;
    let cassette::Error::Argument { path, arg, reason } = err else { return None };
    let flag = match arg {
        Arg::Env => "--env",
        Arg::Format => "--format",
        Arg::TrainShare => "--train",
        Arg::Outputs => "--out",
        Arg::Weights => "--weights",
        Arg::Size => "--size",
        Arg::EvalOn => "--eval-on",
    };
    Some(match path {
        Some(p) => format!("{}: {flag}: {reason}", p.display()),
        None => format!("{flag}: {reason}"),
    })
}

const SKIP_BAD: &str = "`cassette convert --skip-bad` keeps the messages before the damage";

fn mcap_remedy(err: &cassette::mcap::Error) -> Option<&'static str> {
    matches!(err, cassette::mcap::Error::Damaged { .. }).then_some(SKIP_BAD)
}

/// What the command line can do about a library error, in its flags (the libraries name none).
fn remedy(err: &cassette::Error) -> Option<&'static str> {
    match err {
        cassette::Error::NoResume { .. } => Some("run it again with --force"),
        cassette::Error::Stale { .. } => {
            Some("resume with the recipe and inputs it was made with, pass --force to start over, or write elsewhere")
        }
        cassette::Error::MissingAsset { .. } => {
            Some("pass --assets DIR, set CASSETTE_ASSETS, or run `cassette assets fetch`")
        }
        cassette::Error::Download { .. } => {
            Some("copy the asset folder from a machine that has it and pass --assets DIR")
        }
        cassette::Error::Damaged { .. } => Some(SKIP_BAD),
        cassette::Error::OutputExists { .. } => {
            Some("pass --force to replace it (or --resume, where the command has it, to continue it)")
        }
        cassette::Error::NotOurs { .. } => {
            Some("--force replaces only cassette's own outputs: pick another output path, or move it away yourself")
        }
        _ => None,
    }
}

/// The one JSON object a failed run prints on stdout with `--json` (also for a usage error found
/// before the flags are parsed). The path is shown lossily: JSON holds only UTF-8, and the object
/// is for reading, not for opening the file.
pub fn print_error_json(message: &str, kind: &str, path: Option<&std::path::Path>) {
    let v = serde_json::json!({ "error": message, "kind": kind, "path": path.map(|p| p.to_string_lossy()) });
    println!("{v}");
}
