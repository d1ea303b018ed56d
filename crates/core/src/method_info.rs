//! What an estimator reports about itself: typed fields, written into `run.json`
//! (`method_info`) and shown by the report with their units.

use serde::{Deserialize, Serialize};

/// A method's report. Every field is optional: each method fills what it has.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct MethodInfo {
    /// How the tightly coupled filters used the ranges.
    #[serde(flatten, skip_serializing_if = "Option::is_none")]
    pub ranges: Option<RangeUse>,
    /// Estimated range biases (`+bias`, `+bias-anchor`).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub range_biases: Vec<RangeBiasReport>,
    /// The range-only filters' process noise.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub q_accel: Option<QAccelChoice>,
    /// The IMU-driven filters' accelerometer bias at the end (smoother: at the start), body
    /// frame, m/s^2.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub final_accel_bias_b_mps2: Option<[f64; 3]>,
    /// Their gyro bias there, body frame, rad/s.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub final_gyro_bias_b_radps: Option<[f64; 3]>,
    /// Times an IMU-driven filter took its track as lost (most recent ranges rejected) and
    /// started again from a fix.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reinitializations: Option<usize>,
    /// How an IMU-driven filter used the rangefinder's readings (`+rf`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rangefinder: Option<RangeUse>,
    /// Where an IMU-driven filter started and which of its start hypotheses won.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub start: Option<StartReport>,
    /// How far the smoother's other starts that fit the measurements nearly as well end from
    /// the kept trajectory (`tc-rts` from several starts).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub solution_spread: Option<SolutionSpread>,
    /// A learned method's training.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub training: Option<TrainingReport>,
    /// Its residual augmentation (AoI-FusionNet-DGAN).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub augment: Option<AugmentReport>,
    /// How an IMU-driven filter used a network's displacements (`tc-eskf+net`, `tc-rts+net`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub learned_motion: Option<LearnedMotionReport>,
}

impl MethodInfo {
    /// True when the method reported nothing.
    pub fn is_empty(&self) -> bool {
        *self == Self::default()
    }
}

/// The start an IMU-driven filter kept among its hypotheses of heading and position.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StartReport {
    /// Hypotheses run (heading and, without a fix to start from, height).
    pub hypotheses: usize,
    /// True when the start position was a multilateration fix (else a prior from the
    /// anchors' layout).
    pub from_fix: bool,
    /// Heading of the body x axis at the start, rad from east towards north.
    pub yaw0_rad: f64,
    /// Start position, local frame, m.
    pub pos0_m: [f64; 3],
    /// Robust negative log-likelihood of the range innovations of the kept start, and the
    /// next best one's (none with one hypothesis).
    pub neg_log_likelihood: f64,
    /// See `neg_log_likelihood`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub runner_up_neg_log_likelihood: Option<f64>,
}

/// The trajectories that the smoother's other starts end in, against the kept one: those
/// whose robust misfit is within `misfit_margin` of the kept one's fit the measurements
/// nearly as well, so where they lie far from it (further than the stated uncertainty) the
/// measurements leave the trajectory undetermined, whatever the covariance says. A check that
/// needs no reference.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SolutionSpread {
    /// Smoothed starts compared, the kept one included.
    pub runs: usize,
    /// How much larger than the kept one's a misfit may be to count as fitting nearly as well
    /// (robust negative log-likelihood units).
    pub misfit_margin: f64,
    /// Starts within that margin, the kept one excluded.
    pub runs_within_margin: usize,
    /// Largest RMS over the grid steps of the distance between such a trajectory and the kept
    /// one, m (0 when none is within the margin).
    pub rms_distance_m: f64,
    /// Largest distance at any one step, m.
    pub max_distance_m: f64,
    /// The kept trajectory's own position uncertainty: the RMS over the grid steps of
    /// sqrt(trace of its position covariance), m.
    pub stated_sigma_m: f64,
}

impl SolutionSpread {
    /// True when a trajectory that fits the measurements nearly as well lies further from the
    /// kept one than the 95 % bound of the kept one's stated uncertainty
    /// ([`SPREAD_BOUND`] times `stated_sigma_m`): the estimate is one of several that the
    /// data allow.
    pub fn undetermined(&self) -> bool {
        self.runs_within_margin > 0 && self.rms_distance_m > SPREAD_BOUND * self.stated_sigma_m
    }
}

/// The 95 % bound of a 3D position error in units of sqrt(trace of its covariance), for an
/// isotropic covariance: sqrt(chi-square(3 degrees of freedom, 0.95) / 3).
pub const SPREAD_BOUND: f64 = 1.614;

/// Range counts of a tightly coupled filter.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct RangeUse {
    /// Ranges used in an update.
    pub ranges_used: usize,
    /// Of those, down-weighted by the Huber loss.
    pub ranges_downweighted_huber: usize,
    /// Ranges rejected by the innovation gate.
    pub ranges_rejected_gate: usize,
}

/// One estimated range bias.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RangeBiasReport {
    /// `common`, or `anchor ID`.
    pub label: String,
    /// The estimate, m.
    pub value_m: f64,
    /// Its standard deviation, m.
    pub sigma_m: f64,
}

/// The white-noise acceleration PSD of the range-only filters and how it was set.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct QAccelChoice {
    /// The value used, m^2/s^3.
    pub value_m2_per_s3: f64,
    /// True when it was given (`--q-accel Q`), false when chosen by maximum likelihood of the
    /// range innovations.
    pub fixed: bool,
    /// When chosen: every candidate (m^2/s^3) with its robust negative log-likelihood.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub candidates: Vec<(f64, f64)>,
}

/// How a filter used the displacements a network predicted (as velocity measurements at
/// their intervals' midpoints), and how well their stated uncertainty fits.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct LearnedMotionReport {
    /// Displacements predicted (one per interval of `interval_s`).
    pub measurements: usize,
    /// Used by the filter (in the last pass, for the smoother).
    pub used: usize,
    /// Rejected by its chi-square gate (the innovation disagreed with the filter).
    pub rejected_gate: usize,
    /// Mean normalized innovation squared of the used ones, with their inflated variances
    /// (3 when consistent).
    pub mean_nis: f64,
    /// Mean factor the used ones' variances were inflated by for the network's recent
    /// inconsistency (1: none; see the estimators' docs).
    pub mean_inflation: f64,
    /// Length of a displacement's interval, s.
    pub interval_s: f64,
    /// Factor on the network's predicted variances, fitted on validation data so that their
    /// mean NEES there is 3.
    pub variance_scale: f64,
    /// Mean NEES of the validation displacements before that scaling (3 when the network's
    /// own variances are calibrated).
    pub validation_nees_raw: f64,
    /// The same per local axis x, y, z (1 each when calibrated; they sum to
    /// `validation_nees_raw`); `None` for a model saved without it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub validation_nees_axes: Option<[f64; 3]>,
    /// Mean NEES of the displacements against the reference on the test segment, with the
    /// scaled variances (3 when consistent; `None` without a reference).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub test_nees: Option<f64>,
    /// Test displacements whose NEES is within the chi-square (3 dof) 95 % bound, share.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub test_within_95: Option<f64>,
    /// The bias state of the network's shared velocity error, when modelled: its stationary
    /// sigma per local axis (m/s), its correlation time (s) and its estimate at the end
    /// (m/s).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub network_bias: Option<NetworkBiasReport>,
}

/// See [`LearnedMotionReport::network_bias`].
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct NetworkBiasReport {
    /// Stationary sigma per local axis, m/s.
    pub sigma_mps: [f64; 3],
    /// Correlation time, s.
    pub tau_s: f64,
    /// The estimate at the end of the recording (smoothed: at its start), m/s.
    pub final_mps: [f64; 3],
}

/// A learned method's training.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainingReport {
    /// Extra simulated rides that trained.
    pub extra_training_rides: usize,
    /// Grid steps of the extra rides that validated.
    pub extra_ride_validation_steps: usize,
    /// The epoch kept.
    pub best_epoch: usize,
    /// Epochs run.
    pub epochs_run: usize,
    /// Training wall time, s.
    pub training_wall_s: f64,
    /// Best validation endpoint error, m.
    pub best_val_endpoint_m: f64,
    /// Increment scale per axis, m.
    pub step_scale_m: [f64; 3],
    /// Prior of the IMU gate.
    pub q_prior: f64,
    /// The model configuration as JSON.
    pub model: String,
}

/// The residual augmentation of a training.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AugmentReport {
    /// The generator.
    pub generator: String,
    /// Weight of the generated residual in the mixture.
    pub alpha_gan: f64,
    /// Share of a selected window's valid points perturbed.
    pub share: f64,
    /// Probability that a window is augmented: at the first and at the last curriculum
    /// epoch, and the curriculum's length in epochs.
    pub window_probability: (f64, f64, usize),
    /// Generator training iterations.
    pub generator_iterations: usize,
    /// Generator training time, s.
    pub generator_fit_s: f64,
    /// Time to draw the fake residuals, s.
    pub fake_residuals_draw_s: f64,
}
