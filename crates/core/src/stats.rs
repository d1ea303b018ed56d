//! Order statistics shared by evaluation, the report and the learned methods' scaling.

/// Percentile `q` (0..100) of sorted values, linear interpolation between order statistics
/// (numpy's default); NaN for no values.
pub fn percentile(sorted: &[f64], q: f64) -> f64 {
    match sorted.len() {
        0 => f64::NAN,
        1 => sorted[0],
        n => {
            let pos = q / 100.0 * (n - 1) as f64;
            let lo = pos.floor() as usize;
            let hi = (lo + 1).min(n - 1);
            sorted[lo] + (sorted[hi] - sorted[lo]) * (pos - lo as f64)
        }
    }
}

/// Percentile `q` (0..100) as the order statistic nearest to it (no interpolation: always a
/// value of the set); sorts `values`; NaN for no values.
pub fn nearest_rank(mut values: Vec<f64>, q: f64) -> f64 {
    if values.is_empty() {
        return f64::NAN;
    }
    values.sort_by(f64::total_cmp);
    values[((q / 100.0) * (values.len() - 1) as f64).round() as usize]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interpolated_and_nearest_rank_on_a_known_set() {
        let v = [1.0, 2.0, 3.0, 4.0];
        assert_eq!(percentile(&v, 50.0), 2.5);
        assert_eq!(percentile(&v, 100.0), 4.0);
        assert_eq!(percentile(&[7.0], 95.0), 7.0);
        assert!(percentile(&[], 50.0).is_nan());
        assert_eq!(nearest_rank(vec![4.0, 1.0, 3.0, 2.0], 50.0), 3.0);
        assert_eq!(nearest_rank(vec![4.0, 1.0, 3.0, 2.0], 0.0), 1.0);
    }
}
