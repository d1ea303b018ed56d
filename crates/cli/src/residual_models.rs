//! `residual-models` (the residual generators against held-out real residuals) and
//! `augment-ablation` (AoI-FusionNet without augmentation and with each generator).

use std::io::Write;
use std::path::Path;

use anyhow::{bail, Context, Result};
use aoifusion_eval::fidelity::{compare, ecdf, Fidelity};
use aoifusion_eval::metrics::percentile;
use aoifusion_eval::pipeline::evaluate_all;
use aoifusion_eval::residuals::static_residuals;
use aoifusion_nn::residual::augment::training_residuals;
use aoifusion_nn::residual::context::{ResidualContext, ResidualSet};
use aoifusion_nn::residual::{GeneratorKind, ResidualGenerator};

use crate::commands::{learning_setup, write_table, LearningSetup};
use crate::learned::{augment_settings, generator_config, train_and_predict, training_data};
use crate::{EvalArgs, SourceArgs};

/// Share of each static file's samples (in file order) that trains the generators.
pub const STATIC_TRAIN_SHARE: f64 = 0.8;

/// Training and held-out residuals of the Hanyang static files: per file, the first 80 %
/// of its samples train and the rest is held out; the context is the condition (LOS or
/// NLOS) and the true range, at rest.
fn static_sets(dir: &Path) -> Result<(ResidualSet, ResidualSet, String)> {
    let (residuals, report) = static_residuals(dir).map_err(anyhow::Error::msg)?;
    eprintln!(
        "read {} static files ({} without samples, {} garbled rows skipped): {} residuals",
        report.files,
        report.empty_files.len(),
        report.garbled_rows.len(),
        residuals.len()
    );
    let groups = vec!["LOS".to_string(), "NLOS".to_string()];
    let (mut train, mut held) = (
        ResidualSet::new(groups.clone()),
        ResidualSet::new(groups.clone()),
    );
    // a file is a run of consecutive samples with the same condition and true range
    let mut start = 0;
    while start < residuals.len() {
        let (g, d) = (&residuals[start].group, residuals[start].distance_m);
        let mut end = start;
        while end < residuals.len() && residuals[end].group == *g && residuals[end].distance_m == d
        {
            end += 1;
        }
        let cut = start + ((end - start) as f64 * STATIC_TRAIN_SHARE).round() as usize;
        for (i, r) in residuals[start..end].iter().enumerate() {
            let ctx = ResidualContext {
                speed_mps: 0.0,
                accel_mps2: 0.0,
                group: groups.iter().position(|x| *x == r.group).unwrap_or(0),
                visible_share: 1.0,
                prev_aoi_steps: 1.0,
                range_m: r.distance_m,
            };
            let set = if start + i < cut {
                &mut train
            } else {
                &mut held
            };
            set.push(r.residual_m, ctx);
        }
        start = end;
    }
    Ok((train, held, format!("Hanyang static, {}", dir.display())))
}

/// Training residuals (the training parts, extra rides included) and held-out residuals (the
/// validation part) of a scenario or recording.
fn run_sets(
    source: &SourceArgs,
    seed: u64,
    eval: &EvalArgs,
) -> Result<(ResidualSet, ResidualSet, String)> {
    let LearningSetup {
        name, prep, extra, ..
    } = learning_setup(source, seed, eval)?;
    let data = training_data(&prep, &extra);
    let train = training_residuals(&data.train);
    let held = ResidualSet::from_grid(&prep.grid, prep.split.val.clone());
    Ok((train, held, name))
}

/// Trains each generator, samples it on the held-out contexts and compares: writes
/// `fidelity.md`, `fidelity.json`, `residual_samples.csv` and the two figures into `out`.
pub fn residual_models(
    source: &SourceArgs,
    static_dir: Option<&Path>,
    seed: u64,
    generators: &[String],
    eval: &EvalArgs,
    out: &Path,
) -> Result<()> {
    let kinds = generators
        .iter()
        .map(|n| {
            GeneratorKind::parse(n.trim()).with_context(|| {
                format!("unknown generator `{n}` (diffusion, wgan-gp or crms-gan)")
            })
        })
        .collect::<Result<Vec<_>>>()?;
    if kinds.is_empty() {
        bail!("--generators names no generator");
    }
    let configs = kinds
        .iter()
        .map(|&k| generator_config(k, eval, seed))
        .collect::<Result<Vec<_>>>()?;
    let (train, held, label) = match static_dir {
        Some(dir) => static_sets(dir)?,
        None => run_sets(source, seed, eval)?,
    };
    if train.len() < 2 || held.is_empty() {
        bail!(
            "{label}: {} training and {} held-out residuals; need at least 2 and 1",
            train.len(),
            held.len()
        );
    }
    eprintln!(
        "{label}: {} training residuals, {} held out",
        train.len(),
        held.len()
    );
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let real = &held.residual_m;
    let mut rows: Vec<(Fidelity, f64)> = Vec::new();
    let mut samples: Vec<Vec<f64>> = Vec::new();
    for cfg in &configs {
        let g = ResidualGenerator::fit(&train, cfg, true)?;
        let fake = g.sample(&held.context, seed ^ 0x5A3D);
        rows.push((compare(cfg.kind.name(), real, &fake), g.fit_seconds));
        samples.push(fake);
    }
    let md = write_tables(out, &label, &train, &rows)?;
    write_samples(out, &held, &kinds, &samples)?;
    write_figures(out, &label, real, &kinds, &samples, &rows)?;
    print!("{md}");
    Ok(())
}

/// Writes `fidelity.md` and `fidelity.json`; returns the markdown table.
fn write_tables(
    out: &Path,
    label: &str,
    train: &ResidualSet,
    rows: &[(Fidelity, f64)],
) -> Result<String> {
    let r = rows[0].0.real;
    let mut md = format!(
        "### Residual generators against held-out real residuals ({label})\n\n{} training residuals, {} held out; real mean {:.3}, median {:.3}, P95 {:.3}, P99 {:.3} m.\n\n| generator | abs dev mean | abs dev median | abs dev P95 | abs dev P99 | KS | training s |\n|---|---|---|---|---|---|---|\n",
        train.len(),
        rows[0].0.n_real,
        r.mean_m,
        r.median_m,
        r.p95_m,
        r.p99_m
    );
    for (f, secs) in rows {
        let d = f.abs_dev_m;
        md.push_str(&format!(
            "| {} | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} | {secs:.1} |\n",
            f.generator, d[0], d[1], d[2], d[3], f.ks
        ));
    }
    std::fs::write(out.join("fidelity.md"), &md)?;
    let json: Vec<_> = rows
        .iter()
        .map(|(f, s)| serde_json::json!({ "fidelity": f, "training_s": s }))
        .collect();
    std::fs::write(
        out.join("fidelity.json"),
        serde_json::to_string_pretty(&serde_json::json!({ "source": label, "rows": json }))? + "\n",
    )?;
    Ok(md)
}

/// One row per held-out point: its group and range, the real residual and each sample.
fn write_samples(
    out: &Path,
    held: &ResidualSet,
    kinds: &[GeneratorKind],
    samples: &[Vec<f64>],
) -> Result<()> {
    let path = out.join("residual_samples.csv");
    let mut w = std::io::BufWriter::new(
        std::fs::File::create(&path).with_context(|| format!("cannot write {}", path.display()))?,
    );
    let names: Vec<&str> = kinds.iter().map(|k| k.name()).collect();
    writeln!(w, "group,range_m,speed_mps,real_m,{}", names.join(","))?;
    for (i, c) in held.context.iter().enumerate() {
        let fakes: Vec<String> = samples.iter().map(|s| s[i].to_string()).collect();
        writeln!(
            w,
            "{},{},{},{},{}",
            held.groups.get(c.group).map_or("?", |s| s.as_str()),
            c.range_m,
            c.speed_mps,
            held.residual_m[i],
            fakes.join(",")
        )?;
    }
    Ok(())
}

fn write_figures(
    out: &Path,
    label: &str,
    real: &[f64],
    kinds: &[GeneratorKind],
    samples: &[Vec<f64>],
    rows: &[(Fidelity, f64)],
) -> Result<()> {
    let mut sorted = real.to_vec();
    sorted.sort_by(f64::total_cmp);
    let (lo, hi) = (percentile(&sorted, 0.5), percentile(&sorted, 99.5));
    let mut curves = vec![("real".to_string(), ecdf(real, lo, hi, 200))];
    for (kind, s) in kinds.iter().zip(samples) {
        curves.push((kind.name().to_string(), ecdf(s, lo, hi, 200)));
    }
    let figs = [
        aoifusion_report::residuals::cdf_figure(label, curves),
        aoifusion_report::residuals::deviation_figure(
            label,
            rows.iter()
                .map(|(f, _)| (f.generator.clone(), f.abs_dev_m))
                .collect(),
        ),
    ];
    for f in &figs {
        aoifusion_report::figures::render(f, out)?;
    }
    Ok(())
}

/// Trains AoI-FusionNet without augmentation and with each generator on the same data and
/// seed; writes `augment_ablation.md` / `.json` and one folder per variant into `out`.
pub fn augment_ablation(source: &SourceArgs, seed: u64, eval: &EvalArgs, out: &Path) -> Result<()> {
    let LearningSetup {
        rec,
        name,
        cfg,
        tcfg,
        prep,
        extra,
    } = learning_setup(source, seed, eval)?;
    let base = crate::learned::aoi_config(rec.anchors.len(), eval);
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let mut md = format!("### Augmentation ablation on {name} (test segment; m)\n\n| augmentation | protocol | RMSE | MAE | P50 | P95 | P99 | generator s | training s |\n|---|---|---|---|---|---|---|---|---|\n");
    let mut all = Vec::new();
    let variants = std::iter::once("none").chain(GeneratorKind::ALL.iter().map(|k| k.name()));
    for variant in variants {
        eprintln!("augmentation {variant}");
        let augment = augment_settings(Some(variant), None, eval, seed)?;
        let dir = out.join(variant);
        std::fs::create_dir_all(&dir)?;
        let (est, trained) = train_and_predict(
            &prep,
            &extra,
            &tcfg,
            base,
            crate::learned::AOI_FUSIONNET,
            &dir,
            true,
            augment.as_ref(),
        )?;
        let info = |k: &str| {
            est.info
                .iter()
                .find(|(n, _)| n == k)
                .map_or(String::from("-"), |(_, v)| v.clone())
        };
        let gen_s = info("generator_fit_s");
        let train_s = trained.log.last().map_or(0.0, |l| l.elapsed_s);
        for (row, _) in evaluate_all(&prep, std::slice::from_ref(&est), &cfg) {
            md.push_str(&format!(
                "| {variant} | {} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {gen_s} | {train_s:.1} |\n",
                row.protocol, row.rmse_m, row.mae_m, row.p50_m, row.p95_m, row.p99_m
            ));
            all.push(serde_json::json!({ "augmentation": variant, "row": row, "generator_fit_s": gen_s, "training_s": train_s, "best_epoch": trained.best_epoch }));
        }
    }
    write_table(out, "augment_ablation", &md, &all)
}
