//! Truth as functions of time: the cable-car path (its speed profile, sway and attitude) and
//! the indoor drone's flight (take-off, hover, circles, random 3D motion, landing; attitude
//! from its thrust), both behind [`Trajectory`].

use std::f64::consts::PI;

use aoifusion_core::{units::GRAVITY_MPS2, Mat3, Vec3};
use nalgebra::Rotation3;

use crate::scenario::{DroneConfig, PathConfig};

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

/// A platform's truth as functions of time.
pub trait Trajectory {
    /// Position of the body origin at time t, local ENU, m.
    fn position(&self, t_s: f64) -> Vec3;
    /// Body-to-local rotation at time t.
    fn attitude(&self, t_s: f64) -> Mat3;
    /// Total duration, s.
    fn duration_s(&self) -> f64;
    /// Fraction of the route covered at time t (0..1), for the occlusions.
    fn path_fraction(&self, t_s: f64) -> f64;
    /// Heading of the body x axis at the start, rad from east towards north.
    fn heading_rad(&self) -> f64;
    /// True while the platform vibrates (a drone's motors run); false by default.
    fn vibrating(&self, _t_s: f64) -> bool {
        false
    }

    /// The full truth state at time t (derivatives by central differences).
    fn state(&self, t_s: f64) -> TruthState {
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
}

impl Trajectory for CableCarPath {
    /// Total duration: rest, motion, rest, s.
    fn duration_s(&self) -> f64 {
        self.cfg.rest_start_s + self.motion_duration_s() + self.cfg.rest_end_s
    }

    /// Heading of the body x axis, rad from east towards north.
    fn heading_rad(&self) -> f64 {
        self.heading_rad
    }

    /// Fraction of the horizontal path covered at time t (0..1).
    fn path_fraction(&self, t_s: f64) -> f64 {
        self.progress(t_s).0 / self.cfg.horizontal_length_m
    }

    /// Position at time t, m.
    fn position(&self, t_s: f64) -> Vec3 {
        let c = &self.cfg;
        let (u, env) = self.progress(t_s);
        let f = u / c.horizontal_length_m;
        let z = c.vertical_rise_m * f - 4.0 * c.sag_m * f * (1.0 - f);
        let sway = c.sway_amplitude_m * env * (2.0 * PI * t_s / c.sway_period_s).sin();
        self.dir_h * u + self.lateral_h * sway + Vec3::new(0.0, 0.0, z)
    }

    /// Body-to-local rotation at time t: yaw = heading, roll and pitch sway with the speed.
    fn attitude(&self, t_s: f64) -> Mat3 {
        let c = &self.cfg;
        let env = self.progress(t_s).1;
        let roll =
            c.roll_amplitude_deg.to_radians() * env * (2.0 * PI * t_s / c.sway_period_s).sin();
        let pitch =
            c.pitch_amplitude_deg.to_radians() * env * (2.0 * PI * t_s / c.pitch_period_s).sin();
        Rotation3::from_euler_angles(roll, pitch, self.heading_rad).into_inner()
    }
}

/// The indoor drone's flight ([`DroneConfig`]): position is the floor start, a climb to the
/// hover height, and two smoothly faded-in and -out terms, the circles and a random sum of
/// sinusoids (drawn from the seed); attitude has body z along the thrust (acceleration plus
/// gravity) and the body x axis as near the yaw's heading as that allows.
#[derive(Debug, Clone)]
pub struct DronePath {
    cfg: DroneConfig,
    yaw0_rad: f64,
    /// Per axis: (amplitude m, angular frequency rad/s, phase rad) of each sinusoid.
    random: [[(f64, f64, f64); 3]; 3],
    /// Start and end of the climb, the circles, the random motion and the descent, s.
    climb: (f64, f64),
    circles: (f64, f64),
    wander: (f64, f64),
    descent: (f64, f64),
    end_s: f64,
}

/// Fade time of the circle and random terms at each end of their segment, at most, s.
const FADE_S: f64 = 3.0;

/// Smooth step 0 -> 1 over [a, b] whose first three derivatives vanish at both ends (the
/// septic smoothstep), so that acceleration and jerk, hence the thrust attitude and the
/// angular rate, stay continuous.
fn smooth_step(t: f64, a: f64, b: f64) -> f64 {
    let u = ((t - a) / (b - a)).clamp(0.0, 1.0);
    u.powi(4) * (35.0 - 84.0 * u + 70.0 * u * u - 20.0 * u.powi(3))
}

/// 1 inside [a, b], faded in and out over `fade` at its ends, 0 outside.
fn window(t: f64, (a, b): (f64, f64), fade: f64) -> f64 {
    smooth_step(t, a, a + fade) * (1.0 - smooth_step(t, b - fade, b))
}

impl DronePath {
    /// Builds the flight from its configuration (validated by [`crate::Scenario::validate`])
    /// with the random motion (and, when the scenario leaves it open, the start heading)
    /// drawn from `rng`.
    pub fn new(cfg: &DroneConfig, rng: &mut impl rand::Rng) -> Self {
        let yaw0_rad = match cfg.yaw0_deg {
            Some(y) => y.to_radians(),
            None => rng.random_range(-PI..PI),
        };
        let mut random = [[(0.0, 0.0, 0.0); 3]; 3];
        for (axis, comps) in random.iter_mut().enumerate() {
            for c in comps.iter_mut() {
                let period = rng.random_range(5.0..25.0);
                *c = (
                    cfg.random_amplitude_m[axis] / 3.0,
                    2.0 * PI / period,
                    rng.random_range(0.0..2.0 * PI),
                );
            }
        }
        let t0 = cfg.rest_start_s;
        let climb = (t0, t0 + cfg.takeoff_s);
        let c0 = climb.1 + cfg.hover_s;
        let circles = (c0, c0 + cfg.circles as f64 * cfg.circle_period_s);
        let wander = (circles.1, circles.1 + cfg.random_s);
        let d0 = wander.1 + cfg.hover_s;
        let descent = (d0, d0 + cfg.land_s);
        Self {
            cfg: cfg.clone(),
            yaw0_rad,
            random,
            climb,
            circles,
            wander,
            descent,
            end_s: descent.1 + cfg.rest_end_s,
        }
    }

    fn yaw_rad(&self, t_s: f64) -> f64 {
        let c = &self.cfg;
        let flying = window(t_s, (self.climb.1, self.descent.0), FADE_S);
        let phase = 2.0 * PI * (t_s - self.climb.1) / c.yaw_period_s;
        self.yaw0_rad + c.yaw_amplitude_deg.to_radians() * flying * phase.sin()
    }

    fn acceleration(&self, t_s: f64) -> Vec3 {
        let h = DIFF_STEP_S;
        (self.position(t_s + h) - 2.0 * self.position(t_s) + self.position(t_s - h)) / (h * h)
    }
}

impl Trajectory for DronePath {
    fn position(&self, t_s: f64) -> Vec3 {
        let c = &self.cfg;
        let start = Vec3::from(c.start_m);
        let lift = (c.hover_height_m - start.z)
            * (smooth_step(t_s, self.climb.0, self.climb.1)
                - smooth_step(t_s, self.descent.0, self.descent.1));
        let fade = |seg: (f64, f64)| FADE_S.min((seg.1 - seg.0) / 3.0);
        let w_circle = window(t_s, self.circles, fade(self.circles));
        let om = 2.0 * PI / c.circle_period_s;
        let tau = t_s - self.circles.0;
        let r = c.circle_radius_m;
        let circle = Vec3::new(r * ((om * tau).cos() - 1.0), r * (om * tau).sin(), 0.0);
        let w_random = window(t_s, self.wander, fade(self.wander));
        let tau = t_s - self.wander.0;
        let random = Vec3::from_fn(|axis, _| {
            self.random[axis]
                .iter()
                .map(|&(a, w, ph)| a * ((w * tau + ph).sin() - ph.sin()))
                .sum()
        });
        start + Vec3::new(0.0, 0.0, lift) + circle * w_circle + random * w_random
    }

    fn attitude(&self, t_s: f64) -> Mat3 {
        let thrust = self.acceleration(t_s) + Vec3::new(0.0, 0.0, GRAVITY_MPS2);
        let z_b = thrust.normalize();
        let yaw = self.yaw_rad(t_s);
        let heading = Vec3::new(yaw.cos(), yaw.sin(), 0.0);
        let x_b = (heading - z_b * z_b.dot(&heading)).normalize();
        let y_b = z_b.cross(&x_b);
        Mat3::from_columns(&[x_b, y_b, z_b])
    }

    fn duration_s(&self) -> f64 {
        self.end_s
    }

    fn path_fraction(&self, t_s: f64) -> f64 {
        (t_s / self.end_s).clamp(0.0, 1.0)
    }

    fn heading_rad(&self) -> f64 {
        self.yaw0_rad
    }

    fn vibrating(&self, t_s: f64) -> bool {
        // the motors run from just before the climb to just after the touch-down
        t_s > self.climb.0 - 0.5 && t_s < self.descent.1 + 0.5
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Scenario;

    #[test]
    fn default_path_matches_the_paper_geometry_and_speed() {
        let s = Scenario::builtin("nordkette").unwrap();
        let path = CableCarPath::new(s.path.as_ref().unwrap());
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
        let t0 = s.path.as_ref().unwrap().rest_start_s;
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
        let path = CableCarPath::new(s.path.as_ref().unwrap());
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

    fn drone(seed: u64) -> DronePath {
        let s = Scenario::builtin("drone-lab").unwrap();
        let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(seed);
        DronePath::new(s.drone.as_ref().unwrap(), &mut rng)
    }

    #[test]
    fn the_drone_rests_climbs_and_lands_where_it_started() {
        let path = drone(1);
        let c = Scenario::builtin("drone-lab").unwrap().drone.unwrap();
        let start = Vec3::from(c.start_m);
        assert!((path.position(0.0) - start).norm() < 1e-12);
        assert!((path.position(path.duration_s()) - start).norm() < 1e-9);
        let hover = path.position(c.rest_start_s + c.takeoff_s + 1.0);
        assert!((hover.z - c.hover_height_m).abs() < 1e-9, "{hover}");
        // at rest the specific force is +g along body z, and the heading is the start's
        let st = path.state(1.0);
        assert!((st.specific_force_b() - Vec3::new(0.0, 0.0, GRAVITY_MPS2)).norm() < 1e-6);
        let yaw = aoifusion_core::rotation::yaw_rad(&st.rot_nb);
        assert!((yaw - path.heading_rad()).abs() < 1e-9);
    }

    #[test]
    fn the_drone_thrusts_along_body_z_and_its_rates_stay_bounded() {
        let path = drone(2);
        let (mut max_speed, mut max_rate) = (0.0f64, 0.0f64);
        let n = 6000;
        for k in 0..=n {
            let t = path.duration_s() * k as f64 / n as f64;
            let st = path.state(t);
            let f = st.specific_force_b();
            // a quadrotor's specific force is its thrust: along body z only
            assert!(
                f.x.abs() < 1e-3 && f.y.abs() < 1e-3 && f.z > 0.0,
                "t {t}: {f}"
            );
            max_speed = max_speed.max(st.vel_mps.norm());
            max_rate = max_rate.max(st.omega_b_radps.norm());
        }
        assert!(
            max_speed > 0.5 && max_speed < 3.0,
            "max speed {max_speed} m/s"
        );
        assert!(max_rate < 3.0, "max angular rate {max_rate} rad/s");
    }

    #[test]
    fn the_drones_start_heading_comes_from_the_seed_when_left_open() {
        let headings: Vec<f64> = (0..4).map(|s| drone(s).heading_rad()).collect();
        assert!(
            headings.windows(2).all(|w| (w[0] - w[1]).abs() > 1e-6),
            "{headings:?}"
        );
        assert_eq!(drone(3).heading_rad(), drone(3).heading_rad());
    }
}
