//! Rotation helpers.

use crate::{Mat3, Vec3};

/// Heading of a body-to-local rotation: the angle of the body x axis about the local
/// vertical, from east towards north, rad (the yaw of a ZYX Euler decomposition).
pub fn yaw_rad(r: &Mat3) -> f64 {
    r[(1, 0)].atan2(r[(0, 0)])
}

/// Logarithm of a rotation matrix as a rotation vector (axis times angle), accurate for
/// small angles (unlike an acos of the trace): theta = atan2(|w|, (tr R - 1) / 2) with
/// w = vee(R - R^T) / 2.
pub fn log_so3(r: &Mat3) -> Vec3 {
    let w = Vec3::new(
        r[(2, 1)] - r[(1, 2)],
        r[(0, 2)] - r[(2, 0)],
        r[(1, 0)] - r[(0, 1)],
    ) / 2.0;
    let s = w.norm();
    let c = (r.trace() - 1.0) / 2.0;
    let theta = s.atan2(c);
    if s < 1e-12 {
        if c > 0.0 {
            return w;
        }
        // angle near pi: take the axis from the symmetric part
        let b = (r + Mat3::identity()) / 2.0;
        let k = (0..3)
            .max_by(|&i, &j| b[(i, i)].total_cmp(&b[(j, j)]))
            .unwrap_or(0);
        let axis = b.column(k).normalize();
        return axis * theta;
    }
    w * (theta / s)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Rotation3;

    #[test]
    fn log_inverts_exp_at_small_and_large_angles() {
        for v in [
            Vec3::new(1e-7, -2e-7, 3e-8),
            Vec3::new(0.3, -0.2, 0.1),
            Vec3::new(0.0, 3.0, 0.0),
        ] {
            let r = Rotation3::from_scaled_axis(v).into_inner();
            assert!(
                (log_so3(&r) - v).norm() < 1e-12 * v.norm().max(1.0) + 1e-14,
                "{v}"
            );
        }
    }
}
