//! A time-stamped 3D trajectory with linear interpolation.

use crate::Vec3;

/// Positions at increasing times, local ENU frame, metres.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Trajectory {
    /// Sample times, s, strictly increasing.
    pub t_s: Vec<f64>,
    /// Positions, m, one per time.
    pub pos_m: Vec<Vec3>,
}

impl Trajectory {
    /// Builds a trajectory from parallel time and position vectors (equal lengths).
    pub fn new(t_s: Vec<f64>, pos_m: Vec<Vec3>) -> Self {
        assert_eq!(
            t_s.len(),
            pos_m.len(),
            "times and positions differ in length"
        );
        Self { t_s, pos_m }
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.t_s.len()
    }

    /// True when there are no samples.
    pub fn is_empty(&self) -> bool {
        self.t_s.is_empty()
    }

    /// Position at `t_s` by linear interpolation; `None` outside the sampled span.
    pub fn interpolate(&self, t_s: f64) -> Option<Vec3> {
        let n = self.t_s.len();
        if n == 0 || t_s < self.t_s[0] || t_s > self.t_s[n - 1] || t_s.is_nan() {
            return None;
        }
        // index of the first sample with time >= t_s
        let hi = self.t_s.partition_point(|&x| x < t_s);
        if hi == 0 {
            return Some(self.pos_m[0]);
        }
        let lo = hi - 1;
        let (t0, t1) = (self.t_s[lo], self.t_s[hi]);
        let w = if t1 > t0 { (t_s - t0) / (t1 - t0) } else { 0.0 };
        Some(self.pos_m[lo] * (1.0 - w) + self.pos_m[hi] * w)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interpolates_between_and_refuses_outside() {
        let tr = Trajectory::new(
            vec![0.0, 1.0, 3.0],
            vec![
                Vec3::zeros(),
                Vec3::new(1.0, 0.0, 0.0),
                Vec3::new(1.0, 2.0, 0.0),
            ],
        );
        assert_eq!(tr.interpolate(0.5), Some(Vec3::new(0.5, 0.0, 0.0)));
        assert_eq!(tr.interpolate(2.0), Some(Vec3::new(1.0, 1.0, 0.0)));
        assert_eq!(tr.interpolate(3.0), Some(Vec3::new(1.0, 2.0, 0.0)));
        assert_eq!(tr.interpolate(-0.1), None);
        assert_eq!(tr.interpolate(3.1), None);
    }
}
