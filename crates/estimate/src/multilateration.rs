//! Multilateration as nonlinear least squares (paper, "UWB Ranging and Localization"):
//! p = argmin sum_i (|p - a_i| - d_i)^2, solved by Levenberg-Marquardt, with the geometric
//! dilution of precision and the covariance of the fix.

use aoifusion_core::{Mat3, Vec3};
use nalgebra::{DMatrix, SymmetricEigen};

/// Solver settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MultilaterationConfig {
    /// Maximum LM iterations (default 50).
    pub max_iterations: usize,
    /// Stop when the step is shorter than this, m (default 1e-6).
    pub step_tolerance_m: f64,
    /// Fewest anchors for a 3D fix (default 4).
    pub min_anchors: usize,
    /// Floor on the range sigma used in the covariance, m (default 0.05).
    pub sigma_range_floor_m: f64,
    /// A fix from the previous position is kept when its RMS residual is below this, m
    /// (default 1.0).
    pub accept_rms_m: f64,
}

impl Default for MultilaterationConfig {
    fn default() -> Self {
        Self { max_iterations: 50, step_tolerance_m: 1e-6, min_anchors: 4, sigma_range_floor_m: 0.05, accept_rms_m: 1.0 }
    }
}

/// A position fix.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fix {
    /// Position, local ENU, m.
    pub pos_m: Vec3,
    /// Covariance sigma_r^2 (J^T J)^-1, m^2, with sigma_r from the residuals
    /// (N - 3 degrees of freedom), floored at `sigma_range_floor_m`.
    pub cov_m2: Mat3,
    /// Geometric dilution of precision sqrt(trace((J^T J)^-1)).
    pub gdop: f64,
    /// RMS range residual, m.
    pub rms_residual_m: f64,
    /// Anchors used.
    pub n_anchors: usize,
    /// LM iterations taken.
    pub iterations: usize,
}

/// Unit line-of-sight Jacobian rows (p - a_i)/|p - a_i| and residuals |p - a_i| - d_i.
fn jacobian_and_residuals(anchors: &[Vec3], ranges: &[f64], p: &Vec3) -> (DMatrix<f64>, Vec<f64>) {
    let mut j = DMatrix::zeros(anchors.len(), 3);
    let mut r = Vec::with_capacity(anchors.len());
    for (i, (a, d)) in anchors.iter().zip(ranges).enumerate() {
        let diff = p - a;
        let dist = diff.norm().max(1e-9);
        let u = diff / dist;
        j[(i, 0)] = u.x;
        j[(i, 1)] = u.y;
        j[(i, 2)] = u.z;
        r.push(dist - d);
    }
    (j, r)
}

fn cost(anchors: &[Vec3], ranges: &[f64], p: &Vec3) -> f64 {
    anchors.iter().zip(ranges).map(|(a, d)| ((p - a).norm() - d).powi(2)).sum()
}

/// (J^T J) at position p.
fn normal_matrix(anchors: &[Vec3], p: &Vec3) -> Mat3 {
    let mut m = Mat3::zeros();
    for a in anchors {
        let u = (p - a).normalize();
        m += u * u.transpose();
    }
    m
}

/// GDOP of anchors seen from p: sqrt(trace((J^T J)^-1)); infinite when singular.
pub fn gdop(anchors: &[Vec3], p: &Vec3) -> f64 {
    normal_matrix(anchors, p).try_inverse().map_or(f64::INFINITY, |inv| inv.trace().max(0.0).sqrt())
}

/// Levenberg-Marquardt from `init`; `None` with fewer than `min_anchors` or on divergence.
pub fn solve(anchors: &[Vec3], ranges: &[f64], init: Vec3, cfg: &MultilaterationConfig) -> Option<Fix> {
    if anchors.len() < cfg.min_anchors.max(3) || anchors.len() != ranges.len() {
        return None;
    }
    let mut p = init;
    let mut c = cost(anchors, ranges, &p);
    let mut lambda = 1e-3;
    let mut iterations = 0;
    for it in 0..cfg.max_iterations {
        iterations = it + 1;
        let (j, r) = jacobian_and_residuals(anchors, ranges, &p);
        let jt = j.transpose();
        let jtj = &jt * &j;
        let g = &jt * DMatrix::from_column_slice(r.len(), 1, &r);
        let mut step_taken = false;
        let mut step_len = 0.0;
        for _ in 0..20 {
            // (J^T J + lambda diag(J^T J)) delta = -J^T r
            let mut a = jtj.clone();
            for k in 0..3 {
                a[(k, k)] += lambda * jtj[(k, k)].max(1e-12);
            }
            let Some(delta) = a.lu().solve(&(-&g)) else { break };
            let cand = p + Vec3::new(delta[0], delta[1], delta[2]);
            let c_new = cost(anchors, ranges, &cand);
            if c_new.is_finite() && c_new <= c {
                step_len = (cand - p).norm();
                p = cand;
                c = c_new;
                lambda = (lambda / 3.0).max(1e-12);
                step_taken = true;
                break;
            }
            lambda *= 4.0;
        }
        if !step_taken || step_len < cfg.step_tolerance_m {
            break;
        }
    }
    if !p.iter().all(|v| v.is_finite()) {
        return None;
    }
    let n = anchors.len();
    let rms = (c / n as f64).sqrt();
    let dof = n.saturating_sub(3).max(1) as f64;
    let sigma2 = (c / dof).max(cfg.sigma_range_floor_m.powi(2));
    let inv = normal_matrix(anchors, &p).try_inverse()?;
    Some(Fix { pos_m: p, cov_m2: inv * sigma2, gdop: inv.trace().max(0.0).sqrt(), rms_residual_m: rms, n_anchors: n, iterations })
}

/// Initial guesses used when there is no previous fix: the anchors' centroid and points
/// off it along the normal of the anchors' best-fit plane (on both sides, so that the mirror
/// solution of a near-planar layout is tried too).
pub fn initial_guesses(anchors: &[Vec3]) -> Vec<Vec3> {
    let n = anchors.len().max(1) as f64;
    let c = anchors.iter().sum::<Vec3>() / n;
    let mut scatter = Mat3::zeros();
    for a in anchors {
        scatter += (a - c) * (a - c).transpose();
    }
    let eig = SymmetricEigen::new(scatter);
    let k = eig.eigenvalues.imin();
    let normal: Vec3 = eig.eigenvectors.column(k).into();
    let spread = (eig.eigenvalues.max() / n).sqrt().max(1.0);
    let mut out = vec![c];
    for s in [0.2, 0.5, 1.0] {
        out.push(c + normal * spread * s);
        out.push(c - normal * spread * s);
    }
    out
}

/// A fix started from the previous fix when that converges with an RMS residual below
/// `accept_rms_m` (continuity keeps a near-planar layout from flipping to its mirror
/// solution); otherwise the lowest-cost fix over [`initial_guesses`].
pub fn multilaterate(anchors: &[Vec3], ranges: &[f64], previous: Option<Vec3>, cfg: &MultilaterationConfig) -> Option<Fix> {
    if let Some(fix) = previous.and_then(|p0| solve(anchors, ranges, p0, cfg)) {
        if fix.rms_residual_m < cfg.accept_rms_m {
            return Some(fix);
        }
    }
    initial_guesses(anchors)
        .into_iter()
        .filter_map(|p0| solve(anchors, ranges, p0, cfg))
        .min_by(|a, b| a.rms_residual_m.total_cmp(&b.rms_residual_m))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square_layout() -> Vec<Vec3> {
        vec![Vec3::new(0.0, 0.0, 0.0), Vec3::new(10.0, 0.0, 1.0), Vec3::new(0.0, 10.0, 2.0), Vec3::new(10.0, 10.0, 5.0), Vec3::new(5.0, 5.0, 8.0)]
    }

    #[test]
    fn exact_ranges_give_the_exact_fix() {
        let anchors = square_layout();
        let truth = Vec3::new(3.0, 4.0, 2.5);
        let ranges: Vec<f64> = anchors.iter().map(|a| (truth - a).norm()).collect();
        let fix = multilaterate(&anchors, &ranges, None, &MultilaterationConfig::default()).unwrap();
        assert!((fix.pos_m - truth).norm() < 1e-6, "{}", fix.pos_m);
        assert!(fix.rms_residual_m < 1e-6);
        assert!(solve(&anchors[..3], &ranges[..3], truth, &MultilaterationConfig::default()).is_none());
    }

    #[test]
    fn gdop_of_a_known_layout() {
        // six anchors on the axes around the origin: J^T J = 2 I, GDOP = sqrt(3 / 2)
        let anchors = vec![Vec3::x(), -Vec3::x(), Vec3::y(), -Vec3::y(), Vec3::z(), -Vec3::z()];
        assert!((gdop(&anchors, &Vec3::zeros()) - 1.5f64.sqrt()).abs() < 1e-12);
        // four coplanar anchors seen from inside their plane: unobservable vertical
        let flat = vec![Vec3::new(1.0, 0.0, 0.0), Vec3::new(-1.0, 0.0, 0.0), Vec3::new(0.0, 1.0, 0.0), Vec3::new(0.0, -1.0, 0.0)];
        assert!(gdop(&flat, &Vec3::zeros()).is_infinite() || gdop(&flat, &Vec3::zeros()) > 1e6);
    }

    #[test]
    fn covariance_matches_monte_carlo() {
        let anchors = square_layout();
        let truth = Vec3::new(3.0, 4.0, 2.5);
        let sigma = 0.05;
        // deterministic pseudo-noise (no rand in this crate): a fixed sequence
        let mut state = 12345u64;
        let mut gauss = || {
            let mut s = 0.0;
            for _ in 0..12 {
                state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                s += (state >> 11) as f64 / (1u64 << 53) as f64;
            }
            s - 6.0
        };
        let cfg = MultilaterationConfig { sigma_range_floor_m: sigma, ..Default::default() };
        let mut scatter = Mat3::zeros();
        let n = 2000;
        for _ in 0..n {
            let ranges: Vec<f64> = anchors.iter().map(|a| (truth - a).norm() + sigma * gauss()).collect();
            let fix = solve(&anchors, &ranges, truth, &cfg).unwrap();
            let e = fix.pos_m - truth;
            scatter += e * e.transpose();
        }
        let empirical = scatter / n as f64;
        let analytic = normal_matrix(&anchors, &truth).try_inverse().unwrap() * sigma * sigma;
        for i in 0..3 {
            let ratio = empirical[(i, i)] / analytic[(i, i)];
            assert!((0.85..1.15).contains(&ratio), "axis {i}: ratio {ratio}");
        }
    }
}
