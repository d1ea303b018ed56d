//! LC-AKF (paper, "Loose-coupled UWB-IMU Fusion Using Kalman Filter"): a 9-state
//! constant-acceleration Kalman filter x = [p, v, a] fed with the multilaterated UWB position
//! and the gravity-compensated IMU acceleration. The measurement noise of each sensor adapts
//! to the windowed innovation covariance, R_k = C_hat - H P_{k|k-1} H^T, and the UWB part is
//! scaled by alpha(GDOP)^2.

use std::collections::VecDeque;

use aoifusion_core::Vec3;
use aoifusion_preprocess::TimeGrid;
use nalgebra::{SMatrix, SVector};

use crate::multilateration::Fix;
use crate::range_filter::axis_sigmas;
use crate::{Estimate, EstimateError};

type Mat9 = SMatrix<f64, 9, 9>;
type Vec9 = SVector<f64, 9>;
type Mat39 = SMatrix<f64, 3, 9>;
type M3 = SMatrix<f64, 3, 3>;

/// LC-AKF parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LcAkfConfig {
    /// Jerk process-noise sigma in Q = G Q0 G^T, m/s^3 (default 2.0).
    pub sigma_jerk_mps3: f64,
    /// Innovation window N for the adaptive R (default 20).
    pub window: usize,
    /// Initial UWB position noise sigma, m (default 2.0), used until N innovations exist.
    pub sigma_uwb0_m: f64,
    /// Initial acceleration noise sigma, m/s^2 (default 0.05).
    pub sigma_acc0_mps2: f64,
    /// Floor on the adapted UWB variance per axis, m^2 (default 0.01).
    pub var_uwb_floor_m2: f64,
    /// Floor on the adapted acceleration variance per axis, (m/s^2)^2 (default 2.5e-3: the
    /// residual accelerometer bias after calibration is a few 0.01 m/s^2, and a tighter floor
    /// makes the filter overconfident during UWB outages).
    pub var_acc_floor: f64,
    /// Cap on the adapted (unscaled) UWB variance per axis, m^2 (default 25).
    pub var_uwb_cap_m2: f64,
    /// Cap on the adapted acceleration variance per axis, (m/s^2)^2 (default 1).
    pub var_acc_cap: f64,
    /// GDOP above which the UWB noise is inflated: alpha(g) = clamp(g / gdop_ref, 1, 10)
    /// (default 10, a typical GDOP of the default scenario's four-anchor fixes).
    pub gdop_ref: f64,
}

impl Default for LcAkfConfig {
    fn default() -> Self {
        Self {
            sigma_jerk_mps3: 2.0,
            window: 20,
            sigma_uwb0_m: 2.0,
            sigma_acc0_mps2: 0.05,
            var_uwb_floor_m2: 0.01,
            var_acc_floor: 2.5e-3,
            var_uwb_cap_m2: 25.0,
            var_acc_cap: 1.0,
            gdop_ref: 10.0,
        }
    }
}

/// Largest GDOP scaling factor.
pub const GDOP_SCALE_MAX: f64 = 10.0;

/// GDOP scaling factor alpha(g) = clamp(g / g_ref, 1, GDOP_SCALE_MAX).
pub fn gdop_scale(gdop: f64, gdop_ref: f64) -> f64 {
    if gdop.is_finite() {
        (gdop / gdop_ref).clamp(1.0, GDOP_SCALE_MAX)
    } else {
        GDOP_SCALE_MAX
    }
}

/// F for the constant-acceleration model with step dt.
pub fn transition(dt: f64) -> Mat9 {
    let mut f = Mat9::identity();
    for i in 0..3 {
        f[(i, 3 + i)] = dt;
        f[(i, 6 + i)] = dt * dt / 2.0;
        f[(3 + i, 6 + i)] = dt;
    }
    f
}

/// Q = G Q0 G^T with G = [dt^3/6, dt^2/2, dt] per axis and Q0 = sigma_jerk^2 I.
pub fn process_noise(dt: f64, sigma_jerk: f64) -> Mat9 {
    let g = [dt.powi(3) / 6.0, dt * dt / 2.0, dt];
    let mut q = Mat9::zeros();
    for ax in 0..3 {
        for (r, gr) in g.iter().enumerate() {
            for (c, gc) in g.iter().enumerate() {
                q[(3 * r + ax, 3 * c + ax)] = gr * gc * sigma_jerk * sigma_jerk;
            }
        }
    }
    q
}

/// Measurement matrix selecting a 3-block (0 = position, 2 = acceleration).
fn selector(block: usize) -> Mat39 {
    let mut h = Mat39::zeros();
    for i in 0..3 {
        h[(i, 3 * block + i)] = 1.0;
    }
    h
}

/// Adaptive measurement noise from a window of innovations.
///
/// Innovations are stored divided by the GDOP scale alpha of their update, so that the
/// window estimates the unscaled R (the scaling is applied once, at the update).
struct AdaptiveR {
    innovations: VecDeque<Vec3>,
    window: usize,
    r0: M3,
    floor: f64,
    cap: f64,
}

impl AdaptiveR {
    fn new(window: usize, sigma0: f64, floor: f64, cap: f64) -> Self {
        Self {
            innovations: VecDeque::new(),
            window,
            r0: M3::identity() * sigma0 * sigma0,
            floor,
            cap,
        }
    }

    /// R_k = C_hat - H P H^T (unscaled), kept positive definite by flooring its diagonal and
    /// bounded by `cap` so that a burst of large innovations cannot switch the sensor off.
    fn current(&self, hph_unscaled: &M3) -> M3 {
        if self.innovations.len() < self.window.max(2) {
            return self.r0;
        }
        let n = self.innovations.len() as f64;
        // C_hat = 1/(N-1) sum y y^T
        let c: M3 = self
            .innovations
            .iter()
            .map(|y| y * y.transpose())
            .sum::<M3>()
            / (n - 1.0);
        let r = c - hph_unscaled;
        let clamp = |v: f64| v.max(self.floor).min(self.cap);
        M3::from_diagonal(&Vec3::new(
            clamp(r[(0, 0)]),
            clamp(r[(1, 1)]),
            clamp(r[(2, 2)]),
        ))
    }

    fn push(&mut self, y_unscaled: Vec3) {
        self.innovations.push_back(y_unscaled);
        while self.innovations.len() > self.window {
            self.innovations.pop_front();
        }
    }
}

/// The filter state.
struct Kf {
    x: Vec9,
    p: Mat9,
}

impl Kf {
    /// x = F x, P = F P F^T + Q.
    fn predict(&mut self, f: &Mat9, q: &Mat9) {
        self.x = f * self.x;
        self.p = f * self.p * f.transpose() + q;
    }

    /// Update with z = H x + v; R from `adaptive`, scaled by `scale^2` (the GDOP factor).
    fn update(&mut self, h: &Mat39, z: Vec3, adaptive: &mut AdaptiveR, scale: f64) {
        let hph: M3 = h * self.p * h.transpose();
        let r = adaptive.current(&(hph / (scale * scale))) * (scale * scale);
        // y = z - H x, S = H P H^T + R, K = P H^T S^-1
        let y = z - h * self.x;
        let s = hph + r;
        let Some(s_inv) = s.try_inverse() else { return };
        let k = self.p * h.transpose() * s_inv;
        self.x += k * y;
        // Joseph form keeps P symmetric and positive definite: (I-KH) P (I-KH)^T + K R K^T
        let ikh = Mat9::identity() - k * h;
        self.p = ikh * self.p * ikh.transpose() + k * r * k.transpose();
        adaptive.push(y / scale);
    }
}

/// Runs LC-AKF over the grid with the UWB-only fixes (one per step, `None` without fix).
pub fn lc_akf(
    grid: &TimeGrid,
    fixes: &[Option<Fix>],
    cfg: &LcAkfConfig,
) -> Result<Estimate, EstimateError> {
    let imu = grid.imu.as_ref().ok_or(EstimateError::MissingInput {
        method: "lc-akf",
        what: "an IMU",
    })?;
    if cfg.window < 2 {
        return Err(EstimateError::InvalidParameter(format!(
            "lc-akf window {} must be >= 2",
            cfg.window
        )));
    }
    let f = transition(grid.dt_s);
    let q = process_noise(grid.dt_s, cfg.sigma_jerk_mps3);
    let (h_pos, h_acc) = (selector(0), selector(2));
    let mut r_uwb = AdaptiveR::new(
        cfg.window,
        cfg.sigma_uwb0_m,
        cfg.var_uwb_floor_m2,
        cfg.var_uwb_cap_m2,
    );
    let mut r_acc = AdaptiveR::new(
        cfg.window,
        cfg.sigma_acc0_mps2,
        cfg.var_acc_floor,
        cfg.var_acc_cap,
    );
    let mut kf: Option<Kf> = None;
    let mut pos = Vec::with_capacity(grid.len());
    let mut sigma = Vec::with_capacity(grid.len());
    for k in 0..grid.len() {
        match kf.as_mut() {
            None => {
                // initialize at the first fix: p = fix, v = 0, a = IMU acceleration
                if let Some(fix) = &fixes[k] {
                    let mut x = Vec9::zeros();
                    x.fixed_rows_mut::<3>(0).copy_from(&fix.pos_m);
                    x.fixed_rows_mut::<3>(6).copy_from(&imu[k].acc_n_mps2);
                    let mut p = Mat9::identity();
                    p.fixed_view_mut::<3, 3>(0, 0)
                        .copy_from(&(fix.cov_m2 + M3::identity() * 0.01));
                    // the node may already move at the first fix: a wide velocity prior (10 m/s)
                    p.fixed_view_mut::<3, 3>(3, 3)
                        .copy_from(&(M3::identity() * 100.0));
                    kf = Some(Kf { x, p });
                }
            }
            Some(state) => {
                state.predict(&f, &q);
                state.update(&h_acc, imu[k].acc_n_mps2, &mut r_acc, 1.0);
                if let Some(fix) = &fixes[k] {
                    state.update(
                        &h_pos,
                        fix.pos_m,
                        &mut r_uwb,
                        gdop_scale(fix.gdop, cfg.gdop_ref),
                    );
                }
            }
        }
        pos.push(kf.as_ref().map(|s| Vec3::new(s.x[0], s.x[1], s.x[2])));
        sigma.push(
            kf.as_ref()
                .map(|s| axis_sigmas(&s.p.fixed_view::<3, 3>(0, 0).into_owned())),
        );
    }
    let covered = pos.iter().map(Option::is_some).collect();
    Ok(Estimate {
        method: "lc-akf".into(),
        pos_m: pos,
        covered,
        attitude: Vec::new(),
        pos_sigma_m: sigma,
        spread_m: Vec::new(),
        info: Default::default(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use aoifusion_preprocess::grid::ImuStep;

    /// A grid with `n` steps and no ranges, used to drive the filter by hand.
    fn empty_grid(n: usize, dt: f64) -> TimeGrid {
        TimeGrid {
            dt_s: dt,
            t_s: (0..n).map(|k| k as f64 * dt).collect(),
            anchor_ids: vec![],
            anchor_pos_m: vec![],
            range_m: vec![vec![]; n],
            mask: vec![vec![]; n],
            aoi_steps: vec![vec![]; n],
            held_range_m: vec![vec![]; n],
            imu: None,
            merged_ranges: 0,
        }
    }

    #[test]
    fn tracks_a_noiseless_constant_acceleration_path() {
        let (n, dt) = (400, 0.05);
        let (p0, v0, a) = (
            Vec3::new(1.0, -2.0, 3.0),
            Vec3::new(2.0, 0.5, -1.0),
            Vec3::new(0.3, -0.2, 0.1),
        );
        let truth = |t: f64| p0 + v0 * t + a * (t * t / 2.0);
        let mut grid = empty_grid(n, dt);
        grid.imu = Some(vec![
            ImuStep {
                acc_n_mps2: a,
                accel_b_mps2: Vec3::zeros(),
                gyro_b_radps: Vec3::zeros(),
                samples: 1
            };
            n
        ]);
        let fixes: Vec<Option<Fix>> = (0..n)
            .map(|k| {
                Some(Fix {
                    pos_m: truth(k as f64 * dt),
                    cov_m2: M3::identity() * 0.01,
                    gdop: 1.0,
                    rms_residual_m: 0.0,
                    n_anchors: 4,
                    iterations: 1,
                })
            })
            .collect();
        let est = lc_akf(&grid, &fixes, &LcAkfConfig::default()).unwrap();
        let last = est.pos_m[n - 1].unwrap();
        let err = (last - truth((n - 1) as f64 * dt)).norm();
        assert!(err < 1e-3, "final error {err}");
        // and it bridges a 2 s gap with the accelerations alone
        let gap: Vec<Option<Fix>> = fixes
            .iter()
            .enumerate()
            .map(|(k, f)| if (300..340).contains(&k) { None } else { *f })
            .collect();
        let est = lc_akf(&grid, &gap, &LcAkfConfig::default()).unwrap();
        let err = (est.pos_m[339].unwrap() - truth(339.0 * dt)).norm();
        assert!(err < 1e-2, "error after the gap {err}");
    }

    #[test]
    fn refuses_without_imu() {
        let grid = empty_grid(3, 0.05);
        assert!(matches!(
            lc_akf(&grid, &[None, None, None], &LcAkfConfig::default()),
            Err(EstimateError::MissingInput { .. })
        ));
    }

    #[test]
    fn q_is_symmetric_and_matches_the_white_jerk_model_on_position() {
        let q = process_noise(0.1, 2.0);
        assert!((q - q.transpose()).norm() < 1e-15);
        assert!((q[(0, 0)] - (0.1f64.powi(3) / 6.0).powi(2) * 4.0).abs() < 1e-15);
    }
}
