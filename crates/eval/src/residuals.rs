//! Range residuals (measured range minus reference distance) and their statistics: per
//! anchor for a recording, per condition for the Hanyang static files, and by distance.

use std::path::Path;

use aoifusion_core::Recording;
use aoifusion_io::hanyang::read_static_file;
use serde::Serialize;

use crate::metrics::percentile;

/// One residual with its group (anchor id or condition) and the true distance, m.
#[derive(Debug, Clone, PartialEq)]
pub struct Residual {
    /// Group label: `anchor 3`, `LOS`, `NLOS`, ...
    pub group: String,
    /// Range minus reference distance, m.
    pub residual_m: f64,
    /// Reference distance, m.
    pub distance_m: f64,
}

/// Statistics of a set of residuals, m.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ResidualStats {
    /// Group label.
    pub group: String,
    /// Number of residuals.
    pub n: usize,
    /// Mean.
    pub mean_m: f64,
    /// Median.
    pub median_m: f64,
    /// Standard deviation.
    pub std_m: f64,
    /// 95th percentile of |r|.
    pub p95_abs_m: f64,
    /// 99th percentile of |r|.
    pub p99_abs_m: f64,
    /// Share with |r| above `OUTLIER_M`.
    pub outlier_share: f64,
}

/// Threshold for an outlier, m.
pub const OUTLIER_M: f64 = 0.5;

/// Statistics of residuals with the given label.
pub fn stats(group: &str, residuals: &[f64]) -> Option<ResidualStats> {
    if residuals.is_empty() {
        return None;
    }
    let n = residuals.len() as f64;
    let mean = residuals.iter().sum::<f64>() / n;
    let std =
        (residuals.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0)).sqrt();
    let mut sorted = residuals.to_vec();
    sorted.sort_by(f64::total_cmp);
    let mut abs: Vec<f64> = residuals.iter().map(|r| r.abs()).collect();
    abs.sort_by(f64::total_cmp);
    Some(ResidualStats {
        group: group.to_string(),
        n: residuals.len(),
        mean_m: mean,
        median_m: percentile(&sorted, 50.0),
        std_m: std,
        p95_abs_m: percentile(&abs, 95.0),
        p99_abs_m: percentile(&abs, 99.0),
        outlier_share: abs.iter().filter(|&&a| a > OUTLIER_M).count() as f64 / n,
    })
}

/// Residuals of a recording's ranges against its reference, shifting range times by `lag_s`;
/// also returns how many ranges fell outside the reference span (not scored, counted).
pub fn recording_residuals(rec: &Recording, lag_s: f64) -> (Vec<Residual>, usize) {
    let truth = rec.truth_trajectory();
    let mut out = Vec::new();
    let mut outside = 0;
    for r in &rec.uwb {
        let Some(a) = rec.anchor_index(r.anchor_id) else {
            continue;
        };
        match truth.interpolate(r.t_s + lag_s) {
            Some(p) => {
                let d = (p - rec.anchors[a].pos_m).norm();
                out.push(Residual {
                    group: format!("anchor {}", r.anchor_id),
                    residual_m: r.range_m - d,
                    distance_m: d,
                });
            }
            None => outside += 1,
        }
    }
    (out, outside)
}

/// What reading the static folder found besides the residuals.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct StaticReport {
    /// Files read.
    pub files: usize,
    /// Files without any sample (listed).
    pub empty_files: Vec<String>,
    /// Summary rows skipped.
    pub summary_rows: usize,
    /// Blank rows skipped.
    pub blank_rows: usize,
    /// Garbled rows skipped (with their errors).
    pub garbled_rows: Vec<String>,
}

/// Residuals of every file under `Static_measurements/{LOS,NLOS}/height_*/` against the true
/// range from the folder and file names, grouped by condition.
pub fn static_residuals(root: &Path) -> Result<(Vec<Residual>, StaticReport), String> {
    let mut out = Vec::new();
    let mut report = StaticReport::default();
    for cond in ["LOS", "NLOS"] {
        let dir = root.join(cond);
        let heights = std::fs::read_dir(&dir).map_err(|e| {
            format!(
                "{}: {e} (expected the Static_measurements folder with LOS and NLOS inside)",
                dir.display()
            )
        })?;
        let mut files: Vec<_> = heights
            .flatten()
            .flat_map(|h| {
                std::fs::read_dir(h.path())
                    .into_iter()
                    .flatten()
                    .flatten()
                    .map(|f| f.path())
            })
            .filter(|p| p.extension().is_some_and(|e| e == "csv"))
            .collect();
        files.sort();
        for f in files {
            let file = read_static_file(&f).map_err(|e| e.to_string())?;
            report.files += 1;
            report.summary_rows += file.summary_rows;
            report.blank_rows += file.blank_rows;
            report
                .garbled_rows
                .extend(file.bad_rows.iter().map(|e| e.to_string()));
            if file.samples.is_empty() {
                report.empty_files.push(f.display().to_string());
            }
            for s in &file.samples {
                out.push(Residual {
                    group: cond.to_string(),
                    residual_m: s.distance_m - file.true_range_m,
                    distance_m: file.true_range_m,
                });
            }
        }
    }
    Ok((out, report))
}

/// Statistics per group, in order of first appearance, then over all residuals.
pub fn stats_by_group(residuals: &[Residual]) -> Vec<ResidualStats> {
    let mut groups: Vec<&str> = Vec::new();
    for r in residuals {
        if !groups.contains(&r.group.as_str()) {
            groups.push(&r.group);
        }
    }
    groups.sort();
    let mut out: Vec<ResidualStats> = groups
        .iter()
        .filter_map(|g| {
            stats(
                g,
                &residuals
                    .iter()
                    .filter(|r| r.group == *g)
                    .map(|r| r.residual_m)
                    .collect::<Vec<_>>(),
            )
        })
        .collect();
    if groups.len() > 1 {
        out.extend(stats(
            "all",
            &residuals.iter().map(|r| r.residual_m).collect::<Vec<_>>(),
        ));
    }
    out
}

/// Statistics per group and distance bin of `bin_m` metres (label `GROUP [a, b) m`).
pub fn stats_by_distance(residuals: &[Residual], bin_m: f64) -> Vec<ResidualStats> {
    let mut keys: Vec<(String, i64)> = residuals
        .iter()
        .map(|r| (r.group.clone(), (r.distance_m / bin_m).floor() as i64))
        .collect();
    keys.sort();
    keys.dedup();
    keys.iter()
        .filter_map(|(g, b)| {
            let sel: Vec<f64> = residuals
                .iter()
                .filter(|r| &r.group == g && (r.distance_m / bin_m).floor() as i64 == *b)
                .map(|r| r.residual_m)
                .collect();
            stats(
                &format!(
                    "{g} [{:.0}, {:.0}) m",
                    *b as f64 * bin_m,
                    (*b + 1) as f64 * bin_m
                ),
                &sel,
            )
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn statistics_of_a_hand_made_set() {
        let s = stats("g", &[0.1, -0.1, 0.3, 1.0]).unwrap();
        assert!((s.mean_m - 0.325).abs() < 1e-12);
        assert!((s.median_m - 0.2).abs() < 1e-12);
        assert!((s.outlier_share - 0.25).abs() < 1e-12);
        assert_eq!(s.n, 4);
    }
}
