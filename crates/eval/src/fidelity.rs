//! Fidelity of generated residuals against real held-out ones: deviations of the mean,
//! median, P95 and P99, the two-sample Kolmogorov-Smirnov statistic, and empirical CDFs.

use serde::Serialize;

use crate::metrics::percentile;

/// Location statistics of one residual sample, m.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Quantiles {
    /// Mean.
    pub mean_m: f64,
    /// Median.
    pub median_m: f64,
    /// 95th percentile (signed: the upper tail, where NLOS excess delays lie).
    pub p95_m: f64,
    /// 99th percentile (signed).
    pub p99_m: f64,
}

impl Quantiles {
    /// The statistics of `values` (NaN when empty).
    pub fn of(values: &[f64]) -> Self {
        let mut sorted = values.to_vec();
        sorted.sort_by(f64::total_cmp);
        Self {
            mean_m: values.iter().sum::<f64>() / values.len() as f64,
            median_m: percentile(&sorted, 50.0),
            p95_m: percentile(&sorted, 95.0),
            p99_m: percentile(&sorted, 99.0),
        }
    }
}

/// One generator's samples against the real residuals.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Fidelity {
    /// Generator name.
    pub generator: String,
    /// Real residuals compared.
    pub n_real: usize,
    /// Generated residuals compared.
    pub n_fake: usize,
    /// Statistics of the real residuals.
    pub real: Quantiles,
    /// Statistics of the generated residuals.
    pub fake: Quantiles,
    /// |fake - real| of mean, median, P95, P99, m.
    pub abs_dev_m: [f64; 4],
    /// Two-sample Kolmogorov-Smirnov statistic sup |F_real - F_fake|.
    pub ks: f64,
}

/// Compares `fake` with `real`.
pub fn compare(generator: &str, real: &[f64], fake: &[f64]) -> Fidelity {
    let (r, f) = (Quantiles::of(real), Quantiles::of(fake));
    Fidelity {
        generator: generator.to_string(),
        n_real: real.len(),
        n_fake: fake.len(),
        real: r,
        fake: f,
        abs_dev_m: [
            (f.mean_m - r.mean_m).abs(),
            (f.median_m - r.median_m).abs(),
            (f.p95_m - r.p95_m).abs(),
            (f.p99_m - r.p99_m).abs(),
        ],
        ks: ks_statistic(real, fake),
    }
}

/// sup_x |F_a(x) - F_b(x)| of the empirical CDFs (0 for identical samples, 1 for disjoint).
pub fn ks_statistic(a: &[f64], b: &[f64]) -> f64 {
    if a.is_empty() || b.is_empty() {
        return f64::NAN;
    }
    let mut a = a.to_vec();
    let mut b = b.to_vec();
    a.sort_by(f64::total_cmp);
    b.sort_by(f64::total_cmp);
    let (mut i, mut j, mut d) = (0, 0, 0.0f64);
    while i < a.len() && j < b.len() {
        let x = a[i].min(b[j]);
        while i < a.len() && a[i] <= x {
            i += 1;
        }
        while j < b.len() && b[j] <= x {
            j += 1;
        }
        d = d.max((i as f64 / a.len() as f64 - j as f64 / b.len() as f64).abs());
    }
    d
}

/// The empirical CDF of `values` at `points` evenly spaced values over [lo, hi].
pub fn ecdf(values: &[f64], lo: f64, hi: f64, points: usize) -> Vec<(f64, f64)> {
    let mut sorted = values.to_vec();
    sorted.sort_by(f64::total_cmp);
    let n = sorted.len().max(1) as f64;
    (0..points)
        .map(|i| {
            let x = lo + (hi - lo) * i as f64 / (points.max(2) - 1) as f64;
            (x, sorted.partition_point(|&v| v <= x) as f64 / n)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ks_of_hand_made_samples() {
        assert_eq!(ks_statistic(&[1.0, 2.0, 3.0], &[3.0, 1.0, 2.0]), 0.0);
        assert_eq!(ks_statistic(&[0.0, 1.0], &[5.0, 6.0]), 1.0);
        // F_a jumps to 0.5 at 1 while F_b is 0 until 1.5
        assert!((ks_statistic(&[1.0, 2.0], &[1.5, 2.0]) - 0.5).abs() < 1e-12);
    }

    #[test]
    fn deviations_of_a_shifted_sample() {
        let real: Vec<f64> = (0..101).map(|i| i as f64 / 100.0).collect();
        let fake: Vec<f64> = real.iter().map(|v| v + 0.25).collect();
        let f = compare("shift", &real, &fake);
        for d in f.abs_dev_m {
            assert!((d - 0.25).abs() < 1e-9, "{d}");
        }
        assert!((f.real.p95_m - 0.95).abs() < 1e-12);
        assert!((f.ks - 0.25).abs() < 0.011);
        let c = ecdf(&real, 0.0, 1.0, 3);
        assert_eq!(c[0], (0.0, 1.0 / 101.0));
        assert_eq!(c[2].1, 1.0);
    }
}
