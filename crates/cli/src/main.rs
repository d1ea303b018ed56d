//! `aoifusion`: UWB-IMU trajectory estimation under sparse, intermittent ranging.
//!
//! The binary parses arguments into checked settings and dispatches to the library crates;
//! it alone decides how errors are shown (message on stderr, exit code 1; 2 for usage).

mod commands;

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand};

/// UWB-IMU trajectory estimation under sparse, intermittent ranging.
#[derive(Parser, Debug)]
#[command(name = "aoifusion", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Check a recording folder; print a summary, or every error found.
    Validate {
        /// Recording folder.
        dir: PathBuf,
    },
    /// Simulate a scenario and write a recording.
    Simulate {
        #[command(flatten)]
        scenario: ScenarioArgs,
        /// Seed of every random process.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Output recording folder.
        #[arg(long)]
        out: PathBuf,
    },
    /// Built-in scenarios.
    Scenario {
        #[command(subcommand)]
        action: ScenarioAction,
    },
    /// Simulate (or read) a recording, preprocess, estimate and evaluate: the main job.
    Run {
        #[command(flatten)]
        source: SourceArgs,
        /// Seed of the simulation (ignored with --recording).
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Comma-separated methods (uwb-only, lc-akf).
        #[arg(long, default_value = "uwb-only,lc-akf", value_delimiter = ',')]
        methods: Vec<String>,
        #[command(flatten)]
        eval: EvalArgs,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
    },
    /// Run the pipeline on many seeds of a scenario and print each seed's rows with mean and
    /// spread (used for the simulator's calibration).
    Sweep {
        #[command(flatten)]
        scenario: ScenarioArgs,
        /// Seeds as `A..B` (B excluded) or a comma-separated list.
        #[arg(long, default_value = "0..5")]
        seeds: String,
        /// Comma-separated methods.
        #[arg(long, default_value = "uwb-only,lc-akf", value_delimiter = ',')]
        methods: Vec<String>,
        /// Protocol whose rows are summarized.
        #[arg(long, default_value = "absolute")]
        protocol: String,
        #[command(flatten)]
        eval: EvalArgs,
        /// Also write the rows as JSON here.
        #[arg(long)]
        json: Option<PathBuf>,
    },
}

#[derive(Subcommand, Debug)]
enum ScenarioAction {
    /// Print a built-in scenario as TOML (a starting point for --scenario-file).
    Show {
        /// Scenario name.
        #[arg(default_value = "nordkette")]
        name: String,
    },
    /// List the built-in scenarios.
    List,
}

/// Which scenario to simulate.
#[derive(Args, Debug, Clone)]
struct ScenarioArgs {
    /// Built-in scenario name.
    #[arg(long, default_value = "nordkette", conflicts_with = "scenario_file")]
    scenario: String,
    /// A scenario TOML file (see `aoifusion scenario show`).
    #[arg(long)]
    scenario_file: Option<PathBuf>,
}

/// A scenario to simulate, or a recording to read.
#[derive(Args, Debug, Clone)]
struct SourceArgs {
    /// Built-in scenario name (default nordkette).
    #[arg(long, conflicts_with_all = ["scenario_file", "recording"])]
    scenario: Option<String>,
    /// A scenario TOML file.
    #[arg(long, conflicts_with = "recording")]
    scenario_file: Option<PathBuf>,
    /// A recording folder instead of a simulation.
    #[arg(long)]
    recording: Option<PathBuf>,
}

/// Evaluation settings.
#[derive(Args, Debug, Clone)]
struct EvalArgs {
    /// Window length of the window-relative protocol, grid steps.
    #[arg(long, default_value_t = 200)]
    window: usize,
    /// Time-grid rate, Hz.
    #[arg(long, default_value_t = 20.0)]
    grid_hz: f64,
}

fn main() {
    let cli = Cli::parse();
    if let Err(e) = commands::dispatch(cli) {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}
