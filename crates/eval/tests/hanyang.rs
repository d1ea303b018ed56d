//! The Hanyang real data: import, the authors' scoring reproduced on their own LS estimates,
//! our robust multilateration at or below their LS on every run, and the residuals of the
//! static files. Skips, with a message, when ../shared/data is absent.

use std::path::{Path, PathBuf};

use aoifusion_core::Vec3;
use aoifusion_eval::hanyang;
use aoifusion_eval::pipeline::{
    evaluate_all, prepare, run_methods, Method, PipelineConfig, PipelineError,
};
use aoifusion_eval::residuals::{static_residuals, stats_by_group};
use aoifusion_io::hanyang::import_dynamic_run;
use aoifusion_preprocess::GridConfig;

const RUNS: [&str; 6] = [
    "LOS/Trajectory_A/Case_1",
    "LOS/Trajectory_A/Case_2",
    "LOS/Trajectory_B/Case_3",
    "NLOS/Trajectory_A/Case_1",
    "NLOS/Trajectory_B/Case_3",
    "NLOS/Trajectory_B/Case_4",
];

fn data_root() -> Option<PathBuf> {
    aoifusion_io::shared_data::dataset("hanyang-outdoor")
        .map_err(|why| eprintln!("skipped: {why}"))
        .ok()
}

/// `LS RMSE: x m` and `LS RMSE_2d: y` from RMSD_results.txt.
fn published(run: &Path, what: &str) -> (f64, f64) {
    let text = std::fs::read_to_string(run.join("RMSD_results.txt")).unwrap();
    let value = |key: &str| {
        text.lines()
            .find_map(|l| l.strip_prefix(key))
            .map(|v| v.trim().trim_end_matches(" m").parse::<f64>().unwrap())
            .unwrap()
    };
    (
        value(&format!("{what} RMSE: ")),
        value(&format!("{what} RMSE_2d: ")),
    )
}

fn estimates_csv(path: &Path) -> Vec<(f64, Vec3)> {
    let mut r = csv::Reader::from_path(path).unwrap();
    r.records()
        .map(|rec| {
            let rec = rec.unwrap();
            let v: Vec<f64> = (0..4).map(|i| rec[i].parse().unwrap()).collect();
            (v[0] * 1e-9, Vec3::new(v[1], v[2], v[3]))
        })
        .collect()
}

fn rmse(errs: &[Vec3], horizontal: bool) -> f64 {
    (errs
        .iter()
        .map(|e| {
            if horizontal {
                e.x * e.x + e.y * e.y
            } else {
                e.norm_squared()
            }
        })
        .sum::<f64>()
        / errs.len() as f64)
        .sqrt()
}

#[test]
fn the_authors_scoring_reproduces_their_published_numbers() {
    let Some(root) = data_root() else { return };
    for run in RUNS {
        let dir = root.join("Dynamic_measurements").join(run);
        let imported = import_dynamic_run(&dir, None).unwrap();
        let rec = &imported.recording;
        assert!(!rec.meta.has_imu && rec.imu.is_empty() && rec.anchors.len() == 4);
        assert_eq!(
            rec.meta.scoring.as_ref().unwrap().variant,
            if run.contains("_A") { "A" } else { "B" }
        );
        for what in ["LS", "ESKF"] {
            let est = estimates_csv(&dir.join(format!("{what}.csv")));
            let errs = hanyang::errors(&est, &rec.truth, &imported.trajectory, 0.0);
            let (want3, want2) = published(&dir, what);
            assert!(
                (rmse(&errs, false) - want3).abs() < 1e-6,
                "{run} {what}: {} vs {want3}",
                rmse(&errs, false)
            );
            assert!((rmse(&errs, true) - want2).abs() < 1e-6, "{run} {what} 2D");
        }
    }
}

#[test]
fn robust_multilateration_is_at_or_below_the_authors_ls_on_every_run() {
    let Some(root) = data_root() else { return };
    let cfg = PipelineConfig {
        grid: GridConfig { rate_hz: 10.0 },
        ..PipelineConfig::default()
    };
    for run in RUNS {
        let dir = root.join("Dynamic_measurements").join(run);
        let rec = import_dynamic_run(&dir, None).unwrap().recording;
        let prep = prepare(&rec, &cfg).unwrap();
        let reference = aoifusion_eval::Reference::of(&rec, &prep.grid).unwrap();
        let est = run_methods(&rec, &prep, &[Method::UwbOnly, Method::UwbRobust], &cfg).unwrap();
        let rows = evaluate_all(&prep, &reference, &est, &cfg);
        let row = |m: &str, p: &str| {
            rows.iter()
                .map(|(r, _)| r)
                .find(|r| r.method == m && r.protocol == p)
                .unwrap()
                .clone()
        };
        let (ls3, _) = published(&dir, "LS");
        let ours = row("uwb-robust", "hanyang");
        assert!(
            ours.rmse_m <= ls3,
            "{run}: ours {} vs LS {ls3}",
            ours.rmse_m
        );
        // held ranges score more epochs than plain four-anchor steps
        assert!(
            ours.coverage > row("uwb-only", "hanyang").coverage,
            "{run}: coverage"
        );
        assert!(
            rows.iter().any(|(r, _)| r.protocol == "hanyang-lag")
                && rows.iter().any(|(r, _)| r.protocol == "absolute-run")
        );
        // methods that need an IMU refuse clearly
        let err = run_methods(&rec, &prep, &[Method::LcAkf], &cfg).unwrap_err();
        assert!(
            matches!(err, PipelineError::Estimate(_)) && err.to_string().contains("needs an IMU"),
            "{err}"
        );
    }
}

#[test]
fn importer_refuses_a_folder_that_is_not_a_run() {
    let dir = tempfile::tempdir().unwrap();
    let err = import_dynamic_run(dir.path(), Some("A"))
        .unwrap_err()
        .to_string();
    assert!(err.contains("not a Hanyang dynamic run folder"), "{err}");
    let err = import_dynamic_run(dir.path(), None)
        .unwrap_err()
        .to_string();
    assert!(err.contains("--trajectory"), "{err}");
    let err = import_dynamic_run(&dir.path().join("nope"), Some("A"))
        .unwrap_err()
        .to_string();
    assert!(err.contains("does not exist"), "{err}");
}

#[test]
fn static_residuals_match_the_dataset_description() {
    let Some(root) = data_root() else { return };
    let (res, report) = static_residuals(&root.join("Static_measurements")).unwrap();
    assert!(report.files > 700 && !report.empty_files.is_empty());
    let stats = stats_by_group(&res);
    let los = stats.iter().find(|s| s.group == "LOS").unwrap();
    let nlos = stats.iter().find(|s| s.group == "NLOS").unwrap();
    // README: LOS mean +0.21 m, std 0.10 m; NLOS mean +0.26 m, std 0.10 m
    assert!(
        (los.mean_m - 0.21).abs() < 0.02 && (los.std_m - 0.10).abs() < 0.02,
        "{los:?}"
    );
    assert!(
        (nlos.mean_m - 0.26).abs() < 0.02 && (nlos.std_m - 0.10).abs() < 0.02,
        "{nlos:?}"
    );
}
