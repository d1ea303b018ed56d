//! Readers for the Hanyang outdoor UWB dataset (see shared/data/hanyang-outdoor/README.md).

use std::path::Path;

use crate::error::InputError;

/// One static ranging sample with the raw DW1000 single-sided TWR fields.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StaticSample {
    /// Unix time, s.
    pub t_s: f64,
    /// The device's own distance, m.
    pub distance_m: f64,
    /// Round trip at the initiator, DW1000 ticks.
    pub rtd_init_ticks: f64,
    /// Reply delay at the responder, DW1000 ticks.
    pub rtd_resp_ticks: f64,
    /// Raw timestamps as logged (40-bit counters seen as signed 32-bit), ticks:
    /// response rx, poll tx (initiator clock), response tx, poll rx (responder clock).
    pub raw_ts_ticks: [f64; 4],
}

/// A static measurement file: its known geometry and its samples.
#[derive(Debug, Clone, PartialEq)]
pub struct StaticFile {
    /// Anchor height from the folder name, m.
    pub anchor_height_m: f64,
    /// Horizontal distance from the file name, m.
    pub horizontal_m: f64,
    /// True range sqrt(D^2 + (H - 1.0)^2), m (tag at 1.0 m).
    pub true_range_m: f64,
    /// Samples (summary rows skipped).
    pub samples: Vec<StaticSample>,
    /// Number of summary rows ("Distance Mean", ...) skipped.
    pub summary_rows: usize,
    /// Number of rows with every cell empty (seen in near-empty long-range files), skipped.
    pub blank_rows: usize,
    /// Rows with a garbled cell (seen in the real files), skipped and reported here.
    pub bad_rows: Vec<InputError>,
}

/// Height of the tag in the static measurements, m.
pub const STATIC_TAG_HEIGHT_M: f64 = 1.0;

/// Reads one `Static_measurements/{LOS,NLOS}/height_H cm/D m.csv` file.
pub fn read_static_file(path: &Path) -> Result<StaticFile, InputError> {
    let file_stem = path.file_stem().and_then(|s| s.to_str()).unwrap_or("");
    let horizontal_m: f64 = file_stem
        .strip_suffix('m')
        .and_then(|s| s.parse().ok())
        .ok_or_else(|| InputError::file(path, "file name is not `<distance>m.csv`"))?;
    let folder = path
        .parent()
        .and_then(|p| p.file_name())
        .and_then(|s| s.to_str())
        .unwrap_or("");
    let anchor_height_m: f64 = folder
        .strip_prefix("height_")
        .and_then(|s| s.strip_suffix("cm"))
        .and_then(|s| s.parse::<f64>().ok())
        .map(|cm| cm / 100.0)
        .ok_or_else(|| InputError::file(path, "parent folder is not `height_<cm>cm`"))?;
    let true_range_m =
        (horizontal_m.powi(2) + (anchor_height_m - STATIC_TAG_HEIGHT_M).powi(2)).sqrt();

    let mut reader = csv::ReaderBuilder::new()
        .flexible(true)
        .from_path(path)
        .map_err(|e| InputError::file(path, format!("cannot open: {e}")))?;
    let headers = reader
        .headers()
        .map_err(|e| InputError::file(path, format!("cannot read header: {e}")))?
        .clone();
    let col = |name: &str| {
        headers
            .iter()
            .position(|h| h == name)
            .ok_or_else(|| InputError {
                file: path.into(),
                line: Some(1),
                column: Some(name.into()),
                message: "required column is missing".into(),
            })
    };
    let names = [
        "timestamp",
        "Distance",
        "rtd_init",
        "rtd_resp",
        "resp_rx_ts",
        "poll_tx_ts",
        "resp_tx_ts",
        "poll_rx_ts",
    ];
    let idx: Vec<usize> = names.iter().map(|n| col(n)).collect::<Result<_, _>>()?;
    let mut samples = Vec::new();
    let mut summary_rows = 0;
    let mut blank_rows = 0;
    let mut bad_rows = Vec::new();
    for rec in reader.records() {
        let rec = rec.map_err(|e| InputError::file(path, format!("unreadable row: {e}")))?;
        let line = rec.position().map(|p| p.line()).unwrap_or(0);
        let first = rec.get(0).unwrap_or("").trim();
        if rec.len() < headers.len() || first.ends_with(" Mean") || first.ends_with(" Std") {
            summary_rows += 1; // "Distance Mean,10.07" rows, sometimes padded with commas
            continue;
        }
        if rec.iter().all(|c| c.trim().is_empty()) {
            blank_rows += 1;
            continue;
        }
        let mut v = [0.0; 8];
        let parsed: Result<(), InputError> = idx.iter().enumerate().try_for_each(|(k, &i)| {
            v[k] = rec[i].trim().parse::<f64>().map_err(|_| {
                InputError::at(
                    path,
                    line,
                    names[k],
                    format!("value `{}` is not a number", &rec[i]),
                )
            })?;
            Ok(())
        });
        if let Err(e) = parsed {
            bad_rows.push(e);
            continue;
        }
        samples.push(StaticSample {
            t_s: v[0],
            distance_m: v[1],
            rtd_init_ticks: v[2],
            rtd_resp_ticks: v[3],
            raw_ts_ticks: [v[4], v[5], v[6], v[7]],
        });
    }
    Ok(StaticFile {
        anchor_height_m,
        horizontal_m,
        true_range_m,
        samples,
        summary_rows,
        blank_rows,
        bad_rows,
    })
}

/// Height of the tag antenna above the reference trajectory's z, m (dataset README).
pub const TAG_HEIGHT_ABOVE_REFERENCE_M: f64 = 1.0;

/// What the importer noticed about a dynamic run.
#[derive(Debug, Clone, PartialEq)]
pub struct ImportedRun {
    /// The recording (no IMU).
    pub recording: aoifusion_core::Recording,
    /// Trajectory letter, "A" or "B".
    pub trajectory: String,
    /// Ranges per anchor id.
    pub ranges_per_anchor: Vec<(u32, usize)>,
    /// Range rows whose sensor stamp was earlier than the previous row of the same file
    /// (kept, sorted into place).
    pub out_of_order: usize,
}

/// Reads one `Dynamic_measurements/{LOS,NLOS}/Trajectory_X/Case_N` folder: the `A<id>.csv`
/// range files (sensor stamp as time), the anchors' positions (constant within a file) and
/// `trajectory.csv` as the reference with the 1.0 m antenna height added to z. The trajectory
/// letter comes from the folder name unless `trajectory` is given.
pub fn import_dynamic_run(
    dir: &Path,
    trajectory: Option<&str>,
) -> Result<ImportedRun, crate::RecordingError> {
    use aoifusion_core::{
        Anchor, RangeSample, Recording, RecordingMeta, ScoringHint, SensorRates, TruthSample,
        Units, Vec3,
    };
    let fail = |p: InputError| crate::RecordingError { problems: vec![p] };
    if !dir.is_dir() {
        return Err(fail(InputError::file(
            dir,
            "run folder does not exist or is not a folder",
        )));
    }
    let letter = match trajectory {
        Some(t) => t.to_string(),
        None => dir
            .ancestors()
            .filter_map(|a| a.file_name().and_then(|n| n.to_str()))
            .find_map(|n| n.strip_prefix("Trajectory_").map(str::to_string))
            .ok_or_else(|| fail(InputError::file(dir, "cannot tell the trajectory from the path (no `Trajectory_A` or `Trajectory_B` folder above it); pass --trajectory A|B")))?,
    };
    if letter != "A" && letter != "B" {
        return Err(fail(InputError::file(
            dir,
            format!("trajectory `{letter}` is not A or B"),
        )));
    }
    let mut range_files: Vec<std::path::PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| fail(InputError::file(dir, format!("cannot list: {e}"))))?
        .flatten()
        .map(|e| e.path())
        .filter(|p| {
            p.file_name().and_then(|n| n.to_str()).is_some_and(|n| {
                n.starts_with('A')
                    && n.ends_with(".csv")
                    && n[1..n.len() - 4].parse::<u32>().is_ok()
            })
        })
        .collect();
    range_files.sort();
    let traj_path = dir.join("trajectory.csv");
    let mut problems = Vec::new();
    if range_files.is_empty() {
        problems.push(InputError::file(
            dir,
            "no range files `A<id>.csv`: this is not a Hanyang dynamic run folder",
        ));
    }
    if !traj_path.is_file() {
        problems.push(InputError::file(
            &traj_path,
            "file is missing: this is not a Hanyang dynamic run folder",
        ));
    }
    if !problems.is_empty() {
        return Err(crate::RecordingError { problems });
    }

    let mut anchors = Vec::new();
    let mut uwb = Vec::new();
    let mut ranges_per_anchor = Vec::new();
    let mut out_of_order = 0;
    let cols = [
        "field.stamp",
        "field.id",
        "field.x",
        "field.y",
        "field.z",
        "field.distanceFromTag",
    ];
    for path in &range_files {
        let Some(table) = crate::table::read_numeric_table(path, &cols, &[], &mut problems) else {
            continue;
        };
        let Some(first) = table.rows.first() else {
            continue;
        };
        let id = first.values[1] as u32;
        let pos = [first.values[2], first.values[3], first.values[4]];
        let mut last_t = f64::NEG_INFINITY;
        for row in &table.rows {
            let v = &row.values;
            if v[1] as u32 != id {
                problems.push(InputError::at(
                    path,
                    row.line,
                    "field.id",
                    format!(
                        "anchor id {} differs from the file's first row ({id})",
                        v[1]
                    ),
                ));
                continue;
            }
            if [v[2], v[3], v[4]] != pos {
                problems.push(InputError::at(
                    path,
                    row.line,
                    "field.x",
                    "anchor position changes within the file",
                ));
                continue;
            }
            if v[5] < 0.0 {
                problems.push(InputError::at(
                    path,
                    row.line,
                    "field.distanceFromTag",
                    format!("negative range {}", v[5]),
                ));
                continue;
            }
            let t = v[0] * 1e-9;
            if t < last_t {
                out_of_order += 1;
            }
            last_t = t;
            uwb.push(RangeSample {
                t_s: t,
                anchor_id: id,
                range_m: v[5],
                raw: None,
                tag_id: None,
            });
        }
        if anchors.iter().any(|a: &Anchor| a.id == id) {
            problems.push(InputError::file(
                path,
                format!("anchor id {id} also appears in another range file"),
            ));
        }
        anchors.push(Anchor {
            id,
            pos_m: Vec3::from(pos),
        });
        ranges_per_anchor.push((id, table.rows.len()));
    }
    let truth: Vec<TruthSample> = match crate::table::read_numeric_table(
        &traj_path,
        &["timestamp", "x", "y", "z"],
        &[],
        &mut problems,
    ) {
        Some(t) => {
            crate::table::check_time_order(&traj_path, "timestamp", &t.rows, true, &mut problems);
            t.rows
                .iter()
                .map(|r| TruthSample {
                    t_s: r.values[0] * 1e-9,
                    pos_m: Vec3::new(
                        r.values[1],
                        r.values[2],
                        r.values[3] + TAG_HEIGHT_ABOVE_REFERENCE_M,
                    ),
                    attitude_xyzw: None,
                })
                .collect()
        }
        None => Vec::new(),
    };
    if !problems.is_empty() {
        return Err(crate::RecordingError { problems });
    }
    uwb.sort_by(|a, b| a.t_s.total_cmp(&b.t_s));
    let name = dir
        .iter()
        .rev()
        .take(3)
        .collect::<Vec<_>>()
        .into_iter()
        .rev()
        .map(|s| s.to_string_lossy())
        .collect::<Vec<_>>()
        .join("/");
    let meta = RecordingMeta {
        name: format!("hanyang {name}"),
        frame: "local".into(),
        origin_lla: None,
        rates: SensorRates { uwb_hz: 10.0, imu_hz: 0.0, truth_hz: 8.0 },
        units: Units::default(),
        has_imu: false,
        imu_yaw0_rad: None,
        source: format!("aoifusion import hanyang --run {} (Hanyang outdoor UWB dataset, Apache-2.0; the IMU of the original is not available here; reference z includes the 1.0 m antenna height)", dir.display()),
        scoring: Some(ScoringHint { protocol: "hanyang".into(), variant: letter.clone() }),
        imu_noise: None,
    };
    Ok(ImportedRun {
        recording: Recording {
            meta,
            anchors,
            uwb,
            imu: Vec::new(),
            truth,
            tags: Vec::new(),
            height: Vec::new(),
        },
        trajectory: letter,
        ranges_per_anchor,
        out_of_order,
    })
}
