//! The default scenario is calibrated against the paper's UWB-only row (RMSE 1.954 m,
//! P95 3.186 m): over seeds 0-4 the means must be within 25 %, with the vertical axis the
//! largest error component. And the end-to-end pipeline beats trivial baselines.

use aoifusion_core::Vec3;
use aoifusion_estimate::Estimate;
use aoifusion_eval::pipeline::{evaluate_all, prepare, run_methods, Method, PipelineConfig};
use aoifusion_eval::protocol::{evaluate, Protocol};
use aoifusion_sim::{simulate, Scenario};

#[test]
fn uwb_only_on_the_default_scenario_matches_the_paper_within_25_percent() {
    let s = Scenario::builtin("nordkette").unwrap();
    let cfg = PipelineConfig::default();
    let (mut rmse, mut p95, mut z, mut x, mut y) = (0.0, 0.0, 0.0, 0.0, 0.0);
    let seeds = 0..5;
    for seed in seeds.clone() {
        let rec = simulate(&s, seed).unwrap();
        let prep = prepare(&rec, &cfg).unwrap();
        let reference = aoifusion_eval::Reference::of(&rec, &prep.grid).unwrap();
        let est = run_methods(&rec, &prep, &[Method::UwbOnly], &cfg).unwrap();
        let (row, _) = evaluate(
            &est[0],
            &reference.on_grid,
            prep.split.test.clone(),
            Protocol::Absolute,
        );
        assert!(row.coverage > 0.3, "seed {seed}: coverage {}", row.coverage);
        rmse += row.rmse_m / 5.0;
        p95 += row.p95_m / 5.0;
        x += row.rmse_x_m / 5.0;
        y += row.rmse_y_m / 5.0;
        z += row.rmse_z_m / 5.0;
    }
    assert!((rmse / 1.954 - 1.0).abs() <= 0.25, "mean RMSE {rmse}");
    assert!((p95 / 3.186 - 1.0).abs() <= 0.25, "mean P95 {p95}");
    assert!(z > x && z > y, "vertical {z} should dominate x {x}, y {y}");
}

#[test]
fn both_methods_beat_a_trivial_baseline_and_lc_akf_beats_uwb_only() {
    let s = Scenario::builtin("nordkette").unwrap();
    let cfg = PipelineConfig::default();
    let rec = simulate(&s, 21).unwrap();
    let prep = prepare(&rec, &cfg).unwrap();
    let reference = aoifusion_eval::Reference::of(&rec, &prep.grid).unwrap();
    let estimates = run_methods(&rec, &prep, &[Method::UwbOnly, Method::LcAkf], &cfg).unwrap();
    // trivial baseline: the anchors' centroid, whatever the data
    let centroid =
        prep.grid.anchor_pos_m.iter().sum::<Vec3>() / prep.grid.anchor_pos_m.len() as f64;
    let n = prep.grid.len();
    let trivial = Estimate {
        method: "centroid".into(),
        pos_m: vec![Some(centroid); n],
        covered: vec![true; n],
        attitude: Vec::new(),
        pos_sigma_m: Vec::new(),
        spread_m: Vec::new(),
        info: Default::default(),
    };
    let (base, _) = evaluate(
        &trivial,
        &reference.on_grid,
        prep.split.test.clone(),
        Protocol::Absolute,
    );
    let rows: Vec<_> = evaluate_all(&prep, &reference, &estimates, &cfg)
        .into_iter()
        .map(|(r, _)| r)
        .collect();
    assert_eq!(rows.len(), 4);
    let get = |m: &str, p: &str| {
        rows.iter()
            .find(|r| r.method == m && r.protocol == p)
            .unwrap()
            .clone()
    };
    for m in ["uwb-only", "lc-akf"] {
        let abs = get(m, "absolute");
        assert!(
            abs.rmse_m < base.rmse_m / 20.0,
            "{m}: {} vs trivial {}",
            abs.rmse_m,
            base.rmse_m
        );
        assert!(get(m, "window-relative").n_steps > 0);
    }
    assert!(get("lc-akf", "absolute").rmse_m < get("uwb-only", "absolute").rmse_m);
    assert!((get("lc-akf", "absolute").coverage - 1.0).abs() < 1e-9);
}
