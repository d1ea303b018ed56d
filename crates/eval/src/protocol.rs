//! The two evaluation protocols of SPEC section 3, applied to every method on the same test
//! segment:
//! - `absolute`: e_t = p_hat_t - p_t over the test segment;
//! - `window-relative` (the paper's test protocol): the segment is tiled by non-overlapping
//!   windows of T steps (the last may be shorter); in a window starting at t0,
//!   e_t = (p_hat_t - p_hat_t0) - (p_t - p_t0), i.e. every estimate is re-anchored at the
//!   window's true start. Where the window's first step is not covered (UWB-only without a
//!   fresh fix there), the window is anchored at its first covered step instead, so that a
//!   stale held fix does not offset the whole window.
//!
//! Only steps the method covers (a fresh fix for UWB-only; every step once a filter is
//! initialized) and that have a reference count; `coverage` is their share of the segment's
//! steps that have a reference.

use std::ops::Range;

use aoifusion_core::Vec3;
use aoifusion_estimate::Estimate;
pub use aoifusion_io::run_files::MetricsRow;
use aoifusion_preprocess::GridReference;

use crate::metrics::{error_stats, ErrorStats};

/// An evaluation protocol.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Protocol {
    /// Absolute trajectory error over the segment.
    Absolute,
    /// Window-relative error with windows of this many steps.
    WindowRelative(usize),
}

impl Protocol {
    /// Name used in outputs.
    pub fn name(&self) -> &'static str {
        match self {
            Protocol::Absolute => "absolute",
            Protocol::WindowRelative(_) => "window-relative",
        }
    }
}

/// A protocol by name, as `--protocol` reads it (the window length comes from the settings).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ProtocolName {
    /// `absolute`.
    Absolute,
    /// `window-relative`.
    WindowRelative,
}

impl ProtocolName {
    /// Name used in outputs.
    pub fn name(self) -> &'static str {
        match self {
            ProtocolName::Absolute => "absolute",
            ProtocolName::WindowRelative => "window-relative",
        }
    }
}

impl std::fmt::Display for ProtocolName {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for ProtocolName {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "absolute" => Ok(ProtocolName::Absolute),
            "window-relative" => Ok(ProtocolName::WindowRelative),
            other => Err(format!(
                "protocol `{other}` is not one of absolute, window-relative"
            )),
        }
    }
}

/// One evaluated step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepError {
    /// Grid step index.
    pub step: usize,
    /// Error vector, m.
    pub err_m: Vec3,
}

/// Per-step errors of `est` on `segment` under `protocol`.
pub fn step_errors(
    est: &Estimate,
    reference: &GridReference,
    segment: Range<usize>,
    protocol: Protocol,
) -> Vec<StepError> {
    let truth = &reference.pos_m;
    let usable = |k: usize| est.covered[k] && est.pos_m[k].is_some() && truth[k].is_some();
    match protocol {
        Protocol::Absolute => segment
            .filter(|&k| usable(k))
            .map(|k| StepError {
                step: k,
                err_m: est.pos_m[k].unwrap() - truth[k].unwrap(),
            })
            .collect(),
        Protocol::WindowRelative(window) => {
            let window = window.max(1);
            let mut out = Vec::new();
            let mut t0 = segment.start;
            while t0 < segment.end {
                let end = (t0 + window).min(segment.end);
                // anchor at the window's first covered step (its start for a filter; for
                // UWB-only the first fresh fix, not a stale held one)
                if let Some(ta) = (t0..end).find(|&k| usable(k)) {
                    let (e0, p0) = (est.pos_m[ta].unwrap(), truth[ta].unwrap());
                    for k in (ta..end).filter(|&k| usable(k)) {
                        let rel_est = est.pos_m[k].unwrap() - e0;
                        let rel_true = truth[k].unwrap() - p0;
                        out.push(StepError {
                            step: k,
                            err_m: rel_est - rel_true,
                        });
                    }
                }
                t0 = end;
            }
            out
        }
    }
}

/// A row for a protocol given by name (e.g. a dataset's own scoring) from statistics (NaN
/// metrics when nothing could be evaluated).
pub fn metrics_row(
    method: &str,
    protocol: &str,
    stats: Option<ErrorStats>,
    segment_len: usize,
) -> MetricsRow {
    {
        let s = stats.unwrap_or(ErrorStats {
            rmse_m: f64::NAN,
            mae_m: f64::NAN,
            p50_m: f64::NAN,
            p95_m: f64::NAN,
            p99_m: f64::NAN,
            rmse_x_m: f64::NAN,
            rmse_y_m: f64::NAN,
            rmse_z_m: f64::NAN,
            n: 0,
        });
        MetricsRow {
            method: method.to_string(),
            protocol: protocol.to_string(),
            rmse_m: s.rmse_m,
            mae_m: s.mae_m,
            p50_m: s.p50_m,
            p95_m: s.p95_m,
            p99_m: s.p99_m,
            rmse_x_m: s.rmse_x_m,
            rmse_y_m: s.rmse_y_m,
            rmse_z_m: s.rmse_z_m,
            rmse_2d_m: (s.rmse_x_m.powi(2) + s.rmse_y_m.powi(2)).sqrt(),
            coverage: if segment_len > 0 {
                s.n as f64 / segment_len as f64
            } else {
                0.0
            },
            n_steps: s.n,
        }
    }
}

/// Evaluates `est` on `segment` under `protocol`: the row and the per-step errors.
/// Coverage is relative to the segment's steps that have a reference.
pub fn evaluate(
    est: &Estimate,
    reference: &GridReference,
    segment: Range<usize>,
    protocol: Protocol,
) -> (MetricsRow, Vec<StepError>) {
    let len = segment
        .clone()
        .filter(|&k| reference.pos_m[k].is_some())
        .count();
    let errors = step_errors(est, reference, segment, protocol);
    let vecs: Vec<Vec3> = errors.iter().map(|e| e.err_m).collect();
    (
        metrics_row(&est.method, protocol.name(), error_stats(&vecs), len),
        errors,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid_with_truth(truth: Vec<Vec3>) -> GridReference {
        GridReference::from_points(truth)
    }

    #[test]
    fn a_constant_offset_vanishes_window_relative_but_not_absolute() {
        let truth: Vec<Vec3> = (0..10).map(|k| Vec3::new(k as f64, 0.0, 0.0)).collect();
        let grid = grid_with_truth(truth.clone());
        let est = Estimate {
            method: "m".into(),
            pos_m: truth
                .iter()
                .map(|p| Some(p + Vec3::new(0.0, 0.0, 2.0)))
                .collect(),
            covered: vec![true; 10],
            attitude: Vec::new(),
            pos_sigma_m: Vec::new(),
            spread_m: Vec::new(),
            info: Default::default(),
        };
        let (abs, _) = evaluate(&est, &grid, 4..10, Protocol::Absolute);
        let (rel, _) = evaluate(&est, &grid, 4..10, Protocol::WindowRelative(3));
        assert!((abs.rmse_m - 2.0).abs() < 1e-12 && abs.coverage == 1.0 && abs.n_steps == 6);
        assert!(rel.rmse_m.abs() < 1e-12 && rel.n_steps == 6);
    }

    #[test]
    fn drift_restarts_at_each_window_and_coverage_counts_only_covered_steps() {
        // estimate drifts by 1 m per step in y
        let truth: Vec<Vec3> = (0..6).map(|_| Vec3::zeros()).collect();
        let grid = grid_with_truth(truth);
        let mut est = Estimate {
            method: "m".into(),
            pos_m: (0..6)
                .map(|k| Some(Vec3::new(0.0, k as f64, 0.0)))
                .collect(),
            covered: vec![true; 6],
            attitude: Vec::new(),
            pos_sigma_m: Vec::new(),
            spread_m: Vec::new(),
            info: Default::default(),
        };
        let errs = step_errors(&est, &grid, 0..6, Protocol::WindowRelative(3));
        let ys: Vec<f64> = errs.iter().map(|e| e.err_m.y).collect();
        assert_eq!(ys, vec![0.0, 1.0, 2.0, 0.0, 1.0, 2.0]);
        est.covered[1] = false;
        let (row, _) = evaluate(&est, &grid, 0..6, Protocol::Absolute);
        assert!((row.coverage - 5.0 / 6.0).abs() < 1e-12);
    }
}
