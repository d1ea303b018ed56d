//! The Hanyang importer on mutated copies of a small run folder written here (its formats:
//! `A<id>.csv` range files with nanosecond stamps, `trajectory.csv`): it never panics, and
//! every problem names a file of the folder and, inside a table, its line.

use std::fs;
use std::path::Path;

use aoifusion_io::hanyang::import_dynamic_run;

mod common;
use common::{fuzz_cases, mutate, Lcg};

/// Writes a valid run: four anchors ranged in turn at 10 Hz for 6 s and the trajectory at
/// 8 Hz, into `dir/Trajectory_A/Case_1`; returns that folder.
fn small_run(dir: &Path) -> std::path::PathBuf {
    let run = dir.join("Trajectory_A").join("Case_1");
    fs::create_dir_all(&run).unwrap();
    let t0: u64 = 1_734_501_485_000_000_000;
    let anchors = [
        (3, 0.69, 0.87, 0.5),
        (5, 30.2, 1.1, 0.6),
        (9, 29.8, 20.4, 0.5),
        (12, 0.4, 19.9, 0.7),
    ];
    for (i, (id, x, y, z)) in anchors.iter().enumerate() {
        let mut text = String::from(
            "%time,field.stamp,field.id,field.x,field.y,field.z,field.distanceFromTag,field.rssi,field.rssi_fp\n",
        );
        for k in 0..60u64 {
            let stamp = t0 + k * 100_000_000 + i as u64 * 20_000_000;
            let d = 6.0 + 0.05 * k as f64 + i as f64;
            text += &format!(
                "{},{stamp},{id},{x},{y},{z},{d},-79.0,-80.4\n",
                stamp + 240_000
            );
        }
        fs::write(run.join(format!("A{id}.csv")), text).unwrap();
    }
    let mut traj = String::from("timestamp,x,y,z,heading_degrees\n");
    for k in 0..48u64 {
        let t = (t0 + k * 125_000_000) as f64;
        traj += &format!("{t:e},{},{},0.0,0.0\n", 2.0 + 0.1 * k as f64, 3.0);
    }
    fs::write(run.join("trajectory.csv"), traj).unwrap();
    run
}

#[test]
fn the_small_run_imports() {
    let dir = tempfile::tempdir().unwrap();
    let imported = import_dynamic_run(&small_run(dir.path()), None).unwrap();
    assert_eq!(imported.recording.anchors.len(), 4);
    assert_eq!(imported.recording.uwb.len(), 240);
    assert_eq!(imported.recording.truth.len(), 48);
}

#[test]
fn mutated_runs_never_panic_and_every_problem_names_its_file() {
    let files = ["A3.csv", "A5.csv", "A9.csv", "A12.csv", "trajectory.csv"];
    let cases = fuzz_cases();
    let mut rng = Lcg(0x4A4E);
    let mut rejected = 0;
    for case in 0..cases {
        let dir = tempfile::tempdir().unwrap();
        let run = small_run(dir.path());
        let name = files[rng.below(files.len())];
        let path = run.join(name);
        let text = fs::read_to_string(&path).unwrap();
        fs::write(&path, mutate(&text, &mut rng)).unwrap();
        let Ok(result) = std::panic::catch_unwind(|| import_dynamic_run(&run, None)) else {
            panic!("case {case}: importing a mutated {name} panicked");
        };
        if let Err(err) = result {
            rejected += 1;
            for p in &err.problems {
                assert!(p.file.starts_with(&run), "case {case}: {p}");
                // inside a table a problem names its line; only whole-file ones may not
                let whole_file = ["missing", "empty", "no data rows", "cannot"]
                    .iter()
                    .any(|w| p.message.contains(w));
                assert!(p.line.is_some() || whole_file, "case {case} ({name}): {p}");
            }
        }
    }
    assert!(rejected > cases / 10, "{rejected} of {cases} rejected");
}
