//! The parts of a run folder the report uses.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use aoifusion_io::run_files::{read_rows, ErrorRow, GateRow, ImuStepRow, TrajectoryRow};
use serde::Deserialize;

/// One row of `training_log_<method>.csv` (the columns the report draws).
#[derive(Debug, Clone, Deserialize)]
struct EpochRow {
    epoch: usize,
    train_loss: f64,
    val_loss: f64,
}

use crate::ReportError;

/// One row of metrics.json (the writer's own type).
pub use aoifusion_io::run_files::MetricsRow as Row;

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
    /// The method's stated 3D position sigma per step, sqrt of the summed axis variances, m.
    pub sigma_m: Vec<Option<f64>>,
    /// Distance to the other smoothed starts that fit as well (`tc-rts`), m.
    pub spread_m: Vec<Option<f64>>,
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
    /// metrics.json rows (empty for a run without a reference).
    pub rows: Vec<Row>,
    /// The outputs in table order.
    pub methods: Vec<String>,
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

fn input_err(path: &Path, e: impl std::fmt::Display) -> ReportError {
    ReportError::Input {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

/// Reads the rows of a run file by column name.
fn read_file<T: serde::de::DeserializeOwned>(path: &Path) -> Result<Vec<T>, ReportError> {
    read_rows(path).map_err(|e| input_err(path, e))
}

impl RunData {
    /// Reads run.json, metrics.json and errors.csv (when the run was evaluated),
    /// trajectory_*.csv, imu_steps.csv, and the learned methods' logs and gates.
    pub fn read(dir: &Path) -> Result<Self, ReportError> {
        let ppath = dir.join("run.json");
        let provenance = std::fs::read_to_string(&ppath)
            .ok()
            .and_then(|t| serde_json::from_str(&t).ok())
            .unwrap_or(serde_json::Value::Null);
        let mpath = dir.join("metrics.json");
        let evaluated = provenance["evaluated"].as_bool().unwrap_or(true);
        let rows: Vec<Row> = if evaluated || mpath.exists() {
            let text = std::fs::read_to_string(&mpath).map_err(|e| {
                input_err(
                    &mpath,
                    format!("{e} (is this a folder written by `aoifusion run`?)"),
                )
            })?;
            serde_json::from_str(&text).map_err(|e| input_err(&mpath, e))?
        } else {
            Vec::new()
        };
        let mut abs_errors: BTreeMap<String, Vec<f64>> = BTreeMap::new();
        let epath = dir.join("errors.csv");
        if !rows.is_empty() {
            for e in read_file::<ErrorRow>(&epath)? {
                if e.protocol == "absolute" {
                    abs_errors.entry(e.method).or_default().push(e.e_m);
                }
            }
        }
        // the outputs in table order: run.json's list, or (older folders) the metrics rows'
        let mut methods: Vec<String> = provenance["outputs"]
            .as_array()
            .map(|a| {
                a.iter()
                    .filter_map(|v| v.as_str().map(String::from))
                    .collect()
            })
            .unwrap_or_default();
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
            let mut tr = Track::default();
            for r in read_file::<TrajectoryRow>(&tpath)? {
                tr.t_s.push(r.t);
                tr.pos.push(r.position());
                tr.covered.push(r.covered == 1);
                tr.reference.push(r.reference());
                tr.anchors.push(r.anchors_ranged as u32);
                tr.sigma_m
                    .push(match (r.sigma_x_m, r.sigma_y_m, r.sigma_z_m) {
                        (Some(x), Some(y), Some(z)) => Some((x * x + y * y + z * z).sqrt()),
                        _ => None,
                    });
                tr.spread_m.push(r.spread_m);
            }
            tracks.push((m.clone(), tr));
        }
        let ipath = dir.join("imu_steps.csv");
        let imu = if ipath.exists() {
            let mut s = ImuSteps::default();
            for r in read_file::<ImuStepRow>(&ipath)? {
                s.t_s.push(r.t);
                s.accel_b.push([r.fx_b, r.fy_b, r.fz_b]);
                s.gyro_b.push([r.wx_b, r.wy_b, r.wz_b]);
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
                    read_file::<EpochRow>(&tpath)?
                        .into_iter()
                        .map(|r| (r.epoch as f64, r.train_loss, r.val_loss))
                        .collect(),
                ));
            }
            let gpath = dir.join(format!("gates_{m}.csv"));
            if gpath.exists() {
                gates.push((
                    m.clone(),
                    read_file::<GateRow>(&gpath)?
                        .into_iter()
                        .map(|r| (r.t, r.w_imu, r.anchors_ranged as f64))
                        .collect(),
                ));
            }
        }
        Ok(Self {
            dir: dir.to_path_buf(),
            rows,
            methods,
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
        self.methods.clone()
    }

    /// True when the run was scored against a reference.
    pub fn evaluated(&self) -> bool {
        !self.rows.is_empty()
    }
}
