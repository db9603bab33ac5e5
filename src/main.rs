//! The `cassette` command: parse flags, hand the subcommand to its module, map the result to an
//! exit code (0 ok, 1 error, 2 usage, 3 finished but some data was dropped).
mod cli;
mod commands;

use clap::Parser;
use clap::error::ErrorKind;

fn main() {
    cassette::tune_allocator();
    // SAFETY: no thread uses MuJoCo yet.
    unsafe { cassette::env::physics::log_mujoco_to_stderr_only() };
    // Known before parsing, so a usage error can answer in JSON too.
    let json = std::env::args_os().any(|a| a == "--json");
    let cli = match cli::Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) if matches!(e.kind(), ErrorKind::DisplayHelp | ErrorKind::DisplayVersion) => e.exit(),
        Err(e) => {
            if json {
                let first = e.to_string().lines().next().unwrap_or_default().trim_start_matches("error: ").to_string();
                print_error_json(&first, "usage", None);
            }
            let _ = e.print();
            std::process::exit(2);
        }
    };
    let code = match commands::dispatch(&cli) {
        Ok(code) => code,
        Err(err) => {
            let usage = err.downcast_ref::<commands::Usage>().is_some();
            if cli.json {
                let lib = err.chain().find_map(|c| c.downcast_ref::<cassette::Error>());
                let kind = if usage { "usage" } else { lib.map_or("other", cassette::Error::kind) };
                print_error_json(&format!("{err:#}"), kind, lib.and_then(cassette::Error::path));
            }
            eprintln!("error: {err}");
            let top = err.to_string();
            for cause in err.chain().skip(1).map(|c| c.to_string()).filter(|c| !top.contains(c.as_str())) {
                eprintln!("  caused by: {cause}");
            }
            if usage { 2 } else { 1 }
        }
    };
    std::process::exit(code);
}

/// The one JSON object a failed run prints on stdout with `--json`.
fn print_error_json(message: &str, kind: &str, path: Option<&std::path::Path>) {
    let v = serde_json::json!({ "error": message, "kind": kind, "path": path });
    println!("{v}");
}
