//! Seeded sensor runners: UWB ranging with visibility and error models, the IMU, and the
//! reference, all sampled from the truth of a [`crate::path::Trajectory`] (the cable car's
//! or the drone's).
//!
//! Each sensor draws from its own ChaCha8 stream of the run's seed, so changing one sensor's
//! model leaves the other sensors' noise unchanged.

use aoifusion_core::twr::alt_ds_tof_s;
use aoifusion_core::units::{DW1000_TICK_S, SPEED_OF_LIGHT_MPS};
use aoifusion_core::{
    Anchor, ImuSample, Mat3, RangeSample, Recording, RecordingMeta, SensorRates, Tag, TruthSample,
    TwrRaw, Units, Vec3,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, LogNormal, Normal};

use crate::path::{CableCarPath, DronePath, Trajectory};
use crate::scenario::{ImuConfig, RangingConfig, RangingSchedule, Scenario, ScenarioError};

/// Stream ids of the seeded generators.
const STREAM_UWB: u64 = 1;
const STREAM_IMU: u64 = 2;
const STREAM_REFERENCE: u64 = 3;
const STREAM_PATH: u64 = 4;

/// Simulates one run of `scenario` with `seed`.
pub fn simulate(scenario: &Scenario, seed: u64) -> Result<Recording, ScenarioError> {
    scenario.validate(&scenario.name)?;
    let path: Box<dyn Trajectory> = match (&scenario.path, &scenario.drone) {
        (Some(p), _) => Box::new(CableCarPath::new(p)),
        (None, Some(d)) => Box::new(DronePath::new(d, &mut stream(seed, STREAM_PATH))),
        (None, None) => unreachable!("validate requires a path or a drone"),
    };
    let path = path.as_ref();
    let tags: Vec<Tag> = scenario
        .tags
        .iter()
        .map(|t| Tag {
            id: t.id,
            lever_arm_b_m: Vec3::from(t.lever_m),
        })
        .collect();
    let declared_heading = match &scenario.drone {
        Some(d) => d.declare_heading.then(|| path.heading_rad()),
        None => Some(path.heading_rad()),
    };
    let anchors: Vec<Anchor> = scenario
        .anchors
        .iter()
        .map(|a| Anchor {
            id: a.id,
            pos_m: Vec3::from(a.pos_m),
        })
        .collect();
    let uwb = run_uwb(
        scenario,
        path,
        &anchors,
        &tags,
        &mut stream(seed, STREAM_UWB),
    );
    let imu = run_imu(&scenario.imu, path, &mut stream(seed, STREAM_IMU));
    let truth = run_reference(scenario, path, &mut stream(seed, STREAM_REFERENCE));
    let meta = RecordingMeta {
        name: format!("{}-seed{seed}", scenario.name),
        frame: "local-enu".into(),
        origin_lla: None,
        rates: SensorRates {
            uwb_hz: scenario.ranging.rate_hz,
            imu_hz: scenario.imu.rate_hz,
            truth_hz: scenario.reference.rate_hz,
        },
        units: Units::default(),
        has_imu: true,
        imu_yaw0_rad: declared_heading,
        source: format!(
            "aoifusion simulate --scenario {} --seed {seed}",
            scenario.name
        ),
        scoring: None,
        imu_noise: None,
    };
    Ok(Recording {
        meta,
        anchors,
        uwb,
        imu,
        truth,
        tags,
        height: Vec::new(),
    })
}

fn stream(seed: u64, id: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(id);
    rng
}

/// A two-state Markov chain stepped once per epoch.
#[derive(Debug, Clone, Copy)]
struct TwoState {
    bad: bool,
}

impl TwoState {
    fn step(&mut self, rng: &mut ChaCha8Rng, p_enter: f64, p_leave: f64) -> bool {
        let p = if self.bad { p_leave } else { p_enter };
        if rng.random::<f64>() < p {
            self.bad = !self.bad;
        }
        self.bad
    }
}

/// Ranging: per epoch, the anchors in range, not occluded and not in a dropout burst are
/// candidates; the nearest `max_visible` (or the next ones in a round robin) are ranged in
/// slots, from the epoch's tag (the tags take turns) at its lever arm.
fn run_uwb(
    s: &Scenario,
    path: &dyn Trajectory,
    anchors: &[Anchor],
    tags: &[Tag],
    rng: &mut ChaCha8Rng,
) -> Vec<RangeSample> {
    let vis = &s.visibility;
    let r = &s.ranging;
    let n_epochs = (path.duration_s() * r.rate_hz).floor() as usize + 1;
    let mut dropout = vec![TwoState { bad: false }; anchors.len()];
    let mut nlos = vec![TwoState { bad: false }; anchors.len()];
    let ppm = Normal::new(0.0, r.clock_drift_ppm_sigma * 1e-6).expect("sigma >= 0");
    let node_drift = ppm.sample(rng);
    let anchor_drift: Vec<f64> = anchors.iter().map(|_| ppm.sample(rng)).collect();
    let mut out = Vec::new();
    let mut next_in_turn = 0usize;
    for k in 0..n_epochs {
        let t_epoch = k as f64 / r.rate_hz;
        let frac = path.path_fraction(t_epoch);
        let pos = path.position(t_epoch);
        let mut candidates: Vec<(usize, f64)> = Vec::new();
        for (i, a) in anchors.iter().enumerate() {
            let in_burst = dropout[i].step(rng, vis.p_good_to_bad, vis.p_bad_to_good);
            nlos[i].step(rng, r.p_los_to_nlos, r.p_nlos_to_los);
            let dist = (pos - a.pos_m).norm();
            let occluded = vis
                .occlusions
                .iter()
                .any(|o| o.anchor == a.id && frac >= o.from && frac <= o.to);
            if dist <= vis.range_limit_m && !occluded && !in_burst {
                candidates.push((i, dist));
            }
        }
        match r.schedule {
            RangingSchedule::Nearest => {
                candidates.sort_by(|a, b| a.1.total_cmp(&b.1));
                candidates.truncate(vis.max_visible);
            }
            RangingSchedule::RoundRobin => {
                // the candidates from the anchor in turn onwards, wrapping around
                candidates.sort_by_key(|c| (c.0 + anchors.len() - next_in_turn) % anchors.len());
                candidates.truncate(vis.max_visible);
                if let Some(&(last, _)) = candidates.last() {
                    next_in_turn = (last + 1) % anchors.len();
                }
            }
        }
        candidates.sort_by_key(|c| c.0); // slots in anchor order
        let tag = (!tags.is_empty()).then(|| &tags[k % tags.len()]);
        for (slot, &(i, _)) in candidates.iter().enumerate() {
            // the round ends at the next epoch boundary, so it falls into one grid step and
            // its ranges are at most a few slots older than that step's time
            let t_s = t_epoch + 1.0 / r.rate_hz - (candidates.len() - slot - 1) as f64 * r.slot_s;
            let antenna = match tag {
                Some(tag) => path.position(t_s) + path.attitude(t_s) * tag.lever_arm_b_m,
                None => path.position(t_s),
            };
            let true_m = (antenna - anchors[i].pos_m).norm();
            let measured_m =
                (true_m + s.anchors[i].range_bias_m + range_error(r, true_m, nlos[i].bad, rng))
                    .max(0.0);
            let (range_m, raw) = if r.raw_twr {
                let raw = altds_exchange(measured_m, r.reply_delay_s, node_drift, anchor_drift[i]);
                (SPEED_OF_LIGHT_MPS * alt_ds_tof_s(&raw), Some(raw))
            } else {
                (measured_m, None)
            };
            out.push(RangeSample {
                t_s,
                anchor_id: anchors[i].id,
                range_m: range_m.max(0.0),
                raw,
                tag_id: tag.map(|t| t.id),
            });
        }
    }
    out
}

/// One range error draw: LOS bias and noise, NLOS excess path, rare outliers, m.
fn range_error(r: &RangingConfig, dist_m: f64, is_nlos: bool, rng: &mut ChaCha8Rng) -> f64 {
    let sigma = r.sigma_los_m + r.sigma_los_per_100m * dist_m / 100.0;
    let mut e = r.los_bias_m + sigma * rng.sample::<f64, _>(rand_distr::StandardNormal);
    if is_nlos && r.nlos_median_m > 0.0 {
        e += LogNormal::new(r.nlos_median_m.ln(), r.nlos_log_sigma)
            .expect("valid log-normal")
            .sample(rng);
    }
    if rng.random::<f64>() < r.outlier_prob {
        e += rng.random_range(r.outlier_min_m..=r.outlier_max_m);
    }
    e
}

/// Raw AltDS-TWR durations for an apparent distance, with clock offsets (fractions) of the
/// initiator (node) and responder (anchor), quantized to DW1000 ticks.
fn altds_exchange(dist_m: f64, reply_s: f64, drift_a: f64, drift_b: f64) -> TwrRaw {
    let tof = dist_m / SPEED_OF_LIGHT_MPS;
    let q = |x: f64| (x / DW1000_TICK_S).round() * DW1000_TICK_S;
    TwrRaw {
        ra_s: q((2.0 * tof + reply_s) * (1.0 + drift_a)),
        rb_s: q((2.0 * tof + reply_s) * (1.0 + drift_b)),
        da_s: q(reply_s * (1.0 + drift_a)),
        db_s: q(reply_s * (1.0 + drift_b)),
    }
}

/// Per-axis constant bias, bias random walk, scale factor, misalignment and white noise.
struct TriadModel {
    bias: Vec3,
    walk_per_step: f64,
    sigma_white: f64,
    gain: Mat3,
}

impl TriadModel {
    fn new(
        rng: &mut ChaCha8Rng,
        bias_sigma: f64,
        walk: f64,
        density: f64,
        scale_sigma: f64,
        mis_sigma: f64,
        dt: f64,
    ) -> Self {
        let mut n = |s: f64| s * rng.sample::<f64, _>(rand_distr::StandardNormal);
        let bias = Vec3::new(n(bias_sigma), n(bias_sigma), n(bias_sigma));
        let scale = Mat3::from_diagonal(&Vec3::new(
            1.0 + n(scale_sigma),
            1.0 + n(scale_sigma),
            1.0 + n(scale_sigma),
        ));
        let mis = nalgebra::Rotation3::from_scaled_axis(Vec3::new(
            n(mis_sigma),
            n(mis_sigma),
            n(mis_sigma),
        ))
        .into_inner();
        Self {
            bias,
            walk_per_step: walk * dt.sqrt(),
            sigma_white: density / dt.sqrt(),
            gain: scale * mis,
        }
    }

    /// One sample of `truth`, with `vibration` extra white noise (sigma per sample; no
    /// draw when zero, so that a scenario without vibration keeps its noise sequence).
    fn measure(&mut self, truth: Vec3, vibration: f64, rng: &mut ChaCha8Rng) -> Vec3 {
        let mut n = || rng.sample::<f64, _>(rand_distr::StandardNormal);
        self.bias += Vec3::new(n(), n(), n()) * self.walk_per_step;
        let mut white = Vec3::new(n(), n(), n()) * self.sigma_white;
        if vibration > 0.0 {
            white += Vec3::new(n(), n(), n()) * vibration;
        }
        self.gain * truth + self.bias + white
    }
}

/// The IMU runner.
fn run_imu(c: &ImuConfig, path: &dyn Trajectory, rng: &mut ChaCha8Rng) -> Vec<ImuSample> {
    let dt = 1.0 / c.rate_hz;
    let mut accel = TriadModel::new(
        rng,
        c.accel_bias_sigma_mps2,
        c.accel_bias_walk,
        c.accel_noise_density,
        c.accel_scale_sigma,
        c.misalignment_sigma_rad,
        dt,
    );
    let mut gyro = TriadModel::new(
        rng,
        c.gyro_bias_sigma_radps,
        c.gyro_bias_walk,
        c.gyro_noise_density,
        c.gyro_scale_sigma,
        c.misalignment_sigma_rad,
        dt,
    );
    let n = (path.duration_s() * c.rate_hz).floor() as usize + 1;
    (0..n)
        .map(|k| {
            let t_s = k as f64 * dt;
            let st = path.state(t_s);
            let shaking = path.vibrating(t_s);
            let (va, vg) = if shaking {
                (
                    c.vibration_accel_density / dt.sqrt(),
                    c.vibration_gyro_density / dt.sqrt(),
                )
            } else {
                (0.0, 0.0)
            };
            ImuSample {
                t_s,
                accel_b_mps2: accel.measure(st.specific_force_b(), va, rng),
                gyro_b_radps: gyro.measure(st.omega_b_radps, vg, rng),
            }
        })
        .collect()
}

/// The reference runner (RTK-GNSS or motion capture: with the attitude when asked).
fn run_reference(s: &Scenario, path: &dyn Trajectory, rng: &mut ChaCha8Rng) -> Vec<TruthSample> {
    let c = &s.reference;
    let n = (path.duration_s() * c.rate_hz).floor() as usize + 1;
    (0..n)
        .map(|k| {
            let t_s = k as f64 / c.rate_hz;
            let mut g = |sd: f64| sd * rng.sample::<f64, _>(rand_distr::StandardNormal);
            let noise = Vec3::new(
                g(c.sigma_horizontal_m),
                g(c.sigma_horizontal_m),
                g(c.sigma_vertical_m),
            );
            TruthSample {
                t_s,
                pos_m: path.position(t_s) + noise,
                attitude_xyzw: c.attitude.then(|| {
                    let q = nalgebra::UnitQuaternion::from_matrix(&path.attitude(t_s));
                    [q.i, q.j, q.k, q.w]
                }),
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_recording_other_seed_differs() {
        let s = Scenario::builtin("nordkette").unwrap();
        let a = simulate(&s, 3).unwrap();
        let b = simulate(&s, 3).unwrap();
        let c = simulate(&s, 4).unwrap();
        assert_eq!(a, b);
        assert_ne!(a.uwb, c.uwb);
    }

    #[test]
    fn never_more_than_max_visible_anchors_per_epoch() {
        let s = Scenario::builtin("nordkette").unwrap();
        let rec = simulate(&s, 0).unwrap();
        let mut per_epoch = std::collections::HashMap::new();
        for r in &rec.uwb {
            // a round ends on the next epoch boundary: (k/rate, (k+1)/rate]
            *per_epoch
                .entry((r.t_s * s.ranging.rate_hz - 1e-6).floor() as i64)
                .or_insert(0) += 1;
        }
        assert!(per_epoch.values().all(|&n| n <= s.visibility.max_visible));
        assert!(per_epoch.values().any(|&n| n == s.visibility.max_visible));
    }

    #[test]
    fn altds_tof_cancels_clock_drift() {
        let raw = altds_exchange(123.456, 3e-4, 20e-6, -15e-6);
        let d = alt_ds_tof_s(&raw) * SPEED_OF_LIGHT_MPS;
        assert!((d - 123.456).abs() < 0.01, "{d}");
    }

    #[test]
    fn drone_lab_ranges_come_from_both_tags_at_their_lever_arms() {
        let s = Scenario::builtin("drone-lab").unwrap();
        let rec = simulate(&s, 5).unwrap();
        assert_eq!(rec.tags.len(), 2);
        assert!(
            rec.meta.imu_yaw0_rad.is_none(),
            "the heading is left to the estimators"
        );
        assert!(rec.truth.iter().all(|t| t.attitude_xyzw.is_some()));
        for id in [10, 11] {
            assert!(rec.uwb.iter().any(|r| r.tag_id == Some(id)), "tag {id}");
        }
        // sparse: about one range a second, cycling through the anchors
        let per_s = rec.uwb.len() as f64 / rec.imu.last().unwrap().t_s;
        assert!((0.6..=1.1).contains(&per_s), "{per_s} ranges/s");
        let ids: std::collections::HashSet<u32> = rec.uwb.iter().map(|r| r.anchor_id).collect();
        assert_eq!(ids.len(), s.anchors.len());
        let dense = simulate(&Scenario::builtin("drone-lab-dense").unwrap(), 5).unwrap();
        assert!(dense.uwb.len() > 40 * rec.uwb.len());
    }
}
