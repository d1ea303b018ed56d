//! The command line: subcommands and their arguments. Every setting of a run is an optional
//! override of [`RunConfig`] (whose defaults `aoifusion config show` prints).

use std::path::PathBuf;

use anyhow::Result;
use aoifusion_estimate::range_filter::BiasMode;
use aoifusion_eval::protocol::ProtocolName;
use aoifusion_nn::bilstm::BiLstmPreset;
use aoifusion_nn::device::ComputeDevice;
use aoifusion_nn::residual::GeneratorKind;
use aoifusion_pipeline::config::{Augmentation, HeightPrior, NetworkBias, QAccel};
use aoifusion_pipeline::{MethodId, RunConfig, Source};
use clap::{Args, Parser, Subcommand};

/// The methods of `run` and `batch` when `--methods` is not given: every classical method
/// the recording can run (seconds, no training).
const DEFAULT_METHODS: &str = "classical";

/// The methods of `sweep` when `--methods` is not given (the simulator's calibration).
const SWEEP_METHODS: &str = "uwb-only,lc-akf";

/// UWB-IMU trajectory estimation under sparse, intermittent ranging.
#[derive(Parser, Debug)]
#[command(name = "aoifusion", version, about, long_about = None)]
pub struct Cli {
    /// Where the learned methods compute: `cpu` (burn's flex backend), or `wgpu` (a GPU) in a
    /// build with the `wgpu` cargo feature.
    #[arg(long, global = true, default_value = "cpu")]
    pub device: ComputeDevice,
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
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
        net: MethodId,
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
        methods: Vec<MethodId>,
        /// Timed repetitions per method (the best is reported).
        #[arg(long, default_value_t = 3)]
        repeat: usize,
        #[command(flatten)]
        settings: SettingsArgs,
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
    /// The run configuration (every setting of run, train, predict and the other jobs).
    Config {
        #[command(subcommand)]
        action: ConfigAction,
    },
    /// Simulate (or read) a recording, preprocess, estimate and evaluate: the main job.
    Run {
        #[command(flatten)]
        source: SourceArgs,
        /// Seed of the simulation (ignored with --recording).
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Comma-separated methods (uwb-only, uwb-robust, lc-akf, range-ekf, range-rts,
        /// tc-eskf, tc-rts, lc-bilstm, aoi-fusionnet, aoi-fusionnet-dgan, tc-eskf+net,
        /// tc-rts+net), or `all`: every method the recording can run, or `classical`: every
        /// one of those that learns nothing (with --dataset: a list).
        #[arg(long, default_value = DEFAULT_METHODS, value_delimiter = ',')]
        methods: Vec<String>,
        #[command(flatten)]
        settings: SettingsArgs,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        /// Do not write the HTML report at the end.
        #[arg(long)]
        no_report: bool,
        /// A model folder from `aoifusion train` to evaluate on the test segment beside the
        /// methods, without training (a row `<method>@<folder>`; repeatable).
        #[arg(long = "model", value_name = "MODEL")]
        models: Vec<PathBuf>,
        /// A dataset TOML instead of one recording: the learned methods train once on its
        /// `[[train]]` entries (selected on `[[validate]]`), then every `[[test]]` entry runs
        /// with the other methods and the trained models (`tc-rts+net` as the model's
        /// `tc-rts+net@` row), each in `test<i>/`, and dataset_metrics.md/.json tables all
        /// (docs/datasets.md).
        #[arg(long, value_name = "DATASET", conflicts_with_all = ["scenario", "scenario_file", "recording", "models"])]
        dataset: Option<PathBuf>,
    },
    /// Many recordings: each through `run` into its own folder, in parallel, and one summary
    /// (per recording and method, the mean per method) as summary.md/.csv/.json with an
    /// index.html linking every report; a recording that fails is listed and the others go
    /// on. With --merge, the summary of run folders made elsewhere (docs/scaling.md).
    Batch {
        /// Recording folders.
        #[arg(long, num_args = 1.., required_unless_present = "merge", conflicts_with = "merge")]
        recordings: Vec<PathBuf>,
        /// Run folders (each from `aoifusion run --recording R --out FOLDER`) to summarize
        /// instead of running.
        #[arg(long, num_args = 1..)]
        merge: Vec<PathBuf>,
        /// Comma-separated methods, or `all` or `classical` (as for `run`).
        #[arg(long, default_value = DEFAULT_METHODS, value_delimiter = ',')]
        methods: Vec<String>,
        /// Recordings run at the same time [default: the number of cores].
        #[arg(long)]
        jobs: Option<usize>,
        #[command(flatten)]
        settings: SettingsArgs,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        /// Do not write each run's HTML report.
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
        methods: Option<Vec<MethodId>>,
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
        /// The network: aoi-fusionnet, aoi-fusionnet-dgan or lc-bilstm.
        #[arg(long, default_value = "aoi-fusionnet")]
        net: MethodId,
        /// A dataset TOML instead of one recording: its `[[train]]` recordings train (whole,
        /// each by its weight), its `[[validate]]` ones select (docs/datasets.md).
        #[arg(long, conflicts_with_all = ["scenario", "scenario_file", "recording"])]
        dataset: Option<PathBuf>,
        /// Go on with the interrupted training of this model folder from its last checkpoint
        /// (written after every epoch), with the data, seed and settings it was started with;
        /// it ends with the same model as an uninterrupted run.
        #[arg(long, value_name = "MODEL", conflicts_with_all = ["dataset", "scenario", "scenario_file", "recording", "out", "seed", "net", "config"])]
        resume: Option<PathBuf>,
        /// Stop after this many epochs of the schedule, keeping the checkpoint (continue with
        /// `--resume`).
        #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..))]
        stop_after_epochs: Option<u64>,
        #[command(flatten)]
        source: SourceArgs,
        /// Seed of the simulation and of the training.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        #[command(flatten)]
        settings: SettingsArgs,
        /// Output folder (the model folder).
        #[arg(long, required_unless_present = "resume")]
        out: Option<PathBuf>,
    },
    /// Apply a trained network to a recording: trajectory (and, for AoI-FusionNet, the gate
    /// weights) per step.
    Predict {
        /// Model folder written by `aoifusion train`.
        #[arg(long)]
        model: PathBuf,
        /// Recording folder (the grid rate of the training recording, and its anchors unless
        /// the model was trained with `--anchor-input geometry`).
        #[arg(long)]
        recording: PathBuf,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        #[command(flatten)]
        settings: SettingsArgs,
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
        /// A dataset TOML instead of one recording: every variant trains on its `[[train]]`
        /// entries (selected on `[[validate]]`) into its own model folder, then each
        /// `[[test]]` entry runs with `uwb-only` and every variant's model, in `test<i>/`
        /// (docs/datasets.md).
        #[arg(long, value_name = "DATASET", conflicts_with_all = ["scenario", "scenario_file", "recording"])]
        dataset: Option<PathBuf>,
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
        generators: Vec<GeneratorKind>,
        #[command(flatten)]
        settings: SettingsArgs,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
    },
    /// Write every trajectory of a run folder in another format (TUM for evo: `t x y z qx qy
    /// qz qw`), for folders written before `run` wrote them itself.
    Export {
        /// A folder written by `aoifusion run`.
        #[arg(long)]
        run: PathBuf,
        /// The format.
        #[arg(long, value_enum, default_value_t = ExportFormat::Tum)]
        format: ExportFormat,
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
        #[arg(long, default_value = SWEEP_METHODS, value_delimiter = ',')]
        methods: Vec<MethodId>,
        /// Protocol whose rows are summarized: absolute or window-relative.
        #[arg(long, default_value = "absolute")]
        protocol: ProtocolName,
        #[command(flatten)]
        settings: SettingsArgs,
        /// Also write the rows as JSON here.
        #[arg(long)]
        json: Option<PathBuf>,
    },
    /// The generalization protocol: AoI-FusionNet trained once per anchor input on one
    /// scenario, then evaluated with the classical methods on rides of other scenarios (seen
    /// or unseen route and anchor layout), both protocols; generalize.md/.json
    /// (docs/results/generalization.md).
    Generalize {
        /// Comma-separated scenarios the models train on (built-in names or scenario files):
        /// one trains on its ride and extra rides; several on the same seeds' rides of each
        /// at once (written to DIR/train_dataset.toml; the geometry input only when their
        /// anchors differ).
        #[arg(long, default_value = "nordkette", value_delimiter = ',')]
        train: Vec<String>,
        /// Seed of the training ride and of the training.
        #[arg(long, default_value_t = 0)]
        train_seed: u64,
        /// Comma-separated test scenarios (built-in names or scenario files).
        #[arg(
            long,
            default_value = "nordkette,nordkette-moved,nordkette-removed,cablecar-b",
            value_delimiter = ','
        )]
        tests: Vec<String>,
        /// Test seeds as `A..B` (B excluded) or a comma-separated list.
        #[arg(long, default_value = "5..10")]
        seeds: String,
        /// Comma-separated classical methods evaluated on the same test segments.
        #[arg(long, default_value = "uwb-only,tc-rts", value_delimiter = ',')]
        methods: Vec<MethodId>,
        /// Comma-separated anchor inputs, one model each.
        #[arg(long, default_value = "embedding,geometry", value_delimiter = ',')]
        anchor_inputs: Vec<aoifusion_nn::data::AnchorInput>,
        #[command(flatten)]
        settings: SettingsArgs,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
    },
}

/// A trajectory format of `export`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ExportFormat {
    /// TUM: `t x y z qx qy qz qw`, space separated.
    Tum,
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
pub enum ImportDataset {
    /// One drone of a MILUV experiment (UWB ranges of both tags, the PX4 IMU and its noise,
    /// motion capture as the reference with attitude, anchors, lever arms).
    Miluv {
        /// The experiment folder, e.g. ../shared/data/miluv-cirobstacles.
        #[arg(long)]
        dir: PathBuf,
        /// The drone: ifo001, ifo002 or ifo003.
        #[arg(long)]
        drone: String,
        /// The anchor constellation of config/anchors.yaml.
        #[arg(long, default_value = aoifusion_io::miluv::DEFAULT_CONSTELLATION)]
        constellation: String,
        /// Output recording folder.
        #[arg(long)]
        out: PathBuf,
    },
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
    /// A ROS 1 bag: the UWB, IMU, reference and rangefinder topics named by flags
    /// (docs/recording-format.md#importing-ros-logs); `--list` prints its topics.
    Rosbag {
        /// The bag file.
        #[arg(long)]
        bag: PathBuf,
        #[command(flatten)]
        topics: RosTopics,
    },
    /// An MCAP file of ROS 2 (CDR) or ROS 1 messages, with the same flags as `rosbag`.
    Mcap {
        /// The MCAP file.
        #[arg(long)]
        file: PathBuf,
        #[command(flatten)]
        topics: RosTopics,
    },
    /// Any CSV data set by a column map: a TOML file naming per sensor the file, the column
    /// of each quantity and its unit (docs/recording-format.md#importing-any-csv-data-set).
    Csv {
        /// The column map (its files are relative to its folder).
        #[arg(long)]
        map: PathBuf,
        /// Output recording folder.
        #[arg(long)]
        out: PathBuf,
    },
}

/// Which topics of a ROS log become which part of the recording.
#[derive(Args, Debug)]
pub struct RosTopics {
    /// Print the topics with their message types and counts, and stop.
    #[arg(long)]
    pub list: bool,
    /// Output recording folder.
    #[arg(long, required_unless_present = "list")]
    pub out: Option<PathBuf>,
    /// The UWB ranges' topic: sensor_msgs/Range (the frame id names the anchor), or any
    /// message with --uwb-fields.
    #[arg(long, required_unless_present = "list")]
    pub uwb_topic: Option<String>,
    /// Where a UWB message keeps its fields, e.g. 'range=distance,anchor=anchor_id,t=header.stamp';
    /// `ranges[].distance` takes one range per array element; optional tag=FIELD, range_unit=mm.
    #[arg(long)]
    pub uwb_fields: Option<aoifusion_ros::UwbFields>,
    /// The anchors, as the recording format's anchors.csv (id, x, y, z), in the reference's frame.
    #[arg(long, required_unless_present = "list")]
    pub anchors: Option<PathBuf>,
    /// The tags' lever arms, as the recording format's tags.csv (id, lx, ly, lz).
    #[arg(long)]
    pub tags: Option<PathBuf>,
    /// The IMU's topic (sensor_msgs/Imu).
    #[arg(long)]
    pub imu_topic: Option<String>,
    /// The reference trajectory's topic: geometry_msgs/PoseStamped,
    /// PoseWithCovarianceStamped, TransformStamped, nav_msgs/Odometry or tf2_msgs/TFMessage.
    #[arg(long)]
    pub truth_topic: Option<String>,
    /// The reference's child frame on a TransformStamped or TFMessage topic (e.g. base_link).
    #[arg(long)]
    pub truth_child_frame: Option<String>,
    /// A downward rangefinder's topic (sensor_msgs/Range), written as height.csv.
    #[arg(long)]
    pub height_topic: Option<String>,
    /// Which time stamps the samples: `header` (the messages' header.stamp) or `log` (when the
    /// recorder logged them).
    #[arg(long, default_value = "header")]
    pub stamps: aoifusion_ros::StampSource,
    /// The recording's name (default: the file's name).
    #[arg(long)]
    pub name: Option<String>,
}

#[derive(Subcommand, Debug)]
pub enum ScenarioAction {
    /// Print a built-in scenario as TOML (a starting point for --scenario-file).
    Show {
        /// Scenario name.
        #[arg(default_value = "nordkette")]
        name: String,
    },
    /// List the built-in scenarios.
    List,
}

#[derive(Subcommand, Debug)]
pub enum ConfigAction {
    /// Print the default run configuration as TOML (a starting point for --config), or the
    /// configuration a file and flags give.
    Show {
        #[command(flatten)]
        settings: SettingsArgs,
    },
}

/// A training job: data source, seed, settings and output folder (a model folder for
/// `train`; for `ablation` one subfolder per variant plus ablation.md and ablation.json).
#[derive(Args, Debug, Clone)]
pub struct LearnArgs {
    #[command(flatten)]
    pub source: SourceArgs,
    /// Seed of the simulation and of the training.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[command(flatten)]
    pub settings: SettingsArgs,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
}

/// Which scenario to simulate.
#[derive(Args, Debug, Clone)]
pub struct ScenarioArgs {
    /// Built-in scenario name.
    #[arg(long, default_value = "nordkette", conflicts_with = "scenario_file")]
    pub scenario: String,
    /// A scenario TOML file (see `aoifusion scenario show`).
    #[arg(long)]
    pub scenario_file: Option<PathBuf>,
}

impl ScenarioArgs {
    /// The scenario as a source.
    pub fn source(&self) -> Source {
        match &self.scenario_file {
            Some(f) => Source::ScenarioFile(f.clone()),
            None => Source::Builtin(self.scenario.clone()),
        }
    }
}

/// A scenario to simulate, or a recording to read.
#[derive(Args, Debug, Clone)]
pub struct SourceArgs {
    /// Built-in scenario name (default nordkette).
    #[arg(long, conflicts_with_all = ["scenario_file", "recording"])]
    pub scenario: Option<String>,
    /// A scenario TOML file.
    #[arg(long, conflicts_with = "recording")]
    pub scenario_file: Option<PathBuf>,
    /// A recording folder instead of a simulation.
    #[arg(long)]
    pub recording: Option<PathBuf>,
}

impl SourceArgs {
    /// The source these arguments name (the default scenario when none).
    pub fn source(&self) -> Source {
        match (&self.recording, &self.scenario_file, &self.scenario) {
            (Some(dir), _, _) => Source::Recording(dir.clone()),
            (None, Some(f), _) => Source::ScenarioFile(f.clone()),
            (None, None, Some(name)) => Source::Builtin(name.clone()),
            (None, None, None) => Source::default(),
        }
    }
}

/// The settings of a run: a configuration file, then single fields overridden by flags.
/// Defaults live in [`RunConfig`] (`aoifusion config show`).
#[derive(Args, Debug, Clone)]
pub struct SettingsArgs {
    /// A run configuration in TOML (see `aoifusion config show`); the flags below override it.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Window length of the window-relative protocol, grid steps.
    #[arg(long)]
    pub window: Option<usize>,
    /// Time-grid rate, Hz [default: the recording's UWB rate, at least 10 Hz; 20 Hz if it has
    /// none].
    #[arg(long)]
    pub grid_hz: Option<f64>,
    /// uwb-robust and range-ekf/rts: height prior `Z,SIGMA` in m (known tag height of a
    /// ground vehicle; off by default; the methods are then named with `+z`).
    #[arg(long, value_delimiter = ',', num_args = 1..=2, value_names = ["Z", "SIGMA"])]
    pub height_prior: Option<Vec<f64>>,
    /// uwb-robust: oldest held range used, grid steps.
    #[arg(long)]
    pub range_age: Option<u32>,
    /// uwb-robust, range-ekf/rts, tc-eskf/rts: turn the innovation gate off (Huber only).
    #[arg(long)]
    pub no_gate: bool,
    /// uwb-robust: turn the Huber loss off.
    #[arg(long)]
    pub no_huber: bool,
    /// uwb-robust: with --height-prior, allow three-anchor fixes while tracking.
    #[arg(long)]
    pub three_anchor: bool,
    /// range-ekf/rts: estimate range biases: none, common (one for all anchors) or anchor
    /// (one per anchor); the methods are then named with `+bias` / `+bias-anchor`.
    #[arg(long)]
    pub range_bias: Option<BiasMode>,
    /// range-ekf/rts: white-noise acceleration PSD, m^2/s^3, or `auto`: the
    /// candidate (1/64 to 16 by factors of two) whose range innovations are most likely
    /// (from the ranges alone; the choice is in run.json).
    #[arg(long)]
    pub q_accel: Option<QAccel>,
    /// range-ekf/rts, tc-eskf/rts: range noise sigma, m.
    #[arg(long)]
    pub sigma_range: Option<f64>,
    /// range-rts: smoother passes (each relinearizes about the previous smoothed trajectory).
    #[arg(long)]
    pub passes: Option<usize>,
    /// tc-eskf/rts: heading hypotheses when the recording does not declare its heading
    /// (evenly spaced; the one whose range innovations are most likely is kept).
    #[arg(long)]
    pub heading_hypotheses: Option<usize>,
    /// tc-eskf/rts: use the recording's downward rangefinder (height.csv) as a height
    /// measurement above the floor ([imu_filter] in --config sets its sigma and floor); the
    /// methods are then named with `+rf`.
    #[arg(long)]
    pub rangefinder: bool,
    /// tc-eskf/rts+net: model the error the network's velocities share as a Gauss-Markov
    /// bias state of stationary sigma SIGMA m/s and correlation time TAU s, `SIGMA,TAU`
    /// (off by default: each displacement's error independent; docs/estimators.md).
    #[arg(long, value_delimiter = ',', num_args = 1..=2, value_names = ["SIGMA", "TAU"])]
    pub net_bias: Option<Vec<f64>>,
    /// Learned methods: most training epochs (the cosine schedule ends here; `--patience`
    /// may end a training sooner).
    #[arg(long)]
    pub epochs: Option<usize>,
    /// aoi-fusionnet(-dgan), tc-eskf/rts+net: stop a training after this many epochs without
    /// a better validation endpoint error (versions before 2026-12-20 stopped after 20).
    #[arg(long, value_name = "EPOCHS")]
    pub patience: Option<usize>,
    /// Learned methods: stride between training windows, steps.
    #[arg(long)]
    pub stride: Option<usize>,
    /// aoi-fusionnet(-dgan): steps of sensor input the LSTM runs over before each window
    /// (training and inference; our addition, docs/aoi-fusionnet.md). 0: the paper's windows,
    /// each from a zero state.
    #[arg(long)]
    pub context_steps: Option<usize>,
    /// Learned methods: mini-batch size.
    #[arg(long)]
    pub batch: Option<usize>,
    /// aoi-fusionnet(-dgan), tc-eskf/rts+net: peak learning rate of the warm-up and cosine
    /// schedule (LC-Bi-LSTM keeps the paper's).
    #[arg(long)]
    pub lr: Option<f64>,
    /// Learned methods on a simulated scenario: also train on this many extra rides of the
    /// scenario (other seeds, cruise speeds and station rests; the evaluated run is never
    /// among them). 0: the paper's single-trajectory protocol [default: 8 for a scenario, 0
    /// for a recording].
    #[arg(long)]
    pub train_rides: Option<usize>,
    /// Learned methods: relative cruise-speed spread of the extra rides (0.1: +-10 %).
    #[arg(long)]
    pub ride_speed_spread: Option<f64>,
    /// Learned methods: move each extra ride's anchors by up to this much per axis, m (0:
    /// the scenario's layout), for models that meet other layouts (`--anchor-input geometry`).
    #[arg(long, value_name = "M")]
    pub ride_anchor_jitter: Option<f64>,
    /// Learned methods: vary each extra ride's sensors (IMU rate and noise, range noise,
    /// bias, NLOS and dropouts, tag lever arms) for models applied to real data.
    #[arg(long)]
    pub ride_randomize: bool,
    /// aoi-fusionnet(-dgan), tc-eskf/rts+net: train each batch as two halves side by side on
    /// copies of the network, the gradients summed (faster on two or more cores; the same
    /// training up to rounding, so its numbers differ from whole batches' in the last digits
    /// and then by the spread between seeds); `--parallel-halves false` trains whole
    /// batches, as versions before 2026-12-20 did.
    #[arg(long, value_name = "BOOL", num_args = 0..=1, default_missing_value = "true")]
    pub parallel_halves: Option<bool>,
    /// lc-bilstm: size preset, `default` (3 x 64 units per direction) or `paper` (3 x 512).
    #[arg(long)]
    pub bilstm_preset: Option<BiLstmPreset>,
    /// Learned methods with extra rides: this many of them validate (whole, pooled with the
    /// run's validation part) instead of training [default: 2 when at least 6 extra rides,
    /// else 0; 0: every extra ride trains].
    #[arg(long)]
    pub val_rides: Option<usize>,
    /// aoi-fusionnet(-dgan): leave out the held range rate input (our addition, on by
    /// default; docs/aoi-fusionnet.md), i.e. the paper's per-anchor inputs exactly.
    #[arg(long)]
    pub no_range_rate: bool,
    /// aoi-fusionnet(-dgan): what identifies an anchor to the network, `embedding` (the
    /// paper's learned per-anchor embedding: the model works on its training layout only) or
    /// `geometry` (the anchor's distance and direction from the held UWB-only fix and the
    /// range's residual against it: any layout; docs/aoi-fusionnet.md).
    #[arg(long, value_name = "INPUT")]
    pub anchor_input: Option<aoifusion_nn::data::AnchorInput>,
    /// aoi-fusionnet: also train a variance head (the uncertainty of its displacements, for
    /// `tc-rts+net`; the increments are trained as without it). `run --model` on such a
    /// model adds a `tc-rts+net@<folder>` row. Always on for tc-eskf+net and tc-rts+net.
    #[arg(long)]
    pub variance_head: bool,
    /// Residual augmentation of AoI-FusionNet's training windows: the generator, `diffusion`,
    /// `wgan-gp`, `crms-gan`, or `none` [default: diffusion for aoi-fusionnet-dgan, none
    /// otherwise].
    #[arg(long)]
    pub augment: Option<Augmentation>,
    /// Augmentation: alpha_gan, the weight of the generated residual in the mixture.
    #[arg(long)]
    pub alpha_gan: Option<f64>,
    /// Augmentation: share of a selected window's valid points that are perturbed.
    #[arg(long)]
    pub augment_share: Option<f64>,
    /// Residual generators: training iterations (generator steps).
    #[arg(long)]
    pub gen_iterations: Option<usize>,
}

/// The defaults of the settings flags, from [`RunConfig::default`] (the one place they are
/// written), as `(flag id, value)` for the help text.
fn settings_defaults() -> Vec<(&'static str, String)> {
    let c = RunConfig::default();
    vec![
        ("window", c.evaluation.window_steps.to_string()),
        ("range_age", c.uwb_robust.range_age_steps.to_string()),
        ("range_bias", c.range_filter.bias.to_string()),
        ("q_accel", c.range_filter.q_accel.to_string()),
        ("sigma_range", c.ranges.sigma_m.to_string()),
        ("passes", c.range_filter.passes.to_string()),
        (
            "heading_hypotheses",
            c.imu_filter.heading_hypotheses.to_string(),
        ),
        ("epochs", c.learning.epochs.to_string()),
        (
            "patience",
            c.learning
                .patience
                .map_or("none, the schedule runs to its end".into(), |p| {
                    p.to_string()
                }),
        ),
        ("stride", c.learning.stride.to_string()),
        ("context_steps", c.aoi_fusionnet.context_steps.to_string()),
        ("anchor_input", c.aoi_fusionnet.anchor_input.to_string()),
        ("batch", c.learning.batch.to_string()),
        (
            "ride_speed_spread",
            c.learning.ride_speed_spread.to_string(),
        ),
        (
            "ride_anchor_jitter",
            c.learning.ride_anchor_jitter_m.to_string(),
        ),
        ("parallel_halves", c.learning.parallel_halves.to_string()),
        ("bilstm_preset", c.lc_bilstm.preset.to_string()),
        ("alpha_gan", c.augment.alpha_gan.to_string()),
        ("augment_share", c.augment.share.to_string()),
        ("gen_iterations", c.augment.generator_iterations.to_string()),
    ]
}

/// `cmd` with each settings flag's default appended to its help, in every subcommand that
/// has it (the flags stay unset unless given, so that a `--config` file is not overridden).
pub fn with_setting_defaults(mut cmd: clap::Command) -> clap::Command {
    let defaults = settings_defaults();
    for (id, value) in &defaults {
        if cmd.get_arguments().any(|a| a.get_id() == *id) {
            cmd = cmd.mut_arg(*id, |a| {
                let help = a.get_help().map(|h| h.to_string()).unwrap_or_default();
                a.help(format!("{help} [default: {value}]"))
            });
        }
    }
    let names: Vec<String> = cmd
        .get_subcommands()
        .map(|s| s.get_name().to_string())
        .collect();
    for name in names {
        cmd = cmd.mut_subcommand(name, with_setting_defaults);
    }
    cmd
}

/// The two numbers of a `flag A,B` (or `flag A B`).
fn two_values(flag: &str, form: &str, v: &[f64]) -> Result<[f64; 2]> {
    match v {
        [a, b] => Ok([*a, *b]),
        _ => anyhow::bail!("{flag} takes two numbers, {form}; got {}", v.len()),
    }
}

/// Sets `*field` to `value` when the flag was given.
fn set<T>(field: &mut T, value: Option<T>) {
    if let Some(v) = value {
        *field = v;
    }
}

/// Sets the optional setting `*field` to `value` when the flag was given.
fn set_optional<T>(field: &mut Option<T>, value: Option<T>) {
    set(field, value.map(Some));
}

impl SettingsArgs {
    /// The configuration file (or the defaults) with the flags applied, checked.
    pub fn resolve(&self) -> Result<RunConfig> {
        let mut c = match &self.config {
            Some(path) => RunConfig::from_path(path)?,
            None => RunConfig::default(),
        };
        set(&mut c.evaluation.window_steps, self.window);
        set_optional(&mut c.grid.rate_hz, self.grid_hz);
        if let Some(v) = &self.height_prior {
            let [z_m, sigma_m] = two_values("--height-prior", "Z,SIGMA", v)?;
            c.ranges.height_prior = Some(HeightPrior { z_m, sigma_m });
        }
        set(&mut c.uwb_robust.range_age_steps, self.range_age);
        c.ranges.gate &= !self.no_gate;
        c.uwb_robust.huber &= !self.no_huber;
        c.uwb_robust.three_anchor_fixes |= self.three_anchor;
        set(&mut c.range_filter.bias, self.range_bias);
        set(&mut c.range_filter.q_accel, self.q_accel);
        set(&mut c.ranges.sigma_m, self.sigma_range);
        set(&mut c.range_filter.passes, self.passes);
        set(
            &mut c.imu_filter.heading_hypotheses,
            self.heading_hypotheses,
        );
        c.imu_filter.rangefinder |= self.rangefinder;
        if let Some(v) = &self.net_bias {
            let [sigma_mps, tau_s] = two_values("--net-bias", "SIGMA,TAU", v)?;
            c.imu_filter.network_bias = Some(NetworkBias { sigma_mps, tau_s });
        }
        let l = &mut c.learning;
        set(&mut l.epochs, self.epochs);
        set_optional(&mut l.patience, self.patience);
        set(&mut l.stride, self.stride);
        set(&mut l.batch, self.batch);
        set_optional(&mut l.lr, self.lr);
        set(&mut l.ride_speed_spread, self.ride_speed_spread);
        set(&mut l.ride_anchor_jitter_m, self.ride_anchor_jitter);
        l.ride_randomize |= self.ride_randomize;
        set(&mut l.parallel_halves, self.parallel_halves);
        set_optional(&mut l.train_rides, self.train_rides);
        set_optional(&mut l.val_rides, self.val_rides);
        set(&mut c.aoi_fusionnet.context_steps, self.context_steps);
        set(&mut c.aoi_fusionnet.anchor_input, self.anchor_input);
        c.aoi_fusionnet.range_rate &= !self.no_range_rate;
        c.aoi_fusionnet.variance_head |= self.variance_head;
        set(&mut c.lc_bilstm.preset, self.bilstm_preset);
        set(&mut c.augment.generator, self.augment);
        set(&mut c.augment.alpha_gan, self.alpha_gan);
        set(&mut c.augment.share, self.augment_share);
        set(&mut c.augment.generator_iterations, self.gen_iterations);
        c.validate()?;
        Ok(c)
    }
}
