//! Many recordings in one command: each recording runs through [`crate::run`] into its own
//! folder, in parallel (bounded by `jobs`), and the runs' `metrics.json` rows are gathered
//! into one summary (per recording and method, and the mean per method) written as Markdown,
//! CSV and JSON, with an HTML page linking every report. A recording that fails is listed with
//! its error and the others go on. [`merge`] builds the same summary from run folders made
//! elsewhere (one recording per job of a cluster).

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use aoifusion_io::run_files::MetricsRow;
use rayon::prelude::*;
use serde::Serialize;

use crate::config::RunConfig;
use crate::method::MethodSelection;
use crate::run::{run, RunRequest};
use crate::source::Source;

/// The summary's file names in the batch folder.
pub const SUMMARY_FILES: [&str; 4] = ["summary.md", "summary.csv", "summary.json", "index.html"];

/// What to run.
#[derive(Debug, Clone)]
pub struct BatchRequest {
    /// The recording folders.
    pub recordings: Vec<PathBuf>,
    /// The methods of every run.
    pub methods: MethodSelection,
    /// Every setting of every run.
    pub config: RunConfig,
    /// The batch folder: one sub-folder per recording and the summary.
    pub out: PathBuf,
    /// Runs at the same time (at least 1).
    pub jobs: usize,
    /// Write each run's HTML report.
    pub report: bool,
    /// The command line, for each run.json.
    pub command: String,
}

/// One recording of a batch and how its run went.
#[derive(Debug, Clone, PartialEq)]
pub struct BatchEntry {
    /// The name of its folder in the batch (the recording folder's name, made unique).
    pub name: String,
    /// Its run folder.
    pub folder: PathBuf,
    /// Its metrics rows, or why there are none (the run failed, or the recording has no
    /// reference).
    pub rows: Result<Vec<MetricsRow>, String>,
    /// Seconds its run took (0 for a merged folder).
    pub wall_time_s: f64,
}

/// What a batch produced.
#[derive(Debug, Clone, PartialEq)]
pub struct BatchOutcome {
    /// Every recording, in the order given.
    pub entries: Vec<BatchEntry>,
    /// The summary as Markdown (also summary.md).
    pub summary_markdown: String,
    /// Seconds from start to end.
    pub wall_time_s: f64,
}

/// Runs every recording of `req` and writes the summary.
pub fn batch(req: &BatchRequest) -> Result<BatchOutcome> {
    let start = Instant::now();
    if req.recordings.is_empty() {
        bail!("no recordings given");
    }
    req.config.validate()?;
    std::fs::create_dir_all(&req.out)
        .with_context(|| format!("cannot create {}", req.out.display()))?;
    let names = unique_names(&req.recordings);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(req.jobs.max(1))
        .build()
        .context("cannot start the batch's threads")?;
    let bar = indicatif::ProgressBar::new(req.recordings.len() as u64).with_style(
        indicatif::ProgressStyle::with_template("{bar:30} {pos}/{len} recordings {elapsed} {msg}")
            .expect("a valid progress template"),
    );
    let entries: Vec<BatchEntry> = pool.install(|| {
        req.recordings
            .par_iter()
            .zip(names.par_iter())
            .map(|(dir, name)| {
                let entry = run_one(req, dir, name);
                bar.inc(1);
                bar.set_message(format!("{name} done"));
                entry
            })
            .collect()
    });
    bar.finish_and_clear();
    let summary_markdown = write_summary(&req.out, &entries)?;
    Ok(BatchOutcome {
        entries,
        summary_markdown,
        wall_time_s: start.elapsed().as_secs_f64(),
    })
}

/// The summary of run folders made elsewhere (each a `run --recording R --out FOLDER`),
/// written into `out`; a folder without readable metrics is listed with the reason.
pub fn merge(folders: &[PathBuf], out: &Path) -> Result<BatchOutcome> {
    let start = Instant::now();
    if folders.is_empty() {
        bail!("no run folders given");
    }
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let names = unique_names(folders);
    let entries: Vec<BatchEntry> = folders
        .iter()
        .zip(names)
        .map(|(folder, name)| BatchEntry {
            name,
            folder: folder.clone(),
            rows: read_metrics(folder),
            wall_time_s: 0.0,
        })
        .collect();
    let summary_markdown = write_summary(out, &entries)?;
    Ok(BatchOutcome {
        entries,
        summary_markdown,
        wall_time_s: start.elapsed().as_secs_f64(),
    })
}

fn run_one(req: &BatchRequest, dir: &Path, name: &str) -> BatchEntry {
    let folder = req.out.join(name);
    let t0 = Instant::now();
    let outcome = run(&RunRequest {
        source: Source::Recording(dir.to_path_buf()),
        seed: 0,
        methods: req.methods.clone(),
        config: req.config.clone(),
        out: folder.clone(),
        report: req.report,
        command: req.command.clone(),
        quiet: true,
        models: Vec::new(),
        label: Some(name.to_string()),
    });
    let rows = match outcome {
        Err(e) => Err(format!("{e:#}")),
        Ok(o) if !o.evaluated => Err("no reference (truth.csv): nothing to score".into()),
        Ok(_) => read_metrics(&folder),
    };
    BatchEntry {
        name: name.to_string(),
        folder,
        rows,
        wall_time_s: t0.elapsed().as_secs_f64(),
    }
}

fn read_metrics(folder: &Path) -> Result<Vec<MetricsRow>, String> {
    let path = folder.join("metrics.json");
    let text = std::fs::read_to_string(&path)
        .map_err(|e| format!("cannot read {}: {e}", path.display()))?;
    serde_json::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))
}

/// Each folder's last path component, with `-2`, `-3`, ... added to repeats.
fn unique_names(dirs: &[PathBuf]) -> Vec<String> {
    let mut seen: BTreeMap<String, usize> = BTreeMap::new();
    dirs.iter()
        .map(|d| {
            let base = d
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .filter(|n| !n.is_empty() && n != "." && n != "..")
                .unwrap_or_else(|| "recording".into());
            let count = seen.entry(base.clone()).or_insert(0);
            *count += 1;
            if *count == 1 {
                base
            } else {
                format!("{base}-{count}")
            }
        })
        .collect()
}

/// One row of summary.csv / summary.json: a run's metrics row with its recording (flat,
/// since CSV has no nesting).
#[derive(Debug, Clone, PartialEq, Serialize)]
struct SummaryRow<'a> {
    recording: &'a str,
    method: &'a str,
    protocol: &'a str,
    rmse_m: f64,
    mae_m: f64,
    p50_m: f64,
    p95_m: f64,
    p99_m: f64,
    rmse_x_m: f64,
    rmse_y_m: f64,
    rmse_z_m: f64,
    rmse_2d_m: f64,
    coverage: f64,
    n_steps: usize,
}

impl<'a> SummaryRow<'a> {
    fn new(recording: &'a str, m: &'a MetricsRow) -> Self {
        Self {
            recording,
            method: &m.method,
            protocol: &m.protocol,
            rmse_m: m.rmse_m,
            mae_m: m.mae_m,
            p50_m: m.p50_m,
            p95_m: m.p95_m,
            p99_m: m.p99_m,
            rmse_x_m: m.rmse_x_m,
            rmse_y_m: m.rmse_y_m,
            rmse_z_m: m.rmse_z_m,
            rmse_2d_m: m.rmse_2d_m,
            coverage: m.coverage,
            n_steps: m.n_steps,
        }
    }
}

/// The mean over the recordings of one method and protocol.
#[derive(Debug, Clone, PartialEq, Serialize)]
struct MeanRow {
    method: String,
    protocol: String,
    recordings: usize,
    rmse_m: f64,
    p95_m: f64,
    rmse_2d_m: f64,
    rmse_z_m: f64,
}

#[derive(Serialize)]
struct SummaryJson<'a> {
    rows: Vec<SummaryRow<'a>>,
    mean: Vec<MeanRow>,
    failed: BTreeMap<&'a str, &'a str>,
}

/// Means per (method, protocol) over the recordings where the RMSE is finite, in the order
/// the methods and protocols first appear.
fn means(entries: &[BatchEntry]) -> Vec<MeanRow> {
    let mut order: Vec<(String, String)> = Vec::new();
    let mut sums: BTreeMap<(String, String), (usize, [f64; 4])> = BTreeMap::new();
    for row in entries
        .iter()
        .filter_map(|e| e.rows.as_ref().ok())
        .flatten()
    {
        let key = (row.method.clone(), row.protocol.clone());
        if !order.contains(&key) {
            order.push(key.clone());
        }
        if row.rmse_m.is_finite() {
            let s = sums.entry(key).or_insert((0, [0.0; 4]));
            s.0 += 1;
            for (acc, v) in
                s.1.iter_mut()
                    .zip([row.rmse_m, row.p95_m, row.rmse_2d_m, row.rmse_z_m])
            {
                *acc += v;
            }
        }
    }
    order
        .into_iter()
        .map(|key| {
            let (n, s) = sums.get(&key).copied().unwrap_or((0, [f64::NAN; 4]));
            let mean = |v: f64| if n > 0 { v / n as f64 } else { f64::NAN };
            MeanRow {
                method: key.0,
                protocol: key.1,
                recordings: n,
                rmse_m: mean(s[0]),
                p95_m: mean(s[1]),
                rmse_2d_m: mean(s[2]),
                rmse_z_m: mean(s[3]),
            }
        })
        .collect()
}

fn failures(entries: &[BatchEntry]) -> BTreeMap<&str, &str> {
    entries
        .iter()
        .filter_map(|e| {
            e.rows
                .as_ref()
                .err()
                .map(|why| (e.name.as_str(), why.as_str()))
        })
        .collect()
}

/// Writes summary.md, summary.csv, summary.json and index.html into `out`; returns the
/// Markdown.
fn write_summary(out: &Path, entries: &[BatchEntry]) -> Result<String> {
    let rows: Vec<SummaryRow> = entries
        .iter()
        .filter_map(|e| e.rows.as_ref().ok().map(|rows| (e, rows)))
        .flat_map(|(e, rows)| rows.iter().map(move |r| SummaryRow::new(&e.name, r)))
        .collect();
    let mean = means(entries);
    let failed = failures(entries);
    let csv_path = out.join("summary.csv");
    aoifusion_io::run_files::write_rows(&csv_path, &rows)
        .with_context(|| format!("cannot write {}", csv_path.display()))?;
    let json = serde_json::to_string_pretty(&SummaryJson {
        rows: rows.clone(),
        mean: mean.clone(),
        failed: failed.clone(),
    })?;
    write(out, "summary.json", &json)?;
    let md = markdown(&rows, &mean, &failed);
    write(out, "summary.md", &md)?;
    write(out, "index.html", &html(entries, &mean))?;
    Ok(md)
}

fn write(out: &Path, name: &str, text: &str) -> Result<()> {
    let path = out.join(name);
    std::fs::write(&path, text).with_context(|| format!("cannot write {}", path.display()))
}

fn num(v: f64) -> String {
    if v.is_finite() {
        format!("{v:.3}")
    } else {
        "-".into()
    }
}

fn markdown(rows: &[SummaryRow], mean: &[MeanRow], failed: &BTreeMap<&str, &str>) -> String {
    let mut s = String::from("## Per recording\n\n| recording | method | protocol | RMSE | P95 | RMSE 2D | RMSE z | coverage |\n|---|---|---|---|---|---|---|---|\n");
    for r in rows {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} | {} |",
            r.recording,
            r.method,
            r.protocol,
            num(r.rmse_m),
            num(r.p95_m),
            num(r.rmse_2d_m),
            num(r.rmse_z_m),
            num(r.coverage)
        );
    }
    s.push_str("\n## Mean over the recordings\n\n| method | protocol | recordings | RMSE | P95 | RMSE 2D | RMSE z |\n|---|---|---|---|---|---|---|\n");
    for m in mean {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} |",
            m.method,
            m.protocol,
            m.recordings,
            num(m.rmse_m),
            num(m.p95_m),
            num(m.rmse_2d_m),
            num(m.rmse_z_m)
        );
    }
    if !failed.is_empty() {
        s.push_str("\n## Not scored\n\n");
        for (name, why) in failed {
            let _ = writeln!(s, "- {name}: {why}");
        }
    }
    s
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

fn html(entries: &[BatchEntry], mean: &[MeanRow]) -> String {
    let mut s = String::from(
        "<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>aoifusion batch</title>\
         <style>body{font-family:sans-serif;margin:2em}table{border-collapse:collapse}\
         td,th{border:1px solid #ccc;padding:4px 8px;text-align:left}</style></head><body>\n\
         <h1>aoifusion batch</h1>\n<h2>Recordings</h2>\n<table><tr><th>recording</th>\
         <th>status</th><th>report</th><th>run time, s</th></tr>\n",
    );
    for e in entries {
        let report = e.folder.join("report").join("index.html");
        let link = if report.exists() {
            format!("<a href=\"{0}/report/index.html\">{0}</a>", escape(&e.name))
        } else {
            "-".into()
        };
        let status = match &e.rows {
            Ok(rows) => format!("{} rows", rows.len()),
            Err(why) => format!("not scored: {}", escape(why)),
        };
        let _ = writeln!(
            s,
            "<tr><td>{}</td><td>{status}</td><td>{link}</td><td>{:.1}</td></tr>",
            escape(&e.name),
            e.wall_time_s
        );
    }
    s.push_str("</table>\n<h2>Mean over the recordings</h2>\n<table><tr><th>method</th><th>protocol</th><th>recordings</th><th>RMSE, m</th><th>P95, m</th><th>RMSE 2D, m</th><th>RMSE z, m</th></tr>\n");
    for m in mean {
        let _ = writeln!(
            s,
            "<tr><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
            escape(&m.method),
            escape(&m.protocol),
            m.recordings,
            num(m.rmse_m),
            num(m.p95_m),
            num(m.rmse_2d_m),
            num(m.rmse_z_m)
        );
    }
    s.push_str("</table>\n<p>Per recording and method: summary.md, summary.csv, summary.json.</p>\n</body></html>\n");
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn repeated_folder_names_are_made_unique() {
        let dirs: Vec<PathBuf> = ["a/run", "b/run", "c/other", "d/run"]
            .iter()
            .map(PathBuf::from)
            .collect();
        assert_eq!(unique_names(&dirs), ["run", "run-2", "other", "run-3"]);
    }
}
