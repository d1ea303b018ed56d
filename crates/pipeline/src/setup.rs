//! What the learned methods start from: the training settings and the extra simulated rides.

use anyhow::{bail, Result};
use aoifusion_core::Recording;
use aoifusion_eval::pipeline::PipelineConfig;
use aoifusion_nn::training::TrainConfig;
use aoifusion_sim::Scenario;

use crate::config::RunConfig;
use crate::learned::{simulate_rides, ExtraRides, Labeled};
use crate::source::Source;

/// Extra rides of the learned methods on a simulated scenario unless `learning.train_rides`
/// says otherwise.
pub const DEFAULT_TRAIN_RIDES: usize = 8;

/// How many of the extra rides validate unless `learning.val_rides` says. The run's own
/// validation part holds only about four overlapping windows of cruise; selecting and
/// stopping on it kept models that were 2-3 times worse on unseen rides
/// (docs/aoi-fusionnet.md).
pub const DEFAULT_VAL_RIDES: usize = 2;

/// The extra rides that validate: `val_rides`, or [`DEFAULT_VAL_RIDES`] when at least three
/// times as many rides exist; refused unless fewer than the `count` rides.
pub(crate) fn validating_rides(cfg: &RunConfig, count: usize) -> Result<usize> {
    let val_rides = cfg
        .learning
        .val_rides
        .unwrap_or(if count >= 3 * DEFAULT_VAL_RIDES {
            DEFAULT_VAL_RIDES
        } else {
            0
        });
    if val_rides >= count {
        bail!("--val-rides ({val_rides}) must be fewer than the extra rides ({count})");
    }
    Ok(val_rides)
}

/// The extra simulated rides of `learning.train_rides` (for a scenario,
/// [`DEFAULT_TRAIN_RIDES`] by default; none for a recording), each split whole into training
/// or validation.
pub fn extra_rides(
    scenario: Option<&Scenario>,
    seed: u64,
    cfg: &RunConfig,
    pcfg: &PipelineConfig,
) -> Result<Vec<Labeled>> {
    let (train_rides, val_rides) = (cfg.learning.train_rides, cfg.learning.val_rides);
    let count = match (scenario, train_rides) {
        (_, Some(0)) | (None, None) if val_rides.is_some_and(|v| v > 0) => bail!(
            "--val-rides ({}) moves extra rides into validation, but this run has none \
             (they need a simulated scenario and --train-rides above 0)",
            val_rides.unwrap_or(0)
        ),
        (_, Some(0)) | (None, None) => return Ok(Vec::new()),
        (None, Some(_)) => bail!("--train-rides needs a simulated scenario, not a recording"),
        (Some(_), Some(k)) => k,
        (Some(_), None) => DEFAULT_TRAIN_RIDES,
    };
    let scenario = scenario.expect("matched above");
    let rides = ExtraRides {
        count,
        speed_spread: cfg.learning.ride_speed_spread,
        anchor_jitter_m: cfg.learning.ride_anchor_jitter_m,
        randomize_sensors: cfg.learning.ride_randomize,
    };
    let val_rides = validating_rides(cfg, count)?;
    eprintln!(
        "      simulating {} extra rides ({} training, {val_rides} validating)",
        rides.count,
        rides.count - val_rides
    );
    Ok(simulate_rides(scenario, seed, &rides, pcfg)?
        .into_iter()
        .enumerate()
        .map(|(i, (mut p, _))| {
            // a ride trains whole, or (the last `val_rides` of them) validates whole; it is
            // never tested on
            let n = p.prep.grid.len();
            let validates = i >= count - val_rides;
            p.prep.split = aoifusion_preprocess::SequenceSplit {
                train: if validates { 0..0 } else { 0..n },
                val: if validates { 0..n } else { n..n },
                test: n..n,
            };
            p
        })
        .collect())
}

/// AoI-FusionNet's training settings from the configuration.
pub fn train_config(cfg: &RunConfig, seed: u64) -> TrainConfig {
    TrainConfig {
        window: cfg.evaluation.window_steps,
        stride: cfg.learning.stride,
        batch: cfg.learning.batch,
        max_epochs: cfg.learning.epochs,
        patience: cfg.learning.patience,
        context_steps: cfg.aoi_fusionnet.context_steps,
        seed,
        lr: cfg.learning.lr.unwrap_or(TrainConfig::default().lr),
        parallel_halves: cfg.learning.parallel_halves,
        ..Default::default()
    }
}

/// What the learned commands start from: the recording, its settings and preparation, and the
/// extra training rides.
pub struct LearningSetup {
    /// The recording (simulated or read).
    pub rec: Recording,
    /// Its name for messages.
    pub name: String,
    /// Estimator settings.
    pub pcfg: PipelineConfig,
    /// Training settings.
    pub tcfg: TrainConfig,
    /// The prepared recording with its reference.
    pub main: Labeled,
    /// Extra training rides.
    pub extra: Vec<Labeled>,
    /// The scenario it was simulated from (none for a recording read from a folder).
    pub scenario: Option<Scenario>,
}

/// Loads or simulates the source, prepares it and simulates the extra rides; a recording
/// without a reference is refused before any work (there is nothing to train on).
pub fn learning_setup(source: &Source, seed: u64, cfg: &RunConfig) -> Result<LearningSetup> {
    let loaded = source.load(seed, |_| {})?;
    let rec = loaded.recording;
    if rec.truth.is_empty() {
        bail!(
            "{} has no reference trajectory (truth.csv) to train on; train on a recording \
             with one and apply the model with `aoifusion predict`",
            loaded.name
        );
    }
    let pcfg = cfg.pipeline(Some(&rec));
    let tcfg = train_config(cfg, seed);
    let main = Labeled::prepare(&rec, &pcfg)?;
    let extra = extra_rides(loaded.scenario.as_ref(), seed, cfg, &pcfg)?;
    Ok(LearningSetup {
        rec,
        name: loaded.name,
        pcfg,
        tcfg,
        main,
        extra,
        scenario: loaded.scenario,
    })
}
