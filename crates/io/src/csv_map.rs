//! Any CSV data set by a column map (`aoifusion import csv --map MAP.toml`): a TOML file
//! names, per sensor, the file, the column of each quantity and its unit, so that a new data
//! set needs a map instead of an importer. Every bad cell is an error with file, line and
//! column, as in the recording reader; times must increase within each file.
//!
//! ```toml
//! name = "my-robot-day1"
//! [anchors]                      # a table of fixed anchors ...
//! file = "anchors.csv"
//! id = "anchor"
//! position = { columns = ["x", "y", "z"], unit = "m" }
//! # ... or inline: fixed = [{ id = 1, pos_m = [0.0, 0.0, 2.0] }]
//! [uwb]
//! file = "ranges.csv"
//! time = { column = "stamp_ms", unit = "ms" }
//! range = { column = "dist_mm", unit = "mm" }
//! anchor = "anchor_id"
//! tag = "tag_id"                  # optional
//! [imu]                           # optional
//! file = "imu.csv"
//! time = { column = "t", unit = "s" }
//! accel = { columns = ["ax", "ay", "az"], unit = "g" }
//! gyro = { columns = ["wx", "wy", "wz"], unit = "deg/s" }
//! [truth]                         # optional
//! file = "gt.csv"
//! time = { column = "t", unit = "s" }
//! position = { columns = ["x", "y", "z"], unit = "m" }
//! ```

use std::path::{Path, PathBuf};

use aoifusion_core::{
    Anchor, ImuSample, RangeSample, Recording, RecordingMeta, Tag, TruthSample, Units, Vec3,
};
use serde::Deserialize;

use crate::error::{InputError, RecordingError};
use crate::table::{check_time_order, check_time_span, measured_rates, read_numeric_table, Row};

/// The column map.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ColumnMap {
    /// Recording name (default: the map file's name).
    #[serde(default)]
    pub name: Option<String>,
    /// The anchors.
    pub anchors: AnchorMap,
    /// The ranges.
    pub uwb: UwbMap,
    /// The IMU (optional).
    #[serde(default)]
    pub imu: Option<ImuMap>,
    /// The reference trajectory (optional).
    #[serde(default)]
    pub truth: Option<TruthMap>,
    /// The tags' lever arms (optional; ids as in the `tag` column).
    #[serde(default)]
    pub tags: Vec<TagEntry>,
}

/// Anchors from a file or inline.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AnchorMap {
    /// A CSV file of anchors.
    #[serde(default)]
    pub file: Option<PathBuf>,
    /// Its id column.
    #[serde(default)]
    pub id: Option<String>,
    /// Its position columns.
    #[serde(default)]
    pub position: Option<Vector>,
    /// Anchors given inline instead.
    #[serde(default)]
    pub fixed: Vec<FixedAnchor>,
}

/// One anchor written in the map.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FixedAnchor {
    /// Id as in the ranges' anchor column.
    pub id: u32,
    /// Position, local frame, m.
    pub pos_m: [f64; 3],
}

/// One tag's lever arm.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TagEntry {
    /// Id as in the ranges' tag column.
    pub id: u32,
    /// Antenna position in the body frame, m.
    pub lever_m: [f64; 3],
}

/// `[uwb]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UwbMap {
    /// The file.
    pub file: PathBuf,
    /// Time column.
    pub time: TimeColumn,
    /// Range column.
    pub range: LengthColumn,
    /// Anchor id column.
    pub anchor: String,
    /// Tag id column (optional).
    #[serde(default)]
    pub tag: Option<String>,
}

/// `[imu]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ImuMap {
    /// The file.
    pub file: PathBuf,
    /// Time column.
    pub time: TimeColumn,
    /// Specific force columns (x, y, z of the body frame).
    pub accel: AccelColumns,
    /// Angular rate columns.
    pub gyro: GyroColumns,
}

/// `[truth]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TruthMap {
    /// The file.
    pub file: PathBuf,
    /// Time column.
    pub time: TimeColumn,
    /// Position columns.
    pub position: Vector,
}

/// One column and its unit (the unit's default when absent).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Column<U: Unit> {
    /// Header name.
    pub column: String,
    /// Unit.
    #[serde(default)]
    pub unit: U,
}

/// Three columns (x, y, z) and their unit.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Columns3<U: Unit> {
    /// Header names of x, y, z.
    pub columns: [String; 3],
    /// Unit.
    #[serde(default)]
    pub unit: U,
}

/// A time column (default s).
pub type TimeColumn = Column<TimeUnit>;
/// A length column (default m).
pub type LengthColumn = Column<LengthUnit>;
/// Three length columns (default m).
pub type Vector = Columns3<LengthUnit>;
/// Three accelerometer columns (default m/s^2).
pub type AccelColumns = Columns3<AccelUnit>;
/// Three gyro columns (default rad/s).
pub type GyroColumns = Columns3<GyroUnit>;

/// A unit of the map: its default and its factor to the recording's SI unit.
pub trait Unit: Default + Copy {
    /// SI units (s, m, m/s^2, rad/s) per this unit.
    fn factor(self) -> f64;
}

/// Time units.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
pub enum TimeUnit {
    /// Seconds.
    #[default]
    #[serde(rename = "s")]
    Seconds,
    /// Milliseconds.
    #[serde(rename = "ms")]
    Milliseconds,
    /// Microseconds.
    #[serde(rename = "us")]
    Microseconds,
    /// Nanoseconds.
    #[serde(rename = "ns")]
    Nanoseconds,
}

/// Length units.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
pub enum LengthUnit {
    /// Metres.
    #[default]
    #[serde(rename = "m")]
    Metres,
    /// Centimetres.
    #[serde(rename = "cm")]
    Centimetres,
    /// Millimetres.
    #[serde(rename = "mm")]
    Millimetres,
}

/// Accelerometer units.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
pub enum AccelUnit {
    /// m/s^2.
    #[default]
    #[serde(rename = "m/s^2")]
    MetresPerSecondSquared,
    /// Standard gravities (9.80665 m/s^2 each).
    #[serde(rename = "g")]
    Gravities,
}

/// Gyro units.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
pub enum GyroUnit {
    /// rad/s.
    #[default]
    #[serde(rename = "rad/s")]
    RadiansPerSecond,
    /// deg/s.
    #[serde(rename = "deg/s")]
    DegreesPerSecond,
}

impl Unit for TimeUnit {
    fn factor(self) -> f64 {
        match self {
            TimeUnit::Seconds => 1.0,
            TimeUnit::Milliseconds => 1e-3,
            TimeUnit::Microseconds => 1e-6,
            TimeUnit::Nanoseconds => 1e-9,
        }
    }
}

impl Unit for LengthUnit {
    fn factor(self) -> f64 {
        match self {
            LengthUnit::Metres => 1.0,
            LengthUnit::Centimetres => 1e-2,
            LengthUnit::Millimetres => 1e-3,
        }
    }
}

impl Unit for AccelUnit {
    /// The standard gravity for g, as accelerometers define it.
    fn factor(self) -> f64 {
        match self {
            AccelUnit::MetresPerSecondSquared => 1.0,
            AccelUnit::Gravities => 9.80665,
        }
    }
}

impl Unit for GyroUnit {
    fn factor(self) -> f64 {
        match self {
            GyroUnit::RadiansPerSecond => 1.0,
            GyroUnit::DegreesPerSecond => std::f64::consts::PI / 180.0,
        }
    }
}

/// Reads the map file (a TOML error names its line and field).
pub fn read_map(path: &Path) -> Result<ColumnMap, RecordingError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| fail(InputError::file(path, format!("cannot read: {e}"))))?;
    toml::from_str(&text).map_err(|e| {
        let line = e
            .span()
            .map(|s| text[..s.start].lines().count().max(1) as u64);
        fail(InputError {
            file: path.into(),
            line,
            column: None,
            message: e.message().to_string(),
        })
    })
}

fn fail(e: InputError) -> RecordingError {
    RecordingError { problems: vec![e] }
}

/// Imports the data set the map at `map_path` describes; its files are relative to the map's
/// folder.
pub fn import_csv_map(map_path: &Path) -> Result<Recording, RecordingError> {
    let map = read_map(map_path)?;
    let base = map_path.parent().unwrap_or(Path::new("."));
    let mut problems = Vec::new();
    let anchors = read_anchors(&map.anchors, base, map_path, &mut problems);
    let uwb = read_ranges(&map.uwb, base, &mut problems);
    let imu = map
        .imu
        .as_ref()
        .map(|m| read_imu(m, base, &mut problems))
        .unwrap_or_default();
    let truth = map
        .truth
        .as_ref()
        .map(|m| read_truth(m, base, &mut problems))
        .unwrap_or_default();
    if !problems.is_empty() {
        return Err(RecordingError { problems });
    }
    let name = map.name.clone().unwrap_or_else(|| {
        map_path
            .file_stem()
            .map_or("csv".into(), |s| s.to_string_lossy().into_owned())
    });
    let meta = RecordingMeta {
        name,
        frame: "local".into(),
        origin_lla: None,
        rates: measured_rates(anchors.len(), &uwb, &imu, &truth),
        units: Units::default(),
        has_imu: !imu.is_empty(),
        imu_yaw0_rad: None,
        source: format!("aoifusion import csv --map {}", map_path.display()),
        scoring: None,
        imu_noise: None,
    };
    Ok(Recording {
        meta,
        anchors,
        uwb,
        imu,
        truth,
        tags: map
            .tags
            .iter()
            .map(|t| Tag {
                id: t.id,
                lever_arm_b_m: Vec3::from(t.lever_m),
            })
            .collect(),
        height: Vec::new(),
    })
}

/// The rows of `cols` of `path` (optional ones NaN when absent or empty), with the first
/// column a time that must increase (strictly when `strict`; a violation is a problem).
fn timed_rows(
    path: &Path,
    cols: &[&str],
    optional: &[&str],
    strict: bool,
    problems: &mut Vec<InputError>,
) -> Vec<Row> {
    let Some(table) = read_numeric_table(path, cols, optional, problems) else {
        return Vec::new();
    };
    check_time_order(path, cols[0], &table.rows, strict, problems);
    check_time_span(path, cols[0], &table.rows, problems);
    // the rows go on to the other checks, so that one pass reports every problem
    table.rows
}

/// A non-negative integer id from `value` at `line` of `path`, or a problem.
fn id_at(
    path: &Path,
    line: u64,
    column: &str,
    value: f64,
    problems: &mut Vec<InputError>,
) -> Option<u32> {
    if value.fract() == 0.0 && (0.0..=u32::MAX as f64).contains(&value) {
        Some(value as u32)
    } else {
        problems.push(InputError::at(
            path,
            line,
            column,
            format!("id {value} is not a non-negative integer"),
        ));
        None
    }
}

fn read_anchors(
    map: &AnchorMap,
    base: &Path,
    map_path: &Path,
    problems: &mut Vec<InputError>,
) -> Vec<Anchor> {
    match (&map.file, &map.id, &map.position) {
        (Some(file), Some(id), Some(pos)) => {
            let path = base.join(file);
            let cols = [
                id.as_str(),
                &pos.columns[0],
                &pos.columns[1],
                &pos.columns[2],
            ];
            let Some(table) = read_numeric_table(&path, &cols, &[], problems) else {
                return Vec::new();
            };
            let k = pos.unit.factor();
            table
                .rows
                .iter()
                .filter_map(|r| {
                    let id = id_at(&path, r.line, cols[0], r.values[0], problems)?;
                    Some(Anchor {
                        id,
                        pos_m: Vec3::new(r.values[1], r.values[2], r.values[3]) * k,
                    })
                })
                .collect()
        }
        (None, None, None) if !map.fixed.is_empty() => map
            .fixed
            .iter()
            .map(|a| Anchor {
                id: a.id,
                pos_m: Vec3::from(a.pos_m),
            })
            .collect(),
        _ => {
            problems.push(InputError {
                file: map_path.into(),
                line: None,
                column: Some("anchors".into()),
                message: "give either file, id and position, or a fixed list of anchors".into(),
            });
            Vec::new()
        }
    }
}

fn read_ranges(map: &UwbMap, base: &Path, problems: &mut Vec<InputError>) -> Vec<RangeSample> {
    let path = base.join(&map.file);
    let cols = [map.time.column.as_str(), &map.range.column, &map.anchor];
    let optional: Vec<&str> = map.tag.iter().map(String::as_str).collect();
    let rows = timed_rows(&path, &cols, &optional, false, problems);
    let (kt, kr) = (map.time.unit.factor(), map.range.unit.factor());
    rows.iter()
        .filter_map(|r| {
            let anchor_id = id_at(&path, r.line, &map.anchor, r.values[2], problems)?;
            let tag_id = match (map.tag.as_deref(), r.values.get(3)) {
                (Some(col), Some(v)) if !v.is_nan() => {
                    Some(id_at(&path, r.line, col, *v, problems)?)
                }
                _ => None,
            };
            Some(RangeSample {
                t_s: r.values[0] * kt,
                anchor_id,
                range_m: r.values[1] * kr,
                raw: None,
                tag_id,
            })
        })
        .collect()
}

fn read_imu(map: &ImuMap, base: &Path, problems: &mut Vec<InputError>) -> Vec<ImuSample> {
    let path = base.join(&map.file);
    let (a, g) = (&map.accel.columns, &map.gyro.columns);
    let cols = [
        map.time.column.as_str(),
        &a[0],
        &a[1],
        &a[2],
        &g[0],
        &g[1],
        &g[2],
    ];
    let (kt, ka, kg) = (
        map.time.unit.factor(),
        map.accel.unit.factor(),
        map.gyro.unit.factor(),
    );
    timed_rows(&path, &cols, &[], true, problems)
        .iter()
        .map(|r| ImuSample {
            t_s: r.values[0] * kt,
            accel_b_mps2: Vec3::new(r.values[1], r.values[2], r.values[3]) * ka,
            gyro_b_radps: Vec3::new(r.values[4], r.values[5], r.values[6]) * kg,
        })
        .collect()
}

fn read_truth(map: &TruthMap, base: &Path, problems: &mut Vec<InputError>) -> Vec<TruthSample> {
    let path = base.join(&map.file);
    let p = &map.position.columns;
    let cols = [map.time.column.as_str(), &p[0], &p[1], &p[2]];
    let (kt, kp) = (map.time.unit.factor(), map.position.unit.factor());
    timed_rows(&path, &cols, &[], true, problems)
        .iter()
        .map(|r| TruthSample {
            t_s: r.values[0] * kt,
            pos_m: Vec3::new(r.values[1], r.values[2], r.values[3]) * kp,
            attitude_xyzw: None,
        })
        .collect()
}
