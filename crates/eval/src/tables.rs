//! Output files of `aoifusion run`: metrics.json, metrics.csv, metrics.md, errors.csv and one
//! trajectory CSV per method (documented in docs/outputs.md).

use std::fs;
use std::io::Write;
use std::path::Path;

use aoifusion_estimate::multilateration::Fix;
use aoifusion_estimate::Estimate;
use aoifusion_preprocess::{GridReference, TimeGrid};

use aoifusion_io::run_files::{write_rows, ErrorRow, ImuStepRow, TrajectoryRow};
use aoifusion_io::tum::{write_tum, TumPose, IDENTITY_XYZW};

use crate::protocol::{MetricsRow, StepError};

/// Writes `rows` as a JSON list.
pub fn write_metrics_json(path: &Path, rows: &[MetricsRow]) -> std::io::Result<()> {
    let text = serde_json::to_string_pretty(rows).map_err(std::io::Error::other)?;
    fs::write(path, text + "\n")
}

/// Writes `rows` as CSV with the same fields.
pub fn write_metrics_csv(path: &Path, rows: &[MetricsRow]) -> std::io::Result<()> {
    let mut w = csv::Writer::from_path(path)?;
    for r in rows {
        w.serialize(r)?;
    }
    w.flush()
}

/// The paper's "Localization Error Statistics" table, one block per protocol.
pub fn metrics_markdown(rows: &[MetricsRow]) -> String {
    let mut out = String::new();
    let mut protocols: Vec<&str> = rows.iter().map(|r| r.protocol.as_str()).collect();
    protocols.dedup();
    for p in protocols {
        out.push_str(&format!(
            "### Localization error statistics (m), protocol `{p}`\n\n"
        ));
        out.push_str(
            "| Method | RMSE | MAE | P50 | P95 | P99 | RMSE x | RMSE y | RMSE z | coverage |\n",
        );
        out.push_str("|---|---|---|---|---|---|---|---|---|---|\n");
        for r in rows.iter().filter(|r| r.protocol == p) {
            out.push_str(&format!(
                "| {} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} |\n",
                r.method,
                r.rmse_m,
                r.mae_m,
                r.p50_m,
                r.p95_m,
                r.p99_m,
                r.rmse_x_m,
                r.rmse_y_m,
                r.rmse_z_m,
                r.coverage
            ));
        }
        out.push('\n');
    }
    out
}

/// Writes per-step errors ([`ErrorRow`]): method, protocol, step, t, ex, ey, ez, e.
pub fn write_errors_csv(
    path: &Path,
    grid: &TimeGrid,
    evaluated: &[(MetricsRow, Vec<StepError>)],
) -> std::io::Result<()> {
    let rows = evaluated.iter().flat_map(|(row, errs)| {
        errs.iter().map(move |e| ErrorRow {
            method: row.method.clone(),
            protocol: row.protocol.clone(),
            step: e.step,
            t: grid.t_s[e.step],
            ex_m: e.err_m.x,
            ey_m: e.err_m.y,
            ez_m: e.err_m.z,
            e_m: e.err_m.norm(),
        })
    });
    write_rows(path, rows)
}

/// Writes one estimate ([`TrajectoryRow`]): step, t, x, y, z (empty before the first
/// estimate), covered, the reference at the step (empty without one), anchors ranged.
pub fn write_trajectory_csv(
    path: &Path,
    grid: &TimeGrid,
    reference: Option<&GridReference>,
    est: &Estimate,
) -> std::io::Result<()> {
    let visible = grid.visible_count();
    let rows = (0..grid.len()).map(|k| {
        let p = est.pos_m[k];
        let r = reference.and_then(|r| r.at(k));
        let sd = est.pos_sigma_m.get(k).copied().flatten();
        TrajectoryRow {
            step: k,
            t: grid.t_s[k],
            x: p.map(|p| p.x),
            y: p.map(|p| p.y),
            z: p.map(|p| p.z),
            covered: u8::from(est.covered[k]),
            ref_x: r.map(|r| r.x),
            ref_y: r.map(|r| r.y),
            ref_z: r.map(|r| r.z),
            anchors_ranged: visible[k],
            sigma_x_m: sd.map(|s| s.x),
            sigma_y_m: sd.map(|s| s.y),
            sigma_z_m: sd.map(|s| s.z),
            spread_m: est.spread_m.get(k).copied().flatten(),
        }
    });
    write_rows(path, rows)
}

/// Writes every fresh multilateration fix: step, t, position, GDOP, RMS residual, anchors
/// used and the fix's standard deviations per axis.
pub fn write_fixes_csv(path: &Path, grid: &TimeGrid, fixes: &[Option<Fix>]) -> std::io::Result<()> {
    let mut w = std::io::BufWriter::new(fs::File::create(path)?);
    writeln!(
        w,
        "step,t,x,y,z,gdop,rms_residual_m,n_anchors,sigma_x_m,sigma_y_m,sigma_z_m"
    )?;
    for (k, f) in fixes.iter().enumerate() {
        if let Some(f) = f {
            let p = f.pos_m;
            let sd = f.sigma_m();
            writeln!(
                w,
                "{k},{},{},{},{},{},{},{},{},{},{}",
                grid.t_s[k], p.x, p.y, p.z, f.gdop, f.rms_residual_m, f.n_anchors, sd.x, sd.y, sd.z
            )?;
        }
    }
    w.flush()
}

/// Writes the calibrated IMU features per grid step ([`ImuStepRow`]): t, specific force
/// (body, m/s^2), angular rate (body, rad/s), gravity-compensated acceleration (local,
/// m/s^2), samples in the step.
pub fn write_imu_steps_csv(path: &Path, grid: &TimeGrid) -> std::io::Result<()> {
    let Some(imu) = &grid.imu else { return Ok(()) };
    let rows = grid.t_s.iter().zip(imu).map(|(&t, s)| {
        let (f, g, a) = (s.accel_b_mps2, s.gyro_b_radps, s.acc_n_mps2);
        ImuStepRow {
            t,
            fx_b: f.x,
            fy_b: f.y,
            fz_b: f.z,
            wx_b: g.x,
            wy_b: g.y,
            wz_b: g.z,
            ax_n: a.x,
            ay_n: a.y,
            az_n: a.z,
            samples: s.samples,
        }
    });
    write_rows(path, rows)
}

/// The steps of `est` that have a position, as TUM poses (attitude where the method
/// estimates it, identity otherwise).
pub fn trajectory_poses(grid: &TimeGrid, est: &Estimate) -> Vec<TumPose> {
    (0..grid.len())
        .filter_map(|k| {
            let p = est.pos_m[k]?;
            Some(TumPose {
                t_s: grid.t_s[k],
                pos_m: [p.x, p.y, p.z],
                quat_xyzw: est
                    .attitude
                    .get(k)
                    .copied()
                    .flatten()
                    .unwrap_or(IDENTITY_XYZW),
            })
        })
        .collect()
}

/// Writes `est` as `trajectory_<method>.tum` content (see [`trajectory_poses`]).
pub fn write_trajectory_tum(path: &Path, grid: &TimeGrid, est: &Estimate) -> std::io::Result<()> {
    let what = if est.attitude.is_empty() {
        "position estimates; the method estimates no attitude, so it is the identity"
    } else {
        "position and attitude (body to local) estimates"
    };
    write_tum(
        path,
        &format!("aoifusion {}: {what}; local frame, m", est.method),
        &trajectory_poses(grid, est),
    )
}

/// Writes the reference at the grid steps that have one as `reference.tum` (identity
/// attitude).
pub fn write_reference_tum(
    path: &Path,
    grid: &TimeGrid,
    reference: &GridReference,
) -> std::io::Result<()> {
    let poses: Vec<TumPose> = (0..grid.len())
        .filter_map(|k| {
            let p = reference.at(k)?;
            Some(TumPose {
                t_s: grid.t_s[k],
                pos_m: [p.x, p.y, p.z],
                quat_xyzw: IDENTITY_XYZW,
            })
        })
        .collect();
    write_tum(
        path,
        "aoifusion reference at the grid steps; attitude not given (identity); local frame, m",
        &poses,
    )
}
