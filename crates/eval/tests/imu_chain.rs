//! The IMU chain on simulated data: calibration and strapdown track the truth over the
//! first part of the motion, and the bias-optimized accelerations match the truth's.

use aoifusion_core::Vec3;
use aoifusion_eval::pipeline::{prepare, PipelineConfig};
use aoifusion_preprocess::imu::{calibrate, strapdown, RestDetector};
use aoifusion_sim::path::{CableCarPath, Trajectory};
use aoifusion_sim::{simulate, Scenario};

#[test]
fn strapdown_tracks_the_truth_over_twenty_seconds_of_motion() {
    let s = Scenario::builtin("nordkette").unwrap();
    let rec = simulate(&s, 11).unwrap();
    let path = CableCarPath::new(s.path.as_ref().unwrap());
    let cal = calibrate(
        &rec.imu,
        rec.meta.imu_yaw0_rad.unwrap(),
        &RestDetector::default(),
    )
    .unwrap();
    assert!(
        (cal.rest_end_s - s.path.as_ref().unwrap().rest_start_s).abs() < 1.0,
        "rest ends at {}",
        cal.rest_end_s
    );
    let nav = strapdown(&rec.imu, &cal);
    let t_end = s.path.as_ref().unwrap().rest_start_s + 20.0;
    let k = nav.iter().position(|n| n.t_s >= t_end).unwrap();
    let est = nav[k].pos_n_m;
    let truth = path.position(nav[k].t_s) - path.position(0.0);
    let err = (est - truth).norm();
    // residual horizontal bias (not observable from one rest) and turn-on gyro errors
    // stay below a few metres over 20 s of motion
    assert!(
        err < 5.0,
        "strapdown error {err} m after 20 s of motion (est {est}, truth {truth})"
    );
}

#[test]
fn grid_accelerations_follow_the_truth() {
    let s = Scenario::builtin("nordkette").unwrap();
    let rec = simulate(&s, 12).unwrap();
    let path = CableCarPath::new(s.path.as_ref().unwrap());
    let prep = prepare(&rec, &PipelineConfig::default()).unwrap();
    let imu = prep.grid.imu.as_ref().unwrap();
    let mut sq = 0.0;
    let mut n = 0.0;
    for (k, step) in imu.iter().enumerate().skip(10) {
        let t = prep.grid.t_s[k];
        // mean truth acceleration over the step
        let a_true: Vec3 = (0..20)
            .map(|j| {
                path.state(t - prep.grid.dt_s + (j as f64 + 0.5) * prep.grid.dt_s / 20.0)
                    .acc_mps2
            })
            .sum::<Vec3>()
            / 20.0;
        sq += (step.acc_n_mps2 - a_true).norm_squared();
        n += 1.0;
    }
    let rms = (sq / n).sqrt();
    assert!(rms < 0.1, "rms acceleration error {rms} m/s^2");
}
