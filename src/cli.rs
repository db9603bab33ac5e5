//! Command-line types. Handlers receive these parsed structs, never raw strings.
use clap::{Args, Parser, Subcommand};
use std::path::PathBuf;

#[derive(Debug, Parser)]
#[command(name = "cassette", version, about = "Offline-RL datasets for the Cassie biped: collect in MuJoCo, inspect, validate.")]
pub struct Cli {
    /// Asset directory (Cassie model, expert policies). Default: $CASSETTE_ASSETS, ../shared/assets, ~/.cache/cassette/assets.
    #[arg(long, global = true)]
    pub assets: Option<PathBuf>,
    /// Print one JSON object (or JSON lines) for scripts instead of text.
    #[arg(long, global = true)]
    pub json: bool,
    /// No progress bars.
    #[arg(long, short, global = true)]
    pub quiet: bool,
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run an expert in MuJoCo over a recipe's command grid and write a dataset.
    Collect(CollectArgs),
    /// Print a dataset's summary and check its invariants (non-zero exit when broken).
    Inspect(InspectArgs),
    /// Check or fetch the asset directory.
    Assets(AssetsArgs),
}

#[derive(Debug, Args)]
pub struct CollectArgs {
    /// Recipe file, e.g. collectors/expert.toml.
    pub recipe: PathBuf,
    /// Output dataset folder, e.g. datasets/expert.
    #[arg(long)]
    pub out: PathBuf,
    /// Override the recipe's seed.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Parallel workers (threads), each with its own simulator.
    #[arg(long, default_value_t = 1)]
    pub workers: usize,
    /// Only the first N episodes of the grid.
    #[arg(long)]
    pub max_episodes: Option<usize>,
    /// Run one slice I/N of the grid (0-based); the shards of one --out form one dataset.
    #[arg(long)]
    pub shard: Option<String>,
    /// Continue an interrupted run in --out, keeping every finished episode.
    #[arg(long, conflicts_with = "force")]
    pub resume: bool,
    /// Replace an existing dataset in --out.
    #[arg(long)]
    pub force: bool,
}

#[derive(Debug, Args)]
pub struct InspectArgs {
    /// Dataset folder.
    pub dataset: PathBuf,
}

#[derive(Debug, Args)]
pub struct AssetsArgs {
    #[command(subcommand)]
    pub action: AssetsAction,
}

#[derive(Debug, Subcommand)]
pub enum AssetsAction {
    /// Verify every pinned file's sha256.
    Check,
    /// Download missing files from their upstream repositories (needs network access).
    Fetch,
    /// Print the asset directory in use.
    Path,
}
