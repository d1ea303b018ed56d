//! `export`: the trajectories of a run folder in the TUM format, for folders written before
//! `run` wrote `.tum` files itself (their attitude is the identity: the CSV files hold
//! positions only).

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use aoifusion_io::run_files::{read_rows, TrajectoryRow};
use aoifusion_io::tum::{write_tum, TumPose, IDENTITY_XYZW};

/// Writes `trajectory_<method>.tum` next to every `trajectory_<method>.csv` of `run`, and
/// `reference.tum` from the reference column of the first; returns the files written.
pub fn export_tum(run: &Path) -> Result<Vec<PathBuf>> {
    let mut csvs: Vec<PathBuf> = std::fs::read_dir(run)
        .with_context(|| format!("cannot read the run folder {}", run.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.extension().is_some_and(|x| x == "csv")
                && p.file_name()
                    .and_then(|n| n.to_str())
                    .is_some_and(|n| n.starts_with("trajectory_"))
        })
        .collect();
    csvs.sort();
    if csvs.is_empty() {
        bail!(
            "{} holds no trajectory_<method>.csv (is it a folder written by `aoifusion run`?)",
            run.display()
        );
    }
    let mut written = Vec::new();
    let mut reference: Vec<TumPose> = Vec::new();
    for csv in &csvs {
        let rows: Vec<TrajectoryRow> = read_rows(csv).map_err(anyhow::Error::msg)?;
        let pose = |t_s: f64, p: [f64; 3]| TumPose {
            t_s,
            pos_m: p,
            quat_xyzw: IDENTITY_XYZW,
        };
        let poses: Vec<TumPose> = rows
            .iter()
            .filter_map(|r| r.position().map(|p| pose(r.t, p)))
            .collect();
        if reference.is_empty() {
            reference = rows
                .iter()
                .filter_map(|r| r.reference().map(|p| pose(r.t, p)))
                .collect();
        }
        let path = csv.with_extension("tum");
        let name = path.file_stem().and_then(|s| s.to_str()).unwrap_or("");
        write_tum(
            &path,
            &format!("aoifusion {name} (exported from CSV: positions only, identity attitude); local frame, m"),
            &poses,
        )?;
        written.push(path);
    }
    if !reference.is_empty() {
        let path = run.join("reference.tum");
        write_tum(
            &path,
            "aoifusion reference at the grid steps; attitude not given (identity); local frame, m",
            &reference,
        )?;
        written.push(path);
    }
    Ok(written)
}
