//! `generalize`: trains AoI-FusionNet (with its variance head) once per anchor input on one
//! or more scenarios and evaluates every model, alone and as `tc-rts+net`, beside the classical methods, on rides of other scenarios (seen or unseen
//! route, seen or unseen anchor layout), in both protocols: the generalization protocol's
//! table (docs/results/generalization.md).

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use aoifusion_nn::data::{AnchorInput, Normalization};
use aoifusion_sim::Scenario;
use serde::Serialize;

use crate::config::RunConfig;
use crate::dataset::{Dataset, DatasetEntry};
use crate::learned::ride_seed;
use crate::method::{MethodId, MethodSelection};
use crate::run::{run, RunRequest};
use crate::setup::{validating_rides, DEFAULT_TRAIN_RIDES};
use crate::source::{load_scenario, Source};
use crate::train::{train, TrainFrom, TrainRequest};

/// What `generalize` does.
#[derive(Debug, Clone)]
pub struct GeneralizeRequest {
    /// The scenarios the models train on: one, its ride of `train_seed` and the extra rides;
    /// several, each scenario's rides of the same seeds at once (see [`training_dataset`]).
    pub train: Vec<Source>,
    /// Seed of the training ride and of the training.
    pub train_seed: u64,
    /// The scenarios tested on, each on every seed of `seeds`.
    pub tests: Vec<Source>,
    /// Seeds of the test rides (none should be `train_seed`).
    pub seeds: Vec<u64>,
    /// The classical methods evaluated on the same test segments.
    pub methods: Vec<MethodId>,
    /// One model per anchor input.
    pub anchor_inputs: Vec<AnchorInput>,
    /// Every setting (the anchor input is set per model).
    pub config: RunConfig,
    /// Output folder: `model_<input>/`, one run folder per test ride, generalize.md/.json.
    pub out: PathBuf,
}

/// One row of the table: a method on one test scenario in one protocol.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct GeneralizeRow {
    /// The test scenario.
    pub scenario: String,
    /// `seen` or `unseen`, against the training scenario.
    pub route: &'static str,
    /// `seen` or `unseen`.
    pub layout: &'static str,
    /// The method (`aoi-fusionnet@model_<input>` for the trained models).
    pub method: String,
    /// `absolute` or `window-relative`.
    pub protocol: String,
    /// RMSE per test seed, m (in `seeds` order).
    pub rmse_m: Vec<f64>,
    /// Mean RMSE over the seeds, m.
    pub mean_rmse_m: f64,
    /// Mean P95 over the seeds, m.
    pub mean_p95_m: f64,
    /// Why the method has no numbers here (a model that refuses the layout).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub refused: Option<String>,
}

fn seen(same: bool) -> &'static str {
    if same {
        "seen"
    } else {
        "unseen"
    }
}

/// Why the model with normalization `norm` cannot run on `scenario`'s anchors, if it cannot.
fn refusal(norm: &Normalization, scenario: &Scenario) -> Option<String> {
    let ids: Vec<u32> = scenario.anchors.iter().map(|a| a.id).collect();
    (norm.anchor_input == AnchorInput::Embedding && ids != norm.anchor_ids).then(|| {
        format!(
            "refuses: trained with anchors {:?}, the scenario has {ids:?}",
            norm.anchor_ids
        )
    })
}

pub(crate) fn read_normalization(model: &Path) -> Result<Normalization> {
    let path = model.join("normalization.json");
    let text = std::fs::read_to_string(&path)
        .with_context(|| format!("cannot read {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("{}", path.display()))
}

/// What several training scenarios train on: a dataset of each scenario's ride of `seed` and
/// the seeds of its extra rides (`learning.train_rides`, the last `learning.val_rides` of
/// them validating, or the last one when none would), simulated as the scenario is (without
/// the extra rides' speed spread, anchor jitter or sensor randomization), written to `path`
/// for `train --dataset`.
fn training_dataset(train: &[Source], seed: u64, cfg: &RunConfig, path: &Path) -> Result<()> {
    let count = cfg.learning.train_rides.unwrap_or(DEFAULT_TRAIN_RIDES);
    if count == 0 {
        bail!(
            "several training scenarios train on each one's ride and its extra rides, one of \
             which validates: --train-rides must be at least 1"
        );
    }
    let validating = validating_rides(cfg, count)?;
    let mut dataset = Dataset::default();
    for source in train {
        // the dataset file lives in the output folder: a scenario file is named absolutely
        let source = match source {
            Source::ScenarioFile(p) => Source::ScenarioFile(
                std::path::absolute(p)
                    .with_context(|| format!("cannot resolve {}", p.display()))?,
            ),
            other => other.clone(),
        };
        let entry = |seed| DatasetEntry {
            source: source.clone(),
            seed,
            weight: 1.0,
            line: 0,
        };
        dataset.train.push(entry(seed));
        for i in 0..count {
            let ride = entry(ride_seed(seed, i));
            if i < count - validating {
                dataset.train.push(ride);
            } else {
                dataset.validate.push(ride);
            }
        }
        if validating == 0 {
            // every ride trains: the last one validates instead
            let last = dataset.train.pop().expect("the scenario's own ride");
            dataset.validate.push(last);
        }
    }
    let header = "# written by `aoifusion generalize`: what its models trained and validated on\n";
    std::fs::write(path, format!("{header}{}", dataset.to_toml()))
        .with_context(|| format!("cannot write {}", path.display()))
}

/// Trains the models, runs every test ride and writes `generalize.md` and `generalize.json`;
/// returns the Markdown.
pub fn generalize(req: &GeneralizeRequest) -> Result<String> {
    req.config.validate()?;
    let train_scenarios = req
        .train
        .iter()
        .map(load_scenario)
        .collect::<Result<Vec<_>>>()?;
    let Some(first) = train_scenarios.first() else {
        bail!("generalize needs at least one training scenario");
    };
    let ids_differ = train_scenarios.iter().any(|s| {
        s.anchors
            .iter()
            .map(|a| a.id)
            .ne(first.anchors.iter().map(|a| a.id))
    });
    if ids_differ && req.anchor_inputs.contains(&AnchorInput::Embedding) {
        bail!(
            "the training scenarios have different anchors, which a model with per-anchor \
             embeddings cannot learn at once: give --anchor-inputs geometry"
        );
    }
    let names: Vec<String> = train_scenarios
        .iter()
        .map(|s| format!("`{}`", s.name))
        .collect();
    let from = match req.train.as_slice() {
        [one] => TrainFrom::Source(one.clone()),
        several => {
            let path = req.out.join("train_dataset.toml");
            training_dataset(several, req.train_seed, &req.config, &path)?;
            eprintln!(
                "training on {} (the rides in {})",
                names.join(", "),
                path.display()
            );
            TrainFrom::Dataset(path)
        }
    };
    let mut models = Vec::new();
    for &input in &req.anchor_inputs {
        let dir = req.out.join(format!("model_{input}"));
        eprintln!(
            "training aoi-fusionnet ({input} anchor input) on {}",
            names.join(", ")
        );
        let mut config = req.config.clone();
        config.aoi_fusionnet.anchor_input = input;
        // the same increments, and the uncertainty tc-rts+net weighs them by
        config.aoi_fusionnet.variance_head = true;
        train(&TrainRequest {
            net: MethodId::AoiFusionNet,
            from: from.clone(),
            seed: req.train_seed,
            config,
            out: dir.clone(),
            resume: false,
            stop_after_epochs: None,
        })?;
        models.push((dir.clone(), read_normalization(&dir)?));
    }
    // the test rides on the models' grid (every model trained on the same one)
    let mut test_config = req.config.clone();
    if let Some((_, norm)) = models.first() {
        test_config.grid.rate_hz = Some(1.0 / norm.dt_s);
    }
    let mut rows = Vec::new();
    for test in &req.tests {
        let scenario = load_scenario(test)?;
        let route = seen(
            train_scenarios
                .iter()
                .any(|t| scenario.path == t.path && scenario.drone == t.drone),
        );
        let layout = seen(
            train_scenarios
                .iter()
                .any(|t| scenario.anchors == t.anchors),
        );
        let refusals: Vec<Option<String>> =
            models.iter().map(|(_, n)| refusal(n, &scenario)).collect();
        let usable: Vec<PathBuf> = models
            .iter()
            .zip(&refusals)
            .filter(|(_, why)| why.is_none())
            .map(|((d, _), _)| d.clone())
            .collect();
        let mut per_seed = Vec::new();
        for &seed in &req.seeds {
            let out = req.out.join(format!("{}_seed{seed}", scenario.name));
            eprintln!("testing on `{}` seed {seed}", scenario.name);
            run(&RunRequest {
                source: test.clone(),
                seed,
                methods: MethodSelection::List(req.methods.clone()),
                config: test_config.clone(),
                out: out.clone(),
                report: false,
                command: "aoifusion generalize".into(),
                quiet: true,
                models: usable.clone(),
                label: None,
            })
            .with_context(|| format!("testing on `{}` seed {seed}", scenario.name))?;
            per_seed.push(crate::run::read_metrics(&out)?);
        }
        // each row with the reason it has no numbers, if it has none: the classical methods,
        // then per model the network alone and its displacements in tc-rts
        let mut names: Vec<(String, Option<String>)> = req
            .methods
            .iter()
            .map(|m| (m.name().to_string(), None))
            .collect();
        names.extend(models.iter().zip(&refusals).flat_map(|((d, _), why)| {
            [
                (model_row(MethodId::AoiFusionNet, d), why.clone()),
                (model_row(MethodId::TcRtsNet, d), why.clone()),
            ]
        }));
        for protocol in ["absolute", "window-relative"] {
            for (name, refused) in &names {
                let pick = |key: &str| -> Vec<f64> {
                    per_seed
                        .iter()
                        .filter_map(|m| {
                            m.iter()
                                .find(|r| r["method"] == *name && r["protocol"] == protocol)
                                .and_then(|r| r[key].as_f64())
                        })
                        .collect()
                };
                let (rmse, p95) = (pick("rmse_m"), pick("p95_m"));
                let mean = |v: &[f64]| {
                    if v.is_empty() {
                        f64::NAN
                    } else {
                        v.iter().sum::<f64>() / v.len() as f64
                    }
                };
                rows.push(GeneralizeRow {
                    scenario: scenario.name.clone(),
                    route,
                    layout,
                    method: name.clone(),
                    protocol: protocol.into(),
                    mean_rmse_m: mean(&rmse),
                    mean_p95_m: mean(&p95),
                    rmse_m: rmse,
                    refused: refused.clone(),
                });
            }
        }
    }
    let md = table(&names.join(", "), req, &rows);
    std::fs::write(req.out.join("generalize.md"), &md)?;
    std::fs::write(
        req.out.join("generalize.json"),
        serde_json::to_string_pretty(&rows)? + "\n",
    )?;
    Ok(md)
}

/// The row name of method `m` of a trained model in the runs' tables (see
/// [`crate::train::apply_saved`]).
fn model_row(m: MethodId, dir: &Path) -> String {
    let folder = dir.file_name().map(|n| n.to_string_lossy().into_owned());
    format!("{m}@{}", folder.unwrap_or_default())
}

/// The Markdown table: one block per test scenario and protocol.
fn table(train: &str, req: &GeneralizeRequest, rows: &[GeneralizeRow]) -> String {
    let seeds: Vec<String> = req.seeds.iter().map(|s| s.to_string()).collect();
    let mut md = format!(
        "### Generalization: trained on {train} (seed {}), tested on seeds {} (test segment; m)\n\n",
        req.train_seed,
        seeds.join(", ")
    );
    let mut last = (String::new(), String::new());
    for r in rows {
        if (r.scenario.clone(), r.protocol.clone()) != last {
            md += &format!(
                "\n#### `{}` ({} route, {} layout), protocol `{}`\n\n| method | RMSE per seed | mean RMSE | mean P95 |\n|---|---|---|---|\n",
                r.scenario, r.route, r.layout, r.protocol
            );
            last = (r.scenario.clone(), r.protocol.clone());
        }
        match &r.refused {
            Some(why) => md += &format!("| {} | {why} | - | - |\n", r.method),
            None => {
                let per: Vec<String> = r.rmse_m.iter().map(|v| format!("{v:.3}")).collect();
                md += &format!(
                    "| {} | {} | {:.3} | {:.3} |\n",
                    r.method,
                    per.join(" / "),
                    r.mean_rmse_m,
                    r.mean_p95_m
                );
            }
        }
    }
    md
}
