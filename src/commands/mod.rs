//! One module per subcommand: flags → options → library call → printed summary.
mod assets;
mod collect;
mod convert;
mod interop;
mod log_info;
mod merge;
mod plan;
pub mod train;
mod inspect;
pub mod progress;

use crate::cli::{Cli, Command};

pub fn dispatch(cli: &Cli) -> anyhow::Result<i32> {
    match &cli.command {
        Command::Collect(args) => collect::run(cli, args),
        Command::Inspect(args) => inspect::run(cli, args),
        Command::Export(args) => interop::export(cli, args),
        Command::Import(args) => interop::import(cli, args),
        Command::Split(args) => interop::split(cli, args),
        Command::Merge(args) => merge::run(cli, args),
        Command::LogInfo(args) => log_info::run(cli, args),
        Command::Convert(args) => convert::run(cli, args),
        Command::Train(args) => train::train(cli, args),
        Command::Validate(args) => train::validate(cli, args),
        Command::Assets(args) => assets::run(cli, args),
    }
}

/// Prints a serialisable value as one JSON line on stdout.
pub fn print_json<T: serde::Serialize>(value: &T) -> anyhow::Result<()> {
    println!("{}", serde_json::to_string(value)?);
    Ok(())
}
