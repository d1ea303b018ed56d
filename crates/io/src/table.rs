//! A numeric CSV table reader that reports every bad cell with line and column.

use std::collections::HashMap;
use std::path::Path;

use aoifusion_core::{ImuSample, RangeSample, SensorRates, TruthSample};

use crate::error::InputError;

/// One parsed data row: its 1-based line and one value per requested column (NaN for an
/// empty optional cell).
pub(crate) struct Row {
    pub line: u64,
    pub values: Vec<f64>,
}

/// A parsed table with the requested columns, in the order they were requested.
pub(crate) struct NumTable {
    pub rows: Vec<Row>,
    /// Which optional columns are present in the header.
    pub present: Vec<bool>,
}

/// Reads `path`, requiring `required` columns and accepting `optional` ones. Every problem is
/// pushed to `problems`; `None` means the file could not be read as a table at all.
pub(crate) fn read_numeric_table(
    path: &Path,
    required: &[&str],
    optional: &[&str],
    problems: &mut Vec<InputError>,
) -> Option<NumTable> {
    read_table(path, required, optional, problems, false)
}

/// As [`read_numeric_table`]; with `allow_no_rows`, a header without data rows is accepted.
pub(crate) fn read_table(
    path: &Path,
    required: &[&str],
    optional: &[&str],
    problems: &mut Vec<InputError>,
    allow_no_rows: bool,
) -> Option<NumTable> {
    if !path.exists() {
        problems.push(InputError::file(path, "file is missing"));
        return None;
    }
    let mut reader = match csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .flexible(true)
        .from_path(path)
    {
        Ok(r) => r,
        Err(e) => {
            problems.push(InputError::file(path, format!("cannot open: {e}")));
            return None;
        }
    };
    let headers = match reader.headers() {
        Ok(h) => h.clone(),
        Err(e) => {
            problems.push(InputError::file(path, format!("cannot read header: {e}")));
            return None;
        }
    };
    if headers.is_empty() || (headers.len() == 1 && headers[0].is_empty()) {
        problems.push(InputError::file(path, "file is empty (no header line)"));
        return None;
    }
    let index: HashMap<&str, usize> = headers.iter().enumerate().map(|(i, h)| (h, i)).collect();
    let mut missing = false;
    for col in required {
        if !index.contains_key(col) {
            problems.push(InputError {
                file: path.into(),
                line: Some(1),
                column: Some((*col).into()),
                message: "required column is missing from the header".into(),
            });
            missing = true;
        }
    }
    if missing {
        return None;
    }
    let present: Vec<bool> = optional.iter().map(|c| index.contains_key(c)).collect();
    let cols: Vec<(&str, Option<usize>, bool)> = required
        .iter()
        .map(|c| (*c, index.get(c).copied(), true))
        .chain(optional.iter().map(|c| (*c, index.get(c).copied(), false)))
        .collect();

    let mut rows = Vec::new();
    let mut bad_rows = 0;
    for record in reader.records() {
        let record = match record {
            Ok(r) => r,
            Err(e) => {
                let line = e.position().map(|p| p.line()).unwrap_or(0);
                problems.push(InputError {
                    file: path.into(),
                    line: Some(line),
                    column: None,
                    message: format!("unreadable row: {e}"),
                });
                bad_rows += 1;
                continue;
            }
        };
        let line = record.position().map(|p| p.line()).unwrap_or(0);
        if record.len() == 1 && record[0].is_empty() {
            continue; // blank line
        }
        let mut values = Vec::with_capacity(cols.len());
        let mut ok = true;
        for (name, idx, required) in &cols {
            let Some(idx) = idx else {
                values.push(f64::NAN);
                continue;
            };
            let cell = record.get(*idx).unwrap_or("");
            if cell.is_empty() && !required {
                values.push(f64::NAN);
                continue;
            }
            match parse_finite(cell) {
                Ok(v) => values.push(v),
                Err(msg) => {
                    problems.push(InputError::at(path, line, *name, msg));
                    ok = false;
                    values.push(f64::NAN);
                }
            }
        }
        if ok {
            rows.push(Row { line, values });
        } else {
            bad_rows += 1;
        }
    }
    if rows.is_empty() && bad_rows == 0 && !allow_no_rows {
        problems.push(InputError::file(path, "file has a header but no data rows"));
    }
    Some(NumTable { rows, present })
}

/// A recording's rates as its samples show them: per-anchor UWB rate (all ranges over
/// `n_anchors`), IMU and reference rate, each [`mean_rate_hz`]; what an importer writes into
/// `recording.toml`.
pub fn measured_rates(
    n_anchors: usize,
    uwb: &[RangeSample],
    imu: &[ImuSample],
    truth: &[TruthSample],
) -> SensorRates {
    SensorRates {
        uwb_hz: mean_rate_hz(uwb.iter().map(|r| r.t_s)) / n_anchors.max(1) as f64,
        imu_hz: mean_rate_hz(imu.iter().map(|s| s.t_s)),
        truth_hz: mean_rate_hz(truth.iter().map(|s| s.t_s)),
    }
}

/// Mean rate of increasing sample times, Hz: samples per second over their span (0 with fewer
/// than two distinct times).
pub(crate) fn mean_rate_hz(times: impl IntoIterator<Item = f64>) -> f64 {
    let times: Vec<f64> = times.into_iter().collect();
    match (times.first(), times.last()) {
        (Some(a), Some(b)) if b > a => times.len() as f64 / (b - a),
        _ => 0.0,
    }
}

/// Parses a finite number, with a message naming what was found otherwise.
fn parse_finite(cell: &str) -> Result<f64, String> {
    if cell.is_empty() {
        return Err("value is empty".into());
    }
    match cell.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        Ok(_) => Err(format!("value `{cell}` is not a finite number")),
        Err(_) => Err(format!("value `{cell}` is not a number")),
    }
}

/// Checks that times (column `col`, first value of each row) increase: strictly when
/// `strict`, else non-decreasing. Reports each violation.
/// Largest accepted distance of a time from its file's first time, s (about 32 years).
pub const MAX_TIME_SPAN_S: f64 = 1e9;

/// Refuses a time more than [`MAX_TIME_SPAN_S`] from the table's first (in a recording, whose
/// times are seconds: one such row would make the time grid billions of steps long).
pub(crate) fn check_time_span(
    path: &Path,
    col: &str,
    rows: &[Row],
    problems: &mut Vec<InputError>,
) {
    if let Some(first) = rows.first() {
        let t0 = first.values[0];
        // one such row would make the time grid billions of steps long
        if let Some(r) = rows
            .iter()
            .find(|r| (r.values[0] - t0).abs() > MAX_TIME_SPAN_S)
        {
            problems.push(InputError::at(
                path,
                r.line,
                col,
                format!(
                    "time {} is more than {MAX_TIME_SPAN_S:e} s from the file's first time {t0} (line {}): not a plausible recording time",
                    r.values[0], first.line
                ),
            ));
        }
    }
}

pub(crate) fn check_time_order(
    path: &Path,
    col: &str,
    rows: &[Row],
    strict: bool,
    problems: &mut Vec<InputError>,
) {
    for pair in rows.windows(2) {
        let (a, b) = (pair[0].values[0], pair[1].values[0]);
        let bad = if strict { b <= a } else { b < a };
        if bad {
            let want = if strict { "after" } else { "at or after" };
            problems.push(InputError::at(
                path,
                pair[1].line,
                col,
                format!(
                    "time {b} is not {want} the previous time {a} (line {}): times must increase",
                    pair[0].line
                ),
            ));
        }
    }
}
