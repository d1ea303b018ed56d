//! The common time grid: per-anchor range matrix, mask, age of information (AoI) in steps,
//! causal fill and IMU features per step (the reference at grid times is a
//! [`crate::GridReference`] of its own: no estimator input carries it).
//!
//! Step k has time t_k = t_start + k dt and collects the samples in (t_k - dt, t_k], so
//! everything at step k is known by time t_k (causal). Shapes are `[step][anchor]`.

use aoifusion_core::{AnchorId, Sensors, Vec3};

use crate::imu::NavSample;
use crate::PreprocessError;

/// AoI of an anchor never observed so far (its held value is unavailable).
pub const AOI_NEVER: u32 = u32::MAX;

/// Grid parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GridConfig {
    /// Grid rate, Hz (default 20, the UWB rate).
    pub rate_hz: f64,
}

impl Default for GridConfig {
    fn default() -> Self {
        Self { rate_hz: 20.0 }
    }
}

/// IMU features aggregated into one grid step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuStep {
    /// Mean gravity-compensated acceleration, local frame, m/s^2.
    pub acc_n_mps2: Vec3,
    /// Mean calibrated specific force, body frame, m/s^2.
    pub accel_b_mps2: Vec3,
    /// Mean calibrated angular rate, body frame, rad/s.
    pub gyro_b_radps: Vec3,
    /// Number of IMU samples in the step.
    pub samples: u32,
}

/// All sensor data on one time grid.
#[derive(Debug, Clone, PartialEq)]
pub struct TimeGrid {
    /// Step length, s.
    pub dt_s: f64,
    /// Step times, s.
    pub t_s: Vec<f64>,
    /// Anchor ids, in column order.
    pub anchor_ids: Vec<AnchorId>,
    /// Anchor positions, local ENU, m.
    pub anchor_pos_m: Vec<Vec3>,
    /// Range in the step (mean if several), m; NaN where none. `[step][anchor]`.
    pub range_m: Vec<Vec<f64>>,
    /// 1 where the anchor was ranged in the step. `[step][anchor]`.
    pub mask: Vec<Vec<bool>>,
    /// Steps since the anchor's last range (0 when ranged in the step), [`AOI_NEVER`]
    /// before its first range. `[step][anchor]`.
    pub aoi_steps: Vec<Vec<u32>>,
    /// Causally held range (last value at or before the step), m; NaN before the first.
    pub held_range_m: Vec<Vec<f64>>,
    /// IMU features per step, when the recording has an IMU and they were attached.
    pub imu: Option<Vec<ImuStep>>,
    /// Ranges that shared a step with another range of the same anchor (averaged, counted).
    pub merged_ranges: usize,
}

impl TimeGrid {
    /// Builds the grid over the recording's sensor span from its UWB ranges.
    pub fn from_recording<'a>(
        rec: impl Into<Sensors<'a>>,
        cfg: GridConfig,
    ) -> Result<Self, PreprocessError> {
        let rec: Sensors = rec.into();
        if !(cfg.rate_hz.is_finite() && cfg.rate_hz > 0.0) {
            return Err(PreprocessError::InvalidParameter(format!(
                "grid rate {} Hz must be > 0",
                cfg.rate_hz
            )));
        }
        if rec.uwb.is_empty() {
            return Err(PreprocessError::Missing("UWB ranges"));
        }
        let (start, end) = rec
            .sensor_span_s()
            .ok_or(PreprocessError::Missing("sensor samples"))?;
        let dt = 1.0 / cfg.rate_hz;
        // the tolerance keeps an end exactly on a step (up to rounding) from adding a step
        let n = ((end - start) / dt - 1e-9).ceil().max(0.0) as usize + 1;
        let t_s: Vec<f64> = (0..n).map(|k| start + k as f64 * dt).collect();
        let na = rec.anchors.len();
        let mut sum = vec![vec![0.0; na]; n];
        let mut count = vec![vec![0u32; na]; n];
        for r in rec.uwb {
            let Some(a) = rec.anchor_index(r.anchor_id) else {
                continue;
            };
            let k = step_of(r.t_s, start, dt, n);
            sum[k][a] += r.range_m;
            count[k][a] += 1;
        }
        let merged_ranges = count
            .iter()
            .flatten()
            .map(|&c| c.saturating_sub(1) as usize)
            .sum();
        let range_m: Vec<Vec<f64>> = sum
            .iter()
            .zip(&count)
            .map(|(s, c)| {
                s.iter()
                    .zip(c)
                    .map(|(&s, &c)| if c > 0 { s / c as f64 } else { f64::NAN })
                    .collect()
            })
            .collect();
        let mask: Vec<Vec<bool>> = count
            .iter()
            .map(|c| c.iter().map(|&c| c > 0).collect())
            .collect();
        let (aoi_steps, held_range_m) = causal_fill(&range_m, &mask);
        Ok(Self {
            dt_s: dt,
            t_s,
            anchor_ids: rec.anchors.iter().map(|a| a.id).collect(),
            anchor_pos_m: rec.anchors.iter().map(|a| a.pos_m).collect(),
            range_m,
            mask,
            aoi_steps,
            held_range_m,
            imu: None,
            merged_ranges,
        })
    }

    /// Number of steps.
    pub fn len(&self) -> usize {
        self.t_s.len()
    }

    /// True when the grid has no steps.
    pub fn is_empty(&self) -> bool {
        self.t_s.is_empty()
    }

    /// Number of anchors ranged in each step.
    pub fn visible_count(&self) -> Vec<usize> {
        self.mask
            .iter()
            .map(|m| m.iter().filter(|&&b| b).count())
            .collect()
    }

    /// Held value is available (anchor observed at or before the step). `[step][anchor]`.
    pub fn held_available(&self, step: usize, anchor: usize) -> bool {
        self.aoi_steps[step][anchor] != AOI_NEVER
    }

    /// Aggregates navigation samples (from [`crate::imu::strapdown`]) into the steps.
    pub fn attach_imu(&mut self, nav: &[NavSample]) {
        let n = self.len();
        let start = self.t_s[0];
        let mut acc = vec![(Vec3::zeros(), Vec3::zeros(), Vec3::zeros(), 0u32); n];
        for s in nav {
            if s.t_s < start - self.dt_s || s.t_s > self.t_s[n - 1] {
                continue;
            }
            let k = step_of(s.t_s, start, self.dt_s, n);
            acc[k].0 += s.acc_n_mps2;
            acc[k].1 += s.accel_b_mps2;
            acc[k].2 += s.gyro_b_radps;
            acc[k].3 += 1;
        }
        // a step without IMU samples (a logging gap) holds the previous step's features
        let mut steps = Vec::with_capacity(n);
        let mut last = ImuStep {
            acc_n_mps2: Vec3::zeros(),
            accel_b_mps2: Vec3::zeros(),
            gyro_b_radps: Vec3::zeros(),
            samples: 0,
        };
        for (a, b, g, c) in acc {
            if c > 0 {
                let c_f = c as f64;
                last = ImuStep {
                    acc_n_mps2: a / c_f,
                    accel_b_mps2: b / c_f,
                    gyro_b_radps: g / c_f,
                    samples: c,
                };
                steps.push(last);
            } else {
                steps.push(ImuStep { samples: 0, ..last });
            }
        }
        self.imu = Some(steps);
    }
}

/// The step whose interval (t_k - dt, t_k] holds time t.
fn step_of(t_s: f64, start: f64, dt: f64, n: usize) -> usize {
    let x = (t_s - start) / dt;
    // ceil with a small tolerance so that a sample exactly on t_k belongs to step k
    let k = (x - 1e-9).ceil().max(0.0) as usize;
    k.min(n - 1)
}

/// AoI in steps and the causally held range per anchor.
fn causal_fill(range_m: &[Vec<f64>], mask: &[Vec<bool>]) -> (Vec<Vec<u32>>, Vec<Vec<f64>>) {
    let na = range_m.first().map_or(0, |r| r.len());
    let mut aoi = Vec::with_capacity(range_m.len());
    let mut held = Vec::with_capacity(range_m.len());
    let mut last_aoi = vec![AOI_NEVER; na];
    let mut last_val = vec![f64::NAN; na];
    for (r, m) in range_m.iter().zip(mask) {
        for a in 0..na {
            if m[a] {
                last_aoi[a] = 0;
                last_val[a] = r[a];
            } else if last_aoi[a] != AOI_NEVER {
                last_aoi[a] = last_aoi[a].saturating_add(1).min(AOI_NEVER - 1);
            }
        }
        aoi.push(last_aoi.clone());
        held.push(last_val.clone());
    }
    (aoi, held)
}

#[cfg(test)]
mod tests {
    use super::*;
    use aoifusion_core::{
        Anchor, RangeSample, Recording, RecordingMeta, SensorRates, TruthSample, Units,
    };

    fn recording(uwb: Vec<RangeSample>) -> Recording {
        Recording {
            meta: RecordingMeta {
                name: "t".into(),
                frame: "local-enu".into(),
                origin_lla: None,
                rates: SensorRates {
                    uwb_hz: 10.0,
                    imu_hz: 0.0,
                    truth_hz: 1.0,
                },
                units: Units::default(),
                has_imu: false,
                imu_yaw0_rad: None,
                source: String::new(),
                scoring: None,
                imu_noise: None,
            },
            anchors: vec![
                Anchor {
                    id: 7,
                    pos_m: Vec3::zeros(),
                },
                Anchor {
                    id: 9,
                    pos_m: Vec3::x(),
                },
            ],
            uwb,
            imu: vec![],
            truth: vec![
                TruthSample {
                    t_s: 0.0,
                    pos_m: Vec3::zeros(),
                    attitude_xyzw: None,
                },
                TruthSample {
                    t_s: 1.0,
                    pos_m: Vec3::new(1.0, 0.0, 0.0),
                    attitude_xyzw: None,
                },
            ],
            tags: Vec::new(),
            height: Vec::new(),
        }
    }

    #[test]
    fn aoi_counts_steps_since_last_range_and_fill_is_causal() {
        let r = |t: f64, a: u32, d: f64| RangeSample {
            t_s: t,
            anchor_id: a,
            range_m: d,
            raw: None,
            tag_id: None,
        };
        // anchor 7 at steps 0 and 3, anchor 9 first at step 2; 10 Hz grid from t = 0
        let rec = recording(vec![
            r(0.0, 7, 1.0),
            r(0.2, 9, 5.0),
            r(0.3, 7, 2.0),
            r(0.6, 9, 6.0),
        ]);
        let g = TimeGrid::from_recording(&rec, GridConfig { rate_hz: 10.0 }).unwrap();
        assert_eq!(g.len(), 7);
        let aoi7: Vec<u32> = g.aoi_steps.iter().map(|a| a[0]).collect();
        let aoi9: Vec<u32> = g.aoi_steps.iter().map(|a| a[1]).collect();
        assert_eq!(aoi7, vec![0, 1, 2, 0, 1, 2, 3]);
        assert_eq!(aoi9, vec![AOI_NEVER, AOI_NEVER, 0, 1, 2, 3, 0]);
        let held7: Vec<f64> = g.held_range_m.iter().map(|h| h[0]).collect();
        assert_eq!(held7, vec![1.0, 1.0, 1.0, 2.0, 2.0, 2.0, 2.0]);
        assert!(g.held_range_m[1][1].is_nan() && !g.held_available(1, 1) && g.held_available(2, 1));
        assert_eq!(g.visible_count(), vec![1, 0, 1, 1, 0, 0, 1]);
        let reference = crate::GridReference::from_recording(&rec, &g);
        assert_eq!(reference.at(5), Some(Vec3::new(0.5, 0.0, 0.0)));
    }

    #[test]
    fn two_ranges_in_one_step_are_averaged_and_counted() {
        let r = |t: f64, d: f64| RangeSample {
            t_s: t,
            anchor_id: 7,
            range_m: d,
            raw: None,
            tag_id: None,
        };
        let rec = recording(vec![r(0.0, 1.0), r(0.11, 2.0), r(0.15, 4.0)]);
        let g = TimeGrid::from_recording(&rec, GridConfig { rate_hz: 10.0 }).unwrap();
        assert_eq!(g.range_m[2][0], 3.0);
        assert_eq!(g.merged_ranges, 1);
    }
}
