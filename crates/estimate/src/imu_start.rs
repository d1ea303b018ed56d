//! Where the IMU-driven filters start, assuming nothing about the platform: hypotheses of
//! heading (and, with no multilateration fix to start from, of height), each run through the
//! whole forward filter and scored by the robust negative log-likelihood of its range
//! innovations; the best one is kept. Roll and pitch come from gravity; the heading of a
//! platform that moves a few metres is not observable from its fixes before the IMU drifts,
//! but a wrong heading makes every later range disagree with the IMU's motion, which the score
//! sees. No reference is used.

use std::f64::consts::PI;

use aoifusion_core::{Anchor, Mat3, Sensors, Vec3};
use aoifusion_preprocess::TimeGrid;

use crate::eskf::{EskfConfig, EskfInputs};
use crate::multilateration::Fix;

/// One start of the filter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Start {
    /// Grid step of the first output.
    pub k0: usize,
    /// Start position, local frame, m.
    pub pos_m: Vec3,
    /// Its covariance, m^2.
    pub pos_cov_m2: Mat3,
    /// Heading added to the strapdown attitude, about the local vertical, rad.
    pub yaw_offset_rad: f64,
    /// Standard deviation of the heading, rad (`None`: the configured attitude sigma, as on
    /// the other axes: the heading is taken as known).
    pub sigma_yaw_rad: Option<f64>,
    /// True when `pos_m` is a multilateration fix.
    pub from_fix: bool,
}

/// The start hypotheses of `inp`: the first fix (or, without one, a prior from the anchors'
/// layout at the first grid step of the IMU, once below and once above the anchors, since
/// anchors at similar heights leave a mirror solution), each with
/// [`EskfConfig::heading_hypotheses`] headings evenly spaced around the strapdown heading
/// unless the recording declares it. Without a fix the strapdown heading is the frame's x
/// axis, which says nothing about the platform: the headings are then spaced from the
/// [`layout_heading_rad`] instead, so that the same recording in a frame turned about the
/// vertical gets the same hypotheses relative to its anchors and the same estimate. Empty
/// when neither a fix nor anchors exist.
pub fn start_hypotheses(inp: &EskfInputs, cfg: &EskfConfig) -> Vec<Start> {
    let positions = start_positions(inp);
    let n_yaw = if inp.heading_known {
        1
    } else {
        cfg.heading_hypotheses.max(1)
    };
    let sigma_yaw = (n_yaw > 1).then(|| PI / n_yaw as f64);
    let from_layout = n_yaw > 1 && positions.iter().all(|s| !s.from_fix);
    let base = if from_layout {
        layout_heading_rad(inp.rec.anchors)
    } else {
        0.0
    };
    positions
        .iter()
        .flat_map(|s| {
            (0..n_yaw).map(move |j| Start {
                yaw_offset_rad: base + 2.0 * PI * j as f64 / n_yaw as f64,
                sigma_yaw_rad: sigma_yaw,
                ..*s
            })
        })
        .collect()
}

/// A heading fixed to the anchors rather than to the frame: the direction of the first
/// anchor (in the recording's order) from the anchors' centroid, about the local vertical,
/// rad; 0 without anchors or with the first one at the centroid.
pub fn layout_heading_rad(anchors: &[Anchor]) -> f64 {
    let Some(first) = anchors.first() else {
        return 0.0;
    };
    let (centre, _) = anchor_layout(anchors);
    let d = (first.pos_m - centre).xy();
    if d.norm() < 1e-6 {
        0.0
    } else {
        d.y.atan2(d.x)
    }
}

fn start_positions(inp: &EskfInputs) -> Vec<Start> {
    if let Some(k0) = inp.fixes.iter().position(Option::is_some) {
        let fix = inp.fixes[k0].expect("a fix at k0");
        return vec![Start {
            k0,
            pos_m: fix.pos_m,
            pos_cov_m2: fix.cov_m2 + Mat3::identity() * 0.25,
            yaw_offset_rad: 0.0,
            sigma_yaw_rad: None,
            from_fix: true,
        }];
    }
    match inp.rec.imu.first() {
        Some(first) => layout_starts(inp.rec, inp.grid, first.t_s),
        None => Vec::new(),
    }
}

/// Starts from the anchors' layout at the first grid step at or after `t_s`: the anchors'
/// centroid, once below and once above them by half their horizontal spread (at least 1 m),
/// with that spread as the horizontal sigma and a quarter of the offset as the vertical one.
/// Empty without anchors or grid steps after `t_s`.
pub fn layout_starts(rec: Sensors<'_>, grid: &TimeGrid, t_s: f64) -> Vec<Start> {
    let k0 = first_step_at_or_after(grid, t_s);
    if rec.anchors.is_empty() || k0 >= grid.len() {
        return Vec::new();
    }
    let (centre, radius) = anchor_layout(rec.anchors);
    let dz = (radius / 2.0).max(1.0);
    let cov = Mat3::from_diagonal(&Vec3::new(radius * radius, radius * radius, dz * dz / 4.0));
    [-dz, dz]
        .iter()
        .map(|&d| Start {
            k0,
            pos_m: centre + Vec3::new(0.0, 0.0, d),
            pos_cov_m2: cov,
            yaw_offset_rad: 0.0,
            sigma_yaw_rad: None,
            from_fix: false,
        })
        .collect()
}

/// For the range-only filters of a recording with no multilateration fix: one fix list per
/// [`layout_starts`] hypothesis (from the first range), holding a single pseudo-fix, the
/// layout prior, where the filters start.
pub fn layout_start_fixes(rec: Sensors<'_>, grid: &TimeGrid) -> Vec<Vec<Option<Fix>>> {
    let Some(first) = rec.uwb.first() else {
        return Vec::new();
    };
    layout_starts(rec, grid, first.t_s)
        .iter()
        .map(|st| {
            let mut fixes = vec![None; grid.len()];
            fixes[st.k0] = Some(Fix {
                pos_m: st.pos_m,
                cov_m2: st.pos_cov_m2,
                gdop: f64::NAN,
                rms_residual_m: f64::NAN,
                n_anchors: 0,
                iterations: 0,
            });
            fixes
        })
        .collect()
}

fn first_step_at_or_after(grid: &TimeGrid, t_s: f64) -> usize {
    grid.t_s.partition_point(|&t| t < t_s)
}

/// The anchors' centroid and their RMS horizontal distance from it (at least 1 m), m.
fn anchor_layout(anchors: &[Anchor]) -> (Vec3, f64) {
    let n = anchors.len() as f64;
    let centre = anchors.iter().map(|a| a.pos_m).sum::<Vec3>() / n;
    let ms = anchors
        .iter()
        .map(|a| (a.pos_m - centre).xy().norm_squared())
        .sum::<f64>()
        / n;
    (centre, ms.sqrt().max(1.0))
}

/// The initial attitude covariance of the error state (body-frame rotation error) for
/// attitude `rot_nb`: `sigma_rad` on every axis, or `sigma_yaw_rad` about the local vertical.
pub(crate) fn attitude_covariance(
    rot_nb: &Mat3,
    sigma_rad: f64,
    sigma_yaw_rad: Option<f64>,
) -> Mat3 {
    let mut cov = Mat3::identity() * sigma_rad * sigma_rad;
    if let Some(sy) = sigma_yaw_rad {
        // the local vertical in the body frame
        let u = rot_nb.transpose() * Vec3::z();
        cov += u * u.transpose() * (sy * sy - sigma_rad * sigma_rad);
    }
    cov
}
