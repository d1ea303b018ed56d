//! Truth as functions of time: the cable-car path, its speed profile, sway and attitude.

use std::f64::consts::PI;

use aoifusion_core::{units::GRAVITY_MPS2, Mat3, Vec3};
use nalgebra::Rotation3;

use crate::scenario::PathConfig;

/// The full kinematic truth at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruthState {
    /// Position, local ENU, m.
    pub pos_m: Vec3,
    /// Velocity, local ENU, m/s.
    pub vel_mps: Vec3,
    /// Acceleration, local ENU, m/s^2.
    pub acc_mps2: Vec3,
    /// Rotation from body to local frame.
    pub rot_nb: Mat3,
    /// Angular rate of the body, body frame, rad/s.
    pub omega_b_radps: Vec3,
}

impl TruthState {
    /// Specific force in the body frame, m/s^2: R_nb^T (a_n - g_n) with g_n = (0, 0, -g).
    pub fn specific_force_b(&self) -> Vec3 {
        self.rot_nb.transpose() * (self.acc_mps2 + Vec3::new(0.0, 0.0, GRAVITY_MPS2))
    }
}

/// The cable-car path: a sagging chord with a raised-cosine speed profile, sway and small
/// roll/pitch oscillations.
#[derive(Debug, Clone)]
pub struct CableCarPath {
    cfg: PathConfig,
    dir_h: Vec3,
    lateral_h: Vec3,
    heading_rad: f64,
    cruise_s: f64,
}

/// Step of the central differences that derive velocity, acceleration and angular rate, s.
const DIFF_STEP_S: f64 = 1e-3;

impl CableCarPath {
    /// Builds the path from its configuration (validated by [`crate::Scenario::validate`]).
    pub fn new(cfg: &PathConfig) -> Self {
        let heading_rad = cfg.heading_deg.to_radians();
        let dir_h = Vec3::new(heading_rad.cos(), heading_rad.sin(), 0.0);
        let lateral_h = Vec3::new(-heading_rad.sin(), heading_rad.cos(), 0.0);
        let cruise_s = cfg.horizontal_length_m / cfg.cruise_speed_mps - cfg.ramp_s;
        Self {
            cfg: cfg.clone(),
            dir_h,
            lateral_h,
            heading_rad,
            cruise_s,
        }
    }

    /// Duration of the motion between the rests, s.
    pub fn motion_duration_s(&self) -> f64 {
        2.0 * self.cfg.ramp_s + self.cruise_s
    }

    /// Total duration: rest, motion, rest, s.
    pub fn duration_s(&self) -> f64 {
        self.cfg.rest_start_s + self.motion_duration_s() + self.cfg.rest_end_s
    }

    /// Heading of the body x axis, rad from east towards north.
    pub fn heading_rad(&self) -> f64 {
        self.heading_rad
    }

    /// Horizontal distance travelled along the chord at time t, m, and the speed envelope
    /// (horizontal speed / cruise speed, 0..1).
    pub fn progress(&self, t_s: f64) -> (f64, f64) {
        let c = &self.cfg;
        let (vc, tr) = (c.cruise_speed_mps, c.ramp_s);
        let tm = t_s - c.rest_start_s;
        let ramp_dist = |tau: f64| vc / 2.0 * (tau - tr / PI * (PI * tau / tr).sin());
        let ramp_env = |tau: f64| (1.0 - (PI * tau / tr).cos()) / 2.0;
        if tm <= 0.0 {
            (0.0, 0.0)
        } else if tm < tr {
            (ramp_dist(tm), ramp_env(tm))
        } else if tm < tr + self.cruise_s {
            (vc * tr / 2.0 + vc * (tm - tr), 1.0)
        } else if tm < 2.0 * tr + self.cruise_s {
            let tau = 2.0 * tr + self.cruise_s - tm; // time left until the stop
            (c.horizontal_length_m - ramp_dist(tau), ramp_env(tau))
        } else {
            (c.horizontal_length_m, 0.0)
        }
    }

    /// Fraction of the horizontal path covered at time t (0..1).
    pub fn path_fraction(&self, t_s: f64) -> f64 {
        self.progress(t_s).0 / self.cfg.horizontal_length_m
    }

    /// Position at time t, m.
    pub fn position(&self, t_s: f64) -> Vec3 {
        let c = &self.cfg;
        let (u, env) = self.progress(t_s);
        let f = u / c.horizontal_length_m;
        let z = c.vertical_rise_m * f - 4.0 * c.sag_m * f * (1.0 - f);
        let sway = c.sway_amplitude_m * env * (2.0 * PI * t_s / c.sway_period_s).sin();
        self.dir_h * u + self.lateral_h * sway + Vec3::new(0.0, 0.0, z)
    }

    /// Body-to-local rotation at time t: yaw = heading, roll and pitch sway with the speed.
    pub fn attitude(&self, t_s: f64) -> Mat3 {
        let c = &self.cfg;
        let env = self.progress(t_s).1;
        let roll =
            c.roll_amplitude_deg.to_radians() * env * (2.0 * PI * t_s / c.sway_period_s).sin();
        let pitch =
            c.pitch_amplitude_deg.to_radians() * env * (2.0 * PI * t_s / c.pitch_period_s).sin();
        Rotation3::from_euler_angles(roll, pitch, self.heading_rad).into_inner()
    }

    /// The full truth state at time t (derivatives by central differences).
    pub fn state(&self, t_s: f64) -> TruthState {
        let h = DIFF_STEP_S;
        let (p_m, p0, p_p) = (
            self.position(t_s - h),
            self.position(t_s),
            self.position(t_s + h),
        );
        let vel_mps = (p_p - p_m) / (2.0 * h);
        let acc_mps2 = (p_p - 2.0 * p0 + p_m) / (h * h);
        let rot_nb = self.attitude(t_s);
        // omega_b = log(R(t-h)^T R(t+h)) / 2h
        let delta = self.attitude(t_s - h).transpose() * self.attitude(t_s + h);
        let omega_b_radps = aoifusion_core::rotation::log_so3(&delta) / (2.0 * h);
        TruthState {
            pos_m: p0,
            vel_mps,
            acc_mps2,
            rot_nb,
            omega_b_radps,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Scenario;

    #[test]
    fn default_path_matches_the_paper_geometry_and_speed() {
        let s = Scenario::builtin("nordkette").unwrap();
        let path = CableCarPath::new(&s.path);
        let start = path.position(0.0);
        let end = path.position(path.duration_s());
        let d = end - start;
        let horizontal = (d.x * d.x + d.y * d.y).sqrt();
        assert!((horizontal - 620.0).abs() < 1e-6);
        assert!((d.z - 343.0).abs() < 1e-6);
        assert!(
            (700.0..=720.0).contains(&d.norm()),
            "displacement {}",
            d.norm()
        );
        // mean 3D speed over the motion, km/h
        let mut len = 0.0;
        let t0 = s.path.rest_start_s;
        let n = 20000;
        let dt = path.motion_duration_s() / n as f64;
        for k in 0..n {
            len += (path.position(t0 + (k + 1) as f64 * dt) - path.position(t0 + k as f64 * dt))
                .norm();
        }
        let kmh = len / path.motion_duration_s() * 3.6;
        assert!((20.0..=24.0).contains(&kmh), "mean speed {kmh} km/h");
        // at rest the specific force is +g up
        let f = path.state(1.0).specific_force_b();
        assert!((f - Vec3::new(0.0, 0.0, GRAVITY_MPS2)).norm() < 1e-6, "{f}");
    }

    #[test]
    fn derivatives_are_consistent() {
        let s = Scenario::builtin("nordkette").unwrap();
        let path = CableCarPath::new(&s.path);
        // velocity integrates to the displacement
        let (t0, t1) = (15.0, 40.0);
        let n = 25000;
        let dt = (t1 - t0) / n as f64;
        let mut p = path.position(t0);
        for k in 0..n {
            p += path.state(t0 + (k as f64 + 0.5) * dt).vel_mps * dt;
        }
        assert!((p - path.position(t1)).norm() < 1e-3);
    }
}
