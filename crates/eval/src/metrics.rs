//! Error statistics over a set of per-step 3D error vectors.

use aoifusion_core::Vec3;

/// Statistics of 3D errors, m.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ErrorStats {
    /// Root mean square of |e|.
    pub rmse_m: f64,
    /// Mean of |e|.
    pub mae_m: f64,
    /// Median of |e|.
    pub p50_m: f64,
    /// 95th percentile of |e|.
    pub p95_m: f64,
    /// 99th percentile of |e|.
    pub p99_m: f64,
    /// RMS of the x component.
    pub rmse_x_m: f64,
    /// RMS of the y component.
    pub rmse_y_m: f64,
    /// RMS of the z component.
    pub rmse_z_m: f64,
    /// Number of errors.
    pub n: usize,
}

pub use aoifusion_core::stats::percentile;

/// Statistics of the errors; `None` for an empty set.
pub fn error_stats(errors: &[Vec3]) -> Option<ErrorStats> {
    if errors.is_empty() {
        return None;
    }
    let n = errors.len() as f64;
    let mut norms: Vec<f64> = errors.iter().map(|e| e.norm()).collect();
    norms.sort_by(f64::total_cmp);
    let rms =
        |f: &dyn Fn(&Vec3) -> f64| (errors.iter().map(|e| f(e).powi(2)).sum::<f64>() / n).sqrt();
    Some(ErrorStats {
        rmse_m: rms(&|e| e.norm()),
        mae_m: norms.iter().sum::<f64>() / n,
        p50_m: percentile(&norms, 50.0),
        p95_m: percentile(&norms, 95.0),
        p99_m: percentile(&norms, 99.0),
        rmse_x_m: rms(&|e| e.x),
        rmse_y_m: rms(&|e| e.y),
        rmse_z_m: rms(&|e| e.z),
        n: errors.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hand_made_error_set() {
        // norms 3, 4, 0, 12 (from (3,0,0), (0,4,0), 0, (0,0,12))
        let e = vec![
            Vec3::new(3.0, 0.0, 0.0),
            Vec3::new(0.0, 4.0, 0.0),
            Vec3::zeros(),
            Vec3::new(0.0, 0.0, 12.0),
        ];
        let s = error_stats(&e).unwrap();
        assert!((s.rmse_m - (169.0f64 / 4.0).sqrt()).abs() < 1e-12);
        assert!((s.mae_m - 19.0 / 4.0).abs() < 1e-12);
        assert!((s.p50_m - 3.5).abs() < 1e-12); // between 3 and 4
        assert!((s.p95_m - (4.0 + 8.0 * 0.85)).abs() < 1e-12); // pos 2.85
        assert!(
            (s.rmse_x_m - 1.5).abs() < 1e-12
                && (s.rmse_y_m - 2.0).abs() < 1e-12
                && (s.rmse_z_m - 6.0).abs() < 1e-12
        );
        assert!(error_stats(&[]).is_none());
    }
}
