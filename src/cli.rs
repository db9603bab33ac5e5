//! Command-line types. Handlers receive these parsed structs: every closed set of values is an
//! enum that clap checks (`ValueEnum`), so a wrong value is a usage error before any handler runs.
use cassette::env::EnvId;
use clap::{Args, Parser, Subcommand, ValueEnum};
use std::path::PathBuf;

/// A flag whose values are a library enum's: the libraries know nothing of clap, and each flag
/// enum here maps onto its library type.
macro_rules! flag_values {
    ($(#[$m:meta])* $name:ident => $lib:ty { $($(#[$vm:meta])* $v:ident => $lv:expr),+ $(,)? }) => {
        $(#[$m])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
        pub enum $name { $($(#[$vm])* $v),+ }

        impl From<$name> for $lib {
            fn from(v: $name) -> $lib {
                match v { $($name::$v => $lv),+ }
            }
        }
    };
}

flag_values! {
    /// The formats `export` writes.
    ExportFormat => cassette::interop::Format {
        D4rl => cassette::interop::Format::D4rl,
        Minari => cassette::interop::Format::Minari,
        Rllib => cassette::interop::Format::Rllib,
        Lerobot => cassette::interop::Format::Lerobot,
    }
}

flag_values! {
    /// The formats `import` reads.
    ImportFormat => cassette::interop::Format {
        D4rl => cassette::interop::Format::D4rl,
        Minari => cassette::interop::Format::Minari,
    }
}

flag_values! {
    /// Where imported transitions came from.
    SourceFlag => cassette::dataset::Source {
        Sim => cassette::dataset::Source::Sim,
        Hardware => cassette::dataset::Source::Hardware,
    }
}

flag_values! {
    /// What a split keeps together.
    SplitBy => cassette::dataset::split::By {
        Episodes => cassette::dataset::split::By::Episodes,
    }
}

flag_values! {
    /// What merge's weights are shares of.
    MergeBy => cassette::dataset::merge::By {
        Transitions => cassette::dataset::merge::By::Transitions,
        Episodes => cassette::dataset::merge::By::Episodes,
    }
}

flag_values! {
    /// The offline algorithms.
    AlgoFlag => cassette::train::run::Algo {
        #[value(name = "td3bc", alias = "td3+bc")]
        Td3Bc => cassette::train::run::Algo::Td3Bc,
        Td3 => cassette::train::run::Algo::Td3,
        Bc => cassette::train::run::Algo::Bc,
    }
}

flag_values! {
    /// Where an evaluation runs.
    ConditionFlag => cassette::evaluate::conditions::Condition {
        /// The dataset's commands from a clean start (what `train` and `validate` score).
        Clean => cassette::evaluate::conditions::Condition::Clean,
        /// The same with one push per episode (`eval_push`).
        Pushes => cassette::evaluate::conditions::Condition::Pushes,
        /// Commands between the dataset's (`held_out`), from a clean start.
        HeldOutCommands => cassette::evaluate::conditions::Condition::HeldOutCommands,
        /// The dataset's commands from a clean start, the policy acting on the state as the
        /// hardware-log noise model and cassette's estimator give it (`estimated.rs`).
        EstimatedState => cassette::evaluate::conditions::Condition::EstimatedState,
    }
}

flag_values! {
    /// What publishes the estimated-state condition's `/state_estimate`.
    StateEstimateFlag => cassette::hwlog::StateEstimator {
        /// The contact-aided invariant EKF on board, on the noisy sensor messages (the hardware-log default).
        Inekf => cassette::hwlog::StateEstimator::Inekf,
        /// The truth with white noise, a lag and a drift.
        NoisyTruth => cassette::hwlog::StateEstimator::NoisyTruth,
    }
}

/// `--shard I/N`: slice I (0-based) of N.
fn parse_shard(s: &str) -> Result<(usize, usize), String> {
    cassette::collect::plan::parse_shard(s).ok_or_else(|| format!("expected I/N with 0 <= I < N, e.g. 0/4; got {s:?}"))
}

#[derive(Debug, Parser)]
#[command(
    name = "cassette",
    version,
    about = "Offline-RL datasets for the Cassie biped: collect in MuJoCo, inspect, validate."
)]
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
    #[command(
        after_help = "Examples:\n  cassette collect collectors/expert.toml --out datasets/expert --workers 2\n  cassette collect collectors/speed-only.toml --out datasets/speed-only --hardware-log datasets/speed-only-logs"
    )]
    Collect(CollectArgs),
    /// Print a dataset's summary and check its invariants (non-zero exit when broken).
    #[command(
        after_help = "Examples:\n  cassette inspect datasets/expert\n  cassette inspect datasets/expert --deep --heatmap datasets/expert-coverage.png"
    )]
    Inspect(InspectArgs),
    /// Write a dataset as D4RL HDF5, Minari, RLlib Parquet or LeRobot v3.
    #[command(
        after_help = "Examples:\n  cassette export datasets/expert --format d4rl --out expert.hdf5\n  cassette export datasets/expert --format lerobot --out expert-lerobot"
    )]
    Export(ExportArgs),
    /// Read a D4RL HDF5 file or a Minari dataset into a cassette dataset.
    #[command(
        after_help = "Examples:\n  cassette import hopper-medium-v2.hdf5 --format d4rl --env hopper --out datasets/hopper-medium\n  cassette import ~/.minari/datasets/cassette/expert-v0 --format minari --out datasets/expert-again"
    )]
    Import(ImportArgs),
    /// Split a dataset by episodes into two (e.g. train and held-out).
    #[command(
        after_help = "Examples:\n  cassette split datasets/expert --train 0.9 --out datasets/expert-train,datasets/expert-held"
    )]
    Split(SplitArgs),
    /// Mix datasets by weight (e.g. hardware + simulation) into a new dataset.
    #[command(
        after_help = "Examples:\n  cassette merge datasets/sim datasets/hardware --weights 0.7,0.3 --out datasets/mix --seed 1"
    )]
    Merge(MergeArgs),
    /// List the topics of MCAP robot logs (ROS 2 CDR / JSON): types, encodings, counts, decodability.
    #[command(
        after_help = "Examples:\n  cassette log-info datasets/speed-only-logs/episode-000000.mcap\n  cassette log-info robot_run.mcap --fields"
    )]
    LogInfo(LogInfoArgs),
    /// Convert robot logs (MCAP) into a dataset: resample, estimate, relabel rewards, segment.
    #[command(
        after_help = "Examples:\n  cassette convert logs/*.mcap --recipe converters/cassie-ros2.toml --out datasets/robot\n  cassette convert logs/sim/*.mcap --recipe converters/cassie-ros2.toml --out datasets/sim-hw --truth datasets/sim"
    )]
    Convert(ConvertArgs),
    /// Train TD3+BC, TD3 or BC on a dataset and evaluate the policy in the simulator.
    #[command(
        after_help = "Examples:\n  cassette train datasets/expert --algo td3bc --steps 100000 --out runs/td3bc-expert\n  cassette train --online hopper --steps 1000000 --eval-every 10000 --out runs/hopper-online"
    )]
    Train(TrainArgs),
    /// Sanity-train BC, TD3 and TD3+BC briefly and give a verdict: learnable, weak or broken.
    #[command(
        after_help = "Examples:\n  cassette validate datasets/demo/speed-only\n  cassette validate datasets/hardware-run --steps 5000 --json"
    )]
    Validate(ValidateArgs),
    /// Score a policy on a Cassie dataset's commands: clean, with pushes, on held-out commands.
    #[command(
        after_help = "Examples:\n  cassette evaluate datasets/demo/speed-only/validation/bc.safetensors --dataset datasets/demo/speed-only"
    )]
    Evaluate(EvaluateArgs),
    /// Run a study: BC, TD3 and TD3+BC over datasets and seeds; results table, summary, figures.
    #[command(
        after_help = "Examples:\n  cassette study studies/quick.toml --out runs/quick\n  cassette study studies/seed.toml --out runs/seed-study --jobs 2"
    )]
    Study(StudyArgs),
    /// Check or fetch the asset directory.
    #[command(after_help = "Examples:\n  cassette assets check\n  cassette assets fetch")]
    Assets(AssetsArgs),
    /// List the environments: observation and action dims, control rates, D4RL score references.
    #[command(after_help = "Examples:\n  cassette envs\n  cassette envs --json")]
    Envs,
    /// Print shell completions (bash, zsh or fish) on stdout.
    #[command(
        after_help = "Examples:\n  cassette completions bash > ~/.local/share/bash-completion/completions/cassette\n  cassette completions zsh > ~/.zfunc/_cassette"
    )]
    Completions(CompletionsArgs),
}

#[derive(Debug, Args)]
pub struct CompletionsArgs {
    /// The shell to complete for.
    #[arg(value_enum)]
    pub shell: Shell,
}

/// The shells `completions` writes for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Shell {
    Bash,
    Zsh,
    Fish,
}

impl From<Shell> for clap_complete::Shell {
    fn from(s: Shell) -> clap_complete::Shell {
        match s {
            Shell::Bash => clap_complete::Shell::Bash,
            Shell::Zsh => clap_complete::Shell::Zsh,
            Shell::Fish => clap_complete::Shell::Fish,
        }
    }
}

#[derive(Debug, Args)]
pub struct EvaluateArgs {
    /// A policy file: a cassette checkpoint (.safetensors from train or validate) or an expert
    /// (.pt, apex or roadrunner) whose observation layout is the dataset's.
    pub policy: PathBuf,
    /// The Cassie dataset whose commands, episode lengths and expert returns the scores use.
    #[arg(long)]
    pub dataset: PathBuf,
    /// Conditions to score under, comma-separated.
    #[arg(long, value_enum, value_delimiter = ',', default_values_t = [ConditionFlag::Clean, ConditionFlag::Pushes, ConditionFlag::HeldOutCommands, ConditionFlag::EstimatedState])]
    pub conditions: Vec<ConditionFlag>,
    /// Seeds the random baseline and the sensor noise of the estimated state.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// What gives the estimated-state condition's pelvis estimate.
    #[arg(long, value_enum, default_value_t = StateEstimateFlag::Inekf)]
    pub state_estimate: StateEstimateFlag,
}

#[derive(Debug, Args)]
pub struct ConvertArgs {
    /// MCAP files, one or more episodes each.
    #[arg(required = true)]
    pub logs: Vec<PathBuf>,
    /// Converter recipe, e.g. converters/cassie-ros2.toml.
    #[arg(long)]
    pub recipe: PathBuf,
    /// Output dataset folder.
    #[arg(long)]
    pub out: PathBuf,
    /// Continue an interrupted run, keeping the files it finished.
    #[arg(long, conflicts_with = "force")]
    pub resume: bool,
    /// Replace an existing dataset in --out.
    #[arg(long)]
    pub force: bool,
    /// Skip and count bad chunks and undecodable messages (exit code 3) instead of failing.
    #[arg(long)]
    pub skip_bad: bool,
    /// The simulated dataset the logs were recorded from: write fidelity.json and fidelity.png.
    #[arg(long)]
    pub truth: Option<PathBuf>,
    /// Datasets that `convert` wrote from batches of these logs with this recipe: a log found in
    /// one (same path and sha256) is taken from it instead of being read again.
    #[arg(long, value_name = "DIR")]
    pub reuse: Vec<PathBuf>,
    /// Print the job as N batch units plus its completion step (JSON lines) instead of running.
    #[arg(long, value_name = "N", conflicts_with_all = ["resume", "reuse"], value_parser = at_least_one::<usize>)]
    pub plan: Option<usize>,
}

#[derive(Debug, Args)]
pub struct LogInfoArgs {
    /// MCAP files.
    #[arg(required = true)]
    pub logs: Vec<PathBuf>,
    /// Also list each topic's field paths and types (what a recipe can name); --json always has them
    #[arg(long)]
    pub fields: bool,
}

#[derive(Debug, Args)]
pub struct ExportArgs {
    /// Dataset folder.
    pub dataset: PathBuf,
    /// The output format.
    #[arg(long, value_enum)]
    pub format: ExportFormat,
    /// Output: a .hdf5 file (d4rl) or a folder (minari: the one holding data/; rllib; lerobot).
    #[arg(long)]
    pub out: PathBuf,
    /// Minari dataset id NS/NAME-v0 (default cassette/<name>-v0).
    #[arg(long)]
    pub dataset_id: Option<String>,
    /// Minari reference returns for normalised scores (default: lowest/highest episode return).
    #[arg(long, requires = "ref_max_score")]
    pub ref_min_score: Option<f64>,
    /// The highest of the two Minari reference returns (with --ref-min-score).
    #[arg(long, requires = "ref_min_score")]
    pub ref_max_score: Option<f64>,
    /// gzip level of HDF5 datasets (0 stores them uncompressed).
    #[arg(long, default_value_t = 4, value_parser = clap::value_parser!(u8).range(0..=9))]
    pub gzip: u8,
    /// Replace an existing output.
    #[arg(long)]
    pub force: bool,
}

#[derive(Debug, Args)]
pub struct ImportArgs {
    /// A D4RL .hdf5 file, or a Minari dataset folder.
    pub file: PathBuf,
    /// The input format.
    #[arg(long, value_enum)]
    pub format: ImportFormat,
    /// Output dataset folder.
    #[arg(long)]
    pub out: PathBuf,
    /// Where the data came from (when the file does not say).
    #[arg(long, value_enum, default_value_t = SourceFlag::Sim)]
    pub source: SourceFlag,
    /// Transition rate of the data (Hz), for the manifest.
    #[arg(long, value_parser = positive::<f64>)]
    pub control_hz: Option<f64>,
    /// Episode length limit used by D4RL files that carry no timeouts.
    #[arg(long, value_parser = at_least_one::<usize>)]
    pub max_episode_steps: Option<usize>,
    /// The environment the data was recorded in (an id of `cassette envs`, e.g. hopper): its dims
    /// are checked, and `train` and `validate` then score in it. A Minari file's env_spec id
    /// (Hopper-v5, Walker2d-v5, HalfCheetah-v5) is recognised without it.
    #[arg(long)]
    pub env: Option<String>,
    /// Replace an existing dataset.
    #[arg(long)]
    pub force: bool,
}

#[derive(Debug, Args)]
pub struct SplitArgs {
    /// Dataset folder.
    pub dataset: PathBuf,
    /// Share of episodes in the first output.
    #[arg(long, value_parser = share)]
    pub train: f64,
    /// Unit of the split (transitions of one episode stay together).
    #[arg(long, value_enum, default_value_t = SplitBy::Episodes)]
    pub by: SplitBy,
    /// The two outputs, A,B.
    #[arg(long, value_delimiter = ',', required = true)]
    pub out: Vec<PathBuf>,
    /// Seeds the shuffle of episodes.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Replace existing outputs.
    #[arg(long)]
    pub force: bool,
}

#[derive(Debug, Args)]
pub struct MergeArgs {
    /// Dataset folders (two or more).
    #[arg(required = true, num_args = 2..)]
    pub datasets: Vec<PathBuf>,
    /// One weight per dataset: its share of the output (normalised to sum 1), e.g. 0.7,0.3.
    #[arg(long, value_delimiter = ',', required = true, value_parser = weight)]
    pub weights: Vec<f64>,
    /// Output dataset folder.
    #[arg(long)]
    pub out: PathBuf,
    /// What the weights are shares of.
    #[arg(long, value_enum, default_value_t = MergeBy::Transitions)]
    pub by: MergeBy,
    /// Output size in --by units (default: the largest mixture that repeats no data).
    #[arg(long, value_parser = at_least_one::<u64>)]
    pub size: Option<u64>,
    /// Seeds the draw of each input's episodes.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Manifest name (default: the output folder's name).
    #[arg(long)]
    pub name: Option<String>,
    /// Replace an existing dataset in --out.
    #[arg(long)]
    pub force: bool,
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
    #[arg(long, default_value_t = 1, value_parser = at_least_one::<usize>)]
    pub workers: usize,
    /// Only the first N episodes of the grid.
    #[arg(long, value_parser = at_least_one::<usize>)]
    pub max_episodes: Option<usize>,
    /// Run one slice I/N of the grid (0-based); the shards of one --out form one dataset.
    #[arg(long, value_name = "I/N", value_parser = parse_shard)]
    pub shard: Option<(usize, usize)>,
    /// Continue an interrupted run in --out, keeping every finished episode.
    #[arg(long, conflicts_with = "force")]
    pub resume: bool,
    /// Replace an existing dataset in --out.
    #[arg(long)]
    pub force: bool,
    /// Also write one ROS 2 MCAP log per episode into DIR (episode-NNNNNN.mcap): IMU, joint
    /// encoders, a state estimate, command and action, with the recipe's [hardware_log] noise model.
    #[arg(long, value_name = "DIR")]
    pub hardware_log: Option<PathBuf>,
    /// Print the job as N shard units plus its completion step (JSON lines) instead of running.
    #[arg(long, value_name = "N", conflicts_with_all = ["shard", "resume", "force", "hardware_log"], value_parser = at_least_one::<usize>)]
    pub plan: Option<usize>,
}

#[derive(Debug, Args)]
pub struct InspectArgs {
    /// Dataset folder.
    pub dataset: PathBuf,
    /// Also check coverage and hygiene: duplicate episodes, constant dims, action saturation,
    /// reward outliers, the speed × turn command grid, episode lengths.
    #[arg(long)]
    pub deep: bool,
    /// With --deep: write the command-coverage heat map (speed × turn) as a PNG.
    #[arg(long, requires = "deep")]
    pub heatmap: Option<PathBuf>,
    /// Replace an existing --heatmap PNG.
    #[arg(long, requires = "heatmap")]
    pub force: bool,
}

#[derive(Debug, Args)]
pub struct TrainArgs {
    /// Dataset folder (offline training).
    #[arg(required_unless_present = "online")]
    pub dataset: Option<PathBuf>,
    /// Train online TD3 in environment ENV instead (e.g. hopper): the behaviour policies of
    /// the D4RL-style datasets. --steps counts environment steps (one update each).
    #[arg(long, value_name = "ENV", conflicts_with_all = ["dataset", "algo"], value_parser = env_id)]
    pub online: Option<EnvId>,
    /// The offline learner.
    #[arg(long, value_enum, default_value_t = AlgoFlag::Td3Bc)]
    pub algo: AlgoFlag,
    /// Score the policy on this Cassie dataset's commands, episode lengths and expert returns
    /// instead of the training dataset's (e.g. a turn-only policy on the expert sweep's commands)
    #[arg(long, value_name = "DATASET", conflicts_with = "online")]
    pub eval_on: Option<PathBuf>,
    /// TD3+BC's α, the weight of the Q term against the BC term (λ = α / mean|Q|); the paper's 2.5.
    /// Larger trusts the critic more; near 0 is behaviour cloning.
    #[arg(long, value_parser = positive::<f32>)]
    pub alpha: Option<f32>,
    /// Gradient updates (online: environment steps).
    #[arg(long, default_value_t = 100_000, value_parser = at_least_one::<u64>)]
    pub steps: u64,
    /// Output folder: metrics.parquet, policy.safetensors, curve.png, train.json (online:
    /// online.json, checkpoints/, resume.safetensors, policy.safetensors).
    #[arg(long)]
    pub out: PathBuf,
    /// Evaluate in the simulator every K updates (and at the end); 0 = only at the end.
    /// Online: at the first episode end after every K steps, saving the actor as a checkpoint.
    #[arg(long, default_value_t = 5_000)]
    pub eval_every: u64,
    /// Online: save the whole run (for --resume) at the first episode end after every K steps.
    #[arg(long, default_value_t = 10_000, requires = "online")]
    pub checkpoint_every: u64,
    /// Online: uniform random actions and no updates for the first N steps.
    #[arg(long, default_value_t = 25_000, requires = "online")]
    pub start_steps: u64,
    /// Online: continue the run saved in --out (same settings; --steps may grow).
    #[arg(long, requires = "online", conflicts_with = "force")]
    pub resume: bool,
    /// Seeds the networks, the batches and the exploration.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Threads per update: 2 splits every update over two threads (same numbers as 1); use 1
    /// when several trainings share the cores.
    #[arg(long, default_value_t = 2, value_parser = at_least_one::<usize>)]
    pub threads: usize,
    /// Replace the contents of an existing --out folder.
    #[arg(long)]
    pub force: bool,
}

#[derive(Debug, Args)]
pub struct ValidateArgs {
    /// Dataset folder.
    pub dataset: PathBuf,
    /// Updates per learner (docs/training.md gives the minutes the default takes on 2 cores).
    #[arg(long, default_value_t = cassette::learnability::validate::DEFAULT_STEPS, value_parser = at_least_one::<u64>)]
    pub steps: u64,
    /// Evaluate every K updates (default: steps / 10).
    #[arg(long, value_parser = at_least_one::<u64>)]
    pub eval_every: Option<u64>,
    /// Seeds every training.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Score on this Cassie dataset's commands instead of the dataset's own (e.g. a turn-only
    /// set on the expert sweep's commands)
    #[arg(long, value_name = "DATASET")]
    pub eval_on: Option<PathBuf>,
    /// TD3+BC's α values, one run each (comma-separated); offline RL is judged on the best whose
    /// critic stays inside the return bound.
    #[arg(long, value_delimiter = ',', default_values_t = cassette::learnability::validate::DEFAULT_ALPHAS, value_parser = positive::<f64>)]
    pub alphas: Vec<f64>,
    /// Training runs side by side.
    #[arg(long, default_value_t = 2, value_parser = at_least_one::<usize>)]
    pub workers: usize,
    /// Report folder (default DATASET/validation): validate.json, curves.png, metrics.parquet, policies.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Replace an existing report folder.
    #[arg(long)]
    pub force: bool,
}

#[derive(Debug, Args)]
pub struct StudyArgs {
    /// Study file (e.g. studies/quick.toml): datasets, algorithms, seeds, update budget.
    pub study: PathBuf,
    /// Study folder: runs/, results.parquet, summary.json, summary.md, figures/.
    #[arg(long)]
    pub out: PathBuf,
    /// Continue a study folder: finished runs are kept, the rest are trained.
    #[arg(long, conflicts_with = "force")]
    pub resume: bool,
    /// Train every run again (each old run is replaced once its new one is complete).
    #[arg(long)]
    pub force: bool,
    /// Train only these datasets' runs now: names, comma-separated, `*` for any characters
    /// (`maze2d-*,hopper-random`). The other runs stay as they are (finished, or pending).
    #[arg(long, value_delimiter = ',', conflicts_with = "calibrate")]
    pub datasets: Vec<String>,
    /// Runs trained at the same time (the cores are divided among them).
    #[arg(long, default_value_t = 2, value_parser = at_least_one::<usize>)]
    pub jobs: usize,
    /// Build and check the datasets, then print the runs left as units (JSON lines, one
    /// `cassette train` each) and the completion step, instead of training them.
    #[arg(long)]
    pub plan: bool,
    /// Train nothing: write results.parquet, the summaries and the figures from the runs
    /// finished so far (while the study runs, or after it was stopped).
    #[arg(long, conflicts_with_all = ["resume", "force", "plan"])]
    pub report: bool,
    /// Run validate on each dataset instead of training the runs, and hold its verdicts against
    /// the datasets' long-run outcomes (`known`): calibration.json and calibration.md.
    #[arg(long, conflicts_with_all = ["plan", "report"])]
    pub calibrate: bool,
}

impl StudyArgs {
    /// The library's options from the flags (`study` and `study --plan`).
    pub fn options(&self, cli: &Cli) -> cassette::study::StudyOptions {
        cassette::study::StudyOptions {
            file: self.study.clone(),
            out: self.out.clone(),
            assets: cassette::assets::resolve_dir(cli.assets.as_deref()),
            jobs: self.jobs,
            resume: self.resume,
            force: self.force,
            datasets: self.datasets.clone(),
        }
    }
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

/// A finite number above 0 (TD3+BC's α, a rate in Hz).
pub fn positive<T: std::str::FromStr + Into<f64> + Copy>(s: &str) -> Result<T, String> {
    match s.trim().parse::<T>() {
        Ok(a) if a.into().is_finite() && a.into() > 0.0 => Ok(a),
        _ => Err(format!("{s:?} is not a positive number")),
    }
}

/// An environment id of `cassette envs`; an unknown one is a usage error listing the known.
fn env_id(s: &str) -> Result<EnvId, String> {
    EnvId::parse(s).map_err(|e| e.to_string())
}

/// A share of the whole, from 0 to 1.
fn share(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(x) if (0.0..=1.0).contains(&x) => Ok(x),
        _ => Err(format!("{s:?} is not a share between 0 and 1, e.g. 0.9")),
    }
}

/// A mixture weight: finite and not negative (they are normalised to sum 1).
fn weight(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(x) if x.is_finite() && x >= 0.0 => Ok(x),
        _ => Err(format!("{s:?} is not a weight: give a finite number, 0 or more")),
    }
}

/// A count that must be at least 1 (`--workers 0` or `--max-episodes 0` would do nothing).
fn at_least_one<T: std::str::FromStr<Err = std::num::ParseIntError> + PartialEq + From<u8>>(
    s: &str,
) -> Result<T, String> {
    match s.trim().parse::<T>() {
        Ok(n) if n == T::from(0) => Err("must be at least 1".into()),
        Ok(n) => Ok(n),
        Err(e) => Err(format!("{s:?} is not a whole number: {e}")),
    }
}

/// Refuses, before any work, an argument (or `$CASSETTE_ASSETS`) whose value is not UTF-8,
/// naming it as typed (`--out`, `<DATASET>`). Paths are recorded in manifests, JSON reports and
/// `--plan` command lines, which hold only UTF-8, so such a path could not be written down once
/// the work was done (nor read back if mangled).
pub fn check_utf8(m: &clap::ArgMatches) -> Result<(), String> {
    let why = "cassette records paths in JSON manifests and reports, so give it a UTF-8 name";
    if let Some(v) = std::env::var_os("CASSETTE_ASSETS").filter(|v| v.to_str().is_none()) {
        return Err(format!("$CASSETTE_ASSETS: {} is not valid UTF-8; {why}", std::path::Path::new(&v).display()));
    }
    check_args_utf8(&<Cli as clap::CommandFactory>::command(), m).map_err(|e| format!("{e}; {why}"))
}

fn check_args_utf8(cmd: &clap::Command, m: &clap::ArgMatches) -> Result<(), String> {
    for arg in cmd.get_arguments() {
        let Ok(Some(values)) = m.try_get_raw(arg.get_id().as_str()) else { continue };
        if let Some(bad) = values.into_iter().find(|v| v.to_str().is_none()) {
            let name = match arg.get_long() {
                Some(long) => format!("--{long}"),
                None => format!(
                    "<{}>",
                    arg.get_value_names()
                        .and_then(|v| v.first())
                        .map_or_else(|| arg.get_id().as_str().to_uppercase(), |n| n.to_string())
                ),
            };
            return Err(format!("{name}: {} is not valid UTF-8", std::path::Path::new(bad).display()));
        }
    }
    match m.subcommand() {
        Some((name, sub)) => cmd.find_subcommand(name).map_or(Ok(()), |c| check_args_utf8(c, sub)),
        None => Ok(()),
    }
}
