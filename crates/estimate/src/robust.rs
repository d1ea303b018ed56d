//! Robust multilateration for real data (`uwb-robust`): the plain solver of
//! [`crate::multilateration`] plus four documented choices, each switchable so its effect
//! can be measured:
//!
//! 1. **held ranges**: a range counts at a step while its age is at most
//!    `max_range_age_steps` (real anchors are ranged in turn, not in one grid step);
//! 2. **innovation gate**: a range farther than `gate_m + gate_m_per_s * dt` from the range
//!    predicted by the recent fixes (constant velocity over `dt` since the last fix, only when
//!    that fix is younger than `gate_horizon_s`) is rejected as an outlier;
//! 3. **Huber loss**: iteratively reweighted least squares with weight min(1, k / |r|) on the
//!    range residuals, so a remaining outlier pulls with a bounded force;
//! 4. **height prior** (optional, off by default): a pseudo-measurement z = z0 +- sigma, which
//!    makes the vertical observable and allows three-anchor fixes; methods using it carry
//!    `+z` in their name.

use aoifusion_core::Vec3;
use aoifusion_preprocess::TimeGrid;

use crate::multilateration::{
    initial_guesses, levenberg_marquardt, Fix, MultilaterationConfig, ZPrior,
};
use crate::uwb_only::UwbOnly;

/// Settings of the robust solver.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobustConfig {
    /// Plain solver settings (iterations, tolerances, covariance floor).
    pub base: MultilaterationConfig,
    /// Oldest held range used, grid steps (default 1: anchors ranged in turn rarely share a
    /// step, and holding one step scores about as many epochs as the Hanyang authors' LS for
    /// a slightly higher RMSE; docs/results/real-data.md).
    pub max_range_age_steps: u32,
    /// Gate on the range innovation, m (default 1.5; `None` disables the gate).
    pub gate_m: Option<f64>,
    /// Growth of the gate per second since the last fix, m/s (default 2.0).
    pub gate_m_per_s: f64,
    /// The gate is used only when the last fix is younger than this, s (default 2.0).
    pub gate_horizon_s: f64,
    /// Huber threshold on range residuals, m (default 0.2; `None` for plain least squares).
    pub huber_k_m: Option<f64>,
    /// Height prior (z0, sigma) in m (default `None`).
    pub height_prior: Option<(f64, f64)>,
    /// Allow three-anchor fixes when the height prior is on and a recent fix exists (default
    /// false: measured worse on the Hanyang runs).
    pub three_anchor_fixes: bool,
}

impl Default for RobustConfig {
    fn default() -> Self {
        Self {
            base: MultilaterationConfig::default(),
            max_range_age_steps: 1,
            gate_m: Some(1.5),
            gate_m_per_s: 2.0,
            gate_horizon_s: 2.0,
            huber_k_m: Some(0.2),
            height_prior: None,
            three_anchor_fixes: false,
        }
    }
}

impl RobustConfig {
    /// Method name: `uwb-robust`, with `+z` when the height prior is on.
    pub fn method_name(&self) -> String {
        if self.height_prior.is_some() {
            "uwb-robust+z".into()
        } else {
            "uwb-robust".into()
        }
    }

    /// Fewest ranges for a fix: 3 with the height prior and a recent fix to start from (a
    /// three-anchor fix started anywhere else may land on the mirror solution), else the
    /// base minimum (4).
    fn min_ranges(&self, tracking: bool) -> usize {
        if self.height_prior.is_some() && self.three_anchor_fixes && tracking {
            3
        } else {
            self.base.min_anchors
        }
    }
}

/// Weighted Gauss-Newton/LM on ranges with optional height prior; weights from Huber IRLS.
fn solve_robust(anchors: &[Vec3], ranges: &[f64], init: Vec3, cfg: &RobustConfig) -> Option<Fix> {
    let n = anchors.len();
    let mut p = init;
    let mut weights = vec![1.0; n];
    let sigma_r = cfg.base.sigma_range_floor_m.max(0.05);
    let mut iterations = 0;
    let prior = cfg.height_prior.map(|(z0_m, sigma_z_m)| ZPrior {
        z0_m,
        sigma_r_m: sigma_r,
        sigma_z_m,
    });
    for _outer in 0..8 {
        // LM on the weighted problem
        let (p_new, _, it) = levenberg_marquardt(
            anchors,
            ranges,
            &weights,
            prior,
            p,
            cfg.base.max_iterations,
            cfg.base.step_tolerance_m,
        );
        p = p_new;
        iterations += it;
        let Some(k) = cfg.huber_k_m else { break };
        // Huber weights w = min(1, k / |r|)
        let new_w: Vec<f64> = anchors
            .iter()
            .zip(ranges)
            .map(|(a, d)| {
                let res = ((p - a).norm() - d).abs();
                if res <= k {
                    1.0
                } else {
                    k / res
                }
            })
            .collect();
        let change = new_w
            .iter()
            .zip(&weights)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        weights = new_w;
        if change < 1e-3 {
            break;
        }
    }
    if !p.iter().all(|v| v.is_finite()) {
        return None;
    }
    // covariance of the weighted problem: sigma^2 (J^T W J + prior)^-1
    let mut info = nalgebra::Matrix3::zeros();
    let mut ssr = 0.0;
    for i in 0..n {
        let u = (p - anchors[i]).normalize();
        info += u * u.transpose() * weights[i];
        ssr += weights[i] * ((p - anchors[i]).norm() - ranges[i]).powi(2);
    }
    if let Some((_, sz)) = cfg.height_prior {
        info[(2, 2)] += (sigma_r / sz).powi(2);
    }
    let inv = info.try_inverse()?;
    let dof = (n + usize::from(cfg.height_prior.is_some()))
        .saturating_sub(3)
        .max(1) as f64;
    let sigma2 = (ssr / dof).max(sigma_r * sigma_r);
    let rms = (ssr / weights.iter().sum::<f64>().max(1e-9)).sqrt();
    Some(Fix {
        pos_m: p,
        cov_m2: inv * sigma2,
        gdop: inv.trace().max(0.0).sqrt(),
        rms_residual_m: rms,
        n_anchors: n,
        iterations,
    })
}

/// Runs the robust multilateration over the grid.
pub fn uwb_robust(grid: &TimeGrid, cfg: &RobustConfig) -> UwbOnly {
    let mut fixes: Vec<Option<Fix>> = Vec::with_capacity(grid.len());
    let mut pos = Vec::with_capacity(grid.len());
    let mut history: Vec<(f64, Vec3)> = Vec::new(); // recent fixes (t, p)
    let mut held_pos = None;
    for k in 0..grid.len() {
        let t = grid.t_s[k];
        let (mut anchors, mut ranges): (Vec<Vec3>, Vec<f64>) = (0..grid.anchor_ids.len())
            .filter(|&a| grid.aoi_steps[k][a] <= cfg.max_range_age_steps)
            .map(|a| (grid.anchor_pos_m[a], grid.held_range_m[k][a]))
            .unzip();
        let prediction = predict(&history, t, cfg.gate_horizon_s);
        let min_ranges = cfg.min_ranges(prediction.is_some());
        if let (Some(gate), Some((p_pred, dt))) = (cfg.gate_m, prediction) {
            // gated ranges are dropped; if too few remain, the step gets no fix rather
            // than one pulled by an outlier
            let limit = gate + cfg.gate_m_per_s * dt;
            (anchors, ranges) = anchors
                .iter()
                .zip(&ranges)
                .filter(|(a, d)| ((p_pred - *a).norm() - *d).abs() <= limit)
                .map(|(a, d)| (*a, *d))
                .unzip();
        }
        let fix = if anchors.len() >= min_ranges {
            let inits: Vec<Vec3> = match prediction {
                Some((p, _)) => vec![p],
                None => {
                    let mut v = initial_guesses(&anchors);
                    if let Some((z0, _)) = cfg.height_prior {
                        v.iter_mut().for_each(|p| p.z = z0);
                    }
                    v
                }
            };
            inits
                .into_iter()
                .filter_map(|p0| solve_robust(&anchors, &ranges, p0, cfg))
                .min_by(|a, b| a.rms_residual_m.total_cmp(&b.rms_residual_m))
        } else {
            None
        };
        if let Some(f) = &fix {
            history.push((t, f.pos_m));
            if history.len() > 5 {
                history.remove(0);
            }
            held_pos = Some(f.pos_m);
        }
        pos.push(held_pos);
        fixes.push(fix);
    }
    UwbOnly::from_fixes(cfg.method_name(), pos, fixes)
}

/// Constant-velocity prediction at `t` from the recent fixes, with the time since the last
/// fix; `None` when the last fix is older than `horizon_s`.
fn predict(history: &[(f64, Vec3)], t: f64, horizon_s: f64) -> Option<(Vec3, f64)> {
    let &(t1, p1) = history.last()?;
    let dt = t - t1;
    if dt > horizon_s {
        return None;
    }
    // velocity over the recent fixes (at least 0.3 s apart to limit noise)
    let vel = history
        .iter()
        .rev()
        .skip(1)
        .find(|(t0, _)| t1 - t0 >= 0.3)
        .map_or(Vec3::zeros(), |(t0, p0)| (p1 - p0) / (t1 - t0));
    Some((p1 + vel * dt, dt))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn layout() -> Vec<Vec3> {
        vec![
            Vec3::new(0.0, 0.0, 0.5),
            Vec3::new(20.0, 0.0, 2.0),
            Vec3::new(0.0, 20.0, 1.5),
            Vec3::new(20.0, 20.0, 0.8),
            Vec3::new(10.0, -5.0, 2.5),
        ]
    }

    #[test]
    fn huber_bounds_the_pull_of_one_gross_outlier() {
        let anchors = layout();
        let truth = Vec3::new(7.0, 9.0, 1.0);
        let mut ranges: Vec<f64> = anchors.iter().map(|a| (truth - a).norm()).collect();
        ranges[1] += 8.0;
        let plain = RobustConfig {
            huber_k_m: None,
            ..Default::default()
        };
        let robust = RobustConfig::default();
        let e_plain = (solve_robust(&anchors, &ranges, truth, &plain)
            .unwrap()
            .pos_m
            - truth)
            .norm();
        let e_robust = (solve_robust(&anchors, &ranges, truth, &robust)
            .unwrap()
            .pos_m
            - truth)
            .norm();
        assert!(
            e_robust < e_plain / 3.0,
            "robust {e_robust} plain {e_plain}"
        );
    }

    #[test]
    fn height_prior_allows_a_three_anchor_fix() {
        let anchors = layout()[..3].to_vec();
        let truth = Vec3::new(7.0, 9.0, 1.0);
        let ranges: Vec<f64> = anchors.iter().map(|a| (truth - a).norm()).collect();
        let cfg = RobustConfig {
            height_prior: Some((1.0, 0.1)),
            three_anchor_fixes: true,
            ..Default::default()
        };
        assert_eq!(cfg.min_ranges(true), 3);
        assert_eq!(cfg.min_ranges(false), 4);
        let fix = solve_robust(&anchors, &ranges, Vec3::new(5.0, 5.0, 1.0), &cfg).unwrap();
        assert!((fix.pos_m - truth).norm() < 1e-6, "{}", fix.pos_m);
        assert_eq!(cfg.method_name(), "uwb-robust+z");
    }
}
