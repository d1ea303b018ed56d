//! The IMU filters on a real flight (MILUV ifo002 in ../shared/data; skipped with a message
//! when absent, set AOIFUSION_DATA to point elsewhere), with the settings `aoifusion run`
//! uses: no multilateration fix is ever possible, `tc-rts` must start from the ranges and the
//! IMU and beat the range-only smoother over the whole flight, and with the rangefinder beat
//! the GTSAM reference smoother's 0.757 m (the real-IMU issue's figure; 0.600 m on ifo002).

use std::path::PathBuf;

use aoifusion_eval::pipeline::{prepare, run_methods, Method};
use aoifusion_eval::protocol::{evaluate, Protocol};
use aoifusion_eval::Reference;
use aoifusion_io::miluv::{import_miluv, DEFAULT_CONSTELLATION};
use aoifusion_pipeline::RunConfig;

fn data_root() -> Option<PathBuf> {
    aoifusion_io::shared_data::dataset("miluv-cirobstacles")
        .map_err(|why| eprintln!("skipped: {why}"))
        .ok()
}

#[test]
fn on_a_real_flight_tc_rts_starts_without_a_fix_and_beats_the_range_only_smoother() {
    let Some(root) = data_root() else { return };
    let rec = import_miluv(&root, "ifo002", DEFAULT_CONSTELLATION)
        .unwrap()
        .recording;
    let whole_flight_rmse = |config: &RunConfig, methods: &[Method]| -> Vec<f64> {
        let cfg = config.pipeline(Some(&rec));
        let prep = prepare(&rec, &cfg).unwrap();
        let reference = Reference::of(&rec, &prep.grid).unwrap();
        run_methods(&rec, &prep, methods, &cfg)
            .unwrap()
            .iter()
            .map(|e| {
                evaluate(
                    e,
                    &reference.on_grid,
                    0..prep.grid.len(),
                    Protocol::Absolute,
                )
                .0
                .rmse_m
            })
            .collect()
    };
    let plain = RunConfig::default();
    let r = whole_flight_rmse(
        &plain,
        &[Method::UwbRobust, Method::RangeRts, Method::TcRts],
    );
    eprintln!(
        "ifo002 whole flight: uwb-robust {}, range-rts {}, tc-rts {}",
        r[0], r[1], r[2]
    );
    assert!(r[0].is_nan(), "never four ranges in a step: no fix");
    assert!(r[2] < r[1], "tc-rts {} vs range-rts {}", r[2], r[1]);
    let mut with_rf = RunConfig::default();
    with_rf.imu_filter.rangefinder = true;
    let rf = whole_flight_rmse(&with_rf, &[Method::TcRts])[0];
    eprintln!("ifo002 whole flight: tc-rts+rf {rf}");
    assert!(rf < 0.757, "tc-rts+rf {rf} m");
}
