//! Classical estimators on a [`aoifusion_preprocess::TimeGrid`]:
//! [`multilateration`] (Levenberg-Marquardt fix with GDOP and covariance),
//! [`uwb_only`] (a fix wherever at least four anchors were ranged in a step, held in
//! between) and [`lc_akf`] (the paper's loosely coupled adaptive Kalman filter).
//!
//! Every estimator returns an [`Estimate`]: one optional position per grid step.

pub mod eskf;
pub mod imu_start;
pub mod lc_akf;
pub mod measurement;
pub mod multilateration;
pub mod range_filter;
pub mod robust;
pub mod rts;
pub mod uwb_only;

use aoifusion_core::{MethodInfo, Vec3};

/// An estimator's output on a grid: position per step, `None` where it has none yet.
#[derive(Debug, Clone, PartialEq)]
pub struct Estimate {
    /// Method name as used in outputs (`uwb-only`, `lc-akf`, ...).
    pub method: String,
    /// Estimated position per grid step, local ENU, m.
    pub pos_m: Vec<Option<Vec3>>,
    /// Steps where the method had a measurement-based estimate (e.g. a fresh fix), for
    /// coverage; all true for filters once initialized.
    pub covered: Vec<bool>,
    /// Attitude per grid step as a body-to-local unit quaternion `[x, y, z, w]`, for the
    /// methods that estimate it (the IMU-driven filters); empty for the others.
    pub attitude: Vec<Option<[f64; 4]>>,
    /// Standard deviation of the position per grid step and axis, local frame, m, from the
    /// method's own covariance; empty for the methods that state none (the learned ones),
    /// `None` at steps without one.
    pub pos_sigma_m: Vec<Option<Vec3>>,
    /// Per grid step, for a smoother that ran from several starts: the largest distance from
    /// its position to those of the other smoothed starts that fit the measurements about as
    /// well ([`aoifusion_core::SolutionSpread`]; 0 where none does), m; empty for the other
    /// methods.
    pub spread_m: Vec<Option<f64>>,
    /// What the method reports about itself (estimated biases, counts), for run.json.
    pub info: MethodInfo,
}

/// Errors of the estimators.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EstimateError {
    /// The method needs data the recording lacks.
    #[error("method `{method}` needs {what}, which this recording does not have")]
    MissingInput {
        method: &'static str,
        what: &'static str,
    },
    /// Parameters out of range.
    #[error("{0}")]
    InvalidParameter(String),
}
