//! The `cassette` command: parse flags, hand the subcommand to its module, map the result to an
//! exit code (0 ok, 1 error, 2 usage, 3 finished but some data was dropped).
mod cli;
mod commands;
mod printer;

use clap::error::ErrorKind;
use clap::{CommandFactory, FromArgMatches};

fn main() {
    // The default SIGPIPE disposition: with stdout closed (`cassette envs | head -1`) the process
    // ends as every pipeline tool does (141 in a shell) instead of panicking in the next print.
    // It is safe to end there: outputs are staged and renamed into place whole, so a dataset is
    // either committed before the print or not there; sockets (curl runs outside) are not used.
    // SAFETY: no other thread runs yet.
    unsafe { libc::signal(libc::SIGPIPE, libc::SIG_DFL) };
    // Any other failed print (stdout on a full disk, `> /dev/full`) panics inside `println!`;
    // it is an error like any other, said once, not a panic with a backtrace.
    let default_hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let msg = info.payload_as_str().unwrap_or_default();
        if let Some(why) = msg.strip_prefix("failed printing to stdout: ") {
            use std::io::Write;
            let _ = writeln!(std::io::stderr(), "error: cannot write to standard output: {}", why.to_lowercase());
            std::process::exit(1);
        }
        // Nowhere left to say it.
        if msg.starts_with("failed printing to stderr: ") {
            std::process::exit(1);
        }
        default_hook(info)
    }));
    cassette::tune_allocator();
    // SAFETY: no thread uses MuJoCo yet.
    unsafe { cassette::env::physics::log_mujoco_to_stderr_only() };
    // Known before parsing, so a usage error can answer in JSON too.
    let json = std::env::args_os().any(|a| a == "--json");
    let parsed = cli::Cli::command().try_get_matches().and_then(|m| Ok((cli::Cli::from_arg_matches(&m)?, m)));
    let (cli, matches) = match parsed {
        Ok(parsed) => parsed,
        Err(e) if matches!(e.kind(), ErrorKind::DisplayHelp | ErrorKind::DisplayVersion) => e.exit(),
        Err(e) => {
            if json {
                let first = e.to_string().lines().next().unwrap_or_default().trim_start_matches("error: ").to_string();
                printer::print_error_json(&first, "usage", None);
            }
            let _ = e.print();
            std::process::exit(2);
        }
    };
    let checked = cli::check_utf8(&matches).map_err(|e| anyhow::Error::new(commands::Usage(e)));
    let printer = printer::Printer::new(&cli);
    let code = match checked.and_then(|()| commands::dispatch(&printer, &cli)) {
        Ok(code) => code,
        Err(err) => {
            let usage = err.downcast_ref::<commands::Usage>().is_some();
            printer.error(&err, usage);
            if usage { 2 } else { 1 }
        }
    };
    std::process::exit(code);
}
