//! The acceleration bias optimization (paper, IMU preprocessing): the corrected acceleration
//! a(t) + a0 + a1 (t - t0) is chosen to minimize |v_final|^2 + |x_final - x_ref|^2 under the
//! same explicit Euler integration as [`crate::imu::strapdown`]. Per axis both terms are
//! linear in (a0, a1), so the minimizer solves a 2x2 system (with zero residual).

use aoifusion_core::Vec3;

use crate::PreprocessError;

/// Fitted bias model, local frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AccelBiasFit {
    /// Constant correction, m/s^2.
    pub a0_mps2: Vec3,
    /// Linear-in-time correction, m/s^3.
    pub a1_mps3: Vec3,
    /// Reference start time t0, s.
    pub t0_s: f64,
}

impl AccelBiasFit {
    /// Corrected acceleration at time t, m/s^2.
    pub fn apply(&self, t_s: f64, acc_mps2: Vec3) -> Vec3 {
        acc_mps2 + self.a0_mps2 + self.a1_mps3 * (t_s - self.t0_s)
    }
}

/// Final velocity and position of explicit Euler integration of `acc` from `v0`, `x0`.
#[cfg(test)]
fn euler_final(t_s: &[f64], acc: impl Fn(usize) -> Vec3, v0: Vec3, x0: Vec3) -> (Vec3, Vec3) {
    let (mut v, mut x) = (v0, x0);
    for k in 0..t_s.len().saturating_sub(1) {
        let dt = t_s[k + 1] - t_s[k];
        x += v * dt;
        v += acc(k) * dt;
    }
    (v, x)
}

/// Fits a0, a1 over samples `t_s`, `acc_n_mps2` (local frame) that start at rest at `x0_m`
/// (v = 0) and should end at rest at `x_ref_m`: the paper's form.
pub fn optimize_accel_bias(
    t_s: &[f64],
    acc_n_mps2: &[Vec3],
    x0_m: Vec3,
    x_ref_m: Vec3,
) -> Result<AccelBiasFit, PreprocessError> {
    let last = t_s.len().saturating_sub(1);
    optimize_accel_bias_displacement(t_s, acc_n_mps2, &[0], &[last], x_ref_m - x0_m)
}

/// The general form: starts at rest, ends at rest, and the mean position over the samples
/// `late` minus the mean over `early` must equal `displacement_m` (e.g. from UWB fixes,
/// which need not fall on the rests). Minimizes |v_final|^2 + |disp - displacement|^2.
pub fn optimize_accel_bias_displacement(
    t_s: &[f64],
    acc_n_mps2: &[Vec3],
    early: &[usize],
    late: &[usize],
    displacement_m: Vec3,
) -> Result<AccelBiasFit, PreprocessError> {
    if t_s.len() < 3 || t_s.len() != acc_n_mps2.len() {
        return Err(PreprocessError::InvalidParameter(
            "the bias optimization needs at least 3 samples with one acceleration each".into(),
        ));
    }
    if early.is_empty() || late.is_empty() || early.iter().chain(late).any(|&i| i >= t_s.len()) {
        return Err(PreprocessError::InvalidParameter(
            "the bias optimization needs sample indices inside the window".into(),
        ));
    }
    let t0 = t_s[0];
    let base = euler_path(t_s, |k| acc_n_mps2[k]);
    let one = euler_path(t_s, |_| Vec3::repeat(1.0));
    let lin = euler_path(t_s, |k| Vec3::repeat(t_s[k] - t0));
    let disp = |path: &(Vec<Vec3>, Vec3)| mean_at(&path.0, late) - mean_at(&path.0, early);
    let (vb, xb) = (base.1, disp(&base));
    let (v1, x1) = (one.1, disp(&one));
    let (v2, x2) = (lin.1, disp(&lin));
    // per axis: [v1 v2; x1 x2] [a0; a1] = [-vb; displacement - xb]
    let mut a0 = Vec3::zeros();
    let mut a1 = Vec3::zeros();
    for i in 0..3 {
        let det = v1[i] * x2[i] - v2[i] * x1[i];
        if det.abs() < 1e-12 {
            return Err(PreprocessError::Singular(
                "the acceleration bias optimization",
            ));
        }
        let (r1, r2) = (-vb[i], displacement_m[i] - xb[i]);
        a0[i] = (r1 * x2[i] - v2[i] * r2) / det;
        a1[i] = (v1[i] * r2 - x1[i] * r1) / det;
    }
    Ok(AccelBiasFit {
        a0_mps2: a0,
        a1_mps3: a1,
        t0_s: t0,
    })
}

/// Positions at every sample (from 0, at rest) and the final velocity of explicit Euler
/// integration.
fn euler_path(t_s: &[f64], acc: impl Fn(usize) -> Vec3) -> (Vec<Vec3>, Vec3) {
    let (mut v, mut x) = (Vec3::zeros(), Vec3::zeros());
    let mut xs = Vec::with_capacity(t_s.len());
    xs.push(x);
    for k in 0..t_s.len() - 1 {
        let dt = t_s[k + 1] - t_s[k];
        x += v * dt;
        v += acc(k) * dt;
        xs.push(x);
    }
    (xs, v)
}

fn mean_at(xs: &[Vec3], idx: &[usize]) -> Vec3 {
    idx.iter().map(|&i| xs[i]).sum::<Vec3>() / idx.len() as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recovers_a_planted_linear_bias() {
        // true motion: raised-cosine velocity bump from rest to rest, 60 m along x in 20 s
        let n = 8001;
        let t: Vec<f64> = (0..n).map(|k| k as f64 * 20.0 / (n - 1) as f64).collect();
        let acc_true: Vec<Vec3> = t
            .iter()
            .map(|&t| {
                Vec3::new(
                    3.0 * std::f64::consts::PI / 20.0
                        * 2.0
                        * (2.0 * std::f64::consts::PI * t / 20.0).sin()
                        / 2.0,
                    0.0,
                    0.0,
                )
            })
            .collect();
        let (v_end, x_end) = euler_final(&t, |k| acc_true[k], Vec3::zeros(), Vec3::zeros());
        let (a0, a1) = (
            Vec3::new(0.03, -0.02, 0.01),
            Vec3::new(-0.001, 0.0005, 0.002),
        );
        let measured: Vec<Vec3> = t
            .iter()
            .zip(&acc_true)
            .map(|(&t, a)| a - a0 - a1 * t)
            .collect();
        // reference end = where the true (Euler) integration ends
        let fit = optimize_accel_bias(&t, &measured, Vec3::zeros(), x_end).unwrap();
        assert!((fit.a0_mps2 - a0).norm() < 1e-9, "{}", fit.a0_mps2);
        assert!((fit.a1_mps3 - a1).norm() < 1e-10, "{}", fit.a1_mps3);
        let (v, x) = euler_final(
            &t,
            |k| fit.apply(t[k], measured[k]),
            Vec3::zeros(),
            Vec3::zeros(),
        );
        assert!((v - v_end).norm() < 1e-9 && (x - x_end).norm() < 1e-8);
        // the displacement form with a mid-window pair of samples recovers it too
        let (_, x_mid) = euler_final(&t[..=6000], |k| acc_true[k], Vec3::zeros(), Vec3::zeros());
        let (_, x_q) = euler_final(&t[..=2000], |k| acc_true[k], Vec3::zeros(), Vec3::zeros());
        let fit =
            optimize_accel_bias_displacement(&t, &measured, &[2000], &[6000], x_mid - x_q).unwrap();
        assert!((fit.a0_mps2 - a0).norm() < 1e-8 && (fit.a1_mps3 - a1).norm() < 1e-9);
    }
}
