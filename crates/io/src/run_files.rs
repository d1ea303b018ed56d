//! The rows of the files a run folder holds (docs/outputs.md): the writers serialize these
//! structs and the report deserializes them by column name, so that both sides share one
//! schema.

use std::path::Path;

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

/// A number that `metrics.json` may hold as null (NaN when nothing could be scored).
fn nan_if_null<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// One row of `metrics.json` / `metrics.csv` (metrics that could not be computed are NaN,
/// which JSON holds as null).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MetricsRow {
    /// Method name.
    pub method: String,
    /// Protocol name.
    pub protocol: String,
    /// RMSE of the 3D error, m.
    #[serde(deserialize_with = "nan_if_null")]
    pub rmse_m: f64,
    /// Mean 3D error, m.
    #[serde(deserialize_with = "nan_if_null")]
    pub mae_m: f64,
    /// Median 3D error, m.
    #[serde(deserialize_with = "nan_if_null")]
    pub p50_m: f64,
    /// 95th percentile, m.
    #[serde(deserialize_with = "nan_if_null")]
    pub p95_m: f64,
    /// 99th percentile, m.
    #[serde(deserialize_with = "nan_if_null")]
    pub p99_m: f64,
    /// RMSE along x, m.
    #[serde(deserialize_with = "nan_if_null")]
    pub rmse_x_m: f64,
    /// RMSE along y, m.
    #[serde(deserialize_with = "nan_if_null")]
    pub rmse_y_m: f64,
    /// RMSE along z, m.
    #[serde(deserialize_with = "nan_if_null")]
    pub rmse_z_m: f64,
    /// RMSE of the horizontal (x, y) error, m.
    #[serde(deserialize_with = "nan_if_null")]
    pub rmse_2d_m: f64,
    /// Share of the segment's steps with a reference that were evaluated.
    #[serde(deserialize_with = "nan_if_null")]
    pub coverage: f64,
    /// Number of evaluated steps.
    pub n_steps: usize,
}

/// One row of `trajectory_<method>.csv`: a grid step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrajectoryRow {
    /// Grid step index.
    pub step: usize,
    /// Step time, s.
    pub t: f64,
    /// Estimated position, local frame, m (empty before the first estimate).
    pub x: Option<f64>,
    /// See `x`.
    pub y: Option<f64>,
    /// See `x`.
    pub z: Option<f64>,
    /// 1 where the method had a measurement-based estimate (scored steps).
    pub covered: u8,
    /// Reference position at the step, m (empty without one).
    pub ref_x: Option<f64>,
    /// See `ref_x`.
    pub ref_y: Option<f64>,
    /// See `ref_x`.
    pub ref_z: Option<f64>,
    /// Anchors ranged in the step.
    pub anchors_ranged: usize,
    /// Standard deviation of the estimated position per axis from the method's own
    /// covariance, m (empty for the methods that state none, and at steps without one).
    #[serde(default)]
    pub sigma_x_m: Option<f64>,
    /// See `sigma_x_m`.
    #[serde(default)]
    pub sigma_y_m: Option<f64>,
    /// See `sigma_x_m`.
    #[serde(default)]
    pub sigma_z_m: Option<f64>,
    /// For `tc-rts` from several starts: the largest distance at this step to the other
    /// smoothed starts that fit the measurements about as well (0 where none does), m; empty
    /// for the other methods.
    #[serde(default)]
    pub spread_m: Option<f64>,
}

impl TrajectoryRow {
    /// The estimate as a point, when the step has one.
    pub fn position(&self) -> Option<[f64; 3]> {
        Some([self.x?, self.y?, self.z?])
    }

    /// The reference as a point, when the step has one.
    pub fn reference(&self) -> Option<[f64; 3]> {
        Some([self.ref_x?, self.ref_y?, self.ref_z?])
    }
}

/// One row of `errors.csv`: a scored step of one method under one protocol.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ErrorRow {
    /// Method output name.
    pub method: String,
    /// Protocol name.
    pub protocol: String,
    /// Grid step index.
    pub step: usize,
    /// Step time, s.
    pub t: f64,
    /// Error along x, m.
    pub ex_m: f64,
    /// Error along y, m.
    pub ey_m: f64,
    /// Error along z, m.
    pub ez_m: f64,
    /// Norm of the error, m.
    pub e_m: f64,
}

/// One row of `imu_steps.csv`: the calibrated IMU features of a grid step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ImuStepRow {
    /// Step time, s.
    pub t: f64,
    /// Specific force, body frame, m/s^2.
    pub fx_b: f64,
    /// See `fx_b`.
    pub fy_b: f64,
    /// See `fx_b`.
    pub fz_b: f64,
    /// Angular rate, body frame, rad/s.
    pub wx_b: f64,
    /// See `wx_b`.
    pub wy_b: f64,
    /// See `wx_b`.
    pub wz_b: f64,
    /// Gravity-compensated acceleration, local frame, m/s^2.
    pub ax_n: f64,
    /// See `ax_n`.
    pub ay_n: f64,
    /// See `ax_n`.
    pub az_n: f64,
    /// IMU samples in the step.
    pub samples: u32,
}

/// One row of `gates_<method>.csv`: the gate weights of a predicted step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GateRow {
    /// Grid step index.
    pub step: usize,
    /// Step time, s.
    pub t: f64,
    /// IMU weight alpha.
    pub w_imu: f64,
    /// UWB weight, 1 - alpha.
    pub w_uwb: f64,
    /// Anchors ranged in the step.
    pub anchors_ranged: usize,
}

/// Writes `rows` as a CSV file with a header of the field names.
pub fn write_rows<T: Serialize>(
    path: &Path,
    rows: impl IntoIterator<Item = T>,
) -> std::io::Result<()> {
    let mut w = csv::Writer::from_path(path)?;
    for r in rows {
        w.serialize(r).map_err(std::io::Error::other)?;
    }
    w.flush()
}

/// Reads a CSV file of `T` rows by column name; an error names the file and line.
pub fn read_rows<T: DeserializeOwned>(path: &Path) -> Result<Vec<T>, String> {
    let mut r = csv::Reader::from_path(path).map_err(|e| format!("{}: {e}", path.display()))?;
    r.deserialize()
        .map(|row| {
            row.map_err(|e| {
                let line = e.position().map_or(0, |p| p.line());
                format!("{}:{line}: {e}", path.display())
            })
        })
        .collect()
}
