//! `run --dataset DATASET.toml`: the learned methods trained once on the dataset's
//! `[[train]]` entries (selected on its `[[validate]]` ones), then every `[[test]]` entry run
//! with the classical methods and the trained models beside them, each in its own folder,
//! and one table over all (`dataset_metrics.md` / `.json`).

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use serde::Serialize;

use crate::config::RunConfig;
use crate::dataset::{Dataset, Role};
use crate::method::{MethodId, MethodSelection};
use crate::run::{run, RunRequest};
use crate::train::{train, TrainFrom, TrainRequest};

/// What `run --dataset` does.
#[derive(Debug, Clone)]
pub struct DatasetRunRequest {
    /// The dataset description.
    pub dataset: PathBuf,
    /// Seed of the trainings.
    pub seed: u64,
    /// The methods: classical ones run on every test entry, learned ones train once.
    pub methods: Vec<MethodId>,
    /// Every setting.
    pub config: RunConfig,
    /// Output folder: `model_<method>/`, `test<i>/` per test entry, dataset_metrics.md/.json.
    pub out: PathBuf,
    /// Write each test run's report.
    pub report: bool,
    /// The command line, for provenance.
    pub command: String,
}

/// One row of the table: a method on one test entry in one protocol.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct DatasetRow {
    /// The test entry, 1-based, in the file's order.
    pub test: usize,
    /// Its run folder's name.
    pub folder: String,
    /// The method (`<method>@model_<net>` for the trained models).
    pub method: String,
    /// `absolute` or `window-relative`.
    pub protocol: String,
    /// RMSE, m.
    pub rmse_m: f64,
    /// P95, m.
    pub p95_m: f64,
}

/// The networks the learned methods need: one per network kind (`aoi-fusionnet` with the
/// variance head when a learned-motion method asks for it, which then runs as `tc-rts+net`
/// through the model's rows).
fn networks(methods: &[MethodId]) -> Result<Vec<(MethodId, bool)>> {
    if methods.contains(&MethodId::TcEskfNet) {
        bail!(
            "with --dataset the learned motion model runs as tc-rts+net (the trained model's \
             `tc-rts+net@` rows); tc-eskf+net is not available there"
        );
    }
    let motion = methods.contains(&MethodId::TcRtsNet);
    let mut nets: Vec<(MethodId, bool)> = Vec::new();
    for &m in methods.iter().filter(|m| m.is_learned()) {
        let net = if m == MethodId::TcRtsNet {
            MethodId::AoiFusionNet
        } else {
            m
        };
        if !nets.iter().any(|(n, _)| *n == net) {
            nets.push((net, net == MethodId::AoiFusionNet && motion));
        }
    }
    Ok(nets)
}

/// Trains the learned methods on the dataset, runs every test entry and writes the table;
/// returns its Markdown.
pub fn run_dataset(req: &DatasetRunRequest) -> Result<String> {
    req.config.validate()?;
    let dataset = Dataset::from_path(&req.dataset)?;
    require_tests(&dataset, &req.dataset)?;
    let mut models: Vec<PathBuf> = Vec::new();
    for (net, variance_head) in networks(&req.methods)? {
        let dir = req.out.join(format!("model_{net}"));
        eprintln!("training {net} on {}", req.dataset.display());
        let mut config = req.config.clone();
        config.aoi_fusionnet.variance_head |= variance_head;
        train(&TrainRequest {
            net,
            from: TrainFrom::Dataset(req.dataset.clone()),
            seed: req.seed,
            config,
            out: dir.clone(),
            resume: false,
            stop_after_epochs: None,
        })?;
        models.push(dir);
    }
    let classical: Vec<MethodId> = req
        .methods
        .iter()
        .copied()
        .filter(|m| !m.is_learned())
        .collect();
    let rows = test_entries(&TestEntries {
        dataset: &dataset,
        path: &req.dataset,
        models: &models,
        classical: &classical,
        config: &req.config,
        out: &req.out,
        report: req.report,
        command: &req.command,
    })?;
    let tests = rows.iter().map(|r| r.test).max().unwrap_or(0);
    let md = rows_table(
        &format!(
            "Trained on {}, tested on its {tests} [[test]] entries",
            req.dataset.display()
        ),
        &rows,
    );
    crate::ablation::write_table(&req.out, "dataset_metrics", &md, &rows)?;
    Ok(md)
}

/// An error unless `dataset` (read from `path`) has a `[[test]]` entry: checked before any
/// training.
pub fn require_tests(dataset: &Dataset, path: &Path) -> Result<()> {
    if dataset.test.is_empty() {
        bail!(
            "{}: no [[test]] entry to evaluate on (docs/datasets.md)",
            path.display()
        );
    }
    Ok(())
}

/// What [`test_entries`] runs: every `[[test]]` entry of `dataset` with the `classical`
/// methods and the trained `models` beside them.
pub struct TestEntries<'a> {
    /// The dataset.
    pub dataset: &'a Dataset,
    /// Its file, for the messages.
    pub path: &'a Path,
    /// Model folders (their rows `<method>@<folder>`; the runs use the first one's grid).
    pub models: &'a [PathBuf],
    /// Methods that learn nothing.
    pub classical: &'a [MethodId],
    /// The settings.
    pub config: &'a RunConfig,
    /// Where the `test<i>/` run folders go.
    pub out: &'a Path,
    /// Write each run's report.
    pub report: bool,
    /// The command line, for provenance.
    pub command: &'a str,
}

/// Runs every `[[test]]` entry (`test<i>/` under `out`) and returns the absolute and
/// window-relative rows of all (the callers refuse a dataset without one, with
/// [`require_tests`], before they train).
pub fn test_entries(t: &TestEntries) -> Result<Vec<DatasetRow>> {
    // the test runs on the models' grid
    let mut config = t.config.clone();
    if let Some(dir) = t.models.first() {
        config.grid.rate_hz = Some(1.0 / crate::generalize::read_normalization(dir)?.dt_s);
    }
    let mut rows = Vec::new();
    for (i, e) in t.dataset.test.iter().enumerate() {
        let folder = format!("test{}", i + 1);
        let out = t.out.join(&folder);
        eprintln!("testing on [[test]] entry {}", i + 1);
        run(&RunRequest {
            source: e.source.clone(),
            seed: e.seed,
            methods: MethodSelection::List(t.classical.to_vec()),
            config: config.clone(),
            out: out.clone(),
            report: t.report,
            command: t.command.to_string(),
            quiet: true,
            models: t.models.to_vec(),
            label: None,
        })
        .with_context(|| e.locate(t.path, Role::Test, i))?;
        rows.extend(read_rows(&out, i + 1, &folder)?);
    }
    Ok(rows)
}

/// The absolute and window-relative rows of a test run's metrics.json.
fn read_rows(out: &Path, test: usize, folder: &str) -> Result<Vec<DatasetRow>> {
    let metrics = crate::run::read_metrics(out).context("a test entry needs a reference")?;
    Ok(metrics
        .iter()
        .filter(|r| r["protocol"] == "absolute" || r["protocol"] == "window-relative")
        .map(|r| DatasetRow {
            test,
            folder: folder.to_string(),
            method: r["method"].as_str().unwrap_or_default().to_string(),
            protocol: r["protocol"].as_str().unwrap_or_default().to_string(),
            rmse_m: r["rmse_m"].as_f64().unwrap_or(f64::NAN),
            p95_m: r["p95_m"].as_f64().unwrap_or(f64::NAN),
        })
        .collect())
}

/// A `title` and one Markdown block per protocol: a row per method, RMSE / P95 per test
/// entry.
pub fn rows_table(title: &str, rows: &[DatasetRow]) -> String {
    let tests = rows.iter().map(|r| r.test).max().unwrap_or(0);
    let mut md = format!("### {title} (test segment; RMSE / P95, m)\n");
    for protocol in ["absolute", "window-relative"] {
        md += &format!("\n#### protocol `{protocol}`\n\n| method |");
        for t in 1..=tests {
            md += &format!(" test{t} |");
        }
        md += "\n|---|";
        md += &"---|".repeat(tests);
        md += "\n";
        let mut methods: Vec<&str> = Vec::new();
        for r in rows.iter().filter(|r| r.protocol == protocol) {
            if !methods.contains(&r.method.as_str()) {
                methods.push(&r.method);
            }
        }
        for m in methods {
            md += &format!("| `{m}` |");
            for t in 1..=tests {
                match rows
                    .iter()
                    .find(|r| r.test == t && r.method == m && r.protocol == protocol)
                {
                    Some(r) => md += &format!(" {:.3} / {:.3} |", r.rmse_m, r.p95_m),
                    None => md += " - |",
                }
            }
            md += "\n";
        }
    }
    md
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_network_per_kind_and_the_variance_head_for_tc_rts_net() {
        let n = networks(&[
            MethodId::TcRts,
            MethodId::TcRtsNet,
            MethodId::AoiFusionNet,
            MethodId::LcBiLstm,
        ])
        .unwrap();
        assert_eq!(
            n,
            [(MethodId::AoiFusionNet, true), (MethodId::LcBiLstm, false)]
        );
        assert_eq!(
            networks(&[MethodId::AoiFusionNet]).unwrap(),
            [(MethodId::AoiFusionNet, false)]
        );
        assert!(networks(&[MethodId::UwbOnly]).unwrap().is_empty());
        assert!(networks(&[MethodId::TcEskfNet]).is_err());
    }
}
