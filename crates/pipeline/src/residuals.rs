//! `residuals`: range residuals (range minus reference distance) of a recording or of the
//! Hanyang static measurements, with statistics per anchor or condition and by distance.

use std::fmt::Write;
use std::path::Path;

use anyhow::{bail, Context, Result};
use aoifusion_eval::residuals::{
    recording_residuals, static_residuals, stats_by_distance, stats_by_group, ResidualStats,
    OUTLIER_M,
};

use crate::source::load_recording;

/// Where the residuals come from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ResidualSource<'a> {
    /// A recording, its range times shifted by `lag_s` before comparing.
    Recording {
        /// The folder.
        dir: &'a Path,
        /// Shift of the range times, s.
        lag_s: f64,
    },
    /// The Hanyang `Static_measurements` folder.
    Static(&'a Path),
}

fn residual_table(s: &mut String, title: &str, rows: &[ResidualStats]) {
    let _ = writeln!(s, "{title}");
    let _ = writeln!(
        s,
        "{:<28} {:>7} {:>8} {:>8} {:>7} {:>8} {:>8} {:>8}",
        "group", "n", "mean", "median", "std", "P95|r|", "P99|r|", "outliers"
    );
    for r in rows {
        let _ = writeln!(
            s,
            "{:<28} {:>7} {:>8.3} {:>8.3} {:>7.3} {:>8.3} {:>8.3} {:>7.2}%",
            r.group,
            r.n,
            r.mean_m,
            r.median_m,
            r.std_m,
            r.p95_abs_m,
            r.p99_abs_m,
            100.0 * r.outlier_share
        );
    }
}

/// Computes the statistics in `bin_m` distance bins, writes them as JSON to `json` if given;
/// returns the tables.
pub fn residuals(source: ResidualSource, bin_m: f64, json: Option<&Path>) -> Result<String> {
    if !(bin_m.is_finite() && bin_m > 0.0) {
        bail!("--bin-m must be a positive number");
    }
    let (res, note) = match source {
        ResidualSource::Recording { dir, lag_s } => {
            let rec = load_recording(dir)?;
            if rec.truth.is_empty() {
                bail!(
                    "{} has no reference trajectory (truth.csv): a residual is a range minus the reference distance",
                    dir.display()
                );
            }
            let (res, outside) = recording_residuals(&rec, lag_s);
            (
                res,
                serde_json::json!({ "recording": dir.display().to_string(), "lag_s": lag_s, "ranges_outside_reference_span": outside }),
            )
        }
        ResidualSource::Static(dir) => {
            let (res, report) = static_residuals(dir).map_err(anyhow::Error::msg)?;
            eprintln!("{} files, {} empty, {} summary rows and {} blank rows skipped, {} garbled rows skipped", report.files, report.empty_files.len(), report.summary_rows, report.blank_rows, report.garbled_rows.len());
            for g in &report.garbled_rows {
                eprintln!("  skipped: {g}");
            }
            (res, serde_json::to_value(&report)?)
        }
    };
    if res.is_empty() {
        bail!("no residual could be computed");
    }
    let groups = stats_by_group(&res);
    let by_distance = stats_by_distance(&res, bin_m);
    let mut s = String::new();
    residual_table(
        &mut s,
        "residuals (range minus reference distance), m",
        &groups,
    );
    s.push('\n');
    residual_table(
        &mut s,
        &format!("by distance ({bin_m} m bins)"),
        &by_distance,
    );
    if let Some(path) = json {
        let doc = serde_json::json!({ "source": note, "outlier_threshold_m": OUTLIER_M, "groups": groups, "by_distance": by_distance });
        std::fs::write(path, serde_json::to_string_pretty(&doc)? + "\n")
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    Ok(s)
}
