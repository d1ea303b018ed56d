//! Measurement models for the tightly coupled filters, kept apart from the filters: the
//! range to an anchor (with an optional range bias), the height prior, and the robust noise
//! model (chi-square gate plus Huber weighting) that wraps a plain Gaussian one.

use aoifusion_core::{Anchor, Mat3, Vec3};
use nalgebra::Rotation3;

/// A range to a fixed anchor, h(p, b) = |p - a| + b, with Gaussian noise sigma.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RangeModel {
    /// Anchor position, m.
    pub anchor_m: Vec3,
    /// Range noise sigma, m.
    pub sigma_m: f64,
}

impl RangeModel {
    /// One model per anchor, in the anchors' order, with the same noise sigma (m).
    pub fn per_anchor(anchors: &[Anchor], sigma_m: f64) -> Vec<RangeModel> {
        anchors
            .iter()
            .map(|a| RangeModel {
                anchor_m: a.pos_m,
                sigma_m,
            })
            .collect()
    }

    /// Predicted range for position `p` and range bias `bias_m`, m.
    pub fn predict(&self, p: &Vec3, bias_m: f64) -> f64 {
        (p - self.anchor_m).norm() + bias_m
    }

    /// dh/dp: the unit line-of-sight vector (p - a)/|p - a| (dh/db is 1).
    pub fn jacobian_position(&self, p: &Vec3) -> Vec3 {
        let d = p - self.anchor_m;
        d / d.norm().max(1e-9)
    }

    /// Predicted range from an antenna at lever arm `lever_b_m` (body frame) of a body at
    /// `p` with attitude `rot` (body to local): |p + R l - a| + b, m.
    pub fn predict_lever(
        &self,
        p: &Vec3,
        rot: &Rotation3<f64>,
        lever_b_m: &Vec3,
        bias_m: f64,
    ) -> f64 {
        self.predict(&(p + rot * lever_b_m), bias_m)
    }

    /// The Jacobians of [`RangeModel::predict_lever`]: with respect to the position, u^T
    /// (u the unit line of sight from the anchor to the antenna), and to a body-frame
    /// attitude error (R' = R exp(dtheta)): -u^T R [l]x.
    pub fn jacobian_lever(&self, p: &Vec3, rot: &Rotation3<f64>, lever_b_m: &Vec3) -> (Vec3, Vec3) {
        let u = self.jacobian_position(&(p + rot * lever_b_m));
        // -u^T R (l x dtheta) = -(R^T u) . (l x dtheta) = -((R^T u) x l) . dtheta
        let w = rot.matrix().transpose() * u;
        (u, -w.cross(lever_b_m))
    }
}

/// The height prior pseudo-measurement z = z0 with noise sigma (linear: H selects p_z).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeightPrior {
    /// Known height, m.
    pub z0_m: f64,
    /// Its sigma, m.
    pub sigma_m: f64,
}

/// A downward rangefinder: its reading r (m, along the body's -z axis) measures the height
/// above a floor at `floor_z_m`, z = floor + r cos(tilt), with the attitude taken as known
/// (the Jacobian selects p_z); used through the same robust noise model as the ranges, so
/// that an obstacle under the platform is down-weighted or gated.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rangefinder {
    /// Floor height, local frame, m.
    pub floor_z_m: f64,
    /// Reading noise sigma, m.
    pub sigma_m: f64,
    /// Readings at or below this are the sensor's minimum and carry no height, m.
    pub min_range_m: f64,
}

impl Rangefinder {
    /// The height of the body origin that reading `range_m` gives at attitude `rot_nb`:
    /// the floor plus the reading projected on the local vertical.
    pub fn height_m(&self, range_m: f64, rot_nb: &Mat3) -> f64 {
        self.floor_z_m + range_m * rot_nb[(2, 2)]
    }
}

/// Outcome of the robust noise model for one innovation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RobustDecision {
    /// Use the measurement with its variance multiplied by this factor (>= 1).
    Accept { variance_scale: f64 },
    /// Reject it: the normalized innovation is beyond the gate.
    Reject,
}

/// Chi-square gate on the squared normalized innovation plus Huber weighting: an innovation
/// nu with innovation variance S has r = nu / sqrt(S); r^2 above `gate_chi2` is rejected;
/// |r| above `huber_k` is kept with weight k/|r|, i.e. its measurement variance inflated by
/// |r|/k, so a measurement pulls with bounded force instead of being either fully trusted
/// or dropped.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobustNoise {
    /// Gate on r^2 (default 10.83, chi-square with 1 dof at 99.9 %; `f64::INFINITY` to disable).
    pub gate_chi2: f64,
    /// Huber threshold on |r| (default 1.345, 95 % efficiency at the Gaussian).
    pub huber_k: f64,
}

impl Default for RobustNoise {
    fn default() -> Self {
        Self {
            gate_chi2: 10.83,
            huber_k: 1.345,
        }
    }
}

impl RobustNoise {
    /// The same Huber weighting with no gate.
    pub fn without_gate(self) -> Self {
        Self {
            gate_chi2: f64::INFINITY,
            ..self
        }
    }

    /// Decision for innovation `nu` with innovation variance `s`.
    pub fn decide(&self, nu: f64, s: f64) -> RobustDecision {
        let r2 = nu * nu / s.max(1e-18);
        if r2 > self.gate_chi2 {
            return RobustDecision::Reject;
        }
        let r = r2.sqrt();
        RobustDecision::Accept {
            variance_scale: if r > self.huber_k {
                r / self.huber_k
            } else {
                1.0
            },
        }
    }

    /// Negative log-likelihood, up to a constant, of innovation `nu` with variance `s` under
    /// Huber's least-favourable density: 0.5 ln s + rho(nu / sqrt(s)), with rho quadratic up
    /// to `huber_k` and linear beyond (no gate: an outlier costs linearly, not infinitely, so
    /// the score of different noise models compares the same ranges).
    pub fn neg_log_likelihood(&self, nu: f64, s: f64) -> f64 {
        let s = s.max(1e-18);
        0.5 * s.ln() + self.rho(nu / s.sqrt())
    }

    /// Huber's rho of a whitened residual `r`: r^2 / 2 up to `huber_k`, linear beyond.
    pub fn rho(&self, r: f64) -> f64 {
        let (r, k) = (r.abs(), self.huber_k);
        if r <= k {
            0.5 * r * r
        } else {
            k * r - 0.5 * k * k
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_tilted_rangefinder_reads_the_height_along_its_axis() {
        // 30 degrees of roll: a reading of 2 m is 2 cos 30 above the floor
        let rf = Rangefinder {
            floor_z_m: -0.1,
            sigma_m: 0.05,
            min_range_m: 0.2,
        };
        let rot = Rotation3::from_euler_angles(30f64.to_radians(), 0.0, 1.0).into_inner();
        let h = rf.height_m(2.0, &rot);
        assert!(
            (h - (-0.1 + 2.0 * 30f64.to_radians().cos())).abs() < 1e-12,
            "{h}"
        );
    }

    #[test]
    fn range_jacobian_matches_a_numerical_derivative() {
        let m = RangeModel {
            anchor_m: Vec3::new(1.0, -2.0, 0.5),
            sigma_m: 0.1,
        };
        for p in [
            Vec3::new(10.0, 3.0, 1.0),
            Vec3::new(-4.0, 0.5, 7.0),
            Vec3::new(1.2, -2.1, 0.4),
        ] {
            let j = m.jacobian_position(&p);
            let h = 1e-6;
            for k in 0..3 {
                let mut dp = Vec3::zeros();
                dp[k] = h;
                let num = (m.predict(&(p + dp), 0.3) - m.predict(&(p - dp), 0.3)) / (2.0 * h);
                assert!((num - j[k]).abs() < 1e-7, "axis {k}: {num} vs {}", j[k]);
            }
            let num_b = (m.predict(&p, 0.3 + 1e-6) - m.predict(&p, 0.3 - 1e-6)) / 2e-6;
            assert!((num_b - 1.0).abs() < 1e-8);
        }
    }

    #[test]
    fn huber_likelihood_is_quadratic_then_linear_plus_half_log_variance() {
        let r = RobustNoise::default();
        let k = r.huber_k;
        assert_eq!(r.neg_log_likelihood(0.0, 1.0), 0.0);
        assert!((r.neg_log_likelihood(-1.0, 1.0) - 0.5).abs() < 1e-12);
        assert!((r.neg_log_likelihood(2.0, 1.0) - (2.0 * k - 0.5 * k * k)).abs() < 1e-12);
        // S = 4: r = nu / 2 and 0.5 ln 4 added
        let e = 0.5 * 4f64.ln() + 0.5;
        assert!((r.neg_log_likelihood(2.0, 4.0) - e).abs() < 1e-12);
    }

    #[test]
    fn robust_noise_gates_and_downweights() {
        let r = RobustNoise::default();
        assert_eq!(
            r.decide(1.0, 1.0),
            RobustDecision::Accept {
                variance_scale: 1.0
            }
        );
        assert_eq!(
            r.decide(2.69, 1.0),
            RobustDecision::Accept {
                variance_scale: 2.0
            }
        );
        assert_eq!(r.decide(4.0, 1.0), RobustDecision::Reject);
    }
}

#[cfg(test)]
mod lever_arm_tests {
    use super::*;

    #[test]
    fn the_lever_arm_jacobians_match_a_numerical_derivative() {
        let m = RangeModel {
            anchor_m: Vec3::new(3.2, -2.9, 1.9),
            sigma_m: 0.1,
        };
        let p = Vec3::new(0.4, 0.7, 1.1);
        let rot = Rotation3::from_euler_angles(0.2, -0.3, 1.4);
        let l = Vec3::new(0.13, -0.17, -0.05);
        let (dp, dth) = m.jacobian_lever(&p, &rot, &l);
        let h = 1e-6;
        for i in 0..3 {
            let mut e = Vec3::zeros();
            e[i] = h;
            let num_p = (m.predict_lever(&(p + e), &rot, &l, 0.0)
                - m.predict_lever(&(p - e), &rot, &l, 0.0))
                / (2.0 * h);
            let plus = rot * Rotation3::from_scaled_axis(e);
            let minus = rot * Rotation3::from_scaled_axis(-e);
            let num_th = (m.predict_lever(&p, &plus, &l, 0.0)
                - m.predict_lever(&p, &minus, &l, 0.0))
                / (2.0 * h);
            assert!(
                (num_p - dp[i]).abs() < 1e-8,
                "position {i}: {num_p} vs {}",
                dp[i]
            );
            assert!(
                (num_th - dth[i]).abs() < 1e-8,
                "attitude {i}: {num_th} vs {}",
                dth[i]
            );
        }
        // without a lever arm the attitude does not enter
        let (_, zero) = m.jacobian_lever(&p, &rot, &Vec3::zeros());
        assert_eq!(zero, Vec3::zeros());
        assert_eq!(
            m.predict_lever(&p, &rot, &Vec3::zeros(), 0.2),
            m.predict(&p, 0.2)
        );
    }
}
