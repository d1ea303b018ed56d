//! Multilateration as nonlinear least squares (paper, "UWB Ranging and Localization"):
//! p = argmin sum_i (|p - a_i| - d_i)^2, solved by Levenberg-Marquardt, with the geometric
//! dilution of precision and the covariance of the fix.

use aoifusion_core::{Mat3, Vec3};
use nalgebra::{DMatrix, DVector, SymmetricEigen};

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
        Self {
            max_iterations: 50,
            step_tolerance_m: 1e-6,
            min_anchors: 4,
            sigma_range_floor_m: 0.05,
            accept_rms_m: 1.0,
        }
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

impl Fix {
    /// The fix's standard deviation per axis, m.
    pub fn sigma_m(&self) -> Vec3 {
        crate::range_filter::axis_sigmas(&self.cov_m2)
    }
}

/// A height prior (z - z0) / sigma_z written in range units: the residual row is
/// (z - z0) * sigma_r / sigma_z.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct ZPrior {
    pub z0_m: f64,
    pub sigma_r_m: f64,
    pub sigma_z_m: f64,
}

/// Weighted cost sum_i w_i (|p - a_i| - d_i)^2, plus the squared prior row.
fn cost(anchors: &[Vec3], ranges: &[f64], weights: &[f64], prior: Option<ZPrior>, p: &Vec3) -> f64 {
    let mut c: f64 = anchors
        .iter()
        .zip(ranges)
        .zip(weights)
        .map(|((a, d), w)| w * ((p - a).norm() - d).powi(2))
        .sum();
    if let Some(z) = prior {
        c += ((p.z - z.z0_m) * z.sigma_r_m / z.sigma_z_m).powi(2);
    }
    c
}

/// Levenberg-Marquardt on the weighted range problem (and optional height prior) from
/// `init`: (J^T J + lambda diag(J^T J)) delta = -J^T r with rows sqrt(w_i) times the unit
/// line-of-sight vector. Returns the position, its cost and the iterations taken; shared by
/// the plain solver (unit weights) and each reweighting pass of the robust one.
pub(crate) fn levenberg_marquardt(
    anchors: &[Vec3],
    ranges: &[f64],
    weights: &[f64],
    prior: Option<ZPrior>,
    init: Vec3,
    max_iterations: usize,
    step_tolerance_m: f64,
) -> (Vec3, f64, usize) {
    let n = anchors.len();
    let mut p = init;
    let mut lambda = 1e-3;
    let mut c = cost(anchors, ranges, weights, prior, &p);
    let mut iterations = 0;
    for _ in 0..max_iterations {
        iterations += 1;
        let rows = n + usize::from(prior.is_some());
        let mut j = DMatrix::zeros(rows, 3);
        let mut r = DVector::zeros(rows);
        for i in 0..n {
            let diff = p - anchors[i];
            let dist = diff.norm().max(1e-9);
            let sw = weights[i].sqrt();
            for k in 0..3 {
                j[(i, k)] = sw * diff[k] / dist;
            }
            r[i] = sw * (dist - ranges[i]);
        }
        if let Some(z) = prior {
            j[(n, 2)] = z.sigma_r_m / z.sigma_z_m;
            r[n] = (p.z - z.z0_m) * z.sigma_r_m / z.sigma_z_m;
        }
        let jtj = j.transpose() * &j;
        let g = j.transpose() * &r;
        let mut stepped = None;
        for _ in 0..20 {
            let mut a = jtj.clone();
            for k in 0..3 {
                a[(k, k)] += lambda * jtj[(k, k)].max(1e-12);
            }
            let Some(delta) = a.lu().solve(&(-&g)) else {
                break;
            };
            let cand = p + Vec3::new(delta[0], delta[1], delta[2]);
            let c_new = cost(anchors, ranges, weights, prior, &cand);
            if c_new.is_finite() && c_new <= c {
                stepped = Some((cand - p).norm());
                p = cand;
                c = c_new;
                lambda = (lambda / 3.0).max(1e-12);
                break;
            }
            lambda *= 4.0;
        }
        match stepped {
            Some(len) if len >= step_tolerance_m => {}
            _ => break,
        }
    }
    (p, c, iterations)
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
    normal_matrix(anchors, p)
        .try_inverse()
        .map_or(f64::INFINITY, |inv| inv.trace().max(0.0).sqrt())
}

/// Levenberg-Marquardt from `init`; `None` with fewer than `min_anchors` or on divergence.
pub fn solve(
    anchors: &[Vec3],
    ranges: &[f64],
    init: Vec3,
    cfg: &MultilaterationConfig,
) -> Option<Fix> {
    if anchors.len() < cfg.min_anchors.max(3) || anchors.len() != ranges.len() {
        return None;
    }
    let weights = vec![1.0; anchors.len()];
    let (p, c, iterations) = levenberg_marquardt(
        anchors,
        ranges,
        &weights,
        None,
        init,
        cfg.max_iterations,
        cfg.step_tolerance_m,
    );
    if !p.iter().all(|v| v.is_finite()) {
        return None;
    }
    let n = anchors.len();
    let rms = (c / n as f64).sqrt();
    let dof = n.saturating_sub(3).max(1) as f64;
    let sigma2 = (c / dof).max(cfg.sigma_range_floor_m.powi(2));
    let inv = normal_matrix(anchors, &p).try_inverse()?;
    Some(Fix {
        pos_m: p,
        cov_m2: inv * sigma2,
        gdop: inv.trace().max(0.0).sqrt(),
        rms_residual_m: rms,
        n_anchors: n,
        iterations,
    })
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
pub fn multilaterate(
    anchors: &[Vec3],
    ranges: &[f64],
    previous: Option<Vec3>,
    cfg: &MultilaterationConfig,
) -> Option<Fix> {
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
        vec![
            Vec3::new(0.0, 0.0, 0.0),
            Vec3::new(10.0, 0.0, 1.0),
            Vec3::new(0.0, 10.0, 2.0),
            Vec3::new(10.0, 10.0, 5.0),
            Vec3::new(5.0, 5.0, 8.0),
        ]
    }

    #[test]
    fn exact_ranges_give_the_exact_fix() {
        let anchors = square_layout();
        let truth = Vec3::new(3.0, 4.0, 2.5);
        let ranges: Vec<f64> = anchors.iter().map(|a| (truth - a).norm()).collect();
        let fix =
            multilaterate(&anchors, &ranges, None, &MultilaterationConfig::default()).unwrap();
        assert!((fix.pos_m - truth).norm() < 1e-6, "{}", fix.pos_m);
        assert!(fix.rms_residual_m < 1e-6);
        assert!(solve(
            &anchors[..3],
            &ranges[..3],
            truth,
            &MultilaterationConfig::default()
        )
        .is_none());
    }

    #[test]
    fn gdop_of_a_known_layout() {
        // six anchors on the axes around the origin: J^T J = 2 I, GDOP = sqrt(3 / 2)
        let anchors = vec![
            Vec3::x(),
            -Vec3::x(),
            Vec3::y(),
            -Vec3::y(),
            Vec3::z(),
            -Vec3::z(),
        ];
        assert!((gdop(&anchors, &Vec3::zeros()) - 1.5f64.sqrt()).abs() < 1e-12);
        // four coplanar anchors seen from inside their plane: unobservable vertical
        let flat = vec![
            Vec3::new(1.0, 0.0, 0.0),
            Vec3::new(-1.0, 0.0, 0.0),
            Vec3::new(0.0, 1.0, 0.0),
            Vec3::new(0.0, -1.0, 0.0),
        ];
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
                state = state
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                s += (state >> 11) as f64 / (1u64 << 53) as f64;
            }
            s - 6.0
        };
        let cfg = MultilaterationConfig {
            sigma_range_floor_m: sigma,
            ..Default::default()
        };
        let mut scatter = Mat3::zeros();
        let n = 2000;
        for _ in 0..n {
            let ranges: Vec<f64> = anchors
                .iter()
                .map(|a| (truth - a).norm() + sigma * gauss())
                .collect();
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
