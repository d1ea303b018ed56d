//! `residual-models`: the residual generators trained on training residuals and compared with
//! held-out real residuals (table, samples and two figures).

use std::io::Write;
use std::path::Path;

use anyhow::{bail, Context, Result};
use aoifusion_eval::fidelity::{compare, ecdf, Fidelity};
use aoifusion_eval::metrics::percentile;
use aoifusion_eval::residuals::static_residuals;
use aoifusion_nn::residual::augment::training_residuals;
use aoifusion_nn::residual::context::{ResidualContext, ResidualSet};
use aoifusion_nn::residual::{GeneratorKind, ResidualGenerator};

use crate::config::RunConfig;
use crate::learned::{generator_config, training_data};
use crate::setup::{learning_setup, LearningSetup};
use crate::source::Source;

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
    source: &Source,
    seed: u64,
    cfg: &RunConfig,
) -> Result<(ResidualSet, ResidualSet, String)> {
    let LearningSetup {
        name, main, extra, ..
    } = learning_setup(source, seed, cfg)?;
    let data = training_data(&main, &extra);
    let train = training_residuals(&data.train);
    let held = ResidualSet::from_grid(
        &main.prep.grid,
        &main.reference,
        main.prep.split.val.clone(),
    );
    Ok((train, held, name))
}

/// Trains each generator, samples it on the held-out contexts and compares: writes
/// `fidelity.md`, `fidelity.json`, `residual_samples.csv` and the two figures into `out`.
/// Returns the table.
pub fn residual_models(
    source: &Source,
    static_dir: Option<&Path>,
    seed: u64,
    kinds: &[GeneratorKind],
    cfg: &RunConfig,
    out: &Path,
) -> Result<String> {
    cfg.validate()?;
    if kinds.is_empty() {
        bail!("--generators names no generator");
    }
    let configs: Vec<_> = kinds
        .iter()
        .map(|&k| generator_config(k, cfg, seed))
        .collect();
    let (train, held, label) = match static_dir {
        Some(dir) => static_sets(dir)?,
        None => run_sets(source, seed, cfg)?,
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
    write_samples(out, &held, kinds, &samples)?;
    write_figures(out, &label, real, kinds, &samples, &rows)?;
    Ok(md)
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
