//! `aoifusion`: UWB-IMU trajectory estimation under sparse, intermittent ranging.
//!
//! The binary parses arguments into checked settings and dispatches to the library crates;
//! it alone decides how errors are shown (message on stderr, exit code 1; 2 for usage).

mod commands;
mod learned;
mod residual_models;

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand};

/// Large tensor buffers are reused between training steps instead of being returned to the
/// kernel and faulted in again (see `aoifusion_nn::alloc`).
#[global_allocator]
static ALLOCATOR: aoifusion_nn::alloc::BlockCache = aoifusion_nn::alloc::BlockCache::new();

/// UWB-IMU trajectory estimation under sparse, intermittent ranging.
#[derive(Parser, Debug)]
#[command(name = "aoifusion", version, about, long_about = None)]
struct Cli {
    /// Where the learned methods compute: `cpu` (burn's flex backend), or `wgpu` (a GPU) in a
    /// build with the `wgpu` cargo feature.
    #[arg(long, global = true, default_value = "cpu")]
    device: String,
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
    /// Range residuals (range minus reference distance) with statistics per anchor or
    /// condition and by distance.
    Residuals {
        /// A recording (residuals against its reference).
        #[arg(long, conflicts_with = "static_dir")]
        recording: Option<PathBuf>,
        /// The Hanyang `Static_measurements` folder (true range from folder and file names).
        #[arg(long = "static")]
        static_dir: Option<PathBuf>,
        /// Shift range times by this much before comparing, s (recordings only).
        #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
        lag_s: f64,
        /// Width of the distance bins, m.
        #[arg(long, default_value_t = 10.0)]
        bin_m: f64,
        /// Also write the statistics as JSON here.
        #[arg(long)]
        json: Option<PathBuf>,
    },
    /// Measure throughput: the estimators (default), or an AoI-FusionNet training step or
    /// inference on synthetic inputs of the model's shapes.
    Bench {
        /// What to time: `estimators`, `train-step` or `infer`.
        #[arg(value_enum, default_value_t = BenchTarget::Estimators)]
        target: BenchTarget,
        /// train-step / infer: anchors (batch and window come from --batch and --window).
        #[arg(long, default_value_t = 6)]
        anchors: usize,
        /// train-step / infer: the network, aoi-fusionnet or lc-bilstm (its size from
        /// --bilstm-preset).
        #[arg(long, default_value = "aoi-fusionnet")]
        net: String,
        /// train-step / infer: LSTM hidden size (default 128 for aoi-fusionnet, the preset's
        /// for lc-bilstm).
        #[arg(long)]
        hidden: Option<usize>,
        #[command(flatten)]
        source: SourceArgs,
        /// Seed of the simulation (ignored with --recording).
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Comma-separated methods to time.
        #[arg(
            long,
            default_value = "uwb-only,uwb-robust,lc-akf,range-ekf,range-rts,tc-eskf,tc-rts",
            value_delimiter = ','
        )]
        methods: Vec<String>,
        /// Timed repetitions per method (the best is reported).
        #[arg(long, default_value_t = 3)]
        repeat: usize,
        #[command(flatten)]
        eval: EvalArgs,
    },
    /// Import a public dataset into the recording format.
    Import {
        #[command(subcommand)]
        dataset: ImportDataset,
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
        /// Comma-separated methods (uwb-only, uwb-robust, lc-akf, range-ekf, range-rts, tc-eskf, tc-rts, lc-bilstm, aoi-fusionnet, aoi-fusionnet-dgan).
        #[arg(long, default_value = "uwb-only,lc-akf", value_delimiter = ',')]
        methods: Vec<String>,
        #[command(flatten)]
        eval: EvalArgs,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        /// Do not write the HTML report at the end.
        #[arg(long)]
        no_report: bool,
    },
    /// The whole paper pipeline on the embedded default scenario: simulate, every available
    /// method, evaluate, report, into ./aoifusion-out/.
    Reproduce {
        /// Seed of the simulation.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Comma-separated methods (default: every available one).
        #[arg(long, value_delimiter = ',')]
        methods: Option<Vec<String>>,
        /// Quick mode: the classical methods only (no training).
        #[arg(long)]
        quick: bool,
        /// Output folder.
        #[arg(long, default_value = "aoifusion-out")]
        out: PathBuf,
    },
    /// Train AoI-FusionNet (or LC-Bi-LSTM) on a recording's training part (selection on
    /// validation) and save it.
    Train {
        /// The network: aoi-fusionnet or lc-bilstm.
        #[arg(long, default_value = "aoi-fusionnet")]
        net: String,
        #[command(flatten)]
        job: LearnArgs,
    },
    /// Apply a trained network to a recording: trajectory (and, for AoI-FusionNet, the gate
    /// weights) per step.
    Predict {
        /// Model folder written by `aoifusion train`.
        #[arg(long)]
        model: PathBuf,
        /// Recording folder (same anchors and grid rate as the training recording).
        #[arg(long)]
        recording: PathBuf,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        #[command(flatten)]
        eval: EvalArgs,
    },
    /// The ablation of the attention gate (ATT) and the AoI decay, plus the literal AoI
    /// weighting, in the paper's table format (test segment, absolute and window-relative).
    Ablation {
        #[command(flatten)]
        job: LearnArgs,
        /// Comma-separated variants to train (default: all of att-aoi, att-noaoi, noatt-aoi,
        /// noatt-noaoi, att-aoi-literal, att-aoi-norate, att-aoi-nocontext).
        #[arg(long, value_delimiter = ',')]
        variants: Vec<String>,
    },
    /// The augmentation ablation: AoI-FusionNet trained without residual augmentation and
    /// with each generator (diffusion, WGAN-GP, CRMS-GAN), test segment in both protocols.
    AugmentAblation {
        #[command(flatten)]
        job: LearnArgs,
    },
    /// Train the residual generators (diffusion, WGAN-GP, CRMS-GAN) on training residuals and
    /// compare their samples with held-out real residuals: table and figures.
    ResidualModels {
        #[command(flatten)]
        source: SourceArgs,
        /// The Hanyang `Static_measurements` folder instead (per file: the first 80 % of the
        /// samples train, the rest is held out).
        #[arg(long = "static", conflicts_with_all = ["scenario", "scenario_file", "recording"])]
        static_dir: Option<PathBuf>,
        /// Seed of the simulation, the generators and their samples.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Comma-separated generators to compare.
        #[arg(
            long,
            default_value = "diffusion,wgan-gp,crms-gan",
            value_delimiter = ','
        )]
        generators: Vec<String>,
        #[command(flatten)]
        eval: EvalArgs,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
    },
    /// Write the HTML report (and every figure as PNG and SVG) of a run folder.
    Report {
        /// A folder written by `aoifusion run`.
        #[arg(long)]
        run: PathBuf,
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

/// What `bench` times.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum BenchTarget {
    /// The classical estimators on a recording.
    Estimators,
    /// One AoI-FusionNet training step (forward, loss, backward, AdamW).
    TrainStep,
    /// AoI-FusionNet inference on one batch.
    Infer,
}

#[derive(Subcommand, Debug)]
enum ImportDataset {
    /// One dynamic run of the Hanyang outdoor UWB dataset (ranges and RTK reference, no IMU).
    Hanyang {
        /// The run folder, e.g. ../shared/data/hanyang-outdoor/Dynamic_measurements/LOS/Trajectory_A/Case_1.
        #[arg(long)]
        run: PathBuf,
        /// Trajectory letter for the authors' scoring (A or B); read from the path by default.
        #[arg(long)]
        trajectory: Option<String>,
        /// Output recording folder.
        #[arg(long)]
        out: PathBuf,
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

/// A training job: data source, seed, settings and output folder (a model folder for
/// `train`; for `ablation` one subfolder per variant plus ablation.md and ablation.json).
#[derive(Args, Debug, Clone)]
struct LearnArgs {
    #[command(flatten)]
    source: SourceArgs,
    /// Seed of the simulation and of the training.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    #[command(flatten)]
    eval: EvalArgs,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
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
    /// Time-grid rate, Hz (default: the recording's UWB rate, 20 Hz if it has none).
    #[arg(long)]
    grid_hz: Option<f64>,
    /// uwb-robust and range-ekf/rts: height prior `Z,SIGMA` in m (known tag height of a
    /// ground vehicle; off by default; the methods are then named with `+z`).
    #[arg(long, value_delimiter = ',', num_args = 2, value_names = ["Z", "SIGMA"])]
    height_prior: Option<Vec<f64>>,
    /// uwb-robust: oldest held range used, grid steps.
    #[arg(long, default_value_t = 1)]
    range_age: u32,
    /// uwb-robust, range-ekf/rts, tc-eskf/rts: turn the innovation gate off (Huber only).
    #[arg(long)]
    no_gate: bool,
    /// uwb-robust: turn the Huber loss off.
    #[arg(long)]
    no_huber: bool,
    /// uwb-robust: with --height-prior, allow three-anchor fixes while tracking.
    #[arg(long)]
    three_anchor: bool,
    /// range-ekf/rts: estimate range biases: none, common (one for all anchors) or anchor
    /// (one per anchor); the methods are then named with `+bias` / `+bias-anchor`.
    #[arg(long, default_value = "none")]
    range_bias: String,
    /// range-ekf/rts: white-noise acceleration PSD, m^2/s^3, or `auto`: the candidate
    /// (1/64 to 16 by factors of two) whose range innovations are most likely (from the
    /// ranges alone; the choice is in run.json).
    #[arg(long, default_value = "auto")]
    q_accel: String,
    /// range-ekf/rts: range noise sigma, m.
    #[arg(long, default_value_t = 0.15)]
    sigma_range: f64,
    /// range-rts: smoother passes (each relinearizes about the previous smoothed trajectory).
    #[arg(long, default_value_t = 1)]
    passes: usize,
    /// aoi-fusionnet: most training epochs (early stopping may end sooner; the cosine
    /// schedule ends here).
    #[arg(long, default_value_t = aoifusion_nn::training::DEFAULT_MAX_EPOCHS)]
    epochs: usize,
    /// aoi-fusionnet: stride between training windows, steps.
    #[arg(long, default_value_t = 20)]
    stride: usize,
    /// aoi-fusionnet(-dgan): steps of sensor input the LSTM runs over before each window
    /// (training and inference; our addition, docs/aoi-fusionnet.md). 0: the paper's windows,
    /// each from a zero state.
    #[arg(long, default_value_t = aoifusion_nn::training::DEFAULT_CONTEXT_STEPS)]
    context_steps: usize,
    /// aoi-fusionnet: mini-batch size.
    #[arg(long, default_value_t = 64)]
    batch: usize,
    /// aoi-fusionnet and lc-bilstm on a simulated scenario: also train on this many extra rides of the
    /// scenario (other seeds, cruise speeds and station rests; the evaluated run is never
    /// among them). 0: the paper's single-trajectory protocol. Default: 8 for a scenario,
    /// 0 for a recording.
    #[arg(long)]
    train_rides: Option<usize>,
    /// aoi-fusionnet: relative cruise-speed spread of the extra rides (0.1: +-10 %).
    #[arg(long, default_value_t = 0.1)]
    ride_speed_spread: f64,
    /// lc-bilstm: size preset, `default` (3 x 64 units per direction) or `paper` (3 x 512).
    #[arg(long, default_value = "default")]
    bilstm_preset: String,
    /// Learned methods with extra rides: this many of them validate (whole, pooled with the
    /// run's validation part) instead of training (default: 2 when at least 6 extra rides,
    /// else 0; 0: every extra ride trains).
    #[arg(long)]
    val_rides: Option<usize>,
    /// aoi-fusionnet(-dgan): leave out the held range rate input (our addition, on by
    /// default; docs/aoi-fusionnet.md), i.e. the paper's per-anchor inputs exactly.
    #[arg(long)]
    no_range_rate: bool,
    /// Residual augmentation of AoI-FusionNet's training windows: the generator, `diffusion`,
    /// `wgan-gp`, `crms-gan` or `none` (default: diffusion for aoi-fusionnet-dgan, none for
    /// `train`; aoi-fusionnet in `run` is never augmented).
    #[arg(long)]
    augment: Option<String>,
    /// Augmentation: alpha_gan, the weight of the generated residual in the mixture.
    #[arg(long, default_value_t = 0.5)]
    alpha_gan: f64,
    /// Augmentation: share of a selected window's valid points that are perturbed.
    #[arg(long, default_value_t = 0.1)]
    augment_share: f64,
    /// Residual generators: training iterations (generator steps).
    #[arg(long, default_value_t = 3000)]
    gen_iterations: usize,
}

fn main() {
    let cli = Cli::parse();
    if let Err(e) = commands::dispatch(cli) {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}
