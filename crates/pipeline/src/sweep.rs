//! `sweep`: the classical methods over many seeds of a scenario, each seed's rows with mean
//! and spread (used for the simulator's calibration).

use std::fmt::Write;

use anyhow::{bail, Context, Result};
use aoifusion_eval::pipeline::{evaluate_all, prepare, run_methods, Method};
use aoifusion_eval::protocol::MetricsRow;
use aoifusion_eval::Reference;
use serde::Serialize;

use crate::config::RunConfig;
use crate::method::MethodId;
use crate::source::{load_scenario, Source};

/// One row of the sweep.
#[derive(Debug, Clone, Serialize)]
pub struct SweepRow {
    /// The seed.
    pub seed: u64,
    /// Share of grid steps with fewer than four anchors ranged.
    pub share_steps_below_4_anchors: f64,
    /// The metrics.
    #[serde(flatten)]
    pub row: MetricsRow,
}

/// Parses `A..B` (B excluded) or `a,b,c`.
pub fn parse_seeds(text: &str) -> Result<Vec<u64>> {
    if let Some((a, b)) = text.split_once("..") {
        let (a, b): (u64, u64) = (
            a.trim().parse().context("bad --seeds start")?,
            b.trim().parse().context("bad --seeds end")?,
        );
        if b <= a {
            bail!("--seeds {text}: the end must be greater than the start");
        }
        return Ok((a..b).collect());
    }
    text.split(',')
        .map(|s| {
            s.trim()
                .parse::<u64>()
                .with_context(|| format!("bad seed `{s}` in --seeds"))
        })
        .collect()
}

/// The classical estimators behind `methods`; a learned one is refused.
pub fn classical_only(methods: &[MethodId], command: &str) -> Result<Vec<Method>> {
    methods
        .iter()
        .map(|m| {
            m.classical()
                .with_context(|| format!("`{command}` runs the classical methods only, not `{m}`"))
        })
        .collect()
}

/// Runs the methods on every seed; returns the rows of `protocol`, with a progress bar.
pub fn sweep(
    scenario: &Source,
    seeds: &[u64],
    methods: &[MethodId],
    protocol: aoifusion_eval::protocol::ProtocolName,
    cfg: &RunConfig,
) -> Result<Vec<SweepRow>> {
    cfg.validate()?;
    let scenario = load_scenario(scenario)?;
    let methods = classical_only(methods, "sweep")?;
    let pcfg = cfg.pipeline(None);
    let bar = indicatif::ProgressBar::new(seeds.len() as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{bar:30} {pos}/{len} seeds, {elapsed} elapsed, eta {eta}",
        )
        .expect("valid template"),
    );
    let mut rows = Vec::new();
    for &seed in seeds {
        let rec = aoifusion_sim::simulate(&scenario, seed)?;
        let prep = prepare(&rec, &pcfg)?;
        let estimates = run_methods(&rec, &prep, &methods, &pcfg)?;
        let visible = prep.grid.visible_count();
        let below = visible.iter().filter(|&&v| v < 4).count() as f64 / visible.len() as f64;
        let reference = Reference::of(&rec, &prep.grid)
            .with_context(|| format!("seed {seed}: the simulation wrote no reference"))?;
        for (row, _) in evaluate_all(&prep, &reference, &estimates, &pcfg)
            .into_iter()
            .filter(|(r, _)| r.protocol == protocol.name())
        {
            rows.push(SweepRow {
                seed,
                share_steps_below_4_anchors: below,
                row,
            });
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    Ok(rows)
}

/// The sweep as a text table: every row, then mean and spread per method.
pub fn sweep_table(
    scenario: &str,
    protocol: &str,
    seeds: &[u64],
    methods: &[MethodId],
    rows: &[SweepRow],
) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "scenario `{scenario}`, protocol `{protocol}`, seeds {seeds:?}"
    );
    let _ = writeln!(
        s,
        "{:<10} {:>5} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7} {:>8} {:>6}",
        "method",
        "seed",
        "RMSE",
        "MAE",
        "P50",
        "P95",
        "P99",
        "RMSE x",
        "RMSE y",
        "RMSE z",
        "coverage",
        "<4 anc"
    );
    for r in rows {
        let m = &r.row;
        let _ = writeln!(s, "{:<10} {:>5} {:>7.3} {:>7.3} {:>7.3} {:>7.3} {:>7.3} {:>7.3} {:>7.3} {:>7.3} {:>8.3} {:>6.3}", m.method, r.seed, m.rmse_m, m.mae_m, m.p50_m, m.p95_m, m.p99_m, m.rmse_x_m, m.rmse_y_m, m.rmse_z_m, m.coverage, r.share_steps_below_4_anchors);
    }
    for m in methods {
        let sel: Vec<&SweepRow> = rows.iter().filter(|r| r.row.method == m.name()).collect();
        let stat = |f: &dyn Fn(&SweepRow) -> f64| {
            let v: Vec<f64> = sel.iter().map(|r| f(r)).collect();
            let mean = v.iter().sum::<f64>() / v.len() as f64;
            let sd = (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>()
                / (v.len().max(2) - 1) as f64)
                .sqrt();
            format!("{mean:.3} ± {sd:.3}")
        };
        let _ = writeln!(
            s,
            "{:<10} mean ± sd: RMSE {}  P95 {}  RMSE x {}  y {}  z {}  coverage {}  <4 anchors {}",
            m.name(),
            stat(&|r| r.row.rmse_m),
            stat(&|r| r.row.p95_m),
            stat(&|r| r.row.rmse_x_m),
            stat(&|r| r.row.rmse_y_m),
            stat(&|r| r.row.rmse_z_m),
            stat(&|r| r.row.coverage),
            stat(&|r| r.share_steps_below_4_anchors)
        );
    }
    s
}
