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
