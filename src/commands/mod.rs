//! One module per subcommand: flags → options → library call → printed summary.
mod assets;
mod collect;
mod convert;
mod envs;
mod evaluate;
mod inspect;
mod interop;
mod log_info;
mod merge;
mod online;
mod plan;
pub mod progress;
pub mod study;
pub mod train;

use crate::cli::{Cli, Command};
use crate::printer::Printer;

pub fn dispatch(printer: &Printer, cli: &Cli) -> anyhow::Result<i32> {
    cassette::output::set_command(command_name(&cli.command));
    match &cli.command {
        Command::Collect(args) => collect::run(printer, cli, args),
        Command::Inspect(args) => inspect::run(printer, args),
        Command::Export(args) => interop::export(printer, args),
        Command::Import(args) => interop::import(printer, cli, args),
        Command::Split(args) => interop::split(printer, args),
        Command::Merge(args) => merge::run(printer, args),
        Command::LogInfo(args) => log_info::run(printer, args),
        Command::Convert(args) => convert::run(printer, cli, args),
        Command::Train(args) => train::train(printer, cli, args),
        Command::Validate(args) => train::validate(printer, cli, args),
        Command::Evaluate(args) => evaluate::run(printer, cli, args),
        Command::Study(args) => study::run(printer, cli, args),
        Command::Assets(args) => assets::run(printer, cli, args),
        Command::Envs => envs::run(printer, cli),
        Command::Completions(args) => completions(args.shell),
    }
}

/// The subcommand's name as typed, for output markers and lock files.
fn command_name(c: &Command) -> &'static str {
    match c {
        Command::Collect(_) => "collect",
        Command::Inspect(_) => "inspect",
        Command::Export(_) => "export",
        Command::Import(_) => "import",
        Command::Split(_) => "split",
        Command::Merge(_) => "merge",
        Command::LogInfo(_) => "log-info",
        Command::Convert(_) => "convert",
        Command::Train(_) => "train",
        Command::Validate(_) => "validate",
        Command::Evaluate(_) => "evaluate",
        Command::Study(_) => "study",
        Command::Assets(_) => "assets",
        Command::Envs => "envs",
        Command::Completions(_) => "completions",
    }
}

/// `cassette completions SHELL`: the completion script for every subcommand and flag, on stdout.
fn completions(shell: crate::cli::Shell) -> anyhow::Result<i32> {
    use clap::CommandFactory;
    clap_complete::generate(clap_complete::Shell::from(shell), &mut Cli::command(), "cassette", &mut std::io::stdout());
    Ok(0)
}

/// A flag value the command cannot use: exit code 2 (usage), like clap's own parse errors.
#[derive(Debug)]
pub struct Usage(pub String);

impl std::fmt::Display for Usage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for Usage {}
