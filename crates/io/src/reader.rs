//! Reads and validates a recording folder.

use std::collections::HashMap;
use std::path::Path;

use aoifusion_core::{
    Anchor, HeightSample, ImuSample, RangeSample, Recording, RecordingMeta, Tag, TruthSample,
    TwrRaw, Units, Vec3,
};

use crate::error::{InputError, RecordingError, Warning};
use crate::table::{check_time_order, check_time_span, read_numeric_table, NumTable};

/// File names inside a recording folder.
pub const META_FILE: &str = "recording.toml";
/// Anchor list.
pub const ANCHORS_FILE: &str = "anchors.csv";
/// UWB ranges.
pub const UWB_FILE: &str = "uwb.csv";
/// IMU samples.
pub const IMU_FILE: &str = "imu.csv";
/// Reference trajectory.
pub const TRUTH_FILE: &str = "truth.csv";
/// Optional: the platform's UWB tags and their lever arms.
pub const TAGS_FILE: &str = "tags.csv";
/// Optional: a downward rangefinder.
pub const HEIGHT_FILE: &str = "height.csv";

/// A recording read without errors, with what was noticed on the way.
#[derive(Debug, Clone)]
pub struct ReadOutcome {
    /// The recording.
    pub recording: Recording,
    /// Warnings (nothing is dropped without one).
    pub warnings: Vec<Warning>,
}

/// Reads the recording in `dir`, validating every file; returns all problems found.
pub fn read_recording(dir: &Path) -> Result<ReadOutcome, RecordingError> {
    let mut problems = Vec::new();
    let mut warnings = Vec::new();
    if !dir.is_dir() {
        problems.push(InputError::file(
            dir,
            "recording folder does not exist or is not a folder",
        ));
        return Err(RecordingError { problems });
    }
    let meta = read_meta(&dir.join(META_FILE), &mut problems);
    let anchors = read_anchors(&dir.join(ANCHORS_FILE), &mut problems);
    let tags_path = dir.join(TAGS_FILE);
    let tags = if tags_path.exists() {
        read_tags(&tags_path, &mut problems)
    } else {
        Vec::new()
    };
    let uwb = read_uwb(&dir.join(UWB_FILE), &anchors, &tags, &mut problems);
    let has_imu = meta.as_ref().map(|m| m.has_imu).unwrap_or(true);
    let imu_path = dir.join(IMU_FILE);
    let imu = if has_imu {
        read_imu(&imu_path, uwb.first().map(|r| r.t_s), &mut problems)
    } else {
        if imu_path.exists() {
            warnings.push(Warning {
                file: imu_path,
                message: "has_imu = false in recording.toml, so this file is ignored".into(),
            });
        }
        Vec::new()
    };
    let height_path = dir.join(HEIGHT_FILE);
    let height = if height_path.exists() {
        read_height(&height_path, &mut problems)
    } else {
        Vec::new()
    };
    let truth_path = dir.join(TRUTH_FILE);
    let truth = if truth_path.exists() {
        read_truth(&truth_path, &mut problems)
    } else {
        warnings.push(Warning {
            file: truth_path.clone(),
            message: "absent: no reference, so estimates are written but not scored".into(),
        });
        Vec::new()
    };
    if truth.is_empty()
        && truth_path.is_file()
        && problems.iter().all(|p| !p.file.ends_with(TRUTH_FILE))
    {
        warnings.push(Warning {
            file: dir.join(TRUTH_FILE),
            message: "no reference samples: estimates can be written but not scored".into(),
        });
    }
    if let Some(w) = check_raw_consistency(&dir.join(UWB_FILE), &uwb) {
        warnings.push(w);
    }
    if !problems.is_empty() {
        return Err(RecordingError { problems });
    }
    let meta = meta.expect("meta is Some when there are no problems");
    Ok(ReadOutcome {
        recording: Recording {
            meta,
            anchors,
            tags,
            uwb,
            imu,
            truth,
            height,
        },
        warnings,
    })
}

/// Parses and checks `recording.toml`.
fn read_meta(path: &Path, problems: &mut Vec<InputError>) -> Option<RecordingMeta> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) => {
            problems.push(InputError::file(path, format!("cannot read: {e}")));
            return None;
        }
    };
    let meta: RecordingMeta = match toml::from_str(&text) {
        Ok(m) => m,
        Err(e) => {
            let line = e
                .span()
                .map(|s| text[..s.start].lines().count().max(1) as u64);
            problems.push(InputError {
                file: path.into(),
                line,
                column: None,
                message: e.message().to_string(),
            });
            return None;
        }
    };
    let before = problems.len();
    if meta.frame != "local-enu" && meta.frame != "local" {
        problems.push(InputError { file: path.into(), line: None, column: Some("frame".into()), message: format!("frame `{}` is not supported; use \"local-enu\" or \"local\" (any right-handed Cartesian frame with z up)", meta.frame) });
    }
    let want = Units::default();
    let checks = [
        ("units.time", &meta.units.time, &want.time),
        ("units.length", &meta.units.length, &want.length),
        ("units.accel", &meta.units.accel, &want.accel),
        ("units.gyro", &meta.units.gyro, &want.gyro),
    ];
    for (field, got, want) in checks {
        if got != want {
            problems.push(InputError {
                file: path.into(),
                line: None,
                column: Some(field.into()),
                message: format!("unit `{got}` is not supported; convert the data to `{want}`"),
            });
        }
    }
    let rates = [
        ("rates.uwb_hz", meta.rates.uwb_hz),
        ("rates.imu_hz", meta.rates.imu_hz),
        ("rates.truth_hz", meta.rates.truth_hz),
    ];
    for (field, v) in rates {
        if !(v.is_finite() && v >= 0.0) {
            problems.push(InputError {
                file: path.into(),
                line: None,
                column: Some(field.into()),
                message: format!("rate {v} must be a finite number >= 0"),
            });
        }
    }
    if let Some(n) = &meta.imu_noise {
        let fields = [
            ("imu_noise.accel_noise_density", n.accel_noise_density),
            ("imu_noise.gyro_noise_density", n.gyro_noise_density),
            ("imu_noise.accel_bias_walk", n.accel_bias_walk),
            ("imu_noise.gyro_bias_walk", n.gyro_bias_walk),
        ];
        for (field, v) in fields {
            if !(v.is_finite() && v > 0.0) {
                problems.push(InputError {
                    file: path.into(),
                    line: None,
                    column: Some(field.into()),
                    message: format!("noise {v} must be a finite number > 0"),
                });
            }
        }
    }
    (problems.len() == before).then_some(meta)
}

/// Reads a file in the form of `anchors.csv` (id, x, y, z), as importers take it; every
/// problem names file, line and column.
pub fn read_anchors_csv(path: &Path) -> Result<Vec<Anchor>, RecordingError> {
    collect_problems(|problems| read_anchors(path, problems))
}

/// Reads a file in the form of `tags.csv` (id, lx, ly, lz), as importers take it.
pub fn read_tags_csv(path: &Path) -> Result<Vec<Tag>, RecordingError> {
    collect_problems(|problems| read_tags(path, problems))
}

fn collect_problems<T>(read: impl FnOnce(&mut Vec<InputError>) -> T) -> Result<T, RecordingError> {
    let mut problems = Vec::new();
    let value = read(&mut problems);
    if problems.is_empty() {
        Ok(value)
    } else {
        Err(RecordingError { problems })
    }
}

/// Reads `anchors.csv`: id, x, y, z; ids unique non-negative integers.
fn read_anchors(path: &Path, problems: &mut Vec<InputError>) -> Vec<Anchor> {
    let Some(table) = read_numeric_table(path, &["id", "x", "y", "z"], &[], problems) else {
        return Vec::new();
    };
    let mut first_line: HashMap<u32, u64> = HashMap::new();
    let mut anchors = Vec::new();
    for row in &table.rows {
        let Some(id) = as_id(row.values[0]) else {
            problems.push(InputError::at(
                path,
                row.line,
                "id",
                format!("anchor id {} is not a non-negative integer", row.values[0]),
            ));
            continue;
        };
        if let Some(first) = first_line.get(&id) {
            problems.push(InputError::at(
                path,
                row.line,
                "id",
                format!("duplicate anchor id {id} (first at line {first})"),
            ));
            continue;
        }
        first_line.insert(id, row.line);
        anchors.push(Anchor {
            id,
            pos_m: Vec3::new(row.values[1], row.values[2], row.values[3]),
        });
    }
    anchors
}

/// Reads `uwb.csv`: t, anchor_id, range_m and optional raw AltDS-TWR durations.
fn read_uwb(
    path: &Path,
    anchors: &[Anchor],
    tags: &[Tag],
    problems: &mut Vec<InputError>,
) -> Vec<RangeSample> {
    let Some(table) = read_numeric_table(
        path,
        &["t", "anchor_id", "range_m"],
        &["ra_s", "rb_s", "da_s", "db_s", "tag_id"],
        problems,
    ) else {
        return Vec::new();
    };
    check_time_order(path, "t", &table.rows, false, problems);
    check_time_span(path, "t", &table.rows, problems);
    let has_raw = table.present[..4].iter().all(|&p| p);
    let mut out = Vec::with_capacity(table.rows.len());
    for row in &table.rows {
        let v = &row.values;
        let Some(anchor_id) = as_id(v[1]) else {
            problems.push(InputError::at(
                path,
                row.line,
                "anchor_id",
                format!("anchor id {} is not a non-negative integer", v[1]),
            ));
            continue;
        };
        if !anchors.is_empty() && !anchors.iter().any(|a| a.id == anchor_id) {
            problems.push(InputError::at(
                path,
                row.line,
                "anchor_id",
                format!("unknown anchor {anchor_id} (not in anchors.csv)"),
            ));
            continue;
        }
        if v[2] < 0.0 {
            problems.push(InputError::at(
                path,
                row.line,
                "range_m",
                format!("negative range {}", v[2]),
            ));
            continue;
        }
        if v[2] > MAX_RANGE_M {
            problems.push(InputError::at(
                path,
                row.line,
                "range_m",
                format!(
                    "range {} m is above {MAX_RANGE_M} m: not a plausible UWB range (in mm? then divide by 1000)",
                    v[2]
                ),
            ));
            continue;
        }
        let tag_id = match v[7] {
            t if t.is_nan() => None,
            t => match as_id(t) {
                Some(id) if tags.iter().any(|g| g.id == id) => Some(id),
                Some(id) => {
                    let why = if tags.is_empty() {
                        "the recording has no tags.csv to give its lever arm".to_string()
                    } else {
                        "not in tags.csv".to_string()
                    };
                    problems.push(InputError::at(
                        path,
                        row.line,
                        "tag_id",
                        format!("unknown tag {id} ({why})"),
                    ));
                    continue;
                }
                None => {
                    problems.push(InputError::at(
                        path,
                        row.line,
                        "tag_id",
                        format!("tag id {t} is not a non-negative integer"),
                    ));
                    continue;
                }
            },
        };
        let raw = (has_raw && v[3..7].iter().all(|x| x.is_finite())).then(|| TwrRaw {
            ra_s: v[3],
            rb_s: v[4],
            da_s: v[5],
            db_s: v[6],
        });
        out.push(RangeSample {
            t_s: v[0],
            anchor_id,
            range_m: v[2],
            raw,
            tag_id,
        });
    }
    out
}

/// Reads `imu.csv`: t, ax, ay, az (m/s^2), gx, gy, gz (rad/s), with a plausibility check of
/// the units.
fn read_imu(
    path: &Path,
    first_range_t: Option<f64>,
    problems: &mut Vec<InputError>,
) -> Vec<ImuSample> {
    let cols = ["t", "ax", "ay", "az", "gx", "gy", "gz"];
    let Some(table) = read_numeric_table(path, &cols, &[], problems) else {
        return Vec::new();
    };
    check_time_order(path, "t", &table.rows, true, problems);
    check_time_span(path, "t", &table.rows, problems);
    // the time grid spans ranges and IMU samples: they must share a clock
    let far =
        |t: f64| first_range_t.is_some_and(|t0| (t - t0).abs() > crate::table::MAX_TIME_SPAN_S);
    if let Some(r) = table.rows.iter().find(|r| far(r.values[0])) {
        problems.push(InputError::at(
            path,
            r.line,
            "t",
            format!(
                "time {} is more than {:e} s from the first range's time {} in {UWB_FILE}: the files do not share a clock",
                r.values[0],
                crate::table::MAX_TIME_SPAN_S,
                first_range_t.unwrap_or(f64::NAN)
            ),
        ));
        return Vec::new();
    }
    check_imu_units(path, &table, problems);
    table
        .rows
        .iter()
        .map(|r| {
            let v = &r.values;
            ImuSample {
                t_s: v[0],
                accel_b_mps2: Vec3::new(v[1], v[2], v[3]),
                gyro_b_radps: Vec3::new(v[4], v[5], v[6]),
            }
        })
        .collect()
}

/// Rejects accelerations that look like g rather than m/s^2 and rates that look like deg/s.
fn check_imu_units(path: &Path, table: &NumTable, problems: &mut Vec<InputError>) {
    if table.rows.is_empty() {
        return;
    }
    let n = table.rows.len() as f64;
    let mean_norm = table
        .rows
        .iter()
        .map(|r| Vec3::new(r.values[1], r.values[2], r.values[3]).norm())
        .sum::<f64>()
        / n;
    if !(3.0..=30.0).contains(&mean_norm) {
        problems.push(InputError { file: path.into(), line: None, column: Some("ax/ay/az".into()), message: format!("mean |acceleration| is {mean_norm:.3}, not about 9.81: the values are not specific force in m/s^2 (in g? then multiply by 9.80665)") });
    }
    let max_rate = table
        .rows
        .iter()
        .map(|r| Vec3::new(r.values[4], r.values[5], r.values[6]).norm())
        .fold(0.0, f64::max);
    if max_rate > 35.0 {
        problems.push(InputError {
            file: path.into(),
            line: None,
            column: Some("gx/gy/gz".into()),
            message: format!(
                "angular rate reaches {max_rate:.1}: looks like deg/s, expected rad/s"
            ),
        });
    }
}

/// Largest accepted difference of a reference attitude quaternion's norm from 1.
pub const QUATERNION_NORM_TOLERANCE: f64 = 1e-3;

/// Reads `truth.csv`: t, x, y, z and optionally the attitude qx, qy, qz, qw (all four or
/// none; a unit quaternion, body to local); a header without rows is a recording without
/// reference.
fn read_truth(path: &Path, problems: &mut Vec<InputError>) -> Vec<TruthSample> {
    let Some(table) = crate::table::read_table(
        path,
        &["t", "x", "y", "z"],
        &["qx", "qy", "qz", "qw"],
        problems,
        true,
    ) else {
        return Vec::new();
    };
    check_time_order(path, "t", &table.rows, true, problems);
    check_time_span(path, "t", &table.rows, problems);
    let has_attitude = table.present.iter().any(|&p| p);
    if has_attitude && !table.present.iter().all(|&p| p) {
        problems.push(InputError {
            file: path.into(),
            line: Some(1),
            column: Some("qx/qy/qz/qw".into()),
            message: "an attitude needs all four columns qx, qy, qz, qw".into(),
        });
        return Vec::new();
    }
    let mut out = Vec::with_capacity(table.rows.len());
    for r in &table.rows {
        let v = &r.values;
        let attitude_xyzw = if has_attitude && v[4..8].iter().all(|x| x.is_finite()) {
            let q = [v[4], v[5], v[6], v[7]];
            let norm = q.iter().map(|x| x * x).sum::<f64>().sqrt();
            if (norm - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
                problems.push(InputError::at(
                    path,
                    r.line,
                    "qx/qy/qz/qw",
                    format!("attitude quaternion has norm {norm:.6}, not 1"),
                ));
                continue;
            }
            Some(q)
        } else {
            None
        };
        out.push(TruthSample {
            t_s: v[0],
            pos_m: Vec3::new(v[1], v[2], v[3]),
            attitude_xyzw,
        });
    }
    out
}

/// Reads `height.csv`: t, range_m (the distance to the floor along the body's down axis, m;
/// times strictly increasing, ranges not negative and below [`MAX_RANGE_M`]).
fn read_height(path: &Path, problems: &mut Vec<InputError>) -> Vec<HeightSample> {
    let Some(table) = read_numeric_table(path, &["t", "range_m"], &[], problems) else {
        return Vec::new();
    };
    check_time_order(path, "t", &table.rows, true, problems);
    check_time_span(path, "t", &table.rows, problems);
    let mut out = Vec::with_capacity(table.rows.len());
    for r in &table.rows {
        let d = r.values[1];
        if !(0.0..=MAX_RANGE_M).contains(&d) {
            problems.push(InputError::at(
                path,
                r.line,
                "range_m",
                format!("distance {d} m to the floor is negative or implausibly large"),
            ));
            continue;
        }
        out.push(HeightSample {
            t_s: r.values[0],
            range_m: d,
        });
    }
    out
}

/// Reads `tags.csv`: id, lx, ly, lz (the antenna in the body frame, m); ids unique.
fn read_tags(path: &Path, problems: &mut Vec<InputError>) -> Vec<Tag> {
    let Some(table) = read_numeric_table(path, &["id", "lx", "ly", "lz"], &[], problems) else {
        return Vec::new();
    };
    let mut tags: Vec<Tag> = Vec::new();
    for row in &table.rows {
        let v = &row.values;
        let Some(id) = as_id(v[0]) else {
            problems.push(InputError::at(
                path,
                row.line,
                "id",
                format!("tag id {} is not a non-negative integer", v[0]),
            ));
            continue;
        };
        if tags.iter().any(|t| t.id == id) {
            problems.push(InputError::at(
                path,
                row.line,
                "id",
                format!("duplicate tag id {id}"),
            ));
            continue;
        }
        let arm = Vec3::new(v[1], v[2], v[3]);
        if arm.norm() > MAX_LEVER_ARM_M {
            problems.push(InputError::at(
                path,
                row.line,
                "lx/ly/lz",
                format!("lever arm {:.3} m is above {MAX_LEVER_ARM_M} m: not a plausible antenna offset (in mm?)", arm.norm()),
            ));
            continue;
        }
        tags.push(Tag {
            id,
            lever_arm_b_m: arm,
        });
    }
    tags
}

/// Largest accepted lever arm of a tag, m.
pub const MAX_LEVER_ARM_M: f64 = 10.0;

/// Largest accepted range, m: UWB two-way ranging reaches a few hundred metres.
pub const MAX_RANGE_M: f64 = 10_000.0;

/// Largest accepted difference between `range_m` and the range recomputed from the raw
/// AltDS-TWR durations, m.
pub const RAW_RANGE_TOLERANCE_M: f64 = 0.05;

/// Warns (with a count) when `range_m` disagrees with c * T_f from the raw durations.
fn check_raw_consistency(path: &Path, uwb: &[RangeSample]) -> Option<Warning> {
    let with_raw: Vec<(&RangeSample, f64)> = uwb
        .iter()
        .filter_map(|s| {
            s.raw.map(|r| {
                (
                    s,
                    aoifusion_core::units::SPEED_OF_LIGHT_MPS
                        * aoifusion_core::twr::alt_ds_tof_s(&r),
                )
            })
        })
        .collect();
    let off = with_raw
        .iter()
        .filter(|(s, d)| (s.range_m - d).abs() > RAW_RANGE_TOLERANCE_M)
        .count();
    (off > 0).then(|| Warning {
        file: path.into(),
        message: format!("{off} of {} ranges differ from c * T_f of their raw AltDS-TWR durations by more than {RAW_RANGE_TOLERANCE_M} m; range_m is used as given", with_raw.len()),
    })
}

/// A float that is a non-negative integer id.
fn as_id(v: f64) -> Option<u32> {
    (v >= 0.0 && v.fract() == 0.0 && v <= u32::MAX as f64).then_some(v as u32)
}
