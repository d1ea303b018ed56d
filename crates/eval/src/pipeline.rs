//! The end-to-end pipeline: recording -> time grid (+ IMU calibration, strapdown and bias
//! optimization) -> estimators -> metrics rows on the test segment.

use std::fmt;
use std::str::FromStr;

use aoifusion_core::{Sensors, Vec3};
use aoifusion_estimate::eskf::{tc_eskf, tc_rts, EskfConfig, EskfInputs, VelocityMeasurement};
use aoifusion_estimate::imu_start::layout_start_fixes;
use aoifusion_estimate::lc_akf::{lc_akf, LcAkfConfig};
use aoifusion_estimate::multilateration::{Fix, MultilaterationConfig};
use aoifusion_estimate::range_filter::{
    range_ekf_resolved, range_rts_resolved, resolve_q_accel, RangeFilterConfig,
    ResolvedRangeFilter, TightOutput,
};
use aoifusion_estimate::robust::{uwb_robust, RobustConfig};
use aoifusion_estimate::uwb_only::{uwb_only, UwbOnly};
use aoifusion_estimate::{Estimate, EstimateError};
use aoifusion_preprocess::bias::{optimize_accel_bias_displacement, AccelBiasFit};
use aoifusion_preprocess::imu::{
    calibrate_at_rest_or_in_motion, noise_densities_in_motion, strapdown, yaw_alignment_rad,
    ImuCalibration, NavSample, RestDetector,
};
use aoifusion_preprocess::{GridConfig, PreprocessError, SequenceSplit, SplitFractions, TimeGrid};

use crate::protocol::{evaluate, MetricsRow, Protocol, StepError};

/// An estimator selectable with `--methods`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    /// UWB-only multilateration.
    UwbOnly,
    /// Robust multilateration for real data (held ranges, gate, Huber, optional height prior).
    UwbRobust,
    /// Loosely coupled adaptive Kalman filter.
    LcAkf,
    /// Range-only tightly coupled EKF (constant velocity).
    RangeEkf,
    /// Range-only tightly coupled RTS smoother.
    RangeRts,
    /// IMU-driven tightly coupled error-state Kalman filter.
    TcEskf,
    /// Its RTS smoother.
    TcRts,
}

impl Method {
    /// All methods, in table order.
    pub const ALL: [Method; 7] = [
        Method::UwbOnly,
        Method::UwbRobust,
        Method::LcAkf,
        Method::RangeEkf,
        Method::RangeRts,
        Method::TcEskf,
        Method::TcRts,
    ];

    /// Output name (without option suffixes): its entry of [`aoifusion_core::METHOD_NAMES`],
    /// whose first seven are the classical methods in this order.
    pub fn name(&self) -> &'static str {
        aoifusion_core::METHOD_NAMES[*self as usize]
    }
}

impl fmt::Display for Method {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Method {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Method::ALL
            .iter()
            .copied()
            .find(|m| m.name() == s)
            .ok_or_else(|| {
                let names: Vec<&str> = Method::ALL.iter().map(|m| m.name()).collect();
                format!("unknown method `{s}` (available: {})", names.join(", "))
            })
    }
}

/// Pipeline settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PipelineConfig {
    /// Time grid.
    pub grid: GridConfig,
    /// Sequence split.
    pub split: SplitFractions,
    /// Window length of the window-relative protocol, steps (default 200).
    pub window_steps: usize,
    /// Multilateration.
    pub multilateration: MultilaterationConfig,
    /// Robust multilateration (`uwb-robust`).
    pub robust: RobustConfig,
    /// LC-AKF.
    pub lc_akf: LcAkfConfig,
    /// Range-only filter and smoother.
    pub range: RangeFilterConfig,
    /// IMU-driven tightly coupled filter and smoother.
    pub eskf: EskfConfig,
    /// Rest detection for the IMU calibration and bias optimization.
    pub rest: RestDetector,
    /// Fixes averaged at each end of the motion for the bias optimization (default 20).
    pub bias_fixes: usize,
}

impl Default for PipelineConfig {
    fn default() -> Self {
        Self {
            grid: GridConfig::default(),
            split: SplitFractions::default(),
            window_steps: 200,
            multilateration: MultilaterationConfig::default(),
            robust: RobustConfig::default(),
            lc_akf: LcAkfConfig::default(),
            range: RangeFilterConfig::default(),
            eskf: EskfConfig::default(),
            rest: RestDetector::default(),
            bias_fixes: 20,
        }
    }
}

/// What the IMU preprocessing found, for reports.
#[derive(Debug, Clone, PartialEq)]
pub struct ImuPreprocessing {
    /// Static calibration.
    pub calibration: ImuCalibration,
    /// Heading used, rad, and whether it came from the recording (else from UWB fixes).
    pub yaw0_rad: f64,
    /// True when `yaw0_rad` was declared by the recording.
    pub yaw0_declared: bool,
    /// Fitted acceleration bias, when a trailing rest and enough fixes allowed it.
    pub bias: Option<AccelBiasFit>,
    /// Why the bias optimization was skipped, if it was.
    pub bias_skipped: Option<String>,
    /// The IMU's white-noise densities as it ran (accelerometer (m/s^2)/sqrt(Hz), gyro
    /// (rad/s)/sqrt(Hz)), vibration included: the IMU-driven filters use at least these.
    pub noise_in_motion: Option<(f64, f64)>,
    /// True when the calibration came from a rest at the start (else the recording starts in
    /// motion and the filters estimate the biases from zero).
    pub calibrated_at_rest: bool,
}

/// A recording prepared for the estimators (its reference is not part of it: see
/// [`crate::Reference`]).
#[derive(Debug, Clone)]
pub struct Prepared {
    /// The grid (with IMU features when the recording has an IMU).
    pub grid: TimeGrid,
    /// UWB-only fixes (also the LC-AKF's position measurements).
    pub uwb: UwbOnly,
    /// IMU preprocessing summary.
    pub imu: Option<ImuPreprocessing>,
    /// Train/validation/test split of the grid steps.
    pub split: SequenceSplit,
    /// Strapdown samples of the calibrated IMU (empty without an IMU).
    pub nav: Vec<NavSample>,
    /// Why the recording's IMU could not be used, when it has one but preprocessing failed.
    pub imu_unusable: Option<String>,
}

/// Pipeline errors.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PipelineError {
    /// Preprocessing failed.
    #[error(transparent)]
    Preprocess(#[from] PreprocessError),
    /// An estimator failed.
    #[error(transparent)]
    Estimate(#[from] EstimateError),
    /// The recording has an IMU, but it could not be calibrated.
    #[error("method `{method}` needs the IMU, which could not be used: {why}")]
    ImuUnusable { method: &'static str, why: String },
}

/// Builds the grid, runs multilateration and, with an IMU, calibrates, integrates and
/// bias-corrects the accelerations and attaches them to the grid.
pub fn prepare<'a>(
    rec: impl Into<Sensors<'a>>,
    cfg: &PipelineConfig,
) -> Result<Prepared, PipelineError> {
    let rec: Sensors = rec.into();
    let mut grid = TimeGrid::from_recording(rec, cfg.grid)?;
    let uwb = uwb_only(&grid, &cfg.multilateration);
    let split = SequenceSplit::new(grid.len(), cfg.split)?;
    let mut imu_unusable = None;
    let (imu, nav) = if rec.meta.has_imu && !rec.imu.is_empty() {
        // an IMU that cannot be calibrated (e.g. no rest period) leaves the UWB methods usable
        match imu_navigation(rec, &grid, &uwb, cfg) {
            Ok((nav, info)) => {
                grid.attach_imu(&nav);
                (Some(info), nav)
            }
            Err(e) => {
                imu_unusable = Some(e.to_string());
                (None, Vec::new())
            }
        }
    } else {
        (None, Vec::new())
    };
    Ok(Prepared {
        grid,
        uwb,
        imu,
        split,
        nav,
        imu_unusable,
    })
}

/// Fresh fixes as (time, position).
fn fix_times(grid: &TimeGrid, uwb: &UwbOnly) -> Vec<(f64, Vec3)> {
    uwb.fixes
        .iter()
        .enumerate()
        .filter_map(|(k, f)| f.map(|f| (grid.t_s[k], f.pos_m)))
        .collect()
}

/// Calibration, heading, strapdown and bias optimization.
fn imu_navigation(
    rec: Sensors<'_>,
    grid: &TimeGrid,
    uwb: &UwbOnly,
    cfg: &PipelineConfig,
) -> Result<(Vec<NavSample>, ImuPreprocessing), PipelineError> {
    let fixes = fix_times(grid, uwb);
    let (yaw0, declared) = match rec.meta.imu_yaw0_rad {
        Some(y) => (y, true),
        None => (estimate_yaw(rec, &fixes, cfg)?, false),
    };
    let cal = calibrate_at_rest_or_in_motion(rec.imu, yaw0, &cfg.rest)?;
    let mut nav = strapdown(rec.imu, &cal);
    let (bias, bias_skipped) = match fit_bias(rec, &nav, &cal, &fixes, cfg) {
        Ok(fit) => (Some(fit), None),
        Err(why) => (None, Some(why)),
    };
    if let Some(fit) = &bias {
        for s in nav.iter_mut().filter(|s| s.t_s >= fit.t0_s) {
            s.acc_n_mps2 = fit.apply(s.t_s, s.acc_n_mps2);
        }
    }
    Ok((
        nav,
        ImuPreprocessing {
            calibration: cal,
            yaw0_rad: yaw0,
            yaw0_declared: declared,
            bias,
            bias_skipped,
            noise_in_motion: noise_densities_in_motion(rec.imu),
            calibrated_at_rest: cal.from_rest(),
        },
    ))
}

/// Heading from UWB fixes when the recording does not declare it: the yaw that best aligns
/// the yaw-0 strapdown displacements with the fixes' displacements over the first 60 s of fixes.
fn estimate_yaw(
    rec: Sensors<'_>,
    fixes: &[(f64, Vec3)],
    cfg: &PipelineConfig,
) -> Result<f64, PipelineError> {
    let Some(&(t_first, p_first)) = fixes.first() else {
        return Ok(0.0);
    };
    let cal = calibrate_at_rest_or_in_motion(rec.imu, 0.0, &cfg.rest)?;
    let nav = strapdown(rec.imu, &cal);
    let at = |t: f64| nav[nav.partition_point(|s| s.t_s < t).min(nav.len() - 1)].pos_n_m;
    let base = at(t_first);
    let (mut a, mut b) = (Vec::new(), Vec::new());
    for &(t, p) in fixes.iter().filter(|(t, _)| *t - t_first <= 60.0) {
        a.push(at(t) - base);
        b.push(p - p_first);
    }
    Ok(yaw_alignment_rad(&a, &b))
}

/// Bias optimization between the end of the leading rest and the start of the trailing
/// rest, with the displacement between the mean of the first and of the last
/// `cfg.bias_fixes` fixes inside that window.
fn fit_bias(
    rec: Sensors<'_>,
    nav: &[NavSample],
    cal: &ImuCalibration,
    fixes: &[(f64, Vec3)],
    cfg: &PipelineConfig,
) -> Result<AccelBiasFit, String> {
    let trailing = cfg.rest.trailing_rest(rec.imu);
    if trailing == 0 {
        return Err("no rest at the end of the IMU data".into());
    }
    let (i0, i1) = (cal.rest_samples.saturating_sub(1), nav.len() - trailing);
    if i1 <= i0 + 2 {
        return Err("no motion between the rests".into());
    }
    let window = &nav[i0..=i1];
    let (t_a, t_b) = (window[0].t_s, window[window.len() - 1].t_s);
    let inside: Vec<&(f64, Vec3)> = fixes
        .iter()
        .filter(|(t, _)| *t >= t_a && *t <= t_b)
        .collect();
    let k = cfg.bias_fixes.max(1);
    if inside.len() < 2 * k {
        return Err(format!(
            "only {} UWB fixes during the motion, {} needed",
            inside.len(),
            2 * k
        ));
    }
    let idx = |t: f64| window.partition_point(|s| s.t_s < t).min(window.len() - 1);
    let early: Vec<usize> = inside[..k].iter().map(|(t, _)| idx(*t)).collect();
    let late: Vec<usize> = inside[inside.len() - k..]
        .iter()
        .map(|(t, _)| idx(*t))
        .collect();
    let mean = |v: &[&(f64, Vec3)]| v.iter().map(|(_, p)| *p).sum::<Vec3>() / v.len() as f64;
    let displacement = mean(&inside[inside.len() - k..]) - mean(&inside[..k]);
    let t: Vec<f64> = window.iter().map(|s| s.t_s).collect();
    let acc: Vec<Vec3> = window.iter().map(|s| s.acc_n_mps2).collect();
    optimize_accel_bias_displacement(&t, &acc, &early, &late, displacement)
        .map_err(|e| e.to_string())
}

/// Runs the chosen methods on the prepared recording `rec`.
pub fn run_methods<'a>(
    rec: impl Into<Sensors<'a>>,
    prep: &Prepared,
    methods: &[Method],
    cfg: &PipelineConfig,
) -> Result<Vec<Estimate>, PipelineError> {
    let rec: Sensors = rec.into();
    // computed once, on first use: `uwb-robust` itself and the first fix of the tightly
    // coupled filters
    let robust = std::cell::OnceCell::new();
    let robust = || robust.get_or_init(|| uwb_robust(&prep.grid, &cfg.robust));
    // the range-only filter and smoother share one start and one choice of process noise
    let range = std::cell::OnceCell::new();
    let range = || range.get_or_init(|| range_only_start(rec, &prep.grid, &robust().fixes, cfg));
    let range_fixes = || range().0.as_deref().unwrap_or(&robust().fixes);
    methods
        .iter()
        .map(|m| match m {
            Method::LcAkf | Method::TcEskf | Method::TcRts if prep.imu_unusable.is_some() => {
                Err(PipelineError::ImuUnusable {
                    method: m.name(),
                    why: prep.imu_unusable.clone().unwrap_or_default(),
                })
            }
            Method::UwbOnly => Ok(prep.uwb.estimate.clone()),
            Method::UwbRobust => Ok(robust().estimate.clone()),
            Method::LcAkf => Ok(lc_akf(&prep.grid, &prep.uwb.fixes, &cfg.lc_akf)?),
            Method::RangeEkf => {
                Ok(range_ekf_resolved(rec, &prep.grid, range_fixes(), &range().1).estimate)
            }
            Method::RangeRts => {
                Ok(range_rts_resolved(rec, &prep.grid, range_fixes(), &range().1).estimate)
            }
            Method::TcEskf | Method::TcRts => {
                imu_filter(rec, prep, *m, &robust().fixes, &[], cfg).map(|o| o.estimate)
            }
        })
        .collect()
}

/// Runs `tc-eskf` or `tc-rts` (`method`) on the prepared recording, starting from the
/// robust `fixes`, with the `velocity` measurements of a learned motion model (none for the
/// plain methods).
pub fn imu_filter(
    rec: Sensors<'_>,
    prep: &Prepared,
    method: Method,
    fixes: &[Option<Fix>],
    velocity: &[VelocityMeasurement],
    cfg: &PipelineConfig,
) -> Result<TightOutput, PipelineError> {
    if let Some(why) = &prep.imu_unusable {
        return Err(PipelineError::ImuUnusable {
            method: method.name(),
            why: why.clone(),
        });
    }
    let calibration =
        prep.imu
            .as_ref()
            .map(|i| i.calibration)
            .ok_or(EstimateError::MissingInput {
                method: method.name(),
                what: "an IMU",
            })?;
    let inputs = EskfInputs {
        rec,
        grid: &prep.grid,
        nav: &prep.nav,
        calibration: &calibration,
        fixes,
        heading_known: prep.imu.as_ref().is_some_and(|i| i.yaw0_declared),
        velocity,
    };
    let eskf = with_noise_in_motion(&cfg.eskf, prep.imu.as_ref());
    Ok(match method {
        Method::TcEskf => tc_eskf(&inputs, &eskf)?,
        _ => tc_rts(&inputs, &eskf)?,
    })
}

/// Where the range-only filters start and their process noise: at the first robust fix, or
/// without one (sparse ranging), from the anchors' layout below or above the anchors,
/// whichever makes the ranges more likely (the first when the process noise is fixed); the
/// fix list is returned only in that case.
fn range_only_start(
    rec: Sensors<'_>,
    grid: &TimeGrid,
    fixes: &[Option<Fix>],
    cfg: &PipelineConfig,
) -> (Option<Vec<Option<Fix>>>, ResolvedRangeFilter) {
    if fixes.iter().any(Option::is_some) {
        return (None, resolve_q_accel(rec, grid, fixes, &cfg.range));
    }
    let best_score = |r: &ResolvedRangeFilter| {
        r.q_accel
            .candidates
            .iter()
            .map(|c| c.1)
            .filter(|v| v.is_finite())
            .fold(f64::INFINITY, f64::min)
    };
    layout_start_fixes(rec, grid)
        .into_iter()
        .map(|f| {
            let resolved = resolve_q_accel(rec, grid, &f, &cfg.range);
            (Some(f), resolved)
        })
        .min_by(|a, b| best_score(&a.1).total_cmp(&best_score(&b.1)))
        .unwrap_or_else(|| (None, resolve_q_accel(rec, grid, fixes, &cfg.range)))
}

/// The IMU filter's settings with its white-noise densities raised to what the IMU read as
/// it ran, where that is more (a calibration at rest misses the vibration of a flight).
fn with_noise_in_motion(cfg: &EskfConfig, imu: Option<&ImuPreprocessing>) -> EskfConfig {
    let mut out = *cfg;
    if let Some((acc, gyro)) = imu.and_then(|i| i.noise_in_motion) {
        out.accel_noise_density = out.accel_noise_density.max(acc);
        out.gyro_noise_density = out.gyro_noise_density.max(gyro);
    }
    out
}

/// Rows and per-step errors of every estimate: both protocols on the test segment and, for
/// a recording with the `hanyang` scoring hint, the authors' scoring (`hanyang`), its
/// lag-corrected variant (`hanyang-lag`) and our absolute protocol over the whole run
/// (`absolute-run`). Classical methods fit nothing, so scoring them on the whole run is fair;
/// learned methods must not be scored there on a run they trained on.
pub fn evaluate_all(
    prep: &Prepared,
    reference: &crate::Reference,
    estimates: &[Estimate],
    cfg: &PipelineConfig,
) -> Vec<(MetricsRow, Vec<StepError>)> {
    let protocols = [
        Protocol::Absolute,
        Protocol::WindowRelative(cfg.window_steps),
    ];
    let mut out: Vec<(MetricsRow, Vec<StepError>)> = protocols
        .iter()
        .flat_map(|&p| {
            estimates
                .iter()
                .map(move |e| evaluate(e, &reference.on_grid, prep.split.test.clone(), p))
        })
        .collect();
    if let Some(hint) = reference
        .scoring
        .as_ref()
        .filter(|h| h.protocol == "hanyang")
    {
        for e in estimates {
            let points: Vec<(f64, Vec3)> = (0..prep.grid.len())
                .filter(|&k| e.covered[k])
                .filter_map(|k| e.pos_m[k].map(|p| (prep.grid.t_s[k], p)))
                .collect();
            for (name, lag) in [
                ("hanyang", 0.0),
                ("hanyang-lag", crate::hanyang::DEFAULT_LAG_S),
            ] {
                let errs = crate::hanyang::errors(&points, &reference.samples, &hint.variant, lag);
                // coverage: scored estimates per grid step inside the scored span
                let steps = crate::hanyang::segment(&reference.samples, &hint.variant).map_or(
                    0,
                    |(a, b)| {
                        prep.grid
                            .t_s
                            .iter()
                            .filter(|&&t| t + lag >= a && t + lag <= b)
                            .count()
                    },
                );
                out.push((
                    crate::protocol::metrics_row(
                        &e.method,
                        name,
                        crate::metrics::error_stats(&errs),
                        steps,
                    ),
                    Vec::new(),
                ));
            }
            let (mut row, errs) = evaluate(
                e,
                &reference.on_grid,
                0..prep.grid.len(),
                Protocol::Absolute,
            );
            row.protocol = "absolute-run".into();
            out.push((row, errs));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn method_names_parse_and_unknown_ones_are_listed() {
        assert_eq!("lc-akf".parse::<Method>().unwrap(), Method::LcAkf);
        let err = "kalman".parse::<Method>().unwrap_err();
        assert!(
            err.contains("uwb-only") && err.contains("uwb-robust") && err.contains("lc-akf"),
            "{err}"
        );
    }
}
