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
    let folder = path.parent().and_then(|p| p.file_name()).and_then(|s| s.to_str()).unwrap_or("");
    let anchor_height_m: f64 = folder
        .strip_prefix("height_")
        .and_then(|s| s.strip_suffix("cm"))
        .and_then(|s| s.parse::<f64>().ok())
        .map(|cm| cm / 100.0)
        .ok_or_else(|| InputError::file(path, "parent folder is not `height_<cm>cm`"))?;
    let true_range_m = (horizontal_m.powi(2) + (anchor_height_m - STATIC_TAG_HEIGHT_M).powi(2)).sqrt();

    let mut reader = csv::ReaderBuilder::new().flexible(true).from_path(path).map_err(|e| InputError::file(path, format!("cannot open: {e}")))?;
    let headers = reader.headers().map_err(|e| InputError::file(path, format!("cannot read header: {e}")))?.clone();
    let col = |name: &str| headers.iter().position(|h| h == name).ok_or_else(|| InputError { file: path.into(), line: Some(1), column: Some(name.into()), message: "required column is missing".into() });
    let names = ["timestamp", "Distance", "rtd_init", "rtd_resp", "resp_rx_ts", "poll_tx_ts", "resp_tx_ts", "poll_rx_ts"];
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
            v[k] = rec[i].trim().parse::<f64>().map_err(|_| InputError::at(path, line, names[k], format!("value `{}` is not a number", &rec[i])))?;
            Ok(())
        });
        if let Err(e) = parsed {
            bad_rows.push(e);
            continue;
        }
        samples.push(StaticSample { t_s: v[0], distance_m: v[1], rtd_init_ticks: v[2], rtd_resp_ticks: v[3], raw_ts_ticks: [v[4], v[5], v[6], v[7]] });
    }
    Ok(StaticFile { anchor_height_m, horizontal_m, true_range_m, samples, summary_rows, blank_rows, bad_rows })
}
