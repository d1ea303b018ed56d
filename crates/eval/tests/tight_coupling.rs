//! Consistency of the tightly coupled filters: NEES and NIS within chi-square bounds over
//! Monte Carlo runs of a simulation that matches the filter's model, the linear case equal
//! to a plain Kalman filter, smoothed covariance never above the filtered one, planted range
//! biases recovered within their stated uncertainty, and the accuracy goals on the default
//! scenario.

use aoifusion_core::{
    Anchor, Mat3, RangeSample, Recording, RecordingMeta, SensorRates, TruthSample, Units, Vec3,
};
use aoifusion_estimate::measurement::{HeightPrior, RobustNoise};
use aoifusion_estimate::multilateration::Fix;
use aoifusion_estimate::range_filter::{
    range_ekf, range_rts, select_q_accel, BiasMode, RangeFilterConfig, RangeUpdateConfig,
    Q_ACCEL_CANDIDATES_M2_PER_S3,
};
use aoifusion_eval::pipeline::{prepare, run_methods, Method, PipelineConfig};
use aoifusion_eval::protocol::{evaluate, Protocol};
use aoifusion_preprocess::{GridConfig, TimeGrid};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

const DT: f64 = 0.05;
const STEPS: usize = 400;
const SIGMA_R: f64 = 0.15;
const Q: f64 = 1.0;

fn anchors() -> Vec<Anchor> {
    [
        (0.0, 0.0, 0.0),
        (40.0, 0.0, 5.0),
        (0.0, 40.0, 10.0),
        (40.0, 40.0, 0.0),
        (20.0, -10.0, 20.0),
        (20.0, 50.0, -5.0),
    ]
    .iter()
    .enumerate()
    .map(|(i, &(x, y, z))| Anchor {
        id: i as u32,
        pos_m: Vec3::new(x, y, z),
    })
    .collect()
}

/// A recording whose truth follows the filter's own model: white-noise acceleration sampled
/// exactly, initial velocity ~ N(0, 3^2), one Gaussian range per anchor per step.
fn model_recording(seed: u64) -> (Recording, Vec<(Vec3, Vec3)>) {
    model_recording_with_q(seed, Q)
}

/// [`model_recording`] with white-noise acceleration PSD `q`, m^2/s^3.
fn model_recording_with_q(seed: u64, q: f64) -> (Recording, Vec<(Vec3, Vec3)>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let n01 = Normal::new(0.0, 1.0).unwrap();
    let mut g = || n01.sample(&mut rng);
    let mut p = Vec3::new(20.0, 20.0, 5.0);
    let mut v = Vec3::new(3.0 * g(), 3.0 * g(), 3.0 * g());
    // exact discretization of white-noise acceleration: [p; v] noise with covariance
    // q [dt^3/3, dt^2/2; dt^2/2, dt], sampled through its Cholesky factor
    let (a, b, c) = (q * DT.powi(3) / 3.0, q * DT * DT / 2.0, q * DT);
    let l11 = a.sqrt();
    let l21 = b / l11;
    let l22 = (c - l21 * l21).sqrt();
    let anchors = anchors();
    let mut states = Vec::new();
    let mut uwb = Vec::new();
    let mut truth = Vec::new();
    for k in 0..STEPS {
        let t = k as f64 * DT;
        if k > 0 {
            let (z1, z2) = (Vec3::new(g(), g(), g()), Vec3::new(g(), g(), g()));
            p += v * DT + z1 * l11;
            v += z1 * l21 + z2 * l22;
        }
        states.push((p, v));
        truth.push(TruthSample {
            t_s: t,
            pos_m: p,
            attitude_xyzw: None,
        });
        for a in &anchors {
            uwb.push(RangeSample {
                t_s: t,
                anchor_id: a.id,
                range_m: (p - a.pos_m).norm() + SIGMA_R * g(),
                raw: None,
                tag_id: None,
            });
        }
    }
    let meta = RecordingMeta {
        name: "model".into(),
        frame: "local".into(),
        origin_lla: None,
        rates: SensorRates {
            uwb_hz: 20.0,
            imu_hz: 0.0,
            truth_hz: 20.0,
        },
        units: Units::default(),
        has_imu: false,
        imu_yaw0_rad: None,
        source: String::new(),
        scoring: None,
        imu_noise: None,
    };
    (
        Recording {
            meta,
            anchors,
            uwb,
            imu: vec![],
            truth,
            tags: Vec::new(),
            height: Vec::new(),
        },
        states,
    )
}

fn gaussian_config() -> RangeFilterConfig {
    RangeFilterConfig {
        q_accel: Q,
        ranges: RangeUpdateConfig {
            sigma_range_m: SIGMA_R,
            robust: RobustNoise {
                gate_chi2: f64::INFINITY,
                huber_k: f64::INFINITY,
            },
            ..RangeUpdateConfig::default()
        },
        smoother_passes: 1,
        q_accel_auto: false,
        ..RangeFilterConfig::default()
    }
}

#[test]
fn maximum_likelihood_process_noise_recovers_the_simulated_one() {
    for q_true in [0.125, 2.0] {
        for seed in 0..3 {
            let (rec, states) = model_recording_with_q(seed, q_true);
            let grid = TimeGrid::from_recording(&rec, GridConfig { rate_hz: 20.0 }).unwrap();
            let fixes = initial_fix(&grid, states[0].0, seed);
            let sel = select_q_accel(&rec, &grid, &fixes, &gaussian_config());
            assert_eq!(sel.scores.len(), Q_ACCEL_CANDIDATES_M2_PER_S3.len());
            let ratio = sel.q_accel / q_true;
            assert!(
                (0.49..=2.01).contains(&ratio),
                "q {q_true}, seed {seed}: chose {} ({:?})",
                sel.q_accel,
                sel.scores
            );
            // `auto` in the config gives the same trajectory as the chosen q, fixed
            let auto = RangeFilterConfig {
                q_accel_auto: true,
                ..gaussian_config()
            };
            let fixed = RangeFilterConfig {
                q_accel: sel.q_accel,
                ..gaussian_config()
            };
            let (a, f) = (
                range_rts(&rec, &grid, &fixes, &auto),
                range_rts(&rec, &grid, &fixes, &fixed),
            );
            assert_eq!(a.estimate.pos_m, f.estimate.pos_m);
            let q = a.estimate.info.q_accel.as_ref().unwrap();
            assert!(!q.fixed && q.candidates.len() > 3, "{q:?}");
        }
    }
}

#[test]
fn a_process_noise_beyond_the_first_candidates_is_found_not_clamped_to_the_edge() {
    for (q_true, seed) in [(128.0, 0), (1.0 / 512.0, 1)] {
        let (rec, states) = model_recording_with_q(seed, q_true);
        let grid = TimeGrid::from_recording(&rec, GridConfig { rate_hz: 20.0 }).unwrap();
        let fixes = initial_fix(&grid, states[0].0, seed);
        let sel = select_q_accel(&rec, &grid, &fixes, &gaussian_config());
        let qs: Vec<f64> = sel.scores.iter().map(|s| s.0).collect();
        assert!(qs.len() > Q_ACCEL_CANDIDATES_M2_PER_S3.len(), "{qs:?}");
        assert!(qs.windows(2).all(|w| w[0] < w[1]), "{qs:?}");
        // the choice lies inside the set that was searched, near the truth
        assert!(
            sel.q_accel > qs[0] && sel.q_accel < qs[qs.len() - 1],
            "{:?}",
            sel.scores
        );
        let ratio = sel.q_accel / q_true;
        assert!(
            (0.24..=4.01).contains(&ratio),
            "q {q_true}: chose {}",
            sel.q_accel
        );
    }
}

/// The initial fix: truth plus N(0, 0.5^2) per axis, matching the filter's initial P.
fn initial_fix(grid: &TimeGrid, p0: Vec3, seed: u64) -> Vec<Option<Fix>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xfeed);
    let n = Normal::new(0.0, 0.5).unwrap();
    let pos = p0 + Vec3::new(n.sample(&mut rng), n.sample(&mut rng), n.sample(&mut rng));
    let mut fixes = vec![None; grid.len()];
    fixes[0] = Some(Fix {
        pos_m: pos,
        cov_m2: Mat3::zeros(),
        gdop: 1.0,
        rms_residual_m: 0.0,
        n_anchors: 6,
        iterations: 1,
    });
    fixes
}

#[test]
#[allow(clippy::needless_range_loop)] // k indexes estimates, covariances and truth together
fn nees_and_nis_are_within_chi_square_bounds_over_monte_carlo_runs() {
    let runs = 30;
    let mut nees_sum = 0.0;
    let mut nees_n = 0.0;
    let mut nis = Vec::new();
    for seed in 0..runs {
        let (rec, states) = model_recording(seed);
        let grid = TimeGrid::from_recording(&rec, GridConfig { rate_hz: 20.0 }).unwrap();
        let fixes = initial_fix(&grid, states[0].0, seed);
        let out = range_ekf(&rec, &grid, &fixes, &gaussian_config());
        for k in 0..grid.len() {
            let (Some(p), Some(cov)) = (out.estimate.pos_m[k], out.cov_m2[k]) else {
                continue;
            };
            let e = p - states[k].0;
            nees_sum += (e.transpose() * cov.try_inverse().unwrap() * e)[(0, 0)];
            nees_n += 1.0;
        }
        nis.extend(out.nis);
    }
    // position NEES has 3 degrees of freedom; over N samples its mean has sd sqrt(6 / N)
    // for independent samples; consecutive steps are correlated, so allow 10 %
    let mean_nees = nees_sum / nees_n;
    eprintln!("mean position NEES {mean_nees:.3} over {nees_n} samples");
    assert!(
        (mean_nees - 3.0).abs() < 0.3,
        "mean position NEES {mean_nees}"
    );
    let mean_nis = nis.iter().sum::<f64>() / nis.len() as f64;
    assert!((mean_nis - 1.0).abs() < 0.05, "mean NIS {mean_nis}");
    // the share of NIS above the 99 % point of chi-square(1) is about 1 %
    let above = nis.iter().filter(|&&x| x > 6.635).count() as f64 / nis.len() as f64;
    eprintln!(
        "mean NIS {mean_nis:.4}, share above the 99 % bound {above:.4}, {} ranges",
        nis.len()
    );
    assert!(
        (0.005..0.02).contains(&above),
        "NIS above the 99 % bound: {above}"
    );
}

#[test]
#[allow(clippy::needless_range_loop)]
fn smoother_covariance_never_exceeds_the_filters_and_smoothing_helps() {
    let (rec, states) = model_recording(99);
    let grid = TimeGrid::from_recording(&rec, GridConfig { rate_hz: 20.0 }).unwrap();
    let fixes = initial_fix(&grid, states[0].0, 99);
    let f = range_ekf(&rec, &grid, &fixes, &gaussian_config());
    let s = range_rts(&rec, &grid, &fixes, &gaussian_config());
    let (mut ef, mut es) = (0.0, 0.0);
    for k in 0..grid.len() {
        let (pf, ps) = (f.cov_m2[k].unwrap(), s.cov_m2[k].unwrap());
        let min_eig = (pf - ps).symmetric_eigen().eigenvalues.min();
        assert!(
            min_eig > -1e-9,
            "step {k}: filtered minus smoothed covariance has eigenvalue {min_eig}"
        );
        ef += (f.estimate.pos_m[k].unwrap() - states[k].0).norm_squared();
        es += (s.estimate.pos_m[k].unwrap() - states[k].0).norm_squared();
    }
    assert!(es < ef * 0.8, "smoothed {es} vs filtered {ef}");
}

#[test]
fn the_linear_case_equals_a_plain_kalman_filter() {
    // no ranges: the filter predicts with the constant-velocity model and applies the linear
    // height prior at each step; a hand-written KF on the z axis must agree
    let (mut rec, states) = model_recording(5);
    let grid = TimeGrid::from_recording(&rec, GridConfig { rate_hz: 20.0 }).unwrap();
    rec.uwb.clear();
    let fixes = initial_fix(&grid, states[0].0, 5);
    let hp = HeightPrior {
        z0_m: 2.0,
        sigma_m: 0.3,
    };
    let mut cfg = gaussian_config();
    cfg.ranges.height_prior = Some(hp);
    let out = range_ekf(&rec, &grid, &fixes, &cfg);
    let z0 = fixes[0].unwrap().pos_m.z;
    // KF on [z, vz]
    let mut x = nalgebra::Vector2::new(z0, 0.0);
    let mut p = nalgebra::Matrix2::new(0.25, 0.0, 0.0, cfg.sigma_v0_mps.powi(2));
    let h = nalgebra::RowVector2::new(1.0, 0.0);
    let update = |x: &mut nalgebra::Vector2<f64>, p: &mut nalgebra::Matrix2<f64>| {
        let s = (h * *p * h.transpose())[(0, 0)] + hp.sigma_m.powi(2);
        let k = *p * h.transpose() / s;
        *x += k * (hp.z0_m - x[0]);
        *p = (nalgebra::Matrix2::identity() - k * h) * *p;
    };
    update(&mut x, &mut p);
    assert!((out.estimate.pos_m[0].unwrap().z - x[0]).abs() < 1e-12);
    for k in 1..grid.len() {
        let f = nalgebra::Matrix2::new(1.0, DT, 0.0, 1.0);
        let q = nalgebra::Matrix2::new(
            Q * DT.powi(3) / 3.0,
            Q * DT * DT / 2.0,
            Q * DT * DT / 2.0,
            Q * DT,
        );
        x = f * x;
        p = f * p * f.transpose() + q;
        update(&mut x, &mut p);
        let got = out.estimate.pos_m[k].unwrap().z;
        assert!((got - x[0]).abs() < 1e-9, "step {k}: {got} vs {}", x[0]);
        assert!((out.cov_m2[k].unwrap()[(2, 2)] - p[(0, 0)]).abs() < 1e-9);
    }
}

#[test]
fn planted_range_biases_are_recovered_within_their_uncertainty() {
    let (mut rec, states) = model_recording(7);
    let planted = [0.3, -0.2, 0.1, 0.25, -0.15, 0.2];
    for r in &mut rec.uwb {
        r.range_m += planted[r.anchor_id as usize];
    }
    let grid = TimeGrid::from_recording(&rec, GridConfig { rate_hz: 20.0 }).unwrap();
    let fixes = initial_fix(&grid, states[0].0, 7);
    for mode in [BiasMode::PerAnchor, BiasMode::Common] {
        let mut cfg = gaussian_config();
        cfg.ranges.bias = mode;
        let out = range_rts(&rec, &grid, &fixes, &cfg);
        match mode {
            BiasMode::PerAnchor => {
                assert_eq!(out.biases.len(), 6);
                for (b, want) in out.biases.iter().zip(planted) {
                    assert!(
                        (b.value_m - want).abs() < 3.0 * b.sigma_m,
                        "{}: {} +- {} vs {want}",
                        b.label,
                        b.value_m,
                        b.sigma_m
                    );
                    assert!(b.sigma_m < 0.1);
                }
            }
            _ => {
                // one common bias absorbs the mean of the planted ones
                let want = planted.iter().sum::<f64>() / 6.0;
                assert!(
                    (out.biases[0].value_m - want).abs() < 0.1,
                    "{:?}",
                    out.biases
                );
            }
        }
    }
}

#[test]
fn on_the_default_scenario_tc_rts_halves_the_lc_akf_error() {
    let s = aoifusion_sim::Scenario::builtin("nordkette").unwrap();
    let cfg = PipelineConfig::default();
    let (mut akf, mut rts) = (0.0, 0.0);
    for seed in 0..3 {
        let rec = aoifusion_sim::simulate(&s, seed).unwrap();
        let prep = prepare(&rec, &cfg).unwrap();
        let reference = aoifusion_eval::Reference::of(&rec, &prep.grid).unwrap();
        let est = run_methods(
            &rec,
            &prep,
            &[Method::LcAkf, Method::TcRts, Method::TcEskf],
            &cfg,
        )
        .unwrap();
        let rmse = |i: usize| {
            evaluate(
                &est[i],
                &reference.on_grid,
                prep.split.test.clone(),
                Protocol::Absolute,
            )
            .0
            .rmse_m
        };
        akf += rmse(0);
        rts += rmse(1);
        assert!(
            rmse(1) <= rmse(2) + 1e-9,
            "seed {seed}: smoother {} vs filter {}",
            rmse(1),
            rmse(2)
        );
    }
    assert!(
        rts <= 0.5 * akf,
        "tc-rts {rts} vs lc-akf {akf} (sums over three seeds)"
    );
}

/// Ranges from an antenna 0.5 m from the body origin: `tc-rts` told the lever arm
/// (`tags.csv`, each range naming its tag) tracks the body better than taking every range from
/// the body origin.
#[test]
fn the_lever_arm_in_the_range_model_recovers_the_body_position() {
    let s = aoifusion_sim::Scenario::builtin("nordkette").unwrap();
    use aoifusion_sim::path::Trajectory;
    let path = aoifusion_sim::path::CableCarPath::new(s.path.as_ref().unwrap());
    let lever = Vec3::new(0.3, -0.4, 0.1);
    let mut rec = aoifusion_sim::simulate(&s, 3).unwrap();
    // the simulated ranges are from the body origin: move each to the antenna
    for r in rec.uwb.iter_mut() {
        let a = rec
            .anchors
            .iter()
            .find(|a| a.id == r.anchor_id)
            .unwrap()
            .pos_m;
        let (p, rot) = (path.position(r.t_s), path.attitude(r.t_s));
        r.range_m += (p + rot * lever - a).norm() - (p - a).norm();
        r.tag_id = Some(7);
    }
    let unmodelled = rec.clone();
    rec.tags = vec![aoifusion_core::Tag {
        id: 7,
        lever_arm_b_m: lever,
    }];
    let cfg = PipelineConfig::default();
    let rmse = |rec: &Recording| {
        let prep = prepare(rec, &cfg).unwrap();
        let reference = aoifusion_eval::Reference::of(rec, &prep.grid).unwrap();
        let est = run_methods(rec, &prep, &[Method::TcRts], &cfg).unwrap();
        evaluate(
            &est[0],
            &reference.on_grid,
            prep.split.test.clone(),
            Protocol::Absolute,
        )
        .0
        .rmse_m
    };
    let (with, without) = (rmse(&rec), rmse(&unmodelled));
    eprintln!("tc-rts test-segment RMSE with the lever arm {with:.3} m, without {without:.3} m");
    assert!(
        with < 0.8 * without,
        "with the lever arm {with}, without {without}"
    );
}

/// An IMU that goes wrong for 15 s (a 3 m/s^2 accelerometer step) drives `tc-eskf` off the
/// ranges; it takes the track as lost, starts again from a fix, and ends on the ranges.
#[test]
fn a_lost_track_starts_again_from_a_fix() {
    let s = aoifusion_sim::Scenario::builtin("nordkette").unwrap();
    let mut rec = aoifusion_sim::simulate(&s, 3).unwrap();
    let (t0, t1) = (70.0, 85.0);
    for imu in rec.imu.iter_mut().filter(|m| m.t_s > t0 && m.t_s < t1) {
        imu.accel_b_mps2.x += 3.0;
    }
    let cfg = PipelineConfig::default();
    let prep = prepare(&rec, &cfg).unwrap();
    let reference = aoifusion_eval::Reference::of(&rec, &prep.grid).unwrap();
    let est = run_methods(&rec, &prep, &[Method::TcEskf], &cfg).unwrap();
    let reinit = est[0].info.reinitializations.unwrap();
    let last_s = prep.grid.t_s[prep.grid.len() - 1];
    let after = prep.grid.t_s.partition_point(|&t| t < t1 + 5.0)..prep.grid.len();
    let (row, _) = evaluate(&est[0], &reference.on_grid, after, Protocol::Absolute);
    eprintln!(
        "reinitializations {reinit}; RMSE from {:.0} s to the end ({last_s:.0} s): {:.3} m",
        t1 + 5.0,
        row.rmse_m
    );
    assert!(reinit >= 1);
    // without starting again the same run ends 43 m off (docs/estimators.md)
    assert!(row.rmse_m < 1.5, "{}", row.rmse_m);
}

/// A perfect network: the reference's displacement over every 10 grid steps with Gaussian
/// noise of its stated sigma. Its NEES against the reference is chi-square, the filter's
/// innovations of it are consistent (mean NIS near 3, none gated out wrongly) and it makes
/// `tc-rts` better than without it.
#[test]
fn a_perfect_learned_motion_model_is_consistent_and_helps_the_smoother() {
    use aoifusion_estimate::eskf::VelocityMeasurement;
    use aoifusion_estimate::robust::uwb_robust;
    use aoifusion_eval::pipeline::imu_filter;
    let s = aoifusion_sim::Scenario::builtin("nordkette").unwrap();
    let cfg = PipelineConfig::default();
    let rec = aoifusion_sim::simulate(&s, 1).unwrap();
    let prep = prepare(&rec, &cfg).unwrap();
    let reference = aoifusion_eval::Reference::of(&rec, &prep.grid).unwrap();
    let truth = &reference.on_grid;
    let sigma_m = 0.05;
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let noise = Normal::new(0.0, sigma_m).unwrap();
    let (mut velocity, mut nees) = (Vec::new(), Vec::new());
    for k in (0..prep.grid.len() - 10).step_by(10) {
        let (Some(a), Some(b)) = (truth.at(k), truth.at(k + 10)) else {
            continue;
        };
        let e = Vec3::from_fn(|_, _| noise.sample(&mut rng));
        nees.push(e.norm_squared() / (sigma_m * sigma_m));
        let var = Vec3::repeat(sigma_m * sigma_m);
        velocity.extend(VelocityMeasurement::from_displacement(
            prep.grid.t_s[k],
            prep.grid.t_s[k + 10],
            b - a + e,
            var,
        ));
    }
    // the measurements' NEES: mean of n chi-square(3) draws within its 99 % interval
    let n = nees.len() as f64;
    let mean = nees.iter().sum::<f64>() / n;
    let half_width = 2.58 * (6.0 / n).sqrt();
    assert!((mean - 3.0).abs() < half_width, "NEES {mean} over {n}");
    let fixes = uwb_robust(&prep.grid, &cfg.robust).fixes;
    let rmse = |e: &aoifusion_estimate::Estimate| {
        evaluate(e, truth, prep.split.test.clone(), Protocol::Absolute)
            .0
            .rmse_m
    };
    let plain = imu_filter(rec.sensors(), &prep, Method::TcRts, &fixes, &[], &cfg).unwrap();
    let with = imu_filter(rec.sensors(), &prep, Method::TcRts, &fixes, &velocity, &cfg).unwrap();
    let report = with.estimate.info.learned_motion.clone().expect("reported");
    assert_eq!(report.measurements, velocity.len());
    // the IMU filter's process noise is inflated (config docs), so its innovations are at
    // most as large as a consistent filter's: mean NIS at most about 3, hardly any gated
    // out, the variances hardly inflated
    assert!(report.mean_nis > 0.5 && report.mean_nis < 3.5, "{report:?}");
    // rejected: the first half window (it only judges the network) and at most 1 %
    let judging = aoifusion_estimate::eskf::VELOCITY_NIS_WINDOW / 2;
    assert!(
        report.rejected_gate.saturating_sub(judging) * 100 <= report.used,
        "{report:?}"
    );
    assert!(report.mean_inflation < 1.5, "{report:?}");
    let (a, b) = (rmse(&plain.estimate), rmse(&with.estimate));
    assert!(
        b < 0.95 * a,
        "tc-rts {a} m, with the perfect displacements {b} m"
    );
}

/// A network whose every displacement is off by the same velocity (a shared error, as one
/// network pass gives its blocks): with the bias state the filter estimates that velocity
/// from the ranges and the IMU and is better than without it, which takes each displacement's
/// error for independent and follows them.
#[test]
fn a_network_bias_state_estimates_a_shared_velocity_error() {
    use aoifusion_estimate::eskf::{VelocityBias, VelocityMeasurement};
    use aoifusion_estimate::robust::uwb_robust;
    use aoifusion_eval::pipeline::imu_filter;
    let s = aoifusion_sim::Scenario::builtin("nordkette").unwrap();
    let mut cfg = PipelineConfig::default();
    let rec = aoifusion_sim::simulate(&s, 1).unwrap();
    let prep = prepare(&rec, &cfg).unwrap();
    let reference = aoifusion_eval::Reference::of(&rec, &prep.grid).unwrap();
    let truth = &reference.on_grid;
    let sigma_m = 0.05;
    let shared_mps = Vec3::new(0.15, -0.1, 0.05);
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let noise = Normal::new(0.0, sigma_m).unwrap();
    let mut velocity = Vec::new();
    for k in (0..prep.grid.len() - 10).step_by(10) {
        let (Some(a), Some(b)) = (truth.at(k), truth.at(k + 10)) else {
            continue;
        };
        let (t0, t1) = (prep.grid.t_s[k], prep.grid.t_s[k + 10]);
        let e = Vec3::from_fn(|_, _| noise.sample(&mut rng)) + shared_mps * (t1 - t0);
        velocity.extend(VelocityMeasurement::from_displacement(
            t0,
            t1,
            b - a + e,
            Vec3::repeat(sigma_m * sigma_m),
        ));
    }
    let fixes = uwb_robust(&prep.grid, &cfg.robust).fixes;
    let rmse = |e: &aoifusion_estimate::Estimate| {
        evaluate(e, truth, prep.split.test.clone(), Protocol::Absolute)
            .0
            .rmse_m
    };
    let run = |cfg: &PipelineConfig| {
        imu_filter(rec.sensors(), &prep, Method::TcRts, &fixes, &velocity, cfg).unwrap()
    };
    let without = run(&cfg);
    assert!(without
        .estimate
        .info
        .learned_motion
        .as_ref()
        .unwrap()
        .network_bias
        .is_none());
    cfg.eskf.velocity_bias = Some(VelocityBias {
        sigma_mps: Vec3::repeat(0.3),
        tau_s: 1000.0,
    });
    let with = run(&cfg);
    let report = with.estimate.info.learned_motion.clone().unwrap();
    let bias = report.network_bias.expect("the bias state is reported");
    for axis in 0..3 {
        assert!(
            (bias.final_mps[axis] - shared_mps[axis]).abs() < 0.05,
            "estimated {:?}, shared {shared_mps:?}",
            bias.final_mps
        );
    }
    let (a, b) = (rmse(&without.estimate), rmse(&with.estimate));
    assert!(b < a, "without the bias state {a} m, with it {b} m");
}
