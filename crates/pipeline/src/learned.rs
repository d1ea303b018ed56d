//! The learned methods (`aoi-fusionnet`, `aoi-fusionnet-dgan`, `lc-bilstm`): their settings,
//! training data, extra rides, training, inference and gate weights.

use std::path::Path;

use anyhow::{Context, Result};
use aoifusion_core::method_info::{AugmentReport, TrainingReport};
use aoifusion_estimate::Estimate;
use aoifusion_eval::pipeline::{prepare, PipelineConfig, Prepared};
use aoifusion_io::run_files::{write_rows, GateRow};
use aoifusion_nn::bilstm::{BiLstmConfig, BiLstmPreset};
use aoifusion_preprocess::GridReference;

use crate::config::{Augmentation, RunConfig};
use crate::estimator::{Estimator, FitData, Predictor};
use crate::method::MethodId;
use aoifusion_nn::data::Part;
use aoifusion_nn::inference::{predict, Prediction};
use aoifusion_nn::model::ModelConfig;
use aoifusion_nn::residual::augment::{training_residuals, AugmentConfig, Augmenter};
use aoifusion_nn::residual::{GeneratorConfig, GeneratorKind, ResidualGenerator};
use aoifusion_nn::training::{save, train, NetConfig, TrainConfig, Trained, TrainingData};
use aoifusion_sim::Scenario;
use rand::{Rng, SeedableRng};

/// AoI-FusionNet's config for `anchors` anchors with the configuration's switches (the
/// data-derived scales are filled in by training).
pub fn aoi_config(anchors: usize, cfg: &RunConfig) -> ModelConfig {
    ModelConfig {
        use_range_rate: cfg.aoi_fusionnet.range_rate,
        anchor_input: cfg.aoi_fusionnet.anchor_input,
        displacement_variance: cfg.aoi_fusionnet.variance_head,
        use_gate: cfg.aoi_fusionnet.attention_gate,
        use_aoi_decay: cfg.aoi_fusionnet.aoi_decay,
        aoi_weighting: cfg.aoi_fusionnet.aoi_weighting,
        ..ModelConfig::new(anchors, [1.0; 3], 0.0)
    }
}

/// LC-Bi-LSTM's config and training settings: the paper's optimizer and loss with the
/// window, stride, batch, epochs and seed of `base`.
pub fn bilstm_settings(preset: BiLstmPreset, base: &TrainConfig) -> (BiLstmConfig, TrainConfig) {
    let t = BiLstmConfig::train_config(base.seed);
    (
        BiLstmConfig::new(preset),
        TrainConfig {
            window: base.window,
            stride: base.stride,
            batch: base.batch,
            max_epochs: base.max_epochs,
            ..t
        },
    )
}

/// Residual augmentation settings (AoI-FusionNet-DGAN).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AugmentSettings {
    /// How windows are perturbed.
    pub augment: AugmentConfig,
    /// How the generator is trained.
    pub generator: GeneratorConfig,
}

/// The settings of generator `kind` (`[augment] generator_iterations`).
pub fn generator_config(kind: GeneratorKind, cfg: &RunConfig, seed: u64) -> GeneratorConfig {
    GeneratorConfig {
        iterations: cfg.augment.generator_iterations,
        ..GeneratorConfig::new(kind, seed)
    }
}

/// The augmentation `choice` resolves to (`default` is `default`; `None` for `none`) with the
/// configuration's `alpha_gan`, `share` and `generator_iterations`.
pub fn augment_settings(
    choice: Augmentation,
    default: Option<GeneratorKind>,
    cfg: &RunConfig,
    seed: u64,
) -> Option<AugmentSettings> {
    let kind = match choice {
        Augmentation::Default => default,
        Augmentation::None => None,
        Augmentation::Generator(k) => Some(k),
    };
    let generator = generator_config(GeneratorKind::Diffusion, cfg, seed);
    kind.map(|k| AugmentSettings {
        augment: AugmentConfig {
            alpha_gan: cfg.augment.alpha_gan,
            point_share: cfg.augment.share,
            ..AugmentConfig::new(k)
        },
        generator: GeneratorConfig {
            kind: k,
            ..generator
        },
    })
}

/// Fits the generator on the residuals of the training parts and draws the fake residuals
/// of every valid training point; returns the augmenter and the seconds of both stages.
pub fn build_augmenter(
    parts: &[Part],
    s: &AugmentSettings,
    progress: bool,
) -> Result<(Augmenter, f64, f64)> {
    let residuals = training_residuals(parts);
    let generator =
        ResidualGenerator::fit(&residuals, &s.generator, progress).with_context(|| {
            format!(
                "training the {} residual generator",
                s.generator.kind.name()
            )
        })?;
    let start = std::time::Instant::now();
    let aug = Augmenter::new(parts, &generator, s.augment, s.generator.seed ^ 0xFA4E);
    Ok((aug, generator.fit_seconds, start.elapsed().as_secs_f64()))
}

/// A prepared recording with its reference on the grid: what the learned methods train on
/// (the reference is empty for a recording without one).
#[derive(Debug, Clone)]
pub struct Labeled {
    /// The estimators' inputs.
    pub prep: Prepared,
    /// The reference at the grid's steps.
    pub reference: GridReference,
}

impl Labeled {
    /// Prepares `rec` and puts its reference on the grid.
    pub fn prepare(rec: &aoifusion_core::Recording, cfg: &PipelineConfig) -> Result<Self> {
        let prep = prepare(rec, cfg)?;
        let reference = GridReference::from_recording(rec, &prep.grid);
        Ok(Self { prep, reference })
    }
}

/// The training data: the run's training and validation parts plus the `extra` rides (their
/// training parts; their validation parts, when not empty, validate too).
pub fn training_data<'a>(main: &'a Labeled, extra: &'a [Labeled]) -> TrainingData<'a> {
    let prep = &main.prep;
    let mut data = TrainingData::single(
        &prep.grid,
        &main.reference,
        &prep.uwb.estimate.pos_m,
        &prep.split,
    );
    let part = |l: &'a Labeled, steps: std::ops::Range<usize>| Part {
        grid: &l.prep.grid,
        reference: &l.reference,
        uwb_fix_m: &l.prep.uwb.estimate.pos_m,
        steps,
    };
    data.train.extend(
        extra
            .iter()
            .filter(|l| !l.prep.split.train.is_empty())
            .map(|l| part(l, l.prep.split.train.clone())),
    );
    data.extra_val.extend(
        extra
            .iter()
            .filter(|l| !l.prep.split.val.is_empty())
            .map(|l| part(l, l.prep.split.val.clone())),
    );
    data
}

/// Extra simulated rides for training (the cross-ride protocol): the same scenario at a
/// cruise speed scaled by a factor drawn uniformly from 1 +- `speed_spread`, with rests at the
/// stations drawn from [the scenario's, + 10 s] (so that windows starting at rest at either
/// end occur in training, as they do when a test segment is tiled), each with its own seed,
/// disjoint from the evaluated run's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExtraRides {
    /// Number of extra rides (0: the paper's single-trajectory protocol).
    pub count: usize,
    /// Half-width of the relative cruise-speed spread (0.1: +-10 %).
    pub speed_spread: f64,
    /// Half-width of the uniform displacement of each anchor per axis, m (0: none).
    pub anchor_jitter_m: f64,
    /// Vary each ride's sensors ([`randomize_sensors`]).
    pub randomize_sensors: bool,
}

/// Domain randomization of a ride's sensors, drawn from `rng`: IMU rate from 100, 200 or
/// 400 Hz, its noise densities and bias spreads scaled by 2^U(-1, 1); the range noise scaled
/// by 2^U(-1, 1), a common range bias of U(-0.1, 0.1) m added, the NLOS onset and the
/// visibility dropout rates scaled by 2^U(-1, 1); each tag's lever arm moved by U(-0.05, 0.05)
/// m per axis. The ranging rate (and so the grid) stays.
pub fn randomize_sensors(s: &mut Scenario, rng: &mut impl Rng) {
    let factor = |rng: &mut dyn rand::RngCore| 2f64.powf(2.0 * rng.random::<f64>() - 1.0);
    s.imu.rate_hz = [100.0, 200.0, 400.0][rng.random_range(0..3)];
    for v in [
        &mut s.imu.accel_noise_density,
        &mut s.imu.gyro_noise_density,
        &mut s.imu.accel_bias_sigma_mps2,
        &mut s.imu.gyro_bias_sigma_radps,
    ] {
        *v *= factor(rng);
    }
    s.ranging.sigma_los_m *= factor(rng);
    s.ranging.los_bias_m += 0.2 * rng.random::<f64>() - 0.1;
    s.ranging.p_los_to_nlos = (s.ranging.p_los_to_nlos * factor(rng)).min(1.0);
    s.visibility.p_good_to_bad = (s.visibility.p_good_to_bad * factor(rng)).min(1.0);
    for t in s.tags.iter_mut() {
        for v in t.lever_m.iter_mut() {
            *v += 0.1 * rng.random::<f64>() - 0.05;
        }
    }
}

/// Seed of extra ride `i` for an evaluation with `seed` (never a small seed a user evaluates).
pub fn ride_seed(seed: u64, i: usize) -> u64 {
    0x5EED_0000_0000 + seed * 10_000 + i as u64
}

/// Simulates and prepares the extra training rides of `scenario` for an evaluation with
/// `seed`; returns them with their speeds (the cable car's cruise, the drone's on its
/// circles), m/s.
pub fn simulate_rides(
    scenario: &Scenario,
    seed: u64,
    rides: &ExtraRides,
    cfg: &PipelineConfig,
) -> Result<Vec<(Labeled, f64)>> {
    (0..rides.count)
        .map(|i| {
            let s = ride_seed(seed, i);
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(s);
            let factor = 1.0 + rides.speed_spread * (2.0 * rng.random::<f64>() - 1.0);
            let mut ride = scenario.clone();
            let (extra_start, extra_end) = (10.0 * rng.random::<f64>(), 10.0 * rng.random::<f64>());
            if rides.anchor_jitter_m > 0.0 {
                // drawn after the ride's other draws, which stay as they were without it
                for a in ride.anchors.iter_mut() {
                    for v in a.pos_m.iter_mut() {
                        *v += rides.anchor_jitter_m * (2.0 * rng.random::<f64>() - 1.0);
                    }
                }
            }
            if rides.randomize_sensors {
                // drawn last, as the jitter: the other draws stay as they were without it
                randomize_sensors(&mut ride, &mut rng);
            }
            // the ride's speed: the cable car's cruise, the drone's speed on its circles
            let speed = if let Some(path) = ride.path.as_mut() {
                path.cruise_speed_mps *= factor;
                path.rest_start_s += extra_start;
                path.rest_end_s += extra_end;
                path.cruise_speed_mps
            } else if let Some(drone) = ride.drone.as_mut() {
                drone.circle_period_s /= factor;
                drone.rest_start_s += extra_start / 2.0;
                drone.rest_end_s += extra_end / 2.0;
                2.0 * std::f64::consts::PI * drone.circle_radius_m / drone.circle_period_s
            } else {
                0.0
            };
            let rec = aoifusion_sim::simulate(&ride, s)
                .with_context(|| format!("simulating extra ride {i} (speed x {factor:.3})"))?;
            let ride_data =
                Labeled::prepare(&rec, cfg).with_context(|| format!("preparing extra ride {i}"))?;
            Ok((ride_data, speed))
        })
        .collect()
}

/// Runs learned method `m` (AoI-FusionNet with `aoi` as its config, LC-Bi-LSTM with the
/// `preset`, AoI-FusionNet-DGAN with `aoi` and the augmentation `augment`) on `prep`:
/// trains, predicts the test segment, writes the model folder.
#[allow(clippy::too_many_arguments)]
pub fn run_learned(
    m: MethodId,
    main: &Labeled,
    extra: &[Labeled],
    cfg: &TrainConfig,
    aoi: ModelConfig,
    preset: BiLstmPreset,
    augment: Option<&AugmentSettings>,
    out: &Path,
    progress: bool,
) -> Result<Estimate> {
    Ok(match m {
        MethodId::AoiFusionNetDgan => {
            train_and_predict(main, extra, cfg, aoi, m.name(), out, progress, augment)?.0
        }
        MethodId::LcBiLstm => {
            let (mcfg, tcfg) = bilstm_settings(preset, cfg);
            train_and_predict(main, extra, &tcfg, mcfg, m.name(), out, progress, None)?.0
        }
        _ => train_and_predict(main, extra, cfg, aoi, m.name(), out, progress, None)?.0,
    })
}

/// Trains on the prepared recording's training part and the `extra` rides' training parts
/// (selection on the validation parts, see [`training_data`]; training windows perturbed by
/// `augment` if given), predicts on its test segment, and writes the model folder and the gate
/// weights into `out`: [`Network::fit`] then [`FittedNetwork::predict`].
#[allow(clippy::too_many_arguments)]
pub fn train_and_predict<C: NetConfig>(
    main: &Labeled,
    extra: &[Labeled],
    cfg: &TrainConfig,
    model: C,
    name: &str,
    out: &Path,
    progress: bool,
    augment: Option<&AugmentSettings>,
) -> Result<(Estimate, Trained<C>)> {
    let data = FitData { main, extra };
    let params = Network {
        name: name.to_string(),
        net: model,
        train: *cfg,
        augment: augment.copied(),
        out: out.to_path_buf(),
        progress,
    };
    let fitted = params.fit(&data)?;
    let est = fitted.predict_one(&data)?;
    Ok((est, fitted.trained))
}

/// A network's settings before training (linfa's params): which network, how it trains,
/// with which augmentation, and where its model folder goes.
#[derive(Debug, Clone)]
pub struct Network<C: NetConfig> {
    /// The method's output name.
    pub name: String,
    /// The network's configuration.
    pub net: C,
    /// Training settings.
    pub train: TrainConfig,
    /// Residual augmentation of the training windows.
    pub augment: Option<AugmentSettings>,
    /// The run folder (`model_<name>/`, `training_log_<name>.csv`, `gates_<name>.csv`).
    pub out: std::path::PathBuf,
    /// Show training progress.
    pub progress: bool,
}

/// A trained network (linfa's fitted model), saved in its run folder.
pub struct FittedNetwork<C: NetConfig> {
    /// The settings it was trained with.
    pub params: Network<C>,
    /// The trained model, its normalization and log.
    pub trained: Trained<C>,
    /// The augmentation's report, when it was augmented.
    augment: Option<AugmentReport>,
}

impl<C: NetConfig> Estimator for Network<C> {
    type Fitted = FittedNetwork<C>;

    fn fit(&self, data: &FitData) -> Result<FittedNetwork<C>> {
        let name = &self.name;
        let mut training = training_data(data.main, data.extra);
        let augmenter = self
            .augment
            .as_ref()
            .map(|s| build_augmenter(&training.train, s, self.progress))
            .transpose()?;
        if let Some((a, _, _)) = &augmenter {
            training.augment = Some(a);
        }
        let trained = train(&training, self.net.clone(), &self.train, self.progress)
            .with_context(|| format!("training {name}"))?;
        let dir = self.out.join(format!("model_{name}"));
        save(&trained, &dir).with_context(|| format!("saving {name}"))?;
        std::fs::copy(
            dir.join("training_log.csv"),
            self.out.join(format!("training_log_{name}.csv")),
        )?;
        let augment = match (&self.augment, &augmenter) {
            (Some(s), Some((_, fit_s, draw_s))) => Some(AugmentReport {
                generator: s.generator.kind.name().to_string(),
                alpha_gan: s.augment.alpha_gan,
                share: s.augment.point_share,
                window_probability: (
                    s.augment.window_prob_start,
                    s.augment.window_prob_end,
                    s.augment.curriculum_epochs,
                ),
                generator_iterations: s.generator.iterations,
                generator_fit_s: *fit_s,
                fake_residuals_draw_s: *draw_s,
            }),
            _ => None,
        };
        Ok(FittedNetwork {
            params: self.clone(),
            trained,
            augment,
        })
    }
}

impl<C: NetConfig> FittedNetwork<C> {
    /// The prediction on the test segment, chained from the reference at its first step (the
    /// evaluation protocols), with the training's report; writes the gate weights.
    fn predict_one(&self, data: &FitData) -> Result<Estimate> {
        let (main, extra) = (data.main, data.extra);
        let (prep, name, trained) = (&main.prep, &self.params.name, &self.trained);
        let pred = predict(
            &trained.model,
            &trained.normalization,
            &prep.grid,
            &prep.uwb.estimate.pos_m,
            main.reference
                .at(prep.split.test.start)
                .unwrap_or_else(aoifusion_core::Vec3::zeros),
            prep.split.test.clone(),
            self.params.train.window,
            name,
        )?;
        if pred.alpha.iter().any(Option::is_some) {
            write_gates(
                &self.params.out.join(format!("gates_{name}.csv")),
                prep,
                &pred,
            )?;
        }
        let mut est = pred.estimate;
        est.info.training = Some(training_report(trained, extra));
        est.info.augment = self.augment.clone();
        Ok(est)
    }
}

/// What `trained` reports about its training on the run's data with the `extra` rides.
pub fn training_report<C: NetConfig>(trained: &Trained<C>, extra: &[Labeled]) -> TrainingReport {
    TrainingReport {
        extra_training_rides: extra
            .iter()
            .filter(|l| !l.prep.split.train.is_empty())
            .count(),
        extra_ride_validation_steps: extra.iter().map(|l| l.prep.split.val.len()).sum(),
        best_epoch: trained.best_epoch,
        epochs_run: trained.log.last().map(|l| l.epoch).unwrap_or(0),
        training_wall_s: trained.log.last().map_or(0.0, |l| l.elapsed_s),
        best_val_endpoint_m: trained
            .log
            .iter()
            .map(|l| l.val_endpoint_m)
            .fold(f64::INFINITY, f64::min),
        step_scale_m: trained.normalization.step_scale_m,
        q_prior: trained.normalization.q_prior,
        model: serde_json::to_string(&trained.model_config).unwrap_or_default(),
    }
}

impl<C: NetConfig> Predictor for FittedNetwork<C> {
    fn predict(&self, data: &FitData) -> Result<Vec<Estimate>> {
        Ok(vec![self.predict_one(data)?])
    }
}

/// Writes the gate weights per predicted step ([`GateRow`]): t, w_imu (alpha), w_uwb
/// (1 - alpha) and the anchors ranged.
pub fn write_gates(path: &Path, prep: &Prepared, pred: &Prediction) -> Result<()> {
    let visible = prep.grid.visible_count();
    let rows = pred.alpha.iter().enumerate().filter_map(|(k, a)| {
        a.map(|a| GateRow {
            step: k,
            t: prep.grid.t_s[k],
            w_imu: a,
            w_uwb: 1.0 - a,
            anchors_ranged: visible[k],
        })
    });
    write_rows(path, rows).with_context(|| format!("cannot write {}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use aoifusion_core::Vec3;

    #[test]
    fn jittered_rides_move_every_anchor_within_the_bound_and_no_jitter_keeps_the_layout() {
        let scenario = Scenario::builtin("drone-lab-dense").unwrap();
        let cfg = PipelineConfig::default();
        let rides = |anchor_jitter_m| ExtraRides {
            count: 2,
            speed_spread: 0.1,
            anchor_jitter_m,
            randomize_sensors: false,
        };
        let layout = |r: &[(Labeled, f64)]| -> Vec<Vec<Vec3>> {
            r.iter()
                .map(|(l, _)| l.prep.grid.anchor_pos_m.clone())
                .collect()
        };
        let plain = layout(&simulate_rides(&scenario, 0, &rides(0.0), &cfg).unwrap());
        let given: Vec<Vec3> = scenario
            .anchors
            .iter()
            .map(|a| Vec3::from(a.pos_m))
            .collect();
        assert!(plain.iter().all(|l| *l == given));
        let moved = layout(&simulate_rides(&scenario, 0, &rides(0.5), &cfg).unwrap());
        for l in &moved {
            for (a, b) in l.iter().zip(&given) {
                let d = a - b;
                assert!(d.norm() > 0.0 && d.iter().all(|v| v.abs() <= 0.5), "{d:?}");
            }
        }
        assert_ne!(moved[0], moved[1], "each ride its own layout");
    }

    #[test]
    fn randomized_sensors_stay_within_their_ranges_and_the_ride_simulates() {
        let base = Scenario::builtin("drone-lab").unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut seen_rates = Vec::new();
        for _ in 0..6 {
            let mut s = base.clone();
            randomize_sensors(&mut s, &mut rng);
            assert!([100.0, 200.0, 400.0].contains(&s.imu.rate_hz));
            seen_rates.push(s.imu.rate_hz);
            let r = s.imu.accel_noise_density / base.imu.accel_noise_density;
            assert!((0.5..=2.0).contains(&r), "{r}");
            let r = s.ranging.sigma_los_m / base.ranging.sigma_los_m;
            assert!((0.5..=2.0).contains(&r), "{r}");
            assert!((s.ranging.los_bias_m - base.ranging.los_bias_m).abs() <= 0.1);
            for (a, b) in s.tags.iter().zip(&base.tags) {
                for i in 0..3 {
                    assert!((a.lever_m[i] - b.lever_m[i]).abs() <= 0.05);
                }
            }
            assert_eq!(s.ranging.rate_hz, base.ranging.rate_hz);
        }
        seen_rates.dedup();
        assert!(seen_rates.len() > 1, "the rate varies");
        let rides = ExtraRides {
            count: 1,
            speed_spread: 0.1,
            anchor_jitter_m: 0.0,
            randomize_sensors: true,
        };
        let r = simulate_rides(&base, 0, &rides, &PipelineConfig::default()).unwrap();
        let plain = simulate_rides(
            &base,
            0,
            &ExtraRides {
                randomize_sensors: false,
                ..rides
            },
            &PipelineConfig::default(),
        )
        .unwrap();
        // the same flight (the speed drawn first), other sensors
        assert_eq!(r[0].1, plain[0].1);
        assert_eq!(r[0].0.prep.grid.dt_s, plain[0].0.prep.grid.dt_s);
    }
}
