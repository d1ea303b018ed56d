//! `bench`: throughput of the classical estimators on a recording, and the time of a training
//! step or an inference pass of a network on synthetic inputs of its shapes.

use std::fmt::Write;
use std::time::Instant;

use anyhow::{bail, Result};
use aoifusion_eval::pipeline::{prepare, run_methods, Method};
use aoifusion_nn::bench::{aoi_config, infer_seconds, median, train_step_seconds, BenchShape};
use aoifusion_nn::bilstm::{BiLstmConfig, BiLstmPreset};

use crate::config::RunConfig;
use crate::method::MethodId;
use crate::source::Source;
use crate::sweep::classical_only;

/// What a network benchmark times.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NetBench {
    /// One training step (forward, loss, backward, AdamW).
    TrainStep,
    /// Inference on one batch.
    Infer,
}

/// The hidden size a network benchmark uses unless given: 128 for AoI-FusionNet, the
/// preset's for LC-Bi-LSTM.
pub fn default_hidden(net: MethodId, preset: BiLstmPreset) -> usize {
    match net {
        MethodId::LcBiLstm => BiLstmConfig::new(preset).hidden,
        _ => 128,
    }
}

/// Times a training step or inference pass of `net` (median of `repeat`, after two untimed
/// warm-up passes; with `parallel_halves`, AoI-FusionNet's training step as two halves on
/// forks of the network, [`aoifusion_nn::training::loss_and_gradients`]); returns the report.
pub fn bench_network(
    target: NetBench,
    net: MethodId,
    preset: BiLstmPreset,
    shape: &BenchShape,
    repeat: usize,
    parallel_halves: bool,
) -> Result<String> {
    if !net.is_learned() {
        bail!("--net `{net}` is not a network (aoi-fusionnet, aoi-fusionnet-dgan or lc-bilstm)");
    }
    if repeat == 0
        || shape.batch == 0
        || shape.window == 0
        || shape.anchors == 0
        || shape.hidden == 0
    {
        bail!("--repeat, --batch, --window, --anchors and --hidden must be at least 1");
    }
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let train = target == NetBench::TrainStep;
    let what = match (train, parallel_halves && net != MethodId::LcBiLstm) {
        (true, true) => "train-step (parallel halves)",
        (true, false) => "train-step",
        (false, _) => "infer",
    };
    let times = match net {
        MethodId::LcBiLstm => {
            let c = BiLstmConfig {
                hidden: shape.hidden,
                ..BiLstmConfig::new(preset)
            };
            let t = BiLstmConfig::train_config(0);
            if train {
                train_step_seconds(&c, &t, shape, 2, repeat)
            } else {
                infer_seconds(&c, shape, 2, repeat)
            }
        }
        _ => {
            let c = aoi_config(shape);
            let t = aoifusion_nn::training::TrainConfig {
                parallel_halves,
                ..Default::default()
            };
            if train {
                train_step_seconds(&c, &t, shape, 2, repeat)
            } else {
                infer_seconds(&c, shape, 2, repeat)
            }
        }
    };
    let m = median(&times);
    let (lo, hi) = times
        .iter()
        .fold((f64::INFINITY, 0.0f64), |(a, b), &t| (a.min(t), b.max(t)));
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{what} of {}: batch {} window {} anchors {} hidden {}, {threads} threads (RAYON_NUM_THREADS), {} runs",
        net.name(),
        shape.batch, shape.window, shape.anchors, shape.hidden, times.len()
    );
    let _ = writeln!(s, "median {m:.4} s (min {lo:.4}, max {hi:.4})");
    if target == NetBench::Infer {
        let _ = writeln!(s, "{:.1} windows/s", shape.batch as f64 / m);
    }
    let _ = writeln!(s, "{}", crate::memory::peak_resident_line());
    Ok(s)
}

/// Times each classical method on the source's recording (best of `repeat`); returns the
/// table.
pub fn bench_estimators(
    source: &Source,
    seed: u64,
    methods: &[MethodId],
    repeat: usize,
    cfg: &RunConfig,
) -> Result<String> {
    cfg.validate()?;
    let methods = classical_only(methods, "bench")?;
    if repeat == 0 {
        bail!("--repeat must be at least 1");
    }
    let loaded = source.load(seed, |_| {})?;
    let rec = &loaded.recording;
    let pcfg = cfg.pipeline(Some(rec));
    let t = Instant::now();
    let prep = prepare(rec, &pcfg)?;
    let prep_s = t.elapsed().as_secs_f64();
    let mut s = String::new();
    let _ = writeln!(
        s,
        "bench on {}: {} grid epochs at {} Hz, {} ranges, {} IMU samples; preprocessing {:.3} s",
        loaded.name,
        prep.grid.len(),
        pcfg.grid.rate_hz,
        rec.uwb.len(),
        rec.imu.len(),
        prep_s
    );
    let _ = writeln!(
        s,
        "{:<14} {:>10} {:>14} {:>14} {:>16} {:>12} {:>13}",
        "method", "best s", "epochs/s", "ranges/s", "IMU samples/s", "ms/epoch", "allocs/epoch"
    );
    for m in methods {
        if m == Method::UwbOnly {
            let _ = writeln!(
                s,
                "{:<14} runs inside the preprocessing above (its fixes feed lc-akf)",
                m.name()
            );
            continue;
        }
        let mut best = f64::INFINITY;
        let mut allocations = 0;
        for _ in 0..repeat {
            let (t, before) = (Instant::now(), aoifusion_nn::alloc::allocations());
            match run_methods(rec, &prep, &[m], &pcfg) {
                Ok(_) => {
                    best = best.min(t.elapsed().as_secs_f64());
                    allocations = aoifusion_nn::alloc::allocations() - before;
                }
                Err(e) => {
                    let _ = writeln!(s, "{:<14} skipped: {e}", m.name());
                    break;
                }
            }
        }
        if best.is_finite() {
            let per = |n: usize| n as f64 / best;
            let imu = if rec.imu.is_empty()
                || !matches!(m, Method::TcEskf | Method::TcRts | Method::LcAkf)
            {
                "-".to_string()
            } else {
                format!("{:.0}", per(rec.imu.len()))
            };
            let _ = writeln!(
                s,
                "{:<14} {:>10.4} {:>14.0} {:>14.0} {:>16} {:>12.4} {:>13.1}",
                m.name(),
                best,
                per(prep.grid.len()),
                per(rec.uwb.len()),
                imu,
                1e3 * best / prep.grid.len() as f64,
                allocations as f64 / prep.grid.len() as f64
            );
        }
    }
    let _ = writeln!(s, "{}", crate::memory::peak_resident_line());
    Ok(s)
}
