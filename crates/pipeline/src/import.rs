//! Writing recordings: a simulated scenario, or an imported public dataset.

use std::path::Path;

use anyhow::{Context, Result};
use aoifusion_io::write_recording;

use crate::source::{load_scenario, Source};

/// Simulates `scenario` with `seed` into the recording folder `out`; returns a summary line.
pub fn simulate(scenario: &Source, seed: u64, out: &Path) -> Result<String> {
    let scenario = load_scenario(scenario)?;
    let rec = aoifusion_sim::simulate(&scenario, seed)?;
    write_recording(out, &rec)
        .with_context(|| format!("cannot write the recording to {}", out.display()))?;
    Ok(format!(
        "wrote {} ({} ranges, {} IMU samples, {} reference samples)",
        out.display(),
        rec.uwb.len(),
        rec.imu.len(),
        rec.truth.len()
    ))
}

/// Imports one dynamic run of the Hanyang dataset into `out`; returns the summary lines.
pub fn import_hanyang(run: &Path, trajectory: Option<&str>, out: &Path) -> Result<Vec<String>> {
    let imported = aoifusion_io::hanyang::import_dynamic_run(run, trajectory)
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    write_recording(out, &imported.recording)
        .with_context(|| format!("cannot write the recording to {}", out.display()))?;
    let per_anchor: Vec<String> = imported
        .ranges_per_anchor
        .iter()
        .map(|(id, n)| format!("{id}: {n}"))
        .collect();
    let mut lines = vec![format!(
        "wrote {} (trajectory {}, ranges per anchor {}, {} reference samples, no IMU)",
        out.display(),
        imported.trajectory,
        per_anchor.join(", "),
        imported.recording.truth.len()
    )];
    if imported.out_of_order > 0 {
        lines.push(format!("warning: {} ranges had a sensor stamp before the previous row of their file; they were sorted into place", imported.out_of_order));
    }
    Ok(lines)
}

/// Imports the CSV data set that the column map `map` describes into `out` and reads it
/// back through the recording reader (its checks); returns the summary lines.
pub fn import_csv(map: &Path, out: &Path) -> Result<Vec<String>> {
    let rec = aoifusion_io::csv_map::import_csv_map(map).map_err(|e| anyhow::anyhow!("{e}"))?;
    write_and_check(&rec, out)
}

/// Writes `rec` to `out` and reads it back through the recording reader (its checks);
/// returns the summary line and the reader's warnings.
fn write_and_check(rec: &aoifusion_core::Recording, out: &Path) -> Result<Vec<String>> {
    write_recording(out, rec)
        .with_context(|| format!("cannot write the recording to {}", out.display()))?;
    let back = aoifusion_io::read_recording(out).map_err(|e| anyhow::anyhow!("{e}"))?;
    let mut lines = vec![format!(
        "wrote {} ({} ranges to {} anchors, {} IMU samples, {} reference samples, {} rangefinder readings)",
        out.display(),
        rec.uwb.len(),
        rec.anchors.len(),
        rec.imu.len(),
        rec.truth.len(),
        rec.height.len()
    )];
    lines.extend(back.warnings.iter().map(|w| w.to_string()));
    Ok(lines)
}

/// The topics of a ROS log as lines: name, message type, count, and whether it decodes.
pub fn list_ros(file: &Path, format: aoifusion_ros::LogFormat) -> Result<Vec<String>> {
    let log = aoifusion_ros::RosLog::open(file, format)?;
    let width = log
        .topics
        .iter()
        .map(|t| t.name.len())
        .max()
        .unwrap_or(5)
        .max(5);
    let type_width = log
        .topics
        .iter()
        .map(|t| t.type_name.len())
        .max()
        .unwrap_or(4)
        .max(4);
    let mut lines = vec![format!(
        "{:<width$}  {:<type_width$}  {:>8}  decodes",
        "topic", "type", "messages"
    )];
    lines.extend(log.topics.iter().map(|t| {
        let decodes = t
            .decoder_problem()
            .map_or("yes".to_string(), |why| format!("no: {why}"));
        format!(
            "{:<width$}  {:<type_width$}  {:>8}  {decodes}",
            t.name, t.type_name, t.count
        )
    }));
    Ok(lines)
}

/// Imports the topics `opts` names from a ROS log into `out`, reads the recording back
/// through the reader (its checks); returns the summary and the import's report.
pub fn import_ros(
    file: &Path,
    format: aoifusion_ros::LogFormat,
    opts: &aoifusion_ros::ImportOptions,
    out: &Path,
) -> Result<Vec<String>> {
    let log = aoifusion_ros::RosLog::open(file, format)?;
    let imported = aoifusion_ros::import_log(&log, opts)?;
    let mut lines = write_and_check(&imported.recording, out)?;
    lines.extend(imported.report.lines());
    Ok(lines)
}

/// Imports one drone of a MILUV experiment into `out`; returns the summary lines (what was
/// kept, what was left out, and the DS-TWR formula checked on the real stamps).
pub fn import_miluv(
    dir: &Path,
    drone: &str,
    constellation: &str,
    out: &Path,
) -> Result<Vec<String>> {
    let imported = aoifusion_io::miluv::import_miluv(dir, drone, constellation)
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    write_recording(out, &imported.recording)
        .with_context(|| format!("cannot write the recording to {}", out.display()))?;
    let rec = &imported.recording;
    let t = &imported.tof;
    Ok(vec![
        format!(
            "wrote {} ({} tag-to-anchor ranges from tags {}, {} IMU samples, {} reference poses with attitude, {} anchors)",
            out.display(),
            imported.tag_to_anchor,
            rec.tags.iter().map(|t| t.id.to_string()).collect::<Vec<_>>().join(" and "),
            rec.imu.len(),
            rec.truth.len(),
            rec.anchors.len()
        ),
        format!("left out: {} drone-to-drone ranges (the recording format has fixed anchors only)", imported.drone_to_drone),
        format!(
            "DS-TWR check on {} ranges: c * ToF of the raw stamps minus the raw range: mean {:+.4} m, max |.| {:.4} m; of the corrected stamps minus the calibrated range: mean {:+.4} m, max |.| {:.4} m; calibrated minus raw range: mean {:+.3} m, max |.| {:.3} m",
            t.n, t.raw.mean_m, t.raw.max_abs_m, t.calibrated.mean_m, t.calibrated.max_abs_m, t.calibration.mean_m, t.calibration.max_abs_m
        ),
    ])
}
