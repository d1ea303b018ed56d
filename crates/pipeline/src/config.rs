//! The typed run configuration: every setting of `run`, `train`, `predict`, `ablation` and
//! the other commands, with a section per method family. Its [`Default`] is the only place a
//! default is written; the command line overrides single fields, `--config FILE` reads a TOML
//! file of the same shape (missing keys keep their defaults, a misspelt key is an error), and
//! `aoifusion config show` prints the defaults.

use std::fmt;
use std::path::Path;
use std::str::FromStr;

use anyhow::{bail, Context, Result};
use aoifusion_core::Recording;
use aoifusion_estimate::range_filter::BiasMode;
use aoifusion_eval::pipeline::PipelineConfig;
use aoifusion_nn::bilstm::BiLstmPreset;
use aoifusion_nn::residual::GeneratorKind;
use aoifusion_preprocess::GridConfig;
use serde::{Deserialize, Serialize};

/// The slowest grid a recording's ranging rate sets by default, Hz: sparse ranging (MILUV's
/// 0.14 Hz per anchor, `drone-lab`'s 1 Hz) would otherwise make the estimates seconds apart.
pub const MIN_DEFAULT_GRID_HZ: f64 = 10.0;

/// Every setting of a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct RunConfig {
    /// The time grid.
    pub grid: GridSettings,
    /// The evaluation protocols.
    pub evaluation: EvaluationSettings,
    /// The range model shared by the range-based methods.
    pub ranges: RangeSettings,
    /// `uwb-robust`.
    pub uwb_robust: RobustSettings,
    /// `range-ekf`, `range-rts` (and the range-bias states of `tc-eskf`, `tc-rts`).
    pub range_filter: RangeFilterSettings,
    /// `tc-eskf`, `tc-rts`: the start and the rangefinder.
    pub imu_filter: ImuFilterSettings,
    /// The learned methods' data and schedule.
    pub learning: LearningSettings,
    /// AoI-FusionNet (and its DGAN variant).
    pub aoi_fusionnet: AoiFusionNetSettings,
    /// LC-Bi-LSTM.
    pub lc_bilstm: BiLstmSettings,
    /// Residual augmentation and the residual generators.
    pub augment: AugmentSettings,
}

/// `[grid]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct GridSettings {
    /// Time-grid rate, Hz; absent: the recording's UWB rate, at least [`MIN_DEFAULT_GRID_HZ`]
    /// (20 Hz if it has none).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rate_hz: Option<f64>,
}

impl GridSettings {
    /// The time-grid rate for `rec`, Hz: the configured one, else the recording's UWB rate,
    /// at least [`MIN_DEFAULT_GRID_HZ`] (20 Hz without a recording).
    pub fn rate_hz_for(&self, rec: Option<&Recording>) -> f64 {
        let uwb_hz = rec
            .map(|r| r.meta.rates.uwb_hz.max(MIN_DEFAULT_GRID_HZ))
            .filter(|&r| r > 0.0)
            .unwrap_or(20.0);
        self.rate_hz.unwrap_or(uwb_hz)
    }
}

/// `[evaluation]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EvaluationSettings {
    /// Window length of the window-relative protocol (and of the learned methods' windows),
    /// grid steps.
    pub window_steps: usize,
}

impl Default for EvaluationSettings {
    fn default() -> Self {
        Self { window_steps: 200 }
    }
}

/// A known tag height (a ground vehicle).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HeightPrior {
    /// Height, m (local frame).
    pub z_m: f64,
    /// Its standard deviation, m.
    pub sigma_m: f64,
}

/// `[ranges]`: the range model of `uwb-robust`, `range-ekf/rts` and `tc-eskf/rts`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RangeSettings {
    /// Range noise sigma of the range-only and IMU-driven filters, m.
    pub sigma_m: f64,
    /// The innovation gate (off: Huber weighting only).
    pub gate: bool,
    /// Height prior (off when absent; the methods are then named with `+z`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub height_prior: Option<HeightPrior>,
}

impl Default for RangeSettings {
    fn default() -> Self {
        Self {
            sigma_m: 0.15,
            gate: true,
            height_prior: None,
        }
    }
}

/// `[uwb_robust]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RobustSettings {
    /// Oldest held range used, grid steps.
    pub range_age_steps: u32,
    /// The Huber loss.
    pub huber: bool,
    /// With a height prior, allow three-anchor fixes while tracking.
    pub three_anchor_fixes: bool,
}

impl Default for RobustSettings {
    fn default() -> Self {
        Self {
            range_age_steps: 1,
            huber: true,
            three_anchor_fixes: false,
        }
    }
}

/// The white-noise acceleration PSD of the range-only filter.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum QAccel {
    /// The candidate whose range innovations are most likely (from the ranges alone).
    #[default]
    Auto,
    /// This value, m^2/s^3.
    Fixed(f64),
}

/// `[range_filter]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RangeFilterSettings {
    /// Range biases estimated: `none`, `common` or `anchor`.
    #[serde(with = "as_text")]
    pub bias: BiasMode,
    /// Process noise, m^2/s^3, or `auto`.
    #[serde(with = "as_text")]
    pub q_accel: QAccel,
    /// Smoother passes of `range-rts` (each relinearizes about the previous one).
    pub passes: usize,
}

impl Default for RangeFilterSettings {
    fn default() -> Self {
        Self {
            bias: BiasMode::None,
            q_accel: QAccel::Auto,
            passes: 1,
        }
    }
}

/// `[imu_filter]`: the IMU-driven filters' start and their use of a downward rangefinder.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ImuFilterSettings {
    /// Heading hypotheses when the recording does not declare its heading (1: the heading
    /// aligned with the UWB fixes alone).
    pub heading_hypotheses: usize,
    /// Use the recording's rangefinder (`height.csv`) as a height measurement; the methods
    /// are then named with `+rf`.
    pub rangefinder: bool,
    /// Rangefinder reading sigma, m.
    pub rangefinder_sigma_m: f64,
    /// Floor height under the rangefinder, local frame, m.
    pub floor_z_m: f64,
    /// Readings at or below this are the sensor's minimum and are not used, m.
    pub rangefinder_min_m: f64,
    /// `tc-rts`: most smoother passes when no multilateration fix exists to start from (each
    /// later one relinearizes the ranges about the previous smoothed trajectory; fewer once
    /// converged). From a fix, one pass.
    pub smoother_passes: usize,
    /// `tc-eskf+net`, `tc-rts+net`: model the error the network's velocities share as a
    /// bias state (off when absent: each displacement's error taken as independent).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub network_bias: Option<NetworkBias>,
}

/// The learned motion model's velocity error that one network pass gives all its
/// displacements: a first-order Gauss-Markov bias per local axis in the IMU filter's state,
/// which the ranges and the IMU estimate; the filter then takes from the network what
/// changes faster than `tau_s` and not its slowly varying velocity beyond `sigma_mps`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NetworkBias {
    /// Stationary sigma, m/s.
    pub sigma_mps: f64,
    /// Correlation time, s.
    pub tau_s: f64,
}

impl Default for ImuFilterSettings {
    fn default() -> Self {
        Self {
            heading_hypotheses: 12,
            rangefinder: false,
            rangefinder_sigma_m: 0.1,
            floor_z_m: 0.0,
            rangefinder_min_m: 0.0,
            smoother_passes: 20,
            network_bias: None,
        }
    }
}

/// `[learning]`: what the learned methods train on and for how long.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LearningSettings {
    /// Most training epochs (the cosine schedule ends here; early stopping, if `patience` is
    /// set, may end sooner).
    pub epochs: usize,
    /// AoI-FusionNet (and its `+net` uses): stop after this many epochs without a better
    /// validation endpoint error; absent: the default of
    /// [`aoifusion_nn::training::TrainConfig`], none (the schedule runs to its end).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub patience: Option<usize>,
    /// Stride between training windows, steps.
    pub stride: usize,
    /// Mini-batch size.
    pub batch: usize,
    /// Peak learning rate of AoI-FusionNet's schedule (and of its `+net` uses); absent: the
    /// default of [`aoifusion_nn::training::TrainConfig`]. LC-Bi-LSTM keeps the paper's.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lr: Option<f64>,
    /// Extra simulated rides of the scenario that train; absent: 8 for a scenario, none for
    /// a recording.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub train_rides: Option<usize>,
    /// How many of the extra rides validate instead; absent: 2 when at least 6 extra rides.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub val_rides: Option<usize>,
    /// Relative cruise-speed spread of the extra rides (0.1: +-10 %).
    pub ride_speed_spread: f64,
    /// Each extra ride's anchors moved by up to this much per axis, uniformly, m (0: the
    /// scenario's layout; more teaches a geometry-input model other layouts).
    #[serde(default)]
    pub ride_anchor_jitter_m: f64,
    /// Each extra ride's sensors varied (domain randomization, for models applied to real
    /// data): IMU rate and noise, range noise, bias, NLOS and dropouts, tag lever arms; see
    /// [`crate::learned::randomize_sensors`] (default false).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub ride_randomize: bool,
    /// AoI-FusionNet (and its `+net` uses): each training batch as two halves side by side on
    /// forks of the network, the gradients summed ([`aoifusion_nn::training::loss_and_gradients`];
    /// default that of [`aoifusion_nn::training::TrainConfig`], on): faster on two or more
    /// cores, equal to the whole batch's training up to rounding; false trains whole batches.
    pub parallel_halves: bool,
}

impl Default for LearningSettings {
    fn default() -> Self {
        Self {
            epochs: aoifusion_nn::training::DEFAULT_MAX_EPOCHS,
            patience: aoifusion_nn::training::TrainConfig::default().patience,
            stride: 20,
            batch: 64,
            lr: None,
            train_rides: None,
            val_rides: None,
            ride_speed_spread: 0.1,
            ride_anchor_jitter_m: 0.0,
            ride_randomize: false,
            parallel_halves: aoifusion_nn::training::TrainConfig::default().parallel_halves,
        }
    }
}

/// `[aoi_fusionnet]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AoiFusionNetSettings {
    /// Steps of sensor input the LSTM runs over before each window; 0: the paper's windows.
    pub context_steps: usize,
    /// The held range-rate input (off: the paper's per-anchor inputs exactly).
    pub range_rate: bool,
    /// What identifies an anchor: `embedding` (the paper's, one layout) or `geometry`
    /// (distance, direction and residual against the held fix: any layout).
    pub anchor_input: aoifusion_nn::data::AnchorInput,
    /// A variance head beside the increments (trained on block displacements with a Gaussian
    /// negative log-likelihood, the increments unchanged): a model that `tc-rts+net` can use
    /// (`run --model` adds its `tc-rts+net@<folder>` row). Always on for `tc-eskf+net` and
    /// `tc-rts+net`.
    pub variance_head: bool,
    /// The attention gate between the IMU and UWB branches (off: the ablation's `noatt`).
    pub attention_gate: bool,
    /// The AoI decay of each anchor's weight (off: the ablation's `noaoi`).
    pub aoi_decay: bool,
    /// Which availability the AoI decay multiplies: `held` or the paper's `literal`.
    pub aoi_weighting: aoifusion_nn::model::AoiWeighting,
}

impl Default for AoiFusionNetSettings {
    fn default() -> Self {
        Self {
            context_steps: aoifusion_nn::training::DEFAULT_CONTEXT_STEPS,
            range_rate: true,
            anchor_input: aoifusion_nn::data::AnchorInput::Embedding,
            variance_head: false,
            attention_gate: true,
            aoi_decay: true,
            aoi_weighting: aoifusion_nn::model::AoiWeighting::Held,
        }
    }
}

/// `[lc_bilstm]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BiLstmSettings {
    /// Size preset: `default` (3 x 64 units per direction) or `paper` (3 x 512).
    #[serde(with = "as_text")]
    pub preset: BiLstmPreset,
}

impl Default for BiLstmSettings {
    fn default() -> Self {
        Self {
            preset: BiLstmPreset::Default,
        }
    }
}

/// Which residual augmentation trains AoI-FusionNet.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Augmentation {
    /// The command's default: the diffusion generator for `aoi-fusionnet-dgan`, none otherwise.
    #[default]
    Default,
    /// No augmentation.
    None,
    /// This generator.
    Generator(GeneratorKind),
}

/// `[augment]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AugmentSettings {
    /// `default`, `none`, `diffusion`, `wgan-gp` or `crms-gan`.
    #[serde(with = "as_text")]
    pub generator: Augmentation,
    /// Weight of the generated residual in the mixture.
    pub alpha_gan: f64,
    /// Share of a selected window's valid points that are perturbed.
    pub share: f64,
    /// Training iterations of a residual generator (generator steps).
    pub generator_iterations: usize,
}

impl Default for AugmentSettings {
    fn default() -> Self {
        Self {
            generator: Augmentation::Default,
            alpha_gan: 0.5,
            share: 0.1,
            generator_iterations: 3000,
        }
    }
}

impl RunConfig {
    /// Reads a TOML file; keys it leaves out keep their defaults.
    pub fn from_path(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read {}", path.display()))?;
        Self::from_toml(&text).with_context(|| format!("{}", path.display()))
    }

    /// Parses TOML; a misspelt key is an error that names it.
    pub fn from_toml(text: &str) -> Result<Self> {
        let cfg: RunConfig = toml::from_str(text).map_err(|e| anyhow::anyhow!("{e}"))?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// The configuration as TOML.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("a run configuration always serializes")
    }

    /// The configuration as TOML with a header saying what the optional keys mean when they
    /// are absent (what `aoifusion config show` prints; it reads back as the same config).
    pub fn to_documented_toml(&self) -> String {
        let lr = aoifusion_nn::training::TrainConfig::default().lr;
        let header = format!("\
# aoifusion run configuration (aoifusion run --config FILE; flags override it).
# Optional keys, absent unless set:
#   [grid] rate_hz = 10.0                         default: the recording's UWB rate, at least 10 Hz (20 Hz without one)
#   [ranges] height_prior = {{ z_m = 1.0, sigma_m = 0.3 }}   default: no height prior
#   [learning] train_rides = 8                    default: 8 for a scenario, 0 for a recording
#   [learning] val_rides = 2                      default: 2 when at least 6 extra rides
#   [learning] lr = 0.001                         default: {lr} (AoI-FusionNet's peak learning rate)
");
        format!("{header}\n{}", self.to_toml())
    }

    /// Checks every value's range.
    pub fn validate(&self) -> Result<()> {
        let positive = |v: f64| v.is_finite() && v > 0.0;
        if self.evaluation.window_steps == 0 {
            bail!("evaluation.window_steps (--window) must be at least 1 step");
        }
        if let Some(hz) = self.grid.rate_hz {
            if !positive(hz) {
                bail!("grid.rate_hz (--grid-hz) must be a positive number");
            }
        }
        if let Some(h) = self.ranges.height_prior {
            if !(h.z_m.is_finite() && positive(h.sigma_m)) {
                bail!(
                    "ranges.height_prior (--height-prior Z,SIGMA) needs a finite Z and a SIGMA > 0"
                );
            }
        }
        if !positive(self.ranges.sigma_m) {
            bail!("ranges.sigma_m (--sigma-range) must be a positive number");
        }
        if self.range_filter.passes == 0 {
            bail!("range_filter.passes (--passes) must be at least 1");
        }
        let f = &self.imu_filter;
        if f.heading_hypotheses == 0 || f.smoother_passes == 0 {
            bail!("imu_filter.heading_hypotheses (--heading-hypotheses) and imu_filter.smoother_passes must be at least 1");
        }
        if !positive(f.rangefinder_sigma_m)
            || !f.floor_z_m.is_finite()
            || !f.rangefinder_min_m.is_finite()
        {
            bail!("imu_filter.rangefinder_sigma_m must be positive, floor_z_m and rangefinder_min_m finite");
        }
        if let Some(b) = f.network_bias {
            if !positive(b.sigma_mps) || !positive(b.tau_s) {
                bail!("imu_filter.network_bias (--net-bias): sigma_mps and tau_s must be positive numbers");
            }
        }
        let l = &self.learning;
        if l.epochs == 0 || l.stride == 0 || l.batch == 0 {
            bail!("learning.epochs, learning.stride and learning.batch (--epochs, --stride, --batch) must be at least 1");
        }
        if l.patience == Some(0) {
            bail!("learning.patience (--patience) must be at least 1 (leave it out to run the schedule to its end)");
        }
        if l.lr.is_some_and(|lr| !positive(lr)) {
            bail!("learning.lr (--lr) must be a positive number");
        }
        if !(l.ride_anchor_jitter_m.is_finite() && l.ride_anchor_jitter_m >= 0.0) {
            bail!("learning.ride_anchor_jitter_m (--ride-anchor-jitter) must be a number >= 0");
        }
        if !(0.0..0.5).contains(&l.ride_speed_spread) {
            bail!("learning.ride_speed_spread (--ride-speed-spread) must be in [0, 0.5)");
        }
        let a = &self.augment;
        if !(0.0..=1.0).contains(&a.alpha_gan) || !(0.0..=1.0).contains(&a.share) {
            bail!("augment.alpha_gan and augment.share (--alpha-gan, --augment-share) must lie in [0, 1]");
        }
        if a.generator_iterations == 0 {
            bail!("augment.generator_iterations (--gen-iterations) must be at least 1");
        }
        Ok(())
    }

    /// The estimators' settings for `rec` (the grid rate defaults to its UWB rate).
    pub fn pipeline(&self, rec: Option<&Recording>) -> PipelineConfig {
        let mut cfg = PipelineConfig {
            grid: GridConfig {
                rate_hz: self.grid.rate_hz_for(rec),
            },
            window_steps: self.evaluation.window_steps,
            ..PipelineConfig::default()
        };
        let robust = &self.uwb_robust;
        cfg.robust.max_range_age_steps = robust.range_age_steps;
        if !self.ranges.gate {
            cfg.robust.gate_m = None;
            cfg.range.ranges.robust.gate_chi2 = f64::INFINITY;
            cfg.range.robust_gate_in_passes = f64::INFINITY;
            cfg.eskf.ranges.robust.gate_chi2 = f64::INFINITY;
        }
        if !robust.huber {
            cfg.robust.huber_k_m = None;
        }
        cfg.robust.three_anchor_fixes = robust.three_anchor_fixes;
        if let Some(h) = self.ranges.height_prior {
            cfg.robust.height_prior = Some((h.z_m, h.sigma_m));
            cfg.range.ranges.height_prior = Some(aoifusion_estimate::measurement::HeightPrior {
                z0_m: h.z_m,
                sigma_m: h.sigma_m,
            });
            cfg.eskf.ranges.height_prior = cfg.range.ranges.height_prior;
        }
        cfg.range.ranges.bias = self.range_filter.bias;
        match self.range_filter.q_accel {
            QAccel::Auto => cfg.range.q_accel_auto = true,
            QAccel::Fixed(q) => {
                cfg.range.q_accel = q;
                cfg.range.q_accel_auto = false;
            }
        }
        cfg.eskf.ranges.bias = cfg.range.ranges.bias;
        cfg.range.ranges.sigma_range_m = self.ranges.sigma_m;
        cfg.eskf.ranges.sigma_range_m = self.ranges.sigma_m;
        cfg.range.smoother_passes = self.range_filter.passes;
        cfg.eskf.heading_hypotheses = self.imu_filter.heading_hypotheses;
        cfg.eskf.smoother_passes = self.imu_filter.smoother_passes;
        cfg.eskf.velocity_bias =
            self.imu_filter
                .network_bias
                .map(|b| aoifusion_estimate::eskf::VelocityBias {
                    sigma_mps: aoifusion_core::Vec3::repeat(b.sigma_mps),
                    tau_s: b.tau_s,
                });
        cfg.eskf.rangefinder =
            self.imu_filter
                .rangefinder
                .then_some(aoifusion_estimate::measurement::Rangefinder {
                    floor_z_m: self.imu_filter.floor_z_m,
                    sigma_m: self.imu_filter.rangefinder_sigma_m,
                    min_range_m: self.imu_filter.rangefinder_min_m,
                });
        // a calibrated IMU's noise replaces the IMU filter's defaults
        if let Some(n) = rec.and_then(|r| r.meta.imu_noise) {
            cfg.eskf.accel_noise_density = n.accel_noise_density;
            cfg.eskf.gyro_noise_density = n.gyro_noise_density;
            cfg.eskf.accel_bias_walk = n.accel_bias_walk;
            cfg.eskf.gyro_bias_walk = n.gyro_bias_walk;
        }
        cfg
    }
}

/// Fields written as their command-line text (`"auto"`, `"anchor"`, `"wgan-gp"`).
mod as_text {
    use std::fmt::Display;
    use std::str::FromStr;

    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<T: Display, S: Serializer>(v: &T, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(v)
    }

    /// A string, or a number for the fields that also take one (`q_accel = 0.5`).
    #[derive(Deserialize)]
    #[serde(untagged)]
    enum Text {
        Str(String),
        Num(f64),
    }

    pub fn deserialize<'de, T, D>(d: D) -> Result<T, D::Error>
    where
        T: FromStr<Err = String>,
        D: Deserializer<'de>,
    {
        let text = match Text::deserialize(d)? {
            Text::Str(s) => s,
            Text::Num(n) => n.to_string(),
        };
        text.parse().map_err(serde::de::Error::custom)
    }
}

impl fmt::Display for QAccel {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            QAccel::Auto => f.write_str("auto"),
            QAccel::Fixed(q) => write!(f, "{q}"),
        }
    }
}

impl FromStr for QAccel {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        if s == "auto" {
            return Ok(QAccel::Auto);
        }
        match s.parse::<f64>() {
            Ok(q) if q.is_finite() && q > 0.0 => Ok(QAccel::Fixed(q)),
            _ => Err(format!(
                "q_accel `{s}` is neither `auto` nor a positive number"
            )),
        }
    }
}

impl fmt::Display for Augmentation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Augmentation::Default => f.write_str("default"),
            Augmentation::None => f.write_str("none"),
            Augmentation::Generator(k) => f.write_str(k.name()),
        }
    }
}

impl FromStr for Augmentation {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "default" => Ok(Augmentation::Default),
            "none" => Ok(Augmentation::None),
            other => GeneratorKind::parse(other)
                .map(Augmentation::Generator)
                .ok_or_else(|| {
                    format!("augmentation `{other}` is not one of default, none, diffusion, wgan-gp, crms-gan")
                }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn toml_round_trip_gives_the_same_config() {
        let mut cfg = RunConfig::default();
        assert_eq!(RunConfig::from_toml(&cfg.to_toml()).unwrap(), cfg);
        cfg.grid.rate_hz = Some(10.0);
        cfg.ranges.height_prior = Some(HeightPrior {
            z_m: 1.2,
            sigma_m: 0.05,
        });
        cfg.range_filter.q_accel = QAccel::Fixed(0.25);
        cfg.range_filter.bias = BiasMode::PerAnchor;
        cfg.lc_bilstm.preset = BiLstmPreset::Paper;
        cfg.augment.generator = Augmentation::Generator(GeneratorKind::WganGp);
        cfg.learning.train_rides = Some(3);
        cfg.learning.lr = Some(1e-3);
        cfg.imu_filter.network_bias = Some(NetworkBias {
            sigma_mps: 0.1,
            tau_s: 10.0,
        });
        let text = cfg.to_toml();
        assert_eq!(RunConfig::from_toml(&text).unwrap(), cfg, "{text}");
    }

    #[test]
    fn the_network_bias_reaches_the_imu_filters_and_is_off_by_default() {
        assert_eq!(RunConfig::default().pipeline(None).eskf.velocity_bias, None);
        let cfg = RunConfig::from_toml("[imu_filter.network_bias]\nsigma_mps = 0.2\ntau_s = 5.0\n")
            .unwrap();
        let vb = cfg.pipeline(None).eskf.velocity_bias.unwrap();
        assert_eq!(vb.sigma_mps, aoifusion_core::Vec3::repeat(0.2));
        assert_eq!(vb.tau_s, 5.0);
    }

    #[test]
    fn the_documented_toml_reads_back_as_the_same_config() {
        let cfg = RunConfig::default();
        let text = cfg.to_documented_toml();
        assert!(text.starts_with("# aoifusion run configuration"));
        assert_eq!(RunConfig::from_toml(&text).unwrap(), cfg);
    }

    #[test]
    fn a_misspelt_key_is_an_error_naming_it() {
        let err = RunConfig::from_toml("[evaluation]\nwindow_stepz = 100\n").unwrap_err();
        assert!(format!("{err:#}").contains("window_stepz"), "{err:#}");
        let err = RunConfig::from_toml("[learnin]\nepochs = 3\n").unwrap_err();
        assert!(format!("{err:#}").contains("learnin"), "{err:#}");
    }

    #[test]
    fn partial_files_keep_the_defaults_and_bad_values_are_refused() {
        let cfg = RunConfig::from_toml("[learning]\nepochs = 3\n[range_filter]\nq_accel = 0.5\n")
            .unwrap();
        assert_eq!(cfg.learning.epochs, 3);
        assert_eq!(cfg.range_filter.q_accel, QAccel::Fixed(0.5));
        assert_eq!(cfg.learning.batch, 64);
        let err = RunConfig::from_toml("[range_filter]\nq_accel = \"fast\"\n").unwrap_err();
        assert!(format!("{err:#}").contains("fast"), "{err:#}");
        let err = RunConfig::from_toml("[ranges]\nsigma_m = -1.0\n").unwrap_err();
        assert!(format!("{err:#}").contains("sigma"), "{err:#}");
        let err = RunConfig::from_toml("[learning]\nlr = 0.0\n").unwrap_err();
        assert!(format!("{err:#}").contains("learning.lr"), "{err:#}");
        let err =
            RunConfig::from_toml("[imu_filter.network_bias]\nsigma_mps = 0.0\ntau_s = 10.0\n")
                .unwrap_err();
        assert!(format!("{err:#}").contains("network_bias"), "{err:#}");
    }

    #[test]
    fn the_learning_rate_reaches_the_training_settings_and_defaults_to_its_own() {
        let default = crate::setup::train_config(&RunConfig::default(), 0);
        assert_eq!(
            default.lr,
            aoifusion_nn::training::TrainConfig::default().lr
        );
        let cfg = RunConfig::from_toml("[learning]\nlr = 0.001\n").unwrap();
        assert_eq!(crate::setup::train_config(&cfg, 0).lr, 1e-3);
    }
}
