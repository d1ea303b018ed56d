//! The real binary in a temporary folder: the main job, validation, scenarios, errors.

mod binary;

use std::path::{Path, PathBuf};
use std::process::Command;

use binary::{aoifusion, predict, refused, text};

#[test]
fn run_writes_every_documented_output() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let o = aoifusion(&[
        "run",
        "--scenario",
        "nordkette",
        "--seed",
        "2",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    for f in [
        "metrics.json",
        "metrics.csv",
        "metrics.md",
        "errors.csv",
        "trajectory_uwb-only.csv",
        "trajectory_lc-akf.csv",
        "fixes_uwb-only.csv",
        "run.json",
        "scenario.toml",
        "recording/uwb.csv",
    ] {
        assert!(out.join(f).is_file(), "missing {f}\n{}", text(&o));
    }
    let rows: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    let rows = rows.as_array().unwrap();
    // the default methods: the seven classical ones, two protocols each
    assert_eq!(rows.len(), 14);
    for key in [
        "method", "protocol", "rmse_m", "mae_m", "p50_m", "p95_m", "p99_m", "rmse_x_m", "rmse_y_m",
        "rmse_z_m", "coverage",
    ] {
        assert!(rows.iter().all(|r| r.get(key).is_some()), "rows lack {key}");
    }
    let protocols: Vec<&str> = rows
        .iter()
        .map(|r| r["protocol"].as_str().unwrap())
        .collect();
    assert!(protocols.contains(&"absolute") && protocols.contains(&"window-relative"));
    let md = std::fs::read_to_string(out.join("metrics.md")).unwrap();
    assert!(md.contains("| uwb-only |") && md.contains("| lc-akf |"));
    // same seed, same numbers
    let again = dir.path().join("again");
    assert!(
        aoifusion(&["run", "--seed", "2", "--out", again.to_str().unwrap()])
            .status
            .success()
    );
    assert_eq!(
        std::fs::read_to_string(out.join("metrics.json")).unwrap(),
        std::fs::read_to_string(again.join("metrics.json")).unwrap()
    );
    // and the simulated recording runs again from disk with the same result
    let from_disk = dir.path().join("disk");
    let o = aoifusion(&[
        "run",
        "--recording",
        out.join("recording").to_str().unwrap(),
        "--out",
        from_disk.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    assert_eq!(
        std::fs::read_to_string(out.join("metrics.json")).unwrap(),
        std::fs::read_to_string(from_disk.join("metrics.json")).unwrap()
    );
}

#[test]
fn simulate_then_validate_prints_a_summary() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("rec");
    let o = aoifusion(&[
        "simulate",
        "--scenario",
        "nordkette",
        "--seed",
        "5",
        "--out",
        rec.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let o = aoifusion(&["validate", rec.to_str().unwrap()]);
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success()
            && out.contains("valid")
            && out.contains("400.00 Hz")
            && out.contains("4:"),
        "{}",
        text(&o)
    );
}

/// A batch runs its recordings side by side, so each of their notes and warnings names the
/// recording it is about.
#[test]
fn a_batch_names_the_recording_in_each_warning() {
    let dir = tempfile::tempdir().unwrap();
    let mut recs = Vec::new();
    for (name, seed) in [("flight-a", "0"), ("flight-b", "1")] {
        let rec = dir.path().join(name);
        let o = aoifusion(&[
            "simulate",
            "--scenario",
            "drone-lab",
            "--seed",
            seed,
            "--out",
            rec.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", text(&o));
        recs.push(rec.to_str().unwrap().to_string());
    }
    let out = dir.path().join("batch");
    let o = aoifusion(&[
        "batch",
        "--recordings",
        &recs[0],
        &recs[1],
        "--methods",
        "uwb-only,range-ekf",
        "--out",
        out.to_str().unwrap(),
    ]);
    let printed = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{}", text(&o));
    // one range a second: multilateration never has a fix, on either recording
    for name in ["flight-a", "flight-b"] {
        assert!(
            printed.contains(&format!("{name}: warning: nothing scored for `uwb-only`")),
            "{printed}"
        );
    }
    assert!(!printed.contains("\nwarning:"), "{printed}");
}

/// Without a fix `tc-rts` smooths several starts: the run writes how far the others that fit
/// about as well lie, in run.json, per step in its trajectory, and as a report figure.
#[test]
fn a_smoother_from_several_starts_writes_how_far_the_alternatives_lie() {
    use aoifusion_io::run_files::{read_rows, TrajectoryRow};
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let o = aoifusion(&[
        "run",
        "--scenario",
        "drone-lab",
        "--seed",
        "0",
        "--methods",
        "tc-rts",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let run: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("run.json")).unwrap()).unwrap();
    let spread = &run["method_info"]["tc-rts"]["solution_spread"];
    assert_eq!(spread["runs"], 8, "{spread}");
    let rows: Vec<TrajectoryRow> = read_rows(&out.join("trajectory_tc-rts.csv")).unwrap();
    assert!(rows
        .iter()
        .all(|r| r.spread_m.is_some() == r.x.is_some() && r.spread_m.is_none_or(|d| d >= 0.0)));
    assert!(out.join("report/fig_solution_spread.svg").is_file());
    // the simulated drone is determined: no warning
    assert!(!text(&o).contains("undetermined"), "{}", text(&o));
}

#[test]
fn validate_lists_every_problem_and_fails() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("rec");
    assert!(
        aoifusion(&["simulate", "--seed", "1", "--out", rec.to_str().unwrap()])
            .status
            .success()
    );
    let uwb = std::fs::read_to_string(rec.join("uwb.csv")).unwrap();
    let mut lines: Vec<String> = uwb.lines().map(String::from).collect();
    lines[2] = "0.1,77,12.0,,,,".into();
    lines[5] = "0.2,1,-1.0,,,,".into();
    std::fs::write(rec.join("uwb.csv"), lines.join("\n")).unwrap();
    let o = aoifusion(&["validate", rec.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("uwb.csv:3: column `anchor_id`: unknown anchor 77"),
        "{}",
        text(&o)
    );
    assert!(
        err.contains("uwb.csv:6: column `range_m`: negative range"),
        "{}",
        text(&o)
    );
}

#[test]
fn scenario_show_round_trips_through_scenario_file() {
    let dir = tempfile::tempdir().unwrap();
    let o = aoifusion(&["scenario", "show", "nordkette"]);
    assert!(o.status.success());
    let toml = String::from_utf8_lossy(&o.stdout)
        .replace("range_limit_m = 380.0", "range_limit_m = 300.0");
    let file = dir.path().join("mine.toml");
    std::fs::write(&file, toml).unwrap();
    let rec = dir.path().join("rec");
    let o = aoifusion(&[
        "simulate",
        "--scenario-file",
        file.to_str().unwrap(),
        "--seed",
        "3",
        "--out",
        rec.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
}

#[test]
fn user_errors_are_clear() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("o");
    let o = aoifusion(&[
        "run",
        "--methods",
        "uwb-only,magic",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        String::from_utf8_lossy(&o.stderr)
            .contains("unknown method `magic` (available: uwb-only, uwb-robust, lc-akf"),
        "{}",
        text(&o)
    );
    let o = aoifusion(&[
        "simulate",
        "--scenario",
        "everest",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("unknown scenario `everest`"),
        "{}",
        text(&o)
    );
    let bad = dir.path().join("bad.toml");
    std::fs::write(&bad, "name = 1\n").unwrap();
    let o = aoifusion(&[
        "simulate",
        "--scenario-file",
        bad.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("bad.toml"),
        "{}",
        text(&o)
    );
    let o = aoifusion(&[
        "run",
        "--methods",
        "range-rts",
        "--q-accel",
        "fast",
        "--out",
        out.to_str().unwrap(),
    ]);
    // a typed flag: clap refuses the value as a usage error (exit code 2), with its reason
    assert_eq!(o.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&o.stderr)
            .contains("q_accel `fast` is neither `auto` nor a positive number"),
        "{}",
        text(&o)
    );
    let o = aoifusion(&[
        "run",
        "--methods",
        "aoi-fusionnet",
        "--train-rides",
        "0",
        "--val-rides",
        "2",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("--val-rides (2) moves extra rides"),
        "{}",
        text(&o)
    );
    // a two-number flag given one number, and a bias sigma that is not positive
    for (flag, value, says) in [
        (
            "--net-bias",
            "0.1",
            "--net-bias takes two numbers, SIGMA,TAU; got 1",
        ),
        ("--net-bias", "0,10", "sigma_mps and tau_s must be positive"),
        (
            "--height-prior",
            "1.0",
            "--height-prior takes two numbers, Z,SIGMA; got 1",
        ),
    ] {
        let o = aoifusion(&["run", flag, value, "--out", out.to_str().unwrap()]);
        assert_eq!(o.status.code(), Some(1), "{}", text(&o));
        assert!(
            String::from_utf8_lossy(&o.stderr).contains(says),
            "{}",
            text(&o)
        );
    }
    // an ablation variant that does not exist is named, with the ones that do, before any work
    let o = aoifusion(&[
        "ablation",
        "--variants",
        "att-aoi,no-lstm",
        "--context-steps",
        "0",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("unknown ablation variant `no-lstm`")
            && err.contains("att-aoi-norate)")
            && !err.contains("nocontext"),
        "{}",
        text(&o)
    );
    assert!(!Path::new(&out).join("metrics.json").exists());
}

#[test]
fn import_hanyang_then_run_writes_the_authors_protocol() {
    let run = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/data/hanyang-outdoor/Dynamic_measurements/LOS/Trajectory_B/Case_3");
    if !run.is_dir() {
        eprintln!("skipped: {} not found", run.display());
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("rec");
    let o = aoifusion(&[
        "import",
        "hanyang",
        "--run",
        run.to_str().unwrap(),
        "--out",
        rec.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let o = aoifusion(&["validate", rec.to_str().unwrap()]);
    assert!(
        o.status.success() && String::from_utf8_lossy(&o.stdout).contains("imu             none"),
        "{}",
        text(&o)
    );
    let out = dir.path().join("out");
    let o = aoifusion(&[
        "run",
        "--recording",
        rec.to_str().unwrap(),
        "--methods",
        "uwb-only,uwb-robust",
        "--height-prior",
        "1.0,0.3",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let rows: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    let has = |m: &str, p: &str| {
        rows.as_array()
            .unwrap()
            .iter()
            .any(|r| r["method"] == m && r["protocol"] == p)
    };
    assert!(
        has("uwb-robust+z", "hanyang")
            && has("uwb-only", "hanyang-lag")
            && has("uwb-only", "absolute-run")
    );
    // range-rts with its maximum-likelihood process noise beats the GTSAM smoother's
    // 0.477 m (3D RMSE, issue 4's table) on this run
    let o = aoifusion(&[
        "run",
        "--recording",
        rec.to_str().unwrap(),
        "--methods",
        "range-rts",
        "--no-report",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let rows: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    let rmse = rows
        .as_array()
        .unwrap()
        .iter()
        .find(|r| r["method"] == "range-rts" && r["protocol"] == "hanyang")
        .and_then(|r| r["rmse_m"].as_f64())
        .unwrap();
    assert!(rmse < 0.477, "range-rts 3D RMSE {rmse}");
    let info: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("run.json")).unwrap()).unwrap();
    let q = &info["method_info"]["range-rts"]["q_accel"];
    assert_eq!(q["fixed"], false, "{info}");
    assert!(q["value_m2_per_s3"].as_f64().unwrap() > 0.0, "{info}");
    assert!(q["candidates"].as_array().unwrap().len() > 3, "{info}");
    let o = aoifusion(&[
        "run",
        "--recording",
        rec.to_str().unwrap(),
        "--methods",
        "lc-akf",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("needs an IMU"),
        "{}",
        text(&o)
    );
    let o = aoifusion(&["residuals", "--recording", rec.to_str().unwrap()]);
    assert!(
        o.status.success() && String::from_utf8_lossy(&o.stdout).contains("anchor 12"),
        "{}",
        text(&o)
    );
}

#[test]
fn run_writes_a_report_whose_figures_exist_and_whose_table_equals_metrics_json() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let o = aoifusion(&[
        "run",
        "--seed",
        "4",
        "--methods",
        "uwb-only,lc-akf,tc-rts",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let report = out.join("report");
    let html = std::fs::read_to_string(report.join("index.html")).unwrap();
    // every figure the page links exists, as PNG and SVG
    let mut linked = 0;
    for part in html.split("href=\"").skip(1) {
        let name = &part[..part.find('"').unwrap()];
        assert!(report.join(name).is_file(), "missing {name}");
        linked += 1;
    }
    for id in [
        "fig_error_box",
        "fig_error_cdf",
        "fig_rmse_mae",
        "fig_percentiles",
        "fig_uwb_z_error",
        "fig_imu_accel",
        "fig_imu_gyro",
        "fig_anchors_visible",
        "fig_trajectory_plan",
        "fig_trajectory_height",
    ] {
        assert!(
            html.contains(&format!("<figure id=\"{id}\">")),
            "figure {id} not in the page"
        );
        assert!(
            report.join(format!("{id}.png")).is_file()
                && report.join(format!("{id}.svg")).is_file()
        );
    }
    assert!(linked >= 20, "{linked} links");
    // the table equals metrics.json (to its three printed decimals)
    let rows: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    for r in rows.as_array().unwrap() {
        let key = format!(
            "<tr data-method=\"{}\" data-protocol=\"{}\">",
            r["method"].as_str().unwrap(),
            r["protocol"].as_str().unwrap()
        );
        let start = html.find(&key).unwrap_or_else(|| panic!("no row {key}"));
        let row = &html[start..start + html[start..].find("</tr>").unwrap()];
        let cells: Vec<&str> = row
            .split("<td>")
            .skip(2)
            .map(|c| &c[..c.find("</td>").unwrap()])
            .collect();
        let want: Vec<String> = [
            "rmse_m", "mae_m", "p50_m", "p95_m", "p99_m", "rmse_x_m", "rmse_y_m", "rmse_z_m",
            "coverage",
        ]
        .iter()
        .map(|k| format!("{:.3}", r[*k].as_f64().unwrap()))
        .collect();
        assert_eq!(cells, want, "{key}");
    }
    // the standalone command rewrites it
    let o = aoifusion(&["report", "--run", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o));
    let o = aoifusion(&["report", "--run", dir.path().to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("metrics.json"),
        "{}",
        text(&o)
    );
}

#[test]
fn aoi_fusionnet_trains_predicts_and_reports() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let tiny = [
        "--epochs",
        "2",
        "--window",
        "40",
        "--stride",
        "40",
        "--train-rides",
        "2",
        "--val-rides",
        "1",
    ];
    let mut args = vec![
        "run",
        "--seed",
        "1",
        "--methods",
        "uwb-only,aoi-fusionnet",
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend(tiny);
    let o = aoifusion(&args);
    assert!(o.status.success(), "{}", text(&o));
    let rows: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    assert!(rows
        .as_array()
        .unwrap()
        .iter()
        .any(|r| r["method"] == "aoi-fusionnet"
            && r["protocol"] == "window-relative"
            && r["rmse_m"].is_number()));
    // the extra training ride is recorded with the method
    let run: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("run.json")).unwrap()).unwrap();
    let training = &run["method_info"]["aoi-fusionnet"]["training"];
    assert_eq!(training["extra_training_rides"], 1, "{run}");
    // and the other ride validates, whole
    let val_steps = training["extra_ride_validation_steps"].as_u64().unwrap();
    assert!(val_steps > 1000, "{run}");
    for f in [
        "model_aoi-fusionnet/model.bpk",
        "training_log_aoi-fusionnet.csv",
        "gates_aoi-fusionnet.csv",
        "report/fig_loss_aoi-fusionnet.png",
        "report/fig_gate_time_aoi-fusionnet.svg",
        "report/fig_gate_regime_aoi-fusionnet.png",
    ] {
        assert!(out.join(f).is_file(), "missing {f}");
    }
    // predict with the saved model on the simulated recording
    let pred = dir.path().join("pred");
    let model = out.join("model_aoi-fusionnet");
    let recording = out.join("recording");
    let o = predict(&model, &recording, &pred);
    assert!(o.status.success(), "{}", text(&o));
    let gates = std::fs::read_to_string(pred.join("gates_aoi-fusionnet.csv")).unwrap();
    assert!(gates.starts_with("step,t,w_imu,w_uwb,anchors_ranged") && gates.lines().count() > 100);
    // a recording without IMU is refused clearly
    let hanyang_like = dir.path().join("noimu");
    let o = aoifusion(&[
        "simulate",
        "--seed",
        "2",
        "--out",
        hanyang_like.to_str().unwrap(),
    ]);
    assert!(o.status.success());
    let meta = std::fs::read_to_string(hanyang_like.join("recording.toml"))
        .unwrap()
        .replace("has_imu = true", "has_imu = false");
    std::fs::write(hanyang_like.join("recording.toml"), meta).unwrap();
    let o = aoifusion(&[
        "predict",
        "--model",
        out.join("model_aoi-fusionnet").to_str().unwrap(),
        "--recording",
        hanyang_like.to_str().unwrap(),
        "--out",
        pred.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("IMU"),
        "{}",
        text(&o)
    );
}

#[test]
fn aoi_fusionnet_dgan_trains_with_augmentation_and_residual_models_compare() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let o = aoifusion(&[
        "run",
        "--seed",
        "1",
        "--methods",
        "aoi-fusionnet-dgan",
        "--augment",
        "crms-gan",
        "--gen-iterations",
        "10",
        "--epochs",
        "1",
        "--window",
        "40",
        "--stride",
        "40",
        "--train-rides",
        "0",
        "--no-report",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let run: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("run.json")).unwrap()).unwrap();
    let info = &run["method_info"]["aoi-fusionnet-dgan"];
    assert_eq!(info["augment"]["generator"], "crms-gan", "{run}");
    assert_eq!(info["augment"]["alpha_gan"], 0.5, "{run}");
    let rows = std::fs::read_to_string(out.join("metrics.json")).unwrap();
    assert!(rows.contains("aoi-fusionnet-dgan"));
    // an unknown generator is named in the error
    let o = aoifusion(&[
        "run",
        "--methods",
        "aoi-fusionnet-dgan",
        "--augment",
        "magic",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        text(&o).contains("augmentation `magic` is not one of default, none, diffusion"),
        "{}",
        text(&o)
    );
    // the fidelity comparison on the scenario's held-out residuals
    let fid = dir.path().join("fid");
    let o = aoifusion(&[
        "residual-models",
        "--seed",
        "1",
        "--train-rides",
        "0",
        "--gen-iterations",
        "10",
        "--out",
        fid.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(fid.join("fidelity.json")).unwrap()).unwrap();
    let rows = j["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 3);
    let n_real = rows[0]["fidelity"]["n_real"].as_u64().unwrap() as usize;
    for r in rows {
        let ks = r["fidelity"]["ks"].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&ks));
        assert_eq!(r["fidelity"]["n_fake"].as_u64().unwrap() as usize, n_real);
    }
    let samples = std::fs::read_to_string(fid.join("residual_samples.csv")).unwrap();
    assert_eq!(samples.lines().count(), n_real + 1);
    for f in [
        "fidelity.md",
        "fig_residual_cdf.png",
        "fig_residual_cdf.svg",
        "fig_residual_absdev.png",
    ] {
        assert!(fid.join(f).is_file(), "missing {f}");
    }
}

#[test]
fn run_without_methods_runs_every_classical_method_the_recording_can() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("rec");
    let o = aoifusion(&["simulate", "--seed", "4", "--out", rec.to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o));
    let run_json = |out: &Path| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(out.join("run.json")).unwrap()).unwrap()
    };
    let classical: Vec<&str> = aoifusion_pipeline::MethodId::ALL
        .into_iter()
        .filter(|m| !m.is_learned())
        .map(|m| m.name())
        .collect();
    assert_eq!(classical.len(), 7);
    let run_default = |out: &Path| {
        let o = aoifusion(&[
            "run",
            "--recording",
            rec.to_str().unwrap(),
            "--no-report",
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", text(&o));
        o
    };
    // with an IMU: all seven, nothing trained, nothing skipped
    let out = dir.path().join("with_imu");
    run_default(&out);
    let run = run_json(&out);
    assert_eq!(run["methods"], serde_json::json!(classical));
    assert!(run.get("skipped_methods").is_none(), "{run}");
    let rows: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    let tc_rts = rows
        .as_array()
        .unwrap()
        .iter()
        .find(|r| r["method"] == "tc-rts" && r["protocol"] == "absolute")
        .expect("a tc-rts row");
    assert!(tc_rts["rmse_m"].as_f64().unwrap().is_finite());
    // --rangefinder without one is refused, naming the methods that would use it
    refused(
        &[
            "run",
            "--recording",
            rec.to_str().unwrap(),
            "--rangefinder",
            "--no-report",
            "--out",
            dir.path().join("rf").to_str().unwrap(),
        ],
        "--rangefinder: `tc-eskf`, `tc-rts` would use",
    );
    // readings that the filters leave unused are pointed out
    std::fs::write(rec.join("height.csv"), "t,range_m\n1.0,1.5\n2.0,1.5\n").unwrap();
    let o = run_default(&dir.path().join("with_height"));
    assert!(
        text(&o).contains("2 downward rangefinder readings (height.csv) that `tc-eskf`, `tc-rts`"),
        "{}",
        text(&o)
    );
    std::fs::remove_file(rec.join("height.csv")).unwrap();
    // without one: the range methods run, the IMU methods are listed with the reason
    let meta = std::fs::read_to_string(rec.join("recording.toml"))
        .unwrap()
        .replace("has_imu = true", "has_imu = false");
    std::fs::write(rec.join("recording.toml"), meta).unwrap();
    let out = dir.path().join("without_imu");
    let o = run_default(&out);
    assert!(
        text(&o).contains("skipping tc-rts: it needs an IMU"),
        "{}",
        text(&o)
    );
    let run = run_json(&out);
    let ran: Vec<&str> = classical
        .iter()
        .copied()
        .filter(|m| !["lc-akf", "tc-eskf", "tc-rts"].contains(m))
        .collect();
    assert_eq!(run["methods"], serde_json::json!(ran));
    let mut skipped: Vec<&str> = run["skipped_methods"]
        .as_object()
        .unwrap()
        .keys()
        .map(|k| k.as_str())
        .collect();
    skipped.sort();
    assert_eq!(skipped, ["lc-akf", "tc-eskf", "tc-rts"]);
}

#[test]
fn a_recording_without_reference_runs_every_method_that_can_and_writes_tum_files() {
    use aoifusion_io::run_files::{read_rows, TrajectoryRow};
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("rec");
    let o = aoifusion(&["simulate", "--seed", "3", "--out", rec.to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o));
    std::fs::remove_file(rec.join("truth.csv")).unwrap();
    let out = dir.path().join("run");
    let o = aoifusion(&[
        "run",
        "--recording",
        rec.to_str().unwrap(),
        "--methods",
        "all",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(
        text(&o).contains("no metrics: the recording has no reference"),
        "{}",
        text(&o)
    );
    for f in ["metrics.json", "metrics.csv", "errors.csv", "reference.tum"] {
        assert!(!out.join(f).exists(), "{f} written without a reference");
    }
    let page = std::fs::read_to_string(out.join("report/index.html")).unwrap();
    assert!(page.contains("nothing was scored") && page.contains("Methods that could not run"));
    assert!(!page.contains("fig_error_box") && page.contains("fig_trajectory_plan"));
    let run: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("run.json")).unwrap()).unwrap();
    assert_eq!(run["evaluated"], false);
    let skipped = run["skipped_methods"].as_object().unwrap();
    let mut names: Vec<&str> = skipped.keys().map(|k| k.as_str()).collect();
    names.sort();
    assert_eq!(
        names,
        [
            "aoi-fusionnet",
            "aoi-fusionnet-dgan",
            "lc-bilstm",
            "tc-eskf+net",
            "tc-rts+net"
        ]
    );
    assert!(skipped["aoi-fusionnet"]
        .as_str()
        .unwrap()
        .contains("truth.csv"));
    // every method that can run: a CSV and a TUM trajectory, the TUM file the CSV's positions
    for m in [
        "uwb-only",
        "uwb-robust",
        "lc-akf",
        "range-ekf",
        "range-rts",
        "tc-eskf",
        "tc-rts",
    ] {
        let rows: Vec<TrajectoryRow> = read_rows(&out.join(format!("trajectory_{m}.csv"))).unwrap();
        let tum = aoifusion_io::tum::read_tum(&out.join(format!("trajectory_{m}.tum"))).unwrap();
        let with_pos: Vec<&TrajectoryRow> = rows.iter().filter(|r| r.x.is_some()).collect();
        assert_eq!(tum.len(), with_pos.len(), "{m}");
        assert!(!tum.is_empty(), "{m}");
        for (p, r) in tum.iter().zip(&with_pos) {
            assert_eq!(p.t_s, r.t);
            assert_eq!(p.pos_m, r.position().unwrap(), "{m}");
            let q = p.quat_xyzw;
            let norm = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
            assert!((norm - 1.0).abs() < 1e-9, "{m}: {q:?}");
            if !m.starts_with("tc-") {
                assert_eq!(q, [0.0, 0.0, 0.0, 1.0], "{m}");
            }
        }
        assert!(rows.iter().all(|r| r.ref_x.is_none()));
        // every method here states its position's uncertainty: the filters at every step
        // with an estimate, multilateration at its fresh fixes only (not where it holds one)
        let sigma = |r: &TrajectoryRow| {
            [r.sigma_x_m, r.sigma_y_m, r.sigma_z_m]
                .iter()
                .all(|s| s.is_some_and(|s| s > 0.0 && s.is_finite()))
        };
        if m.starts_with("uwb-") {
            assert!(rows.iter().all(|r| sigma(r) == (r.covered == 1)), "{m}");
        } else {
            assert!(with_pos.iter().all(|r| sigma(r)), "{m}");
        }
        assert!(rows.iter().any(sigma), "{m}");
    }
    // the IMU-driven smoother estimates attitude: its TUM file carries it
    let tum = aoifusion_io::tum::read_tum(&out.join("trajectory_tc-rts.tum")).unwrap();
    assert!(tum.iter().any(|p| p.quat_xyzw != [0.0, 0.0, 0.0, 1.0]));
    // export writes the same positions from the CSV files of an older folder
    std::fs::remove_file(out.join("trajectory_range-rts.tum")).unwrap();
    let o = aoifusion(&["export", "--run", out.to_str().unwrap(), "--format", "tum"]);
    assert!(o.status.success(), "{}", text(&o));
    let exported = aoifusion_io::tum::read_tum(&out.join("trajectory_range-rts.tum")).unwrap();
    let rows: Vec<TrajectoryRow> = read_rows(&out.join("trajectory_range-rts.csv")).unwrap();
    assert_eq!(
        exported.len(),
        rows.iter().filter(|r| r.x.is_some()).count()
    );
    // a listed method that cannot run is refused before estimating, with its reason
    let o = aoifusion(&[
        "run",
        "--recording",
        rec.to_str().unwrap(),
        "--methods",
        "tc-rts,aoi-fusionnet",
        "--out",
        dir.path().join("refused").to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        text(&o).contains("method `aoi-fusionnet` cannot run on this recording")
            && text(&o).contains("truth.csv"),
        "{}",
        text(&o)
    );
    assert!(!dir.path().join("refused/trajectory_tc-rts.csv").exists());
    // training on it is refused before any work; a model trained elsewhere predicts on it
    refused(
        &[
            "train",
            "--recording",
            rec.to_str().unwrap(),
            "--out",
            dir.path().join("m0").to_str().unwrap(),
        ],
        "no reference trajectory",
    );
    let model = dir.path().join("model");
    let o = aoifusion(&[
        "train",
        "--epochs",
        "1",
        "--window",
        "40",
        "--stride",
        "40",
        "--train-rides",
        "0",
        "--context-steps",
        "0",
        "--out",
        model.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let pred = dir.path().join("pred");
    let o = predict(&model, &rec, &pred);
    assert!(o.status.success(), "{}", text(&o));
    let p: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(pred.join("predict.json")).unwrap()).unwrap();
    assert_eq!(p["start_from"], "tc-rts", "{p}");
    assert!(pred.join("trajectory_aoi-fusionnet.tum").is_file());
}

#[test]
fn a_closed_pipe_ends_quietly() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("rec");
    let o = aoifusion(&["simulate", "--seed", "1", "--out", rec.to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o));
    // the reader of the pipe is gone before the program prints (as `| head` may be)
    let mut child = Command::new(env!("CARGO_BIN_EXE_aoifusion"))
        .args(["validate", rec.to_str().unwrap()])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let o = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!err.contains("panicked"), "{err}");
    assert_eq!(o.status.code(), Some(0), "{err}");
}

#[test]
fn config_show_prints_the_defaults_and_a_config_file_sets_them() {
    // the help shows the defaults of RunConfig
    let o = aoifusion(&["run", "--help"]);
    let help = String::from_utf8_lossy(&o.stdout).to_string();
    let epochs = aoifusion_nn::training::DEFAULT_MAX_EPOCHS;
    assert!(
        help.contains(&format!("[default: {epochs}]")) && help.contains("[default: auto]"),
        "{help}"
    );
    let o = aoifusion(&["config", "show"]);
    assert!(o.status.success(), "{}", text(&o));
    let shown = String::from_utf8_lossy(&o.stdout).to_string();
    assert!(
        shown.contains("[learning]") && shown.contains(&format!("epochs = {epochs}")),
        "{shown}"
    );
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("cfg.toml");
    std::fs::write(
        &file,
        shown.replace("window_steps = 200", "window_steps = 100"),
    )
    .unwrap();
    let o = aoifusion(&[
        "config",
        "show",
        "--config",
        file.to_str().unwrap(),
        "--epochs",
        "7",
    ]);
    let again = String::from_utf8_lossy(&o.stdout).to_string();
    assert!(
        again.contains("window_steps = 100") && again.contains("epochs = 7"),
        "{again}"
    );
    std::fs::write(&file, "[evaluation]\nwindow = 100\n").unwrap();
    let o = aoifusion(&["config", "show", "--config", file.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        text(&o).contains("cfg.toml") && text(&o).contains("window"),
        "{}",
        text(&o)
    );
}

/// evo (`pip install evo`) reads our TUM files as we mean them: its APE of `tc-rts` against
/// `reference.tum` is the RMSE over every step with both positions, computed from the CSV.
/// Skipped with a message where `evo_ape` is not installed (.ci/run installs it when pip can).
#[test]
fn evo_reads_the_tum_files_as_written() {
    use aoifusion_io::run_files::{read_rows, TrajectoryRow};
    let found = Command::new("evo_ape").arg("--help").output();
    if !found.is_ok_and(|o| o.status.success()) {
        eprintln!("evo_ape not found: skipping the evo check (pip install evo)");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let o = aoifusion(&[
        "run",
        "--methods",
        "tc-rts",
        "--seed",
        "2",
        "--no-report",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let evo = Command::new("evo_ape")
        .current_dir(&out)
        .args(["tum", "reference.tum", "trajectory_tc-rts.tum"])
        .env("MPLBACKEND", "Agg")
        .output()
        .unwrap();
    let printed = String::from_utf8_lossy(&evo.stdout).to_string();
    assert!(
        evo.status.success(),
        "{printed}\n{}",
        String::from_utf8_lossy(&evo.stderr)
    );
    let rmse: f64 = printed
        .lines()
        .find_map(|l| l.trim().strip_prefix("rmse"))
        .and_then(|v| v.trim().parse().ok())
        .unwrap_or_else(|| panic!("no rmse in evo's output:\n{printed}"));
    let rows: Vec<TrajectoryRow> = read_rows(&out.join("trajectory_tc-rts.csv")).unwrap();
    let sq: Vec<f64> = rows
        .iter()
        .filter_map(|r| {
            let (p, q) = (r.position()?, r.reference()?);
            Some((0..3).map(|i| (p[i] - q[i]).powi(2)).sum::<f64>())
        })
        .collect();
    let ours = (sq.iter().sum::<f64>() / sq.len() as f64).sqrt();
    assert!((rmse - ours).abs() < 1e-5, "evo {rmse}, ours {ours}");
}

#[test]
fn a_dataset_trains_on_several_recordings_and_the_model_records_them() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("flight3");
    let o = aoifusion(&[
        "simulate",
        "--scenario",
        "drone-lab-dense",
        "--seed",
        "3",
        "--out",
        rec.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let dataset = dir.path().join("dataset.toml");
    std::fs::write(
        &dataset,
        "[[train]]\nscenario = \"drone-lab-dense\"\nseed = 1\n\n[[train]]\nscenario = \"drone-lab-dense\"\nseed = 2\nweight = 0.5\n\n[[validate]]\nrecording = \"flight3\"\n",
    )
    .unwrap();
    let model = dir.path().join("model");
    let tiny = ["--epochs", "1", "--window", "40", "--stride", "40"];
    let mut args = vec!["train", "--dataset", dataset.to_str().unwrap()];
    args.extend(tiny);
    args.extend(["--out", model.to_str().unwrap()]);
    let o = aoifusion(&args);
    assert!(o.status.success(), "{}", text(&o));
    let prov: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(model.join("provenance.json")).unwrap())
            .unwrap();
    let recs = prov["recordings"].as_array().unwrap();
    let roles: Vec<&str> = recs.iter().map(|r| r["role"].as_str().unwrap()).collect();
    assert_eq!(roles, ["train", "train", "validate"]);
    assert_eq!(recs[1]["weight"], 0.5);
    assert!(recs[2]["name"].as_str().unwrap().ends_with("flight3"));
    for r in recs {
        let h = r["sha256"].as_str().unwrap();
        assert!(
            h.len() == 64 && h.chars().all(|c| c.is_ascii_hexdigit()),
            "{h}"
        );
    }
    assert_ne!(recs[0]["sha256"], recs[1]["sha256"]);
    // the model applies to another recording of the layout
    let o = predict(&model, &rec, &dir.path().join("pred"));
    assert!(o.status.success(), "{}", text(&o));
    // and is evaluated beside the classical methods without training
    let run = dir.path().join("run");
    let o = aoifusion(&[
        "run",
        "--recording",
        rec.to_str().unwrap(),
        "--methods",
        "uwb-only",
        "--model",
        model.to_str().unwrap(),
        "--window",
        "40",
        "--no-report",
        "--out",
        run.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let rows: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("metrics.json")).unwrap()).unwrap();
    let methods: Vec<&str> = rows
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["method"].as_str().unwrap())
        .collect();
    assert!(methods.contains(&"aoi-fusionnet@model"), "{methods:?}");
    assert!(!run.join("model_aoi-fusionnet").exists(), "nothing trained");
    // a broken entry: file, line and entry named, nothing trained
    std::fs::write(
        &dataset,
        "[[train]]\nscenario = \"drone-lab-dense\"\n\n[[validate]]\nrecording = \"flight3\"\nscenario = \"drone-lab\"\n",
    )
    .unwrap();
    let o = aoifusion(&[
        "train",
        "--dataset",
        dataset.to_str().unwrap(),
        "--out",
        dir.path().join("m2").to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1));
    let want = format!(
        "{}:4: [[validate]] entry 1: give exactly one of",
        dataset.display()
    );
    assert!(text(&o).contains(&want), "{}", text(&o));
    assert!(!dir.path().join("m2").exists());
}

/// One epoch of short windows, few of them: the trainings that only have to run.
const ONE_SHORT_EPOCH: [&str; 6] = ["--epochs", "1", "--window", "40", "--stride", "80"];

#[test]
fn a_geometry_model_trains_on_two_layouts_and_an_embedding_model_names_the_entry_it_refuses() {
    let dir = tempfile::tempdir().unwrap();
    let dataset = dir.path().join("layouts.toml");
    std::fs::write(
        &dataset,
        "[[train]]\nscenario = \"nordkette\"\nseed = 1\n\n[[train]]\nscenario = \"nordkette-removed\"\nseed = 2\n\n[[validate]]\nscenario = \"nordkette-removed\"\nseed = 3\n",
    )
    .unwrap();
    let train = |input: &str, out: &Path| {
        let mut args = vec![
            "train",
            "--dataset",
            dataset.to_str().unwrap(),
            "--anchor-input",
            input,
        ];
        args.extend(ONE_SHORT_EPOCH);
        args.extend(["--out", out.to_str().unwrap()]);
        aoifusion(&args)
    };
    let model = dir.path().join("geometry");
    let o = train("geometry", &model);
    assert!(o.status.success(), "{}", text(&o));
    let prov: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(model.join("provenance.json")).unwrap())
            .unwrap();
    assert_eq!(prov["recordings"].as_array().unwrap().len(), 3);
    let refused = dir.path().join("embedding");
    let o = train("embedding", &refused);
    assert_eq!(o.status.code(), Some(1));
    let want = format!("{}:5: [[train]] entry 2 (", dataset.display());
    assert!(
        text(&o).contains(&want) && text(&o).contains("--anchor-input geometry"),
        "{}",
        text(&o)
    );
    assert!(!refused.exists());
}

#[test]
fn a_stopped_training_resumes_to_the_same_model() {
    let dir = tempfile::tempdir().unwrap();
    let train = |out: &Path, extra: &[&str]| {
        let mut args = vec![
            "train",
            "--scenario",
            "drone-lab-dense",
            "--epochs",
            "4",
            "--window",
            "40",
            "--stride",
            "40",
            "--train-rides",
            "1",
            "--out",
            out.to_str().unwrap(),
        ];
        args.extend(extra);
        aoifusion(&args)
    };
    let (whole, parts) = (dir.path().join("whole"), dir.path().join("parts"));
    let o = train(&whole, &[]);
    assert!(o.status.success(), "{}", text(&o));
    let o = train(&parts, &["--stop-after-epochs", "2"]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(
        text(&o).contains("continue with `aoifusion train --resume"),
        "{}",
        text(&o)
    );
    assert!(parts.join("checkpoint/state.json").exists() && !parts.join("model.bpk").exists());
    // settings come from the job; flags are refused
    let resume = |extra: &[&str]| {
        let mut args = vec!["train", "--resume", parts.to_str().unwrap()];
        args.extend(extra);
        aoifusion(&args)
    };
    let o = resume(&["--epochs", "9"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(text(&o).contains("give no settings flags"), "{}", text(&o));
    let o = resume(&[]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(!parts.join("checkpoint").exists() && !parts.join("train_job.json").exists());
    let log = |d: &Path| -> Vec<String> {
        std::fs::read_to_string(d.join("training_log.csv"))
            .unwrap()
            .lines()
            // the elapsed time differs
            .map(|l| l.rsplit_once(',').unwrap().0.to_string())
            .collect()
    };
    assert_eq!(log(&parts), log(&whole));
    assert_eq!(log(&whole).len(), 5);
    let rec = dir.path().join("rec");
    let o = aoifusion(&[
        "simulate",
        "--scenario",
        "drone-lab-dense",
        "--seed",
        "7",
        "--out",
        rec.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let predicted = |m: &Path| {
        let out = m.with_extension("pred");
        let o = predict(m, &rec, &out);
        assert!(o.status.success(), "{}", text(&o));
        std::fs::read_to_string(out.join("trajectory_aoi-fusionnet.csv")).unwrap()
    };
    assert_eq!(predicted(&parts), predicted(&whole));
    let o = resume(&[]);
    assert_eq!(o.status.code(), Some(1));
    assert!(text(&o).contains("this training finished"), "{}", text(&o));
}

#[test]
fn generalize_trains_once_per_anchor_input_and_tables_every_test_scenario() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("gen");
    let o = aoifusion(&[
        "generalize",
        "--train",
        "drone-lab-dense",
        "--tests",
        "drone-lab-dense,cablecar-b",
        "--seeds",
        "5,6",
        "--epochs",
        "1",
        "--window",
        "40",
        "--train-rides",
        "1",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let md = String::from_utf8_lossy(&o.stdout);
    assert!(md.contains("`drone-lab-dense` (seen route, seen layout), protocol `absolute`"));
    assert!(md.contains("`cablecar-b` (unseen route, unseen layout), protocol `window-relative`"));
    let rows: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("generalize.json")).unwrap())
            .unwrap();
    let rows = rows.as_array().unwrap();
    // 2 scenarios x 2 protocols x (2 classical + 2 models, alone and in tc-rts)
    assert_eq!(rows.len(), 24);
    let find = |scenario: &str, method: &str| {
        rows.iter()
            .find(|r| r["scenario"] == scenario && r["method"] == method)
            .unwrap()
    };
    let refused = find("cablecar-b", "aoi-fusionnet@model_embedding");
    assert!(refused["refused"].as_str().unwrap().contains("refuses"));
    assert!(find("cablecar-b", "tc-rts+net@model_embedding")["refused"].is_string());
    let geometry = find("cablecar-b", "aoi-fusionnet@model_geometry");
    assert_eq!(geometry["rmse_m"].as_array().unwrap().len(), 2);
    let fused = find("cablecar-b", "tc-rts+net@model_geometry");
    assert_eq!(fused["rmse_m"].as_array().unwrap().len(), 2);
    let tc = find("drone-lab-dense", "tc-rts");
    assert!(
        tc["mean_rmse_m"].as_f64().unwrap()
            < find("drone-lab-dense", "uwb-only")["mean_rmse_m"]
                .as_f64()
                .unwrap()
    );
    assert!(out.join("cablecar-b_seed6/metrics.json").exists());
}

#[test]
fn generalize_trains_on_several_scenarios_at_once_with_the_geometry_input() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("gen");
    let args = |inputs: &'static str| {
        let mut args = vec![
            "generalize",
            "--train",
            "drone-lab-dense,cablecar-b",
            "--tests",
            "cablecar-b,nordkette-moved",
            "--seeds",
            "5",
            "--anchor-inputs",
            inputs,
        ];
        args.extend(ONE_SHORT_EPOCH);
        args.extend(["--train-rides", "1", "--out", out.to_str().unwrap()]);
        args
    };
    // the embedding input cannot learn two layouts: refused before anything trains
    refused(&args("embedding,geometry"), "--anchor-inputs geometry");
    assert!(!out.join("model_geometry").exists());
    // each scenario needs an extra ride to validate on
    let mut none = args("geometry");
    let k = none.iter().position(|a| *a == "--train-rides").unwrap();
    none[k + 1] = "0";
    refused(&none, "--train-rides must be at least 1");
    let o = aoifusion(&args("geometry"));
    assert!(o.status.success(), "{}", text(&o));
    let md = String::from_utf8_lossy(&o.stdout);
    assert!(
        md.contains("trained on `drone-lab-dense`, `cablecar-b`"),
        "{md}"
    );
    assert!(
        md.contains("`cablecar-b` (seen route, seen layout)"),
        "{md}"
    );
    assert!(
        md.contains("`nordkette-moved` (unseen route, unseen layout)"),
        "{md}"
    );
    // what trained: each scenario's ride and its extra ride (which validates)
    let dataset = std::fs::read_to_string(out.join("train_dataset.toml")).unwrap();
    assert_eq!(dataset.matches("[[train]]").count(), 2, "{dataset}");
    assert_eq!(dataset.matches("[[validate]]").count(), 2, "{dataset}");
    assert!(dataset.contains("cablecar-b") && dataset.contains("drone-lab-dense"));
    let prov = std::fs::read_to_string(out.join("model_geometry/provenance.json")).unwrap();
    assert!(prov.contains("train_dataset.toml"), "{prov}");
}

#[test]
fn tc_rts_net_trains_its_network_and_fuses_its_displacements() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let o = aoifusion(&[
        "run",
        "--scenario",
        "drone-lab-dense",
        "--seed",
        "1",
        "--methods",
        "tc-rts,tc-rts+net",
        "--epochs",
        "2",
        "--window",
        "40",
        "--stride",
        "40",
        "--train-rides",
        "1",
        "--no-report",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let rows: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    let rmse = |m: &str| {
        rows.as_array()
            .unwrap()
            .iter()
            .find(|r| r["method"] == m && r["protocol"] == "absolute")
            .and_then(|r| r["rmse_m"].as_f64())
            .unwrap_or_else(|| panic!("{m} in {rows}"))
    };
    assert!(rmse("tc-rts+net").is_finite() && rmse("tc-rts").is_finite());
    let run: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("run.json")).unwrap()).unwrap();
    let lm = &run["method_info"]["tc-rts+net"]["learned_motion"];
    let (n, used, rejected) = (
        lm["measurements"].as_u64().unwrap(),
        lm["used"].as_u64().unwrap(),
        lm["rejected_gate"].as_u64().unwrap(),
    );
    assert!(n > 10 && used > 0 && used + rejected <= n, "{lm}");
    assert!(lm["test_nees"].as_f64().unwrap() > 0.0, "{lm}");
    assert!(lm["variance_scale"].as_f64().unwrap() > 0.0, "{lm}");
    let config = std::fs::read_to_string(out.join("model_tc-rts+net/config.json")).unwrap();
    assert!(
        config.contains("\"displacement_variance\": true"),
        "{config}"
    );
    // the saved model applied to another ride gives both rows
    let again = dir.path().join("again");
    let o = aoifusion(&[
        "run",
        "--scenario",
        "drone-lab-dense",
        "--seed",
        "2",
        "--methods",
        "uwb-only",
        "--model",
        out.join("model_tc-rts+net").to_str().unwrap(),
        "--window",
        "40",
        "--no-report",
        "--out",
        again.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let metrics = std::fs::read_to_string(again.join("metrics.json")).unwrap();
    assert!(
        metrics.contains("\"aoi-fusionnet@model_tc-rts+net\""),
        "{metrics}"
    );
    assert!(
        metrics.contains("\"tc-rts+net@model_tc-rts+net\""),
        "{metrics}"
    );
}

/// A dataset of `drone-lab-dense` rides in `dir`: seed 1 trains, seed 2 validates, each of
/// `test_seeds` tests.
fn drone_lab_dataset(dir: &Path, test_seeds: &[u64]) -> PathBuf {
    let mut text = String::from(
        "[[train]]\nscenario = \"drone-lab-dense\"\nseed = 1\n\n[[validate]]\nscenario = \"drone-lab-dense\"\nseed = 2\n",
    );
    for s in test_seeds {
        text += &format!("\n[[test]]\nscenario = \"drone-lab-dense\"\nseed = {s}\n");
    }
    let path = dir.join("d.toml");
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn run_with_a_dataset_trains_once_and_tables_every_test_entry() {
    let dir = tempfile::tempdir().unwrap();
    let dataset = drone_lab_dataset(dir.path(), &[3, 4]);
    let out = dir.path().join("out");
    let o = aoifusion(&[
        "run",
        "--dataset",
        dataset.to_str().unwrap(),
        "--methods",
        "uwb-only,tc-rts,tc-rts+net",
        "--epochs",
        "1",
        "--window",
        "40",
        "--stride",
        "40",
        "--no-report",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let rows: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("dataset_metrics.json")).unwrap())
            .unwrap();
    let rows = rows.as_array().unwrap();
    for test in [1, 2] {
        for m in [
            "uwb-only",
            "tc-rts",
            "aoi-fusionnet@model_aoi-fusionnet",
            "tc-rts+net@model_aoi-fusionnet",
        ] {
            assert!(
                rows.iter().any(|r| r["test"] == test
                    && r["method"] == m
                    && r["protocol"] == "absolute"
                    && r["rmse_m"].is_number()),
                "{m} on test {test}: {rows:?}"
            );
        }
    }
    assert!(out.join("model_aoi-fusionnet/provenance.json").exists());
    assert!(out.join("test2/metrics.json").exists());
    let md = std::fs::read_to_string(out.join("dataset_metrics.md")).unwrap();
    assert!(md.contains("| test1 | test2 |"), "{md}");
    // a dataset without test entries is refused before anything trains
    let dataset = drone_lab_dataset(dir.path(), &[]);
    refused(
        &[
            "run",
            "--dataset",
            dataset.to_str().unwrap(),
            "--methods",
            "tc-rts+net",
            "--out",
            dir.path().join("none").to_str().unwrap(),
        ],
        "no [[test]] entry",
    );
    // without --methods (the default `classical` is for one recording) it says what to give
    refused(
        &[
            "run",
            "--dataset",
            dataset.to_str().unwrap(),
            "--out",
            dir.path().join("none").to_str().unwrap(),
        ],
        "--dataset needs --methods as a list",
    );
}

#[test]
fn ablation_with_a_dataset_trains_each_variant_and_tests_them_on_every_test_entry() {
    let dir = tempfile::tempdir().unwrap();
    let dataset = drone_lab_dataset(dir.path(), &[3]);
    let out = dir.path().join("out");
    let o = aoifusion(&[
        "ablation",
        "--dataset",
        dataset.to_str().unwrap(),
        "--variants",
        "att-aoi,noatt-noaoi",
        "--epochs",
        "1",
        "--window",
        "40",
        "--stride",
        "40",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let rows: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("ablation.json")).unwrap()).unwrap();
    let rows = rows.as_array().unwrap();
    for m in [
        "uwb-only",
        "aoi-fusionnet@att-aoi",
        "aoi-fusionnet@noatt-noaoi",
    ] {
        for protocol in ["absolute", "window-relative"] {
            assert!(
                rows.iter().any(|r| r["test"] == 1
                    && r["method"] == m
                    && r["protocol"] == protocol
                    && r["rmse_m"].is_number()),
                "{m} {protocol}: {rows:?}"
            );
        }
    }
    // each variant's model folder carries its switches
    let config = |v: &str| std::fs::read_to_string(out.join(v).join("config.json")).unwrap();
    let (on, off) = (config("att-aoi"), config("noatt-noaoi"));
    assert!(
        on.contains("\"use_gate\": true") && on.contains("\"use_aoi_decay\": true"),
        "{on}"
    );
    assert!(
        off.contains("\"use_gate\": false") && off.contains("\"use_aoi_decay\": false"),
        "{off}"
    );
    assert!(out.join("att-aoi/provenance.json").exists());
    // an unknown variant is refused before anything trains
    refused(
        &[
            "ablation",
            "--dataset",
            dataset.to_str().unwrap(),
            "--variants",
            "att-nothing",
            "--out",
            dir.path().join("none").to_str().unwrap(),
        ],
        "unknown ablation variant `att-nothing`",
    );
    assert!(!dir.path().join("none").join("att-aoi").exists());
}
