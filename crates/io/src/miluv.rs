//! The MILUV dataset (Shalaby et al., CC BY 4.0) as a recording: one drone of one experiment
//! (`DIR/<drone>/{imu_px4,mocap,uwb_range}.csv` and `DIR/config/{anchors,tags,px4_imu_<drone>}.yaml`).
//!
//! What is taken: the tag-to-anchor ranges of the drone's tags (each row naming its tag), the
//! PX4 IMU, the motion-capture body position as the reference with its attitude, the anchors
//! of one constellation, the tags' lever arms and the IMU noise densities of the
//! calibration. Drone-to-drone ranges are counted and left out (the recording format has
//! fixed anchors only). The raw DS-TWR stamps are not kept (their scheme, in which the
//! responder sends twice, is not the AltDS-TWR of `uwb.csv`'s raw columns); instead the
//! import reports how far c * ToF from those stamps lies from the calibrated range.

use std::path::{Path, PathBuf};

use aoifusion_core::units::SPEED_OF_LIGHT_MPS;
use aoifusion_core::{
    Anchor, HeightSample, ImuNoise, ImuSample, RangeSample, Recording, RecordingMeta, Tag,
    TruthSample, Units, Vec3,
};
use yaml_rust2::{Yaml, YamlLoader};

use crate::table::{check_time_order, check_time_span, measured_rates, read_numeric_table, Row};
use crate::{InputError, RecordingError};

/// Anchor constellation of the `cirObstacles` experiments.
pub const DEFAULT_CONSTELLATION: &str = "0";

/// Mean and largest absolute value of a set of differences, m.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Difference {
    /// Mean, m.
    pub mean_m: f64,
    /// Largest absolute value, m.
    pub max_abs_m: f64,
}

impl Difference {
    fn of(d: &[f64]) -> Self {
        Self {
            mean_m: d.iter().sum::<f64>() / d.len().max(1) as f64,
            max_abs_m: d.iter().fold(0.0, |m: f64, x| m.max(x.abs())),
        }
    }
}

/// The DS-TWR formula checked on the real stamps of the kept ranges.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TofCheck {
    /// Ranges compared.
    pub n: usize,
    /// c * ToF from the raw stamps (`tx1_raw`..) minus the dataset's raw range.
    pub raw: Difference,
    /// c * ToF from the corrected stamps (`tx1`..) minus the calibrated range (`range`, what
    /// the recording keeps).
    pub calibrated: Difference,
    /// The calibrated range minus the raw range (the dataset's bias correction).
    pub calibration: Difference,
}

/// An imported drone.
#[derive(Debug, Clone, PartialEq)]
pub struct MiluvImport {
    /// The recording.
    pub recording: Recording,
    /// Tag-to-anchor ranges kept.
    pub tag_to_anchor: usize,
    /// Ranges between two tags (drone to drone), left out.
    pub drone_to_drone: usize,
    /// The raw-stamp check of the kept ranges.
    pub tof: TofCheck,
}

fn fail(p: InputError) -> RecordingError {
    RecordingError { problems: vec![p] }
}

fn read_yaml(path: &Path) -> Result<Yaml, RecordingError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| fail(InputError::file(path, format!("cannot read: {e}"))))?;
    let mut docs = YamlLoader::load_from_str(&text)
        .map_err(|e| fail(InputError::file(path, format!("not YAML: {e}"))))?;
    if docs.is_empty() {
        return Err(fail(InputError::file(path, "empty YAML file")));
    }
    Ok(docs.remove(0))
}

/// A `"[x, y, z]"` string (the devkit's way of writing a vector), m.
fn vector(path: &Path, key: &str, v: &Yaml) -> Result<Vec3, RecordingError> {
    let text = v.as_str().unwrap_or("");
    let parts: Vec<f64> = text
        .trim()
        .trim_start_matches('[')
        .trim_end_matches(']')
        .split([',', ' '])
        .filter(|s| !s.is_empty())
        .filter_map(|s| s.parse().ok())
        .collect();
    match parts.as_slice() {
        [x, y, z] if parts.iter().all(|p| p.is_finite()) => Ok(Vec3::new(*x, *y, *z)),
        _ => Err(fail(InputError {
            file: path.into(),
            line: None,
            column: Some(key.into()),
            message: format!("`{text}` is not a vector [x, y, z]"),
        })),
    }
}

/// The `id: "[x, y, z]"` entries of a YAML mapping, sorted by id.
fn id_vectors(path: &Path, map: &Yaml, what: &str) -> Result<Vec<(u32, Vec3)>, RecordingError> {
    let Some(hash) = map.as_hash() else {
        return Err(fail(InputError::file(path, format!("no {what} mapping"))));
    };
    let mut out = Vec::new();
    for (k, v) in hash {
        let key = k
            .as_str()
            .map(String::from)
            .or_else(|| k.as_i64().map(|i| i.to_string()));
        let Some(id) = key.as_deref().and_then(|s| s.parse::<u32>().ok()) else {
            return Err(fail(InputError::file(
                path,
                format!("{what}: key {k:?} is not an id"),
            )));
        };
        out.push((id, vector(path, &format!("{what} {id}"), v)?));
    }
    out.sort_by_key(|(id, _)| *id);
    Ok(out)
}

/// Numeric columns `cols` of a CSV file by header name (the recording reader's table
/// reader: every bad cell an error with file, line and column); with `timed`, column 0 is a
/// time that must increase strictly and stay within a plausible span.
fn columns(path: &Path, cols: &[&str], timed: bool) -> Result<Vec<Row>, RecordingError> {
    let mut problems = Vec::new();
    let table = read_numeric_table(path, cols, &[], &mut problems);
    if let (Some(t), true) = (&table, timed) {
        check_time_order(path, cols[0], &t.rows, true, &mut problems);
        check_time_span(path, cols[0], &t.rows, &mut problems);
    }
    match table {
        Some(t) if problems.is_empty() => Ok(t.rows),
        _ => Err(RecordingError { problems }),
    }
}

/// Imports `drone` (e.g. `ifo001`) of the experiment folder `dir` with the anchors of
/// `constellation`.
pub fn import_miluv(
    dir: &Path,
    drone: &str,
    constellation: &str,
) -> Result<MiluvImport, RecordingError> {
    let drone_dir = dir.join(drone);
    if !drone_dir.is_dir() {
        return Err(fail(InputError::file(
            &drone_dir,
            "no such drone folder in the experiment (ifo001, ifo002, ifo003 in cirObstacles)",
        )));
    }
    let config = dir.join("config");
    let anchors_path = config.join("anchors.yaml");
    let anchors_yaml = read_yaml(&anchors_path)?;
    let anchors: Vec<Anchor> = id_vectors(
        &anchors_path,
        &anchors_yaml[constellation],
        &format!("constellation `{constellation}`"),
    )?
    .into_iter()
    .map(|(id, pos_m)| Anchor { id, pos_m })
    .collect();
    let tags_path = config.join("tags.yaml");
    let tags: Vec<Tag> = id_vectors(&tags_path, &read_yaml(&tags_path)?[drone], drone)?
        .into_iter()
        .map(|(id, lever_arm_b_m)| Tag { id, lever_arm_b_m })
        .collect();
    let imu_noise = read_imu_noise(&config.join(format!("px4_imu_{drone}.yaml")))?;

    let imu_path = drone_dir.join("imu_px4.csv");
    let imu_cols = [
        "timestamp",
        "linear_acceleration.x",
        "linear_acceleration.y",
        "linear_acceleration.z",
        "angular_velocity.x",
        "angular_velocity.y",
        "angular_velocity.z",
    ];
    let imu_rows = columns(&imu_path, &imu_cols, true)?;
    let imu: Vec<ImuSample> = imu_rows
        .iter()
        .map(|Row { values: v, .. }| ImuSample {
            t_s: v[0],
            accel_b_mps2: Vec3::new(v[1], v[2], v[3]),
            gyro_b_radps: Vec3::new(v[4], v[5], v[6]),
        })
        .collect();

    let mocap_path = drone_dir.join("mocap.csv");
    let pose = [
        "timestamp",
        "pose.position.x",
        "pose.position.y",
        "pose.position.z",
        "pose.orientation.x",
        "pose.orientation.y",
        "pose.orientation.z",
        "pose.orientation.w",
    ];
    let mocap = columns(&mocap_path, &pose, true)?;
    let truth: Vec<TruthSample> = mocap
        .iter()
        .map(|Row { values: v, .. }| {
            // motion capture writes unit quaternions to float precision: normalized here
            let n = (v[4] * v[4] + v[5] * v[5] + v[6] * v[6] + v[7] * v[7]).sqrt();
            TruthSample {
                t_s: v[0],
                pos_m: Vec3::new(v[1], v[2], v[3]),
                attitude_xyzw: (n > 0.5).then(|| [v[4] / n, v[5] / n, v[6] / n, v[7] / n]),
            }
        })
        .collect();

    let height_path = drone_dir.join("height.csv");
    let height = if height_path.exists() {
        let rows = columns(&height_path, &["timestamp", "range"], true)?;
        rows.iter()
            .map(|Row { values: v, .. }| HeightSample {
                t_s: v[0],
                range_m: v[1],
            })
            .collect()
    } else {
        Vec::new()
    };
    let uwb_path = drone_dir.join("uwb_range.csv");
    let uwb_cols = [
        "timestamp",
        "range",
        "from_id",
        "to_id",
        "tx1",
        "rx1",
        "tx2",
        "rx2",
        "tx3",
        "rx3",
        "range_raw",
        "tx1_raw",
        "rx1_raw",
        "tx2_raw",
        "rx2_raw",
        "tx3_raw",
        "rx3_raw",
    ];
    let rows = columns(&uwb_path, &uwb_cols, false)?;
    let is_anchor = |id: u32| anchors.iter().any(|a| a.id == id);
    let is_own_tag = |id: u32| tags.iter().any(|t| t.id == id);
    let (mut uwb, mut drone_to_drone) = (Vec::new(), 0);
    let (mut raw, mut calibrated, mut calib) = (Vec::new(), Vec::new(), Vec::new());
    for Row { line, values: v } in &rows {
        let (from, to) = (v[2] as u32, v[3] as u32);
        let (tag, anchor) = match (is_own_tag(from), is_own_tag(to)) {
            (true, _) if is_anchor(to) => (from, to),
            (_, true) if is_anchor(from) => (to, from),
            _ => {
                if !is_anchor(from) && !is_anchor(to) {
                    drone_to_drone += 1;
                    continue;
                }
                return Err(fail(InputError::at(
                    &uwb_path,
                    *line,
                    "from_id/to_id",
                    format!("range between {from} and {to}: neither is a tag of {drone} next to an anchor of constellation `{constellation}`"),
                )));
            }
        };
        uwb.push(RangeSample {
            t_s: v[0],
            anchor_id: anchor,
            range_m: v[1],
            raw: None,
            tag_id: Some(tag),
        });
        calibrated.push(SPEED_OF_LIGHT_MPS * ds_twr_tof_s(&v[4..10]) - v[1]);
        raw.push(SPEED_OF_LIGHT_MPS * ds_twr_tof_s(&v[11..17]) - v[10]);
        calib.push(v[1] - v[10]);
    }
    let tof = TofCheck {
        n: raw.len(),
        raw: Difference::of(&raw),
        calibrated: Difference::of(&calibrated),
        calibration: Difference::of(&calib),
    };
    let name = dir
        .file_name()
        .and_then(|n| n.to_str())
        .unwrap_or("miluv")
        .to_string();
    let meta = RecordingMeta {
        name: format!("{name}-{drone}"),
        frame: "local".into(),
        origin_lla: None,
        rates: measured_rates(anchors.len(), &uwb, &imu, &truth),
        units: Units::default(),
        has_imu: true,
        imu_yaw0_rad: None,
        source: format!("MILUV (Shalaby et al., CC BY 4.0), {}, drone {drone}, anchor constellation {constellation}: aoifusion import miluv", dir.display()),
        scoring: None,
        imu_noise: Some(imu_noise),
    };
    Ok(MiluvImport {
        recording: Recording {
            meta,
            anchors,
            tags,
            uwb,
            imu,
            truth,
            height,
        },
        tag_to_anchor: tof.n,
        drone_to_drone,
        tof,
    })
}

/// The time of flight of one MILUV exchange from its six stamps `[tx1, rx1, tx2, rx2, tx3,
/// rx3]` (ns): A sends at tx1, B answers at tx2 and again at tx3; the second answer gives
/// the clocks' ratio, so ToF = (Ra - Db (rx3 - rx2) / (tx3 - tx2)) / 2 with Ra = rx2 - tx1
/// and Db = tx2 - rx1, each interval unwrapped across the counter's wrap; seconds.
pub fn ds_twr_tof_s(stamps_ns: &[f64]) -> f64 {
    let [tx1, rx1, tx2, rx2, tx3, rx3] = [
        stamps_ns[0],
        stamps_ns[1],
        stamps_ns[2],
        stamps_ns[3],
        stamps_ns[4],
        stamps_ns[5],
    ];
    // an interval across a wrap of the 32-bit tick counter comes out negative
    let interval = |a: f64, b: f64| {
        let d = b - a;
        if d < 0.0 {
            d + TIMESTAMP_WRAP_NS
        } else {
            d
        }
    };
    let skew = interval(rx2, rx3) / interval(tx2, tx3);
    0.5 * (interval(tx1, rx2) - skew * interval(rx1, tx2)) * 1e-9
}

/// Period of a DW1000 32-bit timestamp, ns: 2^32 ticks of 1 / (128 x 499.2 MHz).
pub const TIMESTAMP_WRAP_NS: f64 = 4_294_967_296.0 / (128.0 * 499.2e6) * 1e9;

/// The noise densities of a PX4 IMU calibration file.
fn read_imu_noise(path: &Path) -> Result<ImuNoise, RecordingError> {
    let y = read_yaml(path)?;
    let get = |k: &str| {
        y[k].as_f64()
            .filter(|v| v.is_finite() && *v > 0.0)
            .ok_or_else(|| {
                fail(InputError {
                    file: PathBuf::from(path),
                    line: None,
                    column: Some(k.into()),
                    message: "missing, or not a positive number".into(),
                })
            })
    };
    Ok(ImuNoise {
        accel_noise_density: get("accelerometer_noise_density")?,
        gyro_noise_density: get("gyroscope_noise_density")?,
        accel_bias_walk: get("accelerometer_random_walk")?,
        gyro_bias_walk: get("gyroscope_random_walk")?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_tof_formula_gives_the_dataset_s_raw_range_on_real_stamps() {
        // the first range of ifo001 in cirObstacles_3_random_0: range_raw 4.826000213623047 m
        let stamps = [
            56243911.07021234,
            26915754.848382413,
            27299479.98046875,
            56627670.61673678,
            28838197.929186694,
            58166397.4233774,
        ];
        let d = SPEED_OF_LIGHT_MPS * ds_twr_tof_s(&stamps);
        assert!((d - 4.826000213623047).abs() < 0.01, "{d}");
        // an exchange of ifo003 whose tx3 wrapped: its calibrated range is 6.565489566787242 m
        let wrapped = [
            4552471547.306287,
            66462172.283359945,
            66766467.16798611,
            4552775887.034344,
            1088774.860293807,
            4554314610.191727,
        ];
        let d = SPEED_OF_LIGHT_MPS * ds_twr_tof_s(&wrapped);
        assert!((d - 6.565489566787242).abs() < 0.01, "{d}");
    }
}
