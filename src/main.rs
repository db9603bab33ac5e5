//! The `cassette` command: parse flags, hand the subcommand to its module, map the result to an
//! exit code (0 ok, 1 error, 2 usage, 3 finished but some data was dropped).
mod cli;
mod commands;

use clap::Parser;

fn main() {
    cassette::tune_allocator();
    // SAFETY: no thread uses MuJoCo yet.
    unsafe { cassette::env::physics::log_mujoco_to_stderr_only() };
    let cli = cli::Cli::parse();
    let code = match commands::dispatch(&cli) {
        Ok(code) => code,
        Err(err) => {
            eprintln!("error: {err}");
            let top = err.to_string();
            for cause in err.chain().skip(1).map(|c| c.to_string()).filter(|c| !top.contains(c.as_str())) {
                eprintln!("  caused by: {cause}");
            }
            1
        }
    };
    std::process::exit(code);
}
