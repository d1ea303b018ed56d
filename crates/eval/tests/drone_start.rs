//! The IMU filters on platforms that move a few metres (the `drone-lab` scenarios): the
//! heading found from the ranges at any start heading, a start without any multilateration
//! fix, a recording that starts in motion, and the rangefinder's height.

use aoifusion_core::{HeightSample, Recording};
use aoifusion_estimate::measurement::Rangefinder;
use aoifusion_eval::pipeline::{prepare, run_methods, Method, PipelineConfig};
use aoifusion_eval::protocol::{evaluate, Protocol};
use aoifusion_eval::Reference;
use aoifusion_preprocess::GridConfig;
use aoifusion_sim::{simulate, Scenario};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// `drone-lab` (or its dense variant) with the start heading `yaw0_deg`, not declared.
fn drone(name: &str, yaw0_deg: Option<f64>, seed: u64) -> Recording {
    let mut s = Scenario::builtin(name).unwrap();
    s.drone.as_mut().unwrap().yaw0_deg = yaw0_deg;
    let rec = simulate(&s, seed).unwrap();
    assert!(rec.meta.imu_yaw0_rad.is_none());
    rec
}

fn config_10_hz() -> PipelineConfig {
    PipelineConfig {
        grid: GridConfig { rate_hz: 10.0 },
        ..PipelineConfig::default()
    }
}

/// Test-segment absolute RMSE of each method, m (NaN without an estimate).
fn rmse(rec: &Recording, methods: &[Method], cfg: &PipelineConfig) -> Vec<f64> {
    let prep = prepare(rec, cfg).unwrap();
    let reference = Reference::of(rec, &prep.grid).unwrap();
    run_methods(rec, &prep, methods, cfg)
        .unwrap()
        .iter()
        .map(|e| {
            evaluate(
                e,
                &reference.on_grid,
                prep.split.test.clone(),
                Protocol::Absolute,
            )
            .0
            .rmse_m
        })
        .collect()
}

fn wrapped_deg(a_rad: f64) -> f64 {
    let d = (a_rad + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI)
        - std::f64::consts::PI;
    d.to_degrees().abs()
}

#[test]
fn the_heading_is_found_from_the_ranges_at_any_start_heading() {
    let cfg = config_10_hz();
    for yaw0 in [0.0, 130.0, -100.0] {
        let rec = drone("drone-lab-dense", Some(yaw0), 1);
        let prep = prepare(&rec, &cfg).unwrap();
        let est = run_methods(&rec, &prep, &[Method::TcRts, Method::UwbRobust], &cfg).unwrap();
        let start = est[0].info.start.clone().expect("a start report");
        let err = wrapped_deg(start.yaw0_rad - yaw0.to_radians());
        assert!(
            err < 5.0,
            "start heading {yaw0} deg: found {:.1} deg ({err:.1} deg off, {} hypotheses)",
            start.yaw0_rad.to_degrees(),
            start.hypotheses
        );
        let reference = Reference::of(&rec, &prep.grid).unwrap();
        let score = |i: usize| {
            evaluate(
                &est[i],
                &reference.on_grid,
                prep.split.test.clone(),
                Protocol::Absolute,
            )
            .0
            .rmse_m
        };
        assert!(
            score(0) < score(1),
            "heading {yaw0}: tc-rts {} vs uwb-robust {}",
            score(0),
            score(1)
        );
    }
}

/// With one range a second there is no fix: the heading hypotheses are 30 degrees apart and
/// the smoother's passes have to find the heading between them, which a prior held at its
/// hypothesis prevents. Seeds 0-4 draw their start headings.
#[test]
fn with_one_range_a_second_the_start_heading_is_found_within_5_degrees() {
    let cfg = config_10_hz();
    for seed in 0..5 {
        let rec = drone("drone-lab", None, seed);
        let prep = prepare(&rec, &cfg).unwrap();
        let est = run_methods(&rec, &prep, &[Method::TcRts], &cfg).unwrap();
        let start = est[0].info.start.clone().expect("a start report");
        assert!(!start.from_fix);
        let [x, y, z, w] = rec.truth[0].attitude_xyzw.expect("the truth's attitude");
        let truth_yaw = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
        let err = wrapped_deg(start.yaw0_rad - truth_yaw);
        assert!(
            err < 5.0,
            "seed {seed}: start heading {:.1} deg, found {:.1} deg ({err:.1} deg off)",
            truth_yaw.to_degrees(),
            start.yaw0_rad.to_degrees()
        );
    }
}

#[test]
fn with_one_range_a_second_and_no_fix_the_imu_smoother_beats_the_range_only_one() {
    let rec = drone("drone-lab", None, 3);
    let cfg = config_10_hz();
    let r = rmse(
        &rec,
        &[Method::UwbRobust, Method::RangeRts, Method::TcRts],
        &cfg,
    );
    assert!(
        r[0].is_nan(),
        "no multilateration fix is possible: {}",
        r[0]
    );
    assert!(
        r[1].is_finite(),
        "range-rts starts from the anchors' layout"
    );
    assert!(r[2] < r[1], "tc-rts {} vs range-rts {}", r[2], r[1]);
    assert!(r[2] < 0.6, "tc-rts {} m", r[2]);
}

#[test]
fn a_recording_that_starts_in_motion_is_calibrated_in_the_filter() {
    let mut s = Scenario::builtin("nordkette").unwrap();
    s.path.as_mut().unwrap().rest_start_s = 0.0;
    let rec = simulate(&s, 2).unwrap();
    let cfg = PipelineConfig::default();
    let prep = prepare(&rec, &cfg).unwrap();
    assert!(prep.imu_unusable.is_none(), "{:?}", prep.imu_unusable);
    assert!(!prep.imu.as_ref().unwrap().calibrated_at_rest);
    let r = rmse(&rec, &[Method::UwbOnly, Method::TcRts], &cfg);
    assert!(r[1] < 0.5 * r[0], "tc-rts {} vs uwb-only {}", r[1], r[0]);
}

#[test]
fn the_rangefinder_height_improves_the_vertical() {
    // a downward rangefinder at 30 Hz reading the true height above the floor (z = 0),
    // 3 cm noise, on the sparse flight
    let mut rec = drone("drone-lab", None, 4);
    let noise = Normal::new(0.0, 0.03).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    rec.height = rec
        .truth
        .iter()
        .step_by(3)
        .map(|t| HeightSample {
            t_s: t.t_s,
            range_m: t.pos_m.z + noise.sample(&mut rng),
        })
        .collect();
    let without = config_10_hz();
    let mut with = config_10_hz();
    with.eskf.rangefinder = Some(Rangefinder {
        floor_z_m: 0.0,
        sigma_m: 0.05,
        min_range_m: 0.0,
    });
    let z_rmse = |cfg: &PipelineConfig| {
        let prep = prepare(&rec, cfg).unwrap();
        let reference = Reference::of(&rec, &prep.grid).unwrap();
        let est = run_methods(&rec, &prep, &[Method::TcRts], cfg).unwrap();
        evaluate(
            &est[0],
            &reference.on_grid,
            0..prep.grid.len(),
            Protocol::Absolute,
        )
        .0
        .rmse_z_m
    };
    let (z_with, z_without) = (z_rmse(&with), z_rmse(&without));
    assert!(
        z_with < 0.5 * z_without && z_with < 0.15,
        "z RMSE with the rangefinder {z_with} m, without {z_without} m"
    );
}

/// `rec` in a local frame turned by `yaw_rad` about the vertical: the anchors and the
/// reference turn, the body-frame sensors (IMU, ranges, lever arms) stay.
fn turned(rec: &Recording, yaw_rad: f64) -> Recording {
    let rot = nalgebra::Rotation3::from_axis_angle(&nalgebra::Vector3::z_axis(), yaw_rad);
    let q = nalgebra::UnitQuaternion::from_rotation_matrix(&rot);
    let mut out = rec.clone();
    for a in &mut out.anchors {
        a.pos_m = rot * a.pos_m;
    }
    for t in &mut out.truth {
        t.pos_m = rot * t.pos_m;
        t.attitude_xyzw = t.attitude_xyzw.map(|[x, y, z, w]| {
            let turned = q * nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                w, x, y, z,
            ));
            [turned.i, turned.j, turned.k, turned.w]
        });
    }
    out
}

/// Without a fix the heading hypotheses are spaced from a direction of the anchors' layout,
/// not from the frame's x axis: the same flight in a turned frame gives the same estimate,
/// turned (a grid fixed to the frame lands elsewhere on the flight's heading and the
/// smoother ends in another minimum).
#[test]
fn without_a_fix_the_imu_smoother_does_not_depend_on_the_frame() {
    let cfg = config_10_hz();
    let rec = drone("drone-lab", None, 2);
    let yaw = 1.9_f64;
    let rot = nalgebra::Rotation3::from_axis_angle(&nalgebra::Vector3::z_axis(), yaw);
    let estimate = |r: &Recording| {
        let prep = prepare(r, &cfg).unwrap();
        run_methods(r, &prep, &[Method::TcRts], &cfg)
            .unwrap()
            .remove(0)
    };
    let (a, b) = (estimate(&rec), estimate(&turned(&rec, yaw)));
    assert_eq!(a.pos_m.len(), b.pos_m.len());
    let worst = a
        .pos_m
        .iter()
        .zip(&b.pos_m)
        .filter_map(|(p, q)| Some((rot * (*p)? - (*q)?).norm()))
        .fold(0.0, f64::max);
    assert!(
        worst < 1e-4,
        "the turned frame's estimate differs by up to {worst} m"
    );
}

/// `tc-rts`'s report on the smoothed starts that fit the measurements nearly as well; its
/// per-step distances hold the report's largest one.
fn solution_spread(rec: &Recording) -> aoifusion_core::SolutionSpread {
    let cfg = config_10_hz();
    let prep = prepare(rec, &cfg).unwrap();
    let est = run_methods(rec, &prep, &[Method::TcRts], &cfg).unwrap();
    let spread = est[0]
        .info
        .solution_spread
        .clone()
        .expect("a spread report");
    let steps = &est[0].spread_m;
    assert_eq!(steps.len(), prep.grid.len());
    for (d, p) in steps.iter().zip(&est[0].pos_m) {
        assert_eq!(d.is_some(), p.is_some());
    }
    let largest = steps.iter().flatten().copied().fold(0.0, f64::max);
    assert!(
        (largest - spread.max_distance_m).abs() < 1e-12,
        "{largest} {spread:?}"
    );
    spread
}

/// Where the measurements decide the trajectory, the smoother's starts that fit them nearly as
/// well end in it. With every anchor at one height (as on MILUV) a trajectory mirrored across
/// their plane fits the ranges as well as the true one, and the report says that the
/// trajectory is undetermined, which the smoother's covariance does not.
#[test]
fn the_solution_spread_says_when_anchors_at_one_height_leave_the_trajectory_undetermined() {
    let s = solution_spread(&drone("drone-lab", None, 0));
    assert!(
        s.runs > 1 && s.runs_within_margin > 0 && !s.undetermined(),
        "drone-lab: {s:?}"
    );
    let mut scenario = Scenario::builtin("drone-lab").unwrap();
    for a in &mut scenario.anchors {
        a.pos_m[2] = 1.8;
    }
    let s = solution_spread(&simulate(&scenario, 0).unwrap());
    assert!(s.undetermined(), "anchors at one height: {s:?}");
}

/// On a simulated flight whose sensors the filter models, `tc-rts`'s stated position sigma
/// fits its error: the mean of e^2 / sigma^2 over the steps and axes near 1 (0.71-1.66 on
/// seeds 0-4, docs/results/estimators.md), not the several times more of a covariance that
/// claims too much, nor the fraction of one that claims too little.
#[test]
fn on_a_simulated_flight_the_smoothers_stated_sigma_fits_its_error() {
    let rec = drone("drone-lab", None, 0);
    let cfg = config_10_hz();
    let prep = prepare(&rec, &cfg).unwrap();
    let reference = Reference::of(&rec, &prep.grid).unwrap();
    let est = run_methods(&rec, &prep, &[Method::TcRts], &cfg).unwrap();
    let e = &est[0];
    let z: Vec<f64> = (0..prep.grid.len())
        .filter_map(|k| {
            let (p, s, r) = (e.pos_m[k]?, e.pos_sigma_m[k]?, reference.on_grid.at(k)?);
            Some((0..3).map(move |i| ((p[i] - r[i]) / s[i]).powi(2)))
        })
        .flatten()
        .collect();
    assert!(z.len() > 1000, "{} axis errors", z.len());
    let mean = z.iter().sum::<f64>() / z.len() as f64;
    assert!((0.25..4.0).contains(&mean), "mean e^2/sigma^2 {mean:.2}");
}
