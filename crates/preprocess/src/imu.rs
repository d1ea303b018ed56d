//! IMU calibration and strapdown (paper, "IMU Calibration and Preprocessing"): static biases
//! from a rest period, initial attitude by gravity alignment, orientation by gyro
//! integration, rotation to the local frame, gravity removal, explicit Euler integration.

use aoifusion_core::units::GRAVITY_MPS2;
use aoifusion_core::{ImuSample, Mat3, Vec3};
use nalgebra::Rotation3;

use crate::PreprocessError;

/// How rest periods are detected.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RestDetector {
    /// Window length, s (default 0.5).
    pub window_s: f64,
    /// A window is static when its mean specific force is within this of the first window's,
    /// m/s^2 (default 0.05).
    pub max_accel_shift_mps2: f64,
    /// ... and its mean angular rate within this of the first window's, rad/s (default 0.01).
    pub max_gyro_shift_radps: f64,
    /// Minimum rest duration, s (default 1.0).
    pub min_rest_s: f64,
}

impl Default for RestDetector {
    fn default() -> Self {
        Self {
            window_s: 0.5,
            max_accel_shift_mps2: 0.05,
            max_gyro_shift_radps: 0.01,
            min_rest_s: 1.0,
        }
    }
}

impl RestDetector {
    /// Number of leading samples of `imu` that are at rest (0 if shorter than `min_rest_s`).
    pub fn leading_rest(&self, imu: &[ImuSample]) -> usize {
        let windows = self.windows(imu.iter());
        self.rest_len(imu, &windows)
    }

    /// Number of trailing samples of `imu` that are at rest (0 if shorter than `min_rest_s`).
    pub fn trailing_rest(&self, imu: &[ImuSample]) -> usize {
        let rev: Vec<ImuSample> = imu
            .iter()
            .rev()
            .map(|s| ImuSample { t_s: -s.t_s, ..*s })
            .collect();
        let windows = self.windows(rev.iter());
        self.rest_len(&rev, &windows)
    }

    /// Window (end index, mean accel, mean gyro) over samples in time order.
    fn windows<'a>(&self, imu: impl Iterator<Item = &'a ImuSample>) -> Vec<(usize, Vec3, Vec3)> {
        let mut out = Vec::new();
        let (mut a, mut g, mut n, mut t0) = (Vec3::zeros(), Vec3::zeros(), 0usize, None);
        for (i, s) in imu.enumerate() {
            let start = *t0.get_or_insert(s.t_s);
            a += s.accel_b_mps2;
            g += s.gyro_b_radps;
            n += 1;
            if s.t_s - start >= self.window_s {
                out.push((i + 1, a / n as f64, g / n as f64));
                (a, g, n, t0) = (Vec3::zeros(), Vec3::zeros(), 0, None);
            }
        }
        out
    }

    fn rest_len(&self, imu: &[ImuSample], windows: &[(usize, Vec3, Vec3)]) -> usize {
        let Some(&(_, a0, g0)) = windows.first() else {
            return 0;
        };
        let mut end = 0;
        for &(idx, a, g) in windows {
            if (a - a0).norm() > self.max_accel_shift_mps2
                || (g - g0).norm() > self.max_gyro_shift_radps
            {
                break;
            }
            end = idx;
        }
        // the window where the motion starts is excluded, and the last static one too, to keep
        // the rest estimate clear of the first motion
        let end = end.saturating_sub(windows.first().map_or(0, |w| w.0));
        if end == 0 || imu[end - 1].t_s - imu[0].t_s < self.min_rest_s {
            0
        } else {
            end
        }
    }
}

/// Result of the static calibration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuCalibration {
    /// Gyro bias, body frame, rad/s.
    pub gyro_bias_b_radps: Vec3,
    /// Accelerometer bias along gravity, body frame, m/s^2 (horizontal bias is not observable
    /// from one rest and is left to the bias optimization).
    pub accel_bias_b_mps2: Vec3,
    /// Body-to-local rotation at the first sample.
    pub rot_nb0: Mat3,
    /// Samples used for the calibration (the leading rest).
    pub rest_samples: usize,
    /// End of the leading rest, s.
    pub rest_end_s: f64,
}

/// Calibrates from the leading rest: gyro bias = mean rate; roll and pitch from the mean
/// specific force; yaw given (`yaw0_rad`, rad from east towards north); the accelerometer
/// bias along gravity makes |f| = g at rest.
pub fn calibrate(
    imu: &[ImuSample],
    yaw0_rad: f64,
    rest: &RestDetector,
) -> Result<ImuCalibration, PreprocessError> {
    if imu.is_empty() {
        return Err(PreprocessError::Missing("IMU samples"));
    }
    let n = rest.leading_rest(imu);
    if n == 0 {
        return Err(PreprocessError::NoRest {
            which: "start",
            min_s: rest.min_rest_s,
            purpose: "the static IMU calibration",
        });
    }
    let f_mean = imu[..n].iter().map(|s| s.accel_b_mps2).sum::<Vec3>() / n as f64;
    let w_mean = imu[..n].iter().map(|s| s.gyro_b_radps).sum::<Vec3>() / n as f64;
    let rot_nb0 = levelled_attitude(&f_mean, yaw0_rad);
    let accel_bias_b_mps2 = f_mean - f_mean.normalize() * GRAVITY_MPS2;
    Ok(ImuCalibration {
        gyro_bias_b_radps: w_mean,
        accel_bias_b_mps2,
        rot_nb0,
        rest_samples: n,
        rest_end_s: imu[n - 1].t_s,
    })
}

/// How long the in-motion calibration averages the specific force for roll and pitch, s.
pub const IN_MOTION_LEVELLING_S: f64 = 1.0;

/// Calibration of an IMU whose recording starts in motion: the leading rest of
/// [`calibrate`] when there is one, else roll and pitch from the mean specific force over the
/// first [`IN_MOTION_LEVELLING_S`] (the platform's own accelerations average out far better
/// than they vanish) and zero biases, left to the filter to estimate (`rest_samples` 0).
pub fn calibrate_at_rest_or_in_motion(
    imu: &[ImuSample],
    yaw0_rad: f64,
    rest: &RestDetector,
) -> Result<ImuCalibration, PreprocessError> {
    match calibrate(imu, yaw0_rad, rest) {
        Err(PreprocessError::NoRest { .. }) => {}
        done => return done,
    }
    let t0 = imu[0].t_s;
    let n = imu
        .partition_point(|s| s.t_s - t0 < IN_MOTION_LEVELLING_S)
        .max(1);
    let f_mean = imu[..n].iter().map(|s| s.accel_b_mps2).sum::<Vec3>() / n as f64;
    Ok(ImuCalibration {
        gyro_bias_b_radps: Vec3::zeros(),
        accel_bias_b_mps2: Vec3::zeros(),
        rot_nb0: levelled_attitude(&f_mean, yaw0_rad),
        rest_samples: 0,
        rest_end_s: t0,
    })
}

/// Body-to-local rotation with roll and pitch that align the specific force `f_b` with the
/// local vertical, and yaw `yaw_rad`.
fn levelled_attitude(f_b: &Vec3, yaw_rad: f64) -> Mat3 {
    let roll = f_b.y.atan2(f_b.z);
    let pitch = (-f_b.x).atan2((f_b.y * f_b.y + f_b.z * f_b.z).sqrt());
    Rotation3::from_euler_angles(roll, pitch, yaw_rad).into_inner()
}

impl ImuCalibration {
    /// True when the biases came from a rest (else the filter has to estimate them).
    pub fn from_rest(&self) -> bool {
        self.rest_samples > 0
    }
}

/// White-noise densities of an IMU as it runs, vibration included: per 1 s window, the
/// RMS over the axes of each sample's deviation from the centred mean of its
/// [`NOISE_SMOOTHING_SAMPLES`] neighbours (which keeps the platform's own motion out), times
/// sqrt(dt); the median over the windows, so that a rest or a manoeuvre does not decide it.
/// A calibration at rest (motors off) sees a fraction of what the IMU reads in flight.
/// Returns (accelerometer (m/s^2)/sqrt(Hz), gyro (rad/s)/sqrt(Hz)); `None` with less than
/// one window of samples.
pub fn noise_densities_in_motion(imu: &[ImuSample]) -> Option<(f64, f64)> {
    let m = NOISE_SMOOTHING_SAMPLES;
    if imu.len() < 2 * m + 2 {
        return None;
    }
    let dt = (imu[imu.len() - 1].t_s - imu[0].t_s) / (imu.len() - 1) as f64;
    let per_window = ((1.0 / dt).round() as usize).max(2 * m + 2);
    let mut acc = Vec::new();
    let mut gyro = Vec::new();
    for w in imu.chunks_exact(per_window) {
        let (mut sa, mut sg, mut n) = (0.0, 0.0, 0usize);
        for i in m..w.len() - m {
            let around = &w[i - m..=i + m];
            let k = around.len() as f64;
            let mean_a = around.iter().map(|s| s.accel_b_mps2).sum::<Vec3>() / k;
            let mean_g = around.iter().map(|s| s.gyro_b_radps).sum::<Vec3>() / k;
            sa += (w[i].accel_b_mps2 - mean_a).norm_squared() / 3.0;
            sg += (w[i].gyro_b_radps - mean_g).norm_squared() / 3.0;
            n += 1;
        }
        // the deviation from a mean of k samples that include it has variance (1 - 1/k) s^2
        let keep = 1.0 - 1.0 / (2 * m + 1) as f64;
        acc.push((sa / n as f64 / keep * dt).sqrt());
        gyro.push((sg / n as f64 / keep * dt).sqrt());
    }
    if acc.is_empty() {
        return None;
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    Some((median(&mut acc), median(&mut gyro)))
}

/// Neighbours on each side of the mean that [`noise_densities_in_motion`] removes.
pub const NOISE_SMOOTHING_SAMPLES: usize = 5;

/// One strapdown output sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NavSample {
    /// Time, s.
    pub t_s: f64,
    /// Gravity-compensated acceleration, local frame, m/s^2.
    pub acc_n_mps2: Vec3,
    /// Calibrated specific force, body frame, m/s^2.
    pub accel_b_mps2: Vec3,
    /// Calibrated angular rate, body frame, rad/s.
    pub gyro_b_radps: Vec3,
    /// Integrated velocity, local frame, m/s (zero at the first sample).
    pub vel_n_mps: Vec3,
    /// Integrated position, local frame, m (zero at the first sample).
    pub pos_n_m: Vec3,
    /// Body-to-local rotation.
    pub rot_nb: Mat3,
}

/// Strapdown integration: R_{k+1} = R_k Exp(w_k dt), a_n = R f - g, then explicit Euler
/// v_{k+1} = v_k + a_k dt, p_{k+1} = p_k + v_k dt.
pub fn strapdown(imu: &[ImuSample], cal: &ImuCalibration) -> Vec<NavSample> {
    let g_n = Vec3::new(0.0, 0.0, GRAVITY_MPS2);
    let mut rot = cal.rot_nb0;
    let (mut v, mut p) = (Vec3::zeros(), Vec3::zeros());
    let mut out = Vec::with_capacity(imu.len());
    for (k, s) in imu.iter().enumerate() {
        let f_b = s.accel_b_mps2 - cal.accel_bias_b_mps2;
        let w_b = s.gyro_b_radps - cal.gyro_bias_b_radps;
        let acc_n = rot * f_b - g_n;
        out.push(NavSample {
            t_s: s.t_s,
            acc_n_mps2: acc_n,
            accel_b_mps2: f_b,
            gyro_b_radps: w_b,
            vel_n_mps: v,
            pos_n_m: p,
            rot_nb: rot,
        });
        if let Some(next) = imu.get(k + 1) {
            let dt = next.t_s - s.t_s;
            p += v * dt;
            v += acc_n * dt;
            rot *= Rotation3::from_scaled_axis(w_b * dt).into_inner();
        }
    }
    out
}

/// Yaw offset (rad) that best rotates horizontal IMU displacements onto reference
/// displacements (2D Procrustes): argmin_theta sum |R(theta) a_i - b_i|^2.
pub fn yaw_alignment_rad(imu_disp_m: &[Vec3], ref_disp_m: &[Vec3]) -> f64 {
    let (mut cross, mut dot) = (0.0, 0.0);
    for (a, b) in imu_disp_m.iter().zip(ref_disp_m) {
        cross += a.x * b.y - a.y * b.x;
        dot += a.x * b.x + a.y * b.y;
    }
    cross.atan2(dot)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn strapdown_on_a_tilted_resting_sensor_gives_zero_acceleration() {
        // 2 s at rest, body rolled 10 degrees, gyro bias 0.01 rad/s, accel bias on z 0.1
        let rot = Rotation3::from_euler_angles(0.17, -0.05, 0.3).into_inner();
        let f = rot.transpose() * Vec3::new(0.0, 0.0, GRAVITY_MPS2);
        let imu: Vec<ImuSample> = (0..800)
            .map(|k| ImuSample {
                t_s: k as f64 / 400.0,
                accel_b_mps2: f * 1.01,
                gyro_b_radps: Vec3::new(0.01, 0.0, -0.02),
            })
            .collect();
        let cal = calibrate(&imu, 0.3, &RestDetector::default()).unwrap();
        assert!((cal.rot_nb0 - rot).norm() < 1e-9, "{}", cal.rot_nb0 - rot);
        let nav = strapdown(&imu, &cal);
        let last = nav.last().unwrap();
        assert!(last.acc_n_mps2.norm() < 1e-9 && last.pos_n_m.norm() < 1e-9);
    }

    #[test]
    fn procrustes_recovers_a_rotation() {
        let a = vec![Vec3::new(1.0, 0.0, 0.0), Vec3::new(2.0, 1.0, 0.0)];
        let th: f64 = 0.4;
        let b: Vec<Vec3> = a
            .iter()
            .map(|v| {
                Vec3::new(
                    th.cos() * v.x - th.sin() * v.y,
                    th.sin() * v.x + th.cos() * v.y,
                    0.0,
                )
            })
            .collect();
        assert!((yaw_alignment_rad(&a, &b) - th).abs() < 1e-12);
    }

    #[test]
    fn noise_densities_of_white_noise_are_recovered() {
        // 60 s at 200 Hz of white noise of known densities on a slowly moving signal
        use rand::SeedableRng;
        use rand_distr::{Distribution, Normal};
        let (rate, acc_d, gyro_d) = (200.0, 0.03, 0.003);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let na = Normal::new(0.0, acc_d * f64::sqrt(rate)).unwrap();
        let ng = Normal::new(0.0, gyro_d * f64::sqrt(rate)).unwrap();
        let imu: Vec<ImuSample> = (0..12_000)
            .map(|k| {
                let t = k as f64 / rate;
                let slow = Vec3::new((0.5 * t).sin(), (0.3 * t).cos(), 9.81);
                ImuSample {
                    t_s: t,
                    accel_b_mps2: slow + Vec3::from_fn(|_, _| na.sample(&mut rng)),
                    gyro_b_radps: slow * 0.1 + Vec3::from_fn(|_, _| ng.sample(&mut rng)),
                }
            })
            .collect();
        let (a, g) = noise_densities_in_motion(&imu).unwrap();
        assert!((a / acc_d - 1.0).abs() < 0.05, "accel {a}");
        assert!((g / gyro_d - 1.0).abs() < 0.05, "gyro {g}");
    }

    #[test]
    fn a_recording_without_a_rest_is_levelled_from_its_first_second() {
        // a tilted sensor that rotates from the first sample: no rest, so roll and pitch come
        // from the mean specific force and the biases are left at zero
        let rot = Rotation3::from_euler_angles(0.1, -0.05, 0.0).into_inner();
        let f = rot.transpose() * Vec3::new(0.0, 0.0, GRAVITY_MPS2);
        let imu: Vec<ImuSample> = (0..800)
            .map(|k| ImuSample {
                t_s: k as f64 / 400.0,
                accel_b_mps2: f,
                gyro_b_radps: Vec3::new(0.0, 0.0, 0.5 * (k as f64 / 40.0).sin()),
            })
            .collect();
        let rest = RestDetector::default();
        assert!(calibrate(&imu, 0.0, &rest).is_err());
        let cal = calibrate_at_rest_or_in_motion(&imu, 0.0, &rest).unwrap();
        assert!(!cal.from_rest());
        assert!((cal.rot_nb0 - rot).norm() < 1e-9);
        assert_eq!(cal.gyro_bias_b_radps, Vec3::zeros());
    }
}
