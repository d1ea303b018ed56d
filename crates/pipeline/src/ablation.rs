//! `ablation` (the attention gate, the AoI decay and our additions switched off one at a time)
//! and `augment-ablation` (AoI-FusionNet without residual augmentation and with each
//! generator): the same data and seed for every variant, one model folder each, and a table.
//! `ablation --dataset` trains the variants on a dataset and tests them on its `[[test]]`
//! entries.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use aoifusion_estimate::Estimate;
use aoifusion_eval::pipeline::evaluate_all;
use aoifusion_eval::protocol::MetricsRow;
use aoifusion_nn::model::{AoiWeighting, ModelConfig};
use aoifusion_nn::residual::GeneratorKind;
use aoifusion_nn::training::{TrainConfig, Trained};

use crate::config::{Augmentation, RunConfig};
use crate::dataset::Dataset;
use crate::learned::{aoi_config, augment_settings, train_and_predict, AugmentSettings};
use crate::method::MethodId;
use crate::run_dataset::{require_tests, rows_table, test_entries, TestEntries};
use crate::setup::{learning_setup, LearningSetup};
use crate::source::Source;
use crate::train::{train, TrainFrom, TrainRequest};

/// One row of the ablation: which parts of the model are on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AblationVariant {
    /// Its name (`att-aoi`, ...).
    pub label: &'static str,
    /// The attention gate.
    pub gate: bool,
    /// The AoI decay.
    pub aoi: bool,
    /// How AoI weights the anchors.
    pub weighting: AoiWeighting,
    /// The held range-rate input.
    pub rate: bool,
    /// Context steps before each window.
    pub context_steps: usize,
}

impl AblationVariant {
    /// `base` with this variant's switches.
    pub fn config(&self, base: &RunConfig) -> RunConfig {
        let mut c = base.clone();
        let a = &mut c.aoi_fusionnet;
        a.attention_gate = self.gate;
        a.aoi_decay = self.aoi;
        a.aoi_weighting = self.weighting;
        a.range_rate = self.rate;
        a.context_steps = self.context_steps;
        c
    }
}

/// The ablation's variants: ATT x AoI, the literal weighting, and our two additions left out
/// one at a time where the configuration has them on (range rate, context steps).
pub fn ablation_variants(rate: bool, context_steps: usize) -> Vec<AblationVariant> {
    use AoiWeighting::{Held, Literal};
    let v = |label, gate, aoi, weighting, rate, context_steps| AblationVariant {
        label,
        gate,
        aoi,
        weighting,
        rate,
        context_steps,
    };
    let c = context_steps;
    let mut out = vec![
        v("att-aoi", true, true, Held, rate, c),
        v("att-noaoi", true, false, Held, rate, c),
        v("noatt-aoi", false, true, Held, rate, c),
        v("noatt-noaoi", false, false, Held, rate, c),
        v("att-aoi-literal", true, true, Literal, rate, c),
    ];
    if rate {
        out.push(v("att-aoi-norate", true, true, Held, false, c));
    }
    if c > 0 {
        out.push(v("att-aoi-nocontext", true, true, Held, rate, 0));
    }
    out
}

/// One trained variant of a table: its folder name, model, training settings and
/// augmentation.
struct Trial {
    label: String,
    model: ModelConfig,
    tcfg: TrainConfig,
    augment: Option<AugmentSettings>,
}

/// What a row writer gets: the trial, one evaluated row, the estimate and the trained model.
type RowWriter<'a> =
    dyn Fn(&Trial, &MetricsRow, &Estimate, &Trained) -> (String, serde_json::Value) + 'a;

/// Trains every trial on the same data (one folder each under `out`), evaluates it on the
/// test segment and writes `out/STEM.md` (the `header` and one line per row) and
/// `out/STEM.json`; returns the table.
fn run_trials(
    setup: &LearningSetup,
    out: &Path,
    stem: &str,
    header: String,
    trials: Vec<Trial>,
    row: &RowWriter,
) -> Result<String> {
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let reference = reference_of(&setup.main);
    let (mut md, mut all) = (header, Vec::new());
    for trial in trials {
        eprintln!("variant {}", trial.label);
        let dir = out.join(&trial.label);
        std::fs::create_dir_all(&dir)?;
        let (est, trained) = train_and_predict(
            &setup.main,
            &setup.extra,
            &trial.tcfg,
            trial.model,
            MethodId::AoiFusionNet.name(),
            &dir,
            true,
            trial.augment.as_ref(),
        )?;
        for (r, _) in evaluate_all(
            &setup.main.prep,
            &reference,
            std::slice::from_ref(&est),
            &setup.pcfg,
        ) {
            let (line, json) = row(&trial, &r, &est, &trained);
            md.push_str(&line);
            all.push(json);
        }
    }
    write_table(out, stem, &md, &all)?;
    Ok(md)
}

/// The evaluation reference of a training recording (no dataset scoring hint: the
/// ablations score the test segment only).
fn reference_of(l: &crate::learned::Labeled) -> aoifusion_eval::Reference {
    aoifusion_eval::Reference {
        on_grid: l.reference.clone(),
        samples: Vec::new(),
        scoring: None,
    }
}

/// The variants of `cfg` named in `only` (all when empty); an unknown name is an error that
/// lists the known ones.
fn selected_variants(cfg: &RunConfig, only: &[String]) -> Result<Vec<AblationVariant>> {
    let a = &cfg.aoi_fusionnet;
    let mut variants = ablation_variants(a.range_rate, a.context_steps);
    if let Some(unknown) = only
        .iter()
        .find(|name| !variants.iter().any(|v| v.label == name.as_str()))
    {
        let known: Vec<&str> = variants.iter().map(|v| v.label).collect();
        bail!(
            "unknown ablation variant `{unknown}` (with these settings: {})",
            known.join(", ")
        );
    }
    if !only.is_empty() {
        variants.retain(|v| only.iter().any(|name| name == v.label));
    }
    Ok(variants)
}

/// `ablation`: trains the variants named in `only` (all when empty); returns the table.
pub fn ablation(
    source: &Source,
    seed: u64,
    cfg: &RunConfig,
    out: &Path,
    only: &[String],
) -> Result<String> {
    cfg.validate()?;
    let variants = selected_variants(cfg, only)?;
    let setup = learning_setup(source, seed, cfg)?;
    let trials = variants
        .iter()
        .map(|v| Trial {
            label: v.label.to_string(),
            model: aoi_config(setup.rec.anchors.len(), &v.config(cfg)),
            tcfg: TrainConfig {
                context_steps: v.context_steps,
                ..setup.tcfg
            },
            augment: None,
        })
        .collect();
    let header = format!("### Ablation on {} (test segment; m)\n\n| ATT | AoI | weighting | range rate | context steps | protocol | RMSE | MAE | P95 | P99 |\n|---|---|---|---|---|---|---|---|---|---|\n", setup.name);
    let row = |t: &Trial, row: &MetricsRow, _: &Estimate, _: &Trained| {
        let m = &t.model;
        let mark = |b: bool| if b { "yes" } else { "no" };
        let line = format!(
            "| {} | {} | {:?} | {} | {} | {} | {:.3} | {:.3} | {:.3} | {:.3} |\n",
            mark(m.use_gate),
            mark(m.use_aoi_decay),
            m.aoi_weighting,
            mark(m.use_range_rate),
            t.tcfg.context_steps,
            row.protocol,
            row.rmse_m,
            row.mae_m,
            row.p95_m,
            row.p99_m
        );
        let json = serde_json::json!({ "variant": t.label, "att": m.use_gate, "aoi": m.use_aoi_decay, "weighting": format!("{:?}", m.aoi_weighting), "range_rate": m.use_range_rate, "context_steps": t.tcfg.context_steps, "row": row });
        (line, json)
    };
    run_trials(&setup, out, "ablation", header, trials, &row)
}

/// What `ablation --dataset` does.
#[derive(Debug, Clone)]
pub struct DatasetAblationRequest {
    /// The dataset description: `[[train]]` / `[[validate]]` train every variant, each
    /// `[[test]]` entry evaluates them.
    pub dataset: PathBuf,
    /// Seed of the trainings.
    pub seed: u64,
    /// The settings the variants switch parts of.
    pub config: RunConfig,
    /// Output folder: one model folder per variant, `test<i>/` per test entry,
    /// ablation.md / ablation.json.
    pub out: PathBuf,
    /// The variants to train (all when empty).
    pub only: Vec<String>,
    /// The command line, for provenance.
    pub command: String,
}

/// `ablation --dataset`: every variant trained on the dataset (one model folder each, as
/// `train --dataset` makes it), then each `[[test]]` entry run with `uwb-only` and every
/// variant's model (`aoi-fusionnet@<variant>` rows); returns the table.
pub fn ablation_dataset(req: &DatasetAblationRequest) -> Result<String> {
    req.config.validate()?;
    let variants = selected_variants(&req.config, &req.only)?;
    let dataset = Dataset::from_path(&req.dataset)?;
    require_tests(&dataset, &req.dataset)?;
    let mut models = Vec::new();
    for v in &variants {
        eprintln!("variant {}", v.label);
        let dir = req.out.join(v.label);
        train(&TrainRequest {
            net: MethodId::AoiFusionNet,
            from: TrainFrom::Dataset(req.dataset.clone()),
            seed: req.seed,
            config: v.config(&req.config),
            out: dir.clone(),
            resume: false,
            stop_after_epochs: None,
        })?;
        models.push(dir);
    }
    let rows = test_entries(&TestEntries {
        dataset: &dataset,
        path: &req.dataset,
        models: &models,
        classical: &[MethodId::UwbOnly],
        config: &req.config,
        out: &req.out,
        report: false,
        command: &req.command,
    })?;
    let md = rows_table(
        &format!("Ablation trained on {}", req.dataset.display()),
        &rows,
    );
    write_table(&req.out, "ablation", &md, &rows)?;
    Ok(md)
}

/// `augment-ablation`: AoI-FusionNet without augmentation and with each generator on the
/// same data and seed; returns the table.
pub fn augment_ablation(source: &Source, seed: u64, cfg: &RunConfig, out: &Path) -> Result<String> {
    cfg.validate()?;
    let setup = learning_setup(source, seed, cfg)?;
    let base = aoi_config(setup.rec.anchors.len(), cfg);
    let choices = std::iter::once(Augmentation::None)
        .chain(GeneratorKind::ALL.into_iter().map(Augmentation::Generator));
    let trials = choices
        .map(|choice| Trial {
            label: choice.to_string(),
            model: base,
            tcfg: setup.tcfg,
            augment: augment_settings(choice, None, cfg, seed),
        })
        .collect();
    let header = format!("### Augmentation ablation on {} (test segment; m)\n\n| augmentation | protocol | RMSE | MAE | P50 | P95 | P99 | generator s | training s |\n|---|---|---|---|---|---|---|---|---|\n", setup.name);
    let row = |t: &Trial, row: &MetricsRow, est: &Estimate, trained: &Trained| {
        let gen_s = est
            .info
            .augment
            .as_ref()
            .map_or(String::from("-"), |a| format!("{:.1}", a.generator_fit_s));
        let train_s = trained.log.last().map_or(0.0, |l| l.elapsed_s);
        let line = format!(
            "| {} | {} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {gen_s} | {train_s:.1} |\n",
            t.label, row.protocol, row.rmse_m, row.mae_m, row.p50_m, row.p95_m, row.p99_m
        );
        let json = serde_json::json!({ "augmentation": t.label, "row": row, "generator_fit_s": gen_s, "training_s": train_s, "best_epoch": trained.best_epoch });
        (line, json)
    };
    run_trials(&setup, out, "augment_ablation", header, trials, &row)
}

/// Writes `out/STEM.md` (the table `md`) and `out/STEM.json` (its `rows`).
pub fn write_table<R: serde::Serialize>(
    out: &Path,
    stem: &str,
    md: &str,
    rows: &[R],
) -> Result<()> {
    std::fs::write(out.join(format!("{stem}.md")), md)?;
    std::fs::write(
        out.join(format!("{stem}.json")),
        serde_json::to_string_pretty(rows)? + "\n",
    )?;
    Ok(())
}
