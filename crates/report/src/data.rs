//! The parts of a run folder the report uses.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::ReportError;

/// A number that metrics.json may hold as null (NaN when nothing could be scored).
fn number<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// One row of metrics.json.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct Row {
    /// Method.
    pub method: String,
    /// Protocol.
    pub protocol: String,
    /// RMSE, m.
    #[serde(deserialize_with = "number")]
    pub rmse_m: f64,
    /// MAE, m.
    #[serde(deserialize_with = "number")]
    pub mae_m: f64,
    /// P50, m.
    #[serde(deserialize_with = "number")]
    pub p50_m: f64,
    /// P95, m.
    #[serde(deserialize_with = "number")]
    pub p95_m: f64,
    /// P99, m.
    #[serde(deserialize_with = "number")]
    pub p99_m: f64,
    /// RMSE x, m.
    #[serde(deserialize_with = "number")]
    pub rmse_x_m: f64,
    /// RMSE y, m.
    #[serde(deserialize_with = "number")]
    pub rmse_y_m: f64,
    /// RMSE z, m.
    #[serde(deserialize_with = "number")]
    pub rmse_z_m: f64,
    /// Coverage.
    #[serde(deserialize_with = "number")]
    pub coverage: f64,
}

/// One method's trajectory file: per grid step time, estimate, covered, reference, anchors.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Track {
    /// Step times, s.
    pub t_s: Vec<f64>,
    /// Estimate per step.
    pub pos: Vec<Option<[f64; 3]>>,
    /// Scored steps.
    pub covered: Vec<bool>,
    /// Reference per step.
    pub reference: Vec<Option<[f64; 3]>>,
    /// Anchors ranged per step.
    pub anchors: Vec<u32>,
}

/// Calibrated IMU per grid step (imu_steps.csv).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ImuSteps {
    /// Times, s.
    pub t_s: Vec<f64>,
    /// Calibrated specific force, body frame, m/s^2.
    pub accel_b: Vec<[f64; 3]>,
    /// Calibrated angular rate, body frame, rad/s.
    pub gyro_b: Vec<[f64; 3]>,
}

/// Three numbers of one CSV row.
pub type Triple = (f64, f64, f64);

/// Everything read from a run folder.
#[derive(Debug, Clone)]
pub struct RunData {
    /// The folder.
    pub dir: PathBuf,
    /// metrics.json rows.
    pub rows: Vec<Row>,
    /// Absolute-protocol error norms per method, m (from errors.csv).
    pub abs_errors: BTreeMap<String, Vec<f64>>,
    /// Trajectories per method, in metrics order.
    pub tracks: Vec<(String, Track)>,
    /// Calibrated IMU, when the run had one.
    pub imu: Option<ImuSteps>,
    /// run.json as parsed JSON.
    pub provenance: serde_json::Value,
    /// Training logs per learned method: (epoch, train loss, validation loss).
    pub training: Vec<(String, Vec<Triple>)>,
    /// Gate weights per learned method: (t, w_imu, anchors ranged).
    pub gates: Vec<(String, Vec<Triple>)>,
}

/// Reads the numeric columns `cols` of a CSV file.
fn numeric_rows(path: &Path, cols: &[usize]) -> Result<Vec<Vec<f64>>, ReportError> {
    let mut r = csv::Reader::from_path(path).map_err(|e| input_err(path, e))?;
    let mut out = Vec::new();
    for rec in r.records() {
        let rec = rec.map_err(|e| input_err(path, e))?;
        out.push(
            cols.iter()
                .map(|&c| cell(&rec, c).unwrap_or(f64::NAN))
                .collect(),
        );
    }
    Ok(out)
}

fn input_err(path: &Path, e: impl std::fmt::Display) -> ReportError {
    ReportError::Input {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

fn cell(rec: &csv::StringRecord, i: usize) -> Option<f64> {
    rec.get(i)
        .and_then(|s| if s.is_empty() { None } else { s.parse().ok() })
}

impl RunData {
    /// Reads metrics.json, errors.csv, run.json, trajectory_*.csv and imu_steps.csv.
    pub fn read(dir: &Path) -> Result<Self, ReportError> {
        let mpath = dir.join("metrics.json");
        let text = std::fs::read_to_string(&mpath).map_err(|e| {
            input_err(
                &mpath,
                format!("{e} (is this a folder written by `aoifusion run`?)"),
            )
        })?;
        let rows: Vec<Row> = serde_json::from_str(&text).map_err(|e| input_err(&mpath, e))?;
        let ppath = dir.join("run.json");
        let provenance = std::fs::read_to_string(&ppath)
            .ok()
            .and_then(|t| serde_json::from_str(&t).ok())
            .unwrap_or(serde_json::Value::Null);

        let epath = dir.join("errors.csv");
        let mut abs_errors: BTreeMap<String, Vec<f64>> = BTreeMap::new();
        let mut r = csv::Reader::from_path(&epath).map_err(|e| input_err(&epath, e))?;
        for rec in r.records() {
            let rec = rec.map_err(|e| input_err(&epath, e))?;
            if &rec[1] == "absolute" {
                let e = cell(&rec, 7).ok_or_else(|| {
                    input_err(
                        &epath,
                        format!("line {}: bad e_m", rec.position().map_or(0, |p| p.line())),
                    )
                })?;
                abs_errors.entry(rec[0].to_string()).or_default().push(e);
            }
        }
        let mut methods: Vec<String> = Vec::new();
        for row in &rows {
            if !methods.contains(&row.method) {
                methods.push(row.method.clone());
            }
        }
        let mut tracks = Vec::new();
        for m in &methods {
            let tpath = dir.join(format!("trajectory_{m}.csv"));
            if !tpath.exists() {
                continue;
            }
            let mut r = csv::Reader::from_path(&tpath).map_err(|e| input_err(&tpath, e))?;
            let mut tr = Track::default();
            for rec in r.records() {
                let rec = rec.map_err(|e| input_err(&tpath, e))?;
                let v3 = |i: usize| Some([cell(&rec, i)?, cell(&rec, i + 1)?, cell(&rec, i + 2)?]);
                tr.t_s.push(cell(&rec, 1).unwrap_or(f64::NAN));
                tr.pos.push(v3(2));
                tr.covered.push(&rec[5] == "1");
                tr.reference.push(v3(6));
                tr.anchors
                    .push(rec.get(9).and_then(|s| s.parse().ok()).unwrap_or(0));
            }
            tracks.push((m.clone(), tr));
        }
        let ipath = dir.join("imu_steps.csv");
        let imu = if ipath.exists() {
            let mut r = csv::Reader::from_path(&ipath).map_err(|e| input_err(&ipath, e))?;
            let mut s = ImuSteps::default();
            for rec in r.records() {
                let rec = rec.map_err(|e| input_err(&ipath, e))?;
                let v: Vec<f64> = (0..7).map(|i| cell(&rec, i).unwrap_or(f64::NAN)).collect();
                s.t_s.push(v[0]);
                s.accel_b.push([v[1], v[2], v[3]]);
                s.gyro_b.push([v[4], v[5], v[6]]);
            }
            Some(s)
        } else {
            None
        };
        let mut training = Vec::new();
        let mut gates = Vec::new();
        for m in &methods {
            let tpath = dir.join(format!("training_log_{m}.csv"));
            if tpath.exists() {
                training.push((
                    m.clone(),
                    numeric_rows(&tpath, &[0, 1, 2])?
                        .into_iter()
                        .map(|v| (v[0], v[1], v[2]))
                        .collect(),
                ));
            }
            let gpath = dir.join(format!("gates_{m}.csv"));
            if gpath.exists() {
                gates.push((
                    m.clone(),
                    numeric_rows(&gpath, &[1, 2, 4])?
                        .into_iter()
                        .map(|v| (v[0], v[1], v[2]))
                        .collect(),
                ));
            }
        }
        Ok(Self {
            dir: dir.to_path_buf(),
            rows,
            abs_errors,
            tracks,
            imu,
            provenance,
            training,
            gates,
        })
    }

    /// Methods in table order.
    pub fn methods(&self) -> Vec<String> {
        let mut out: Vec<String> = Vec::new();
        for r in &self.rows {
            if !out.contains(&r.method) {
                out.push(r.method.clone());
            }
        }
        out
    }
}
