//! Training: AdamW, the composite Huber loss, linear warm-up then cosine decay, early stopping
//! on the validation endpoint error, the best checkpoint with its config, normalization and
//! per-epoch log.

use std::io::Write;
use std::path::Path;
use std::time::Instant;

use aoifusion_preprocess::{SequenceSplit, TimeGrid};
use burn::optim::{AdamWConfig, GradientsParams};
use burn::prelude::*;
use burn::store::ModuleRecord;
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::data::{make_batch, window_starts, Batch, Normalization};
use crate::model::{AoiFusionNet, ModelConfig};
use crate::NnError;

/// Training settings (defaults from the paper where it gives them).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TrainConfig {
    /// Window length T, steps (default 200).
    pub window: usize,
    /// Stride between training windows, steps (default 10).
    pub stride: usize,
    /// Batch size (default 64).
    pub batch: usize,
    /// Most epochs (default 200).
    pub max_epochs: usize,
    /// Early-stopping patience on the validation endpoint error, epochs (default 20).
    pub patience: usize,
    /// Peak learning rate (default 3e-4).
    pub lr: f64,
    /// AdamW weight decay (default 1e-4).
    pub weight_decay: f32,
    /// Linear warm-up, epochs (default 5); then cosine decay to 10 % at `max_epochs`.
    pub warmup_epochs: usize,
    /// Huber deltas: increments, cumulative positions, endpoint, m (default 0.05, 1.0, 1.0).
    pub huber_delta_m: [f64; 3],
    /// Weights of the cumulative and endpoint terms (default 0.1, 0.1).
    pub loss_weights: [f64; 2],
    /// Seed of initialization and shuffling.
    pub seed: u64,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            window: 200,
            stride: 10,
            batch: 64,
            max_epochs: 200,
            patience: 20,
            lr: 3e-4,
            weight_decay: 1e-4,
            warmup_epochs: 5,
            huber_delta_m: [0.05, 1.0, 1.0],
            loss_weights: [0.1, 0.1],
            seed: 0,
        }
    }
}

/// One row of training_log.csv.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpochLog {
    /// Epoch (1-based).
    pub epoch: usize,
    /// Mean training loss.
    pub train_loss: f64,
    /// Validation loss (same composite loss).
    pub val_loss: f64,
    /// Mean validation endpoint error, m.
    pub val_endpoint_m: f64,
    /// Learning rate used.
    pub lr: f64,
    /// Seconds since the start.
    pub elapsed_s: f64,
}

/// A trained model with everything needed to apply it.
pub struct Trained {
    /// The best model (inference device).
    pub model: AoiFusionNet,
    /// Its config.
    pub model_config: ModelConfig,
    /// The normalization it was trained with.
    pub normalization: Normalization,
    /// The training settings.
    pub train_config: TrainConfig,
    /// Per-epoch log.
    pub log: Vec<EpochLog>,
    /// Epoch of the best validation endpoint error.
    pub best_epoch: usize,
}

/// Huber loss, elementwise: 0.5 e^2 for |e| <= delta, delta (|e| - delta / 2) beyond.
pub fn huber<const D: usize>(e: Tensor<D>, delta: f64) -> Tensor<D> {
    let a = e.abs();
    let quad = a.clone().clamp_max(delta);
    quad.clone() * quad.clone() * 0.5 + (a - quad) * delta
}

/// The composite loss: increments, cumulative positions, Euclidean endpoint error.
pub fn composite_loss(dp: Tensor<3>, target: Tensor<3>, cfg: &TrainConfig) -> Tensor<1> {
    let [b, t, _] = dp.dims();
    let inc = huber(dp.clone() - target.clone(), cfg.huber_delta_m[0]).mean();
    let cum_err = dp.cumsum(1) - target.cumsum(1); // [B, T, 3]
    let cum = huber(cum_err.clone(), cfg.huber_delta_m[1]).mean();
    let end = cum_err.narrow(1, t - 1, 1).reshape([b, 3]);
    let end_norm = (end.clone() * end).sum_dim(1).sqrt(); // [B, 1]
    let tail = huber(end_norm, cfg.huber_delta_m[2]).mean();
    inc + cum * cfg.loss_weights[0] + tail * cfg.loss_weights[1]
}

fn forward_batch(model: &AoiFusionNet, b: Batch) -> (Tensor<3>, Tensor<3>) {
    let out = model.forward(b.imu, b.range, b.aoi, b.mask, b.avail);
    (out.dp, b.target)
}

/// Learning rate of an epoch (0-based): linear warm-up, then cosine decay to 10 %.
pub fn learning_rate(cfg: &TrainConfig, epoch: usize) -> f64 {
    if epoch < cfg.warmup_epochs {
        return cfg.lr * (epoch + 1) as f64 / cfg.warmup_epochs as f64;
    }
    let span = (cfg.max_epochs.saturating_sub(cfg.warmup_epochs)).max(1) as f64;
    let x = ((epoch - cfg.warmup_epochs) as f64 / span).min(1.0);
    cfg.lr * (0.1 + 0.9 * 0.5 * (1.0 + (std::f64::consts::PI * x).cos()))
}

/// Validation loss and mean endpoint error over `starts`.
fn validate(
    model: &AoiFusionNet,
    grid: &TimeGrid,
    norm: &Normalization,
    starts: &[usize],
    cfg: &TrainConfig,
    device: &Device,
) -> (f64, f64) {
    let (mut loss, mut end, mut n) = (0.0, 0.0, 0.0);
    for chunk in starts.chunks(cfg.batch) {
        let batch = make_batch(grid, norm, chunk, cfg.window, device);
        let (dp, target) = forward_batch(model, batch);
        let [b, _, _] = dp.dims();
        loss +=
            composite_loss(dp.clone(), target.clone(), cfg).into_scalar::<f32>() as f64 * b as f64;
        let e = (dp.sum_dim(1) - target.sum_dim(1)).reshape([b, 3]);
        let norms = (e.clone() * e).sum_dim(1).sqrt();
        end += norms.sum().into_scalar::<f32>() as f64;
        n += b as f64;
    }
    (loss / n.max(1.0), end / n.max(1.0))
}

/// Trains on the training part of `grid` and selects on its validation part.
pub fn train(
    grid: &TimeGrid,
    split: &SequenceSplit,
    model_config: Option<ModelConfig>,
    cfg: &TrainConfig,
    progress: bool,
) -> Result<Trained, NnError> {
    let norm = Normalization::fit(grid, split.train.clone())?;
    let train_starts = window_starts(grid, split.train.clone(), cfg.window, cfg.stride);
    let mut val_starts =
        window_starts(grid, split.val.clone(), cfg.window, (cfg.window / 4).max(1));
    if train_starts.is_empty() {
        return Err(NnError::Input(format!(
            "the training part ({} steps) holds no window of {} steps with a reference",
            split.train.len(),
            cfg.window
        )));
    }
    if val_starts.is_empty() {
        // a validation part shorter than a window: validate on its end-aligned window
        if split.val.end > cfg.window
            && (split.val.end - cfg.window - 1..split.val.end).all(|k| grid.truth_m[k].is_some())
        {
            val_starts.push(split.val.end - cfg.window - 1);
        } else {
            return Err(NnError::Input(
                "the validation part holds no window with a reference".into(),
            ));
        }
    }
    let mcfg = model_config.unwrap_or_else(|| {
        ModelConfig::new(grid.anchor_ids.len(), norm.step_scale_m, norm.q_prior)
    });
    let mcfg = ModelConfig {
        anchors: grid.anchor_ids.len(),
        step_scale_m: norm.step_scale_m,
        q_prior: norm.q_prior,
        ..mcfg
    };
    let device = Device::default().autodiff();
    device.seed(cfg.seed);
    let inner = device.clone().inner();
    let mut model = mcfg.init(&device);
    let mut optim = AdamWConfig::new()
        .with_weight_decay(cfg.weight_decay)
        .init();
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let mut log = Vec::new();
    let mut best: Option<(f64, AoiFusionNet, usize)> = None;
    let start = Instant::now();
    let bar = if progress {
        indicatif::ProgressBar::new(cfg.max_epochs as u64)
    } else {
        indicatif::ProgressBar::hidden()
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "training {bar:30} epoch {pos}/{len} {msg} ({elapsed}, eta {eta})",
        )
        .expect("valid template"),
    );
    for epoch in 0..cfg.max_epochs {
        let lr = learning_rate(cfg, epoch);
        let mut order = train_starts.clone();
        order.shuffle(&mut rng);
        let (mut sum, mut n) = (0.0, 0.0);
        for chunk in order.chunks(cfg.batch) {
            let batch = make_batch(grid, &norm, chunk, cfg.window, &device);
            let (dp, target) = forward_batch(&model, batch);
            let loss = composite_loss(dp, target, cfg);
            sum += loss.clone().into_scalar::<f32>() as f64 * chunk.len() as f64;
            n += chunk.len() as f64;
            let grads = GradientsParams::from_grads(loss.backward(), &model);
            model = optim.step(lr, model, grads);
        }
        let valid = model.valid();
        let (val_loss, val_end) = validate(&valid, grid, &norm, &val_starts, cfg, &inner);
        log.push(EpochLog {
            epoch: epoch + 1,
            train_loss: sum / n.max(1.0),
            val_loss,
            val_endpoint_m: val_end,
            lr,
            elapsed_s: start.elapsed().as_secs_f64(),
        });
        bar.set_message(format!(
            "train {:.4} val {:.4} endpoint {:.3} m",
            sum / n.max(1.0),
            val_loss,
            val_end
        ));
        bar.inc(1);
        let improved = best.as_ref().is_none_or(|(b, _, _)| val_end < *b);
        if improved {
            best = Some((val_end, valid, epoch + 1));
        } else if epoch + 1 - best.as_ref().map_or(0, |b| b.2) >= cfg.patience {
            break;
        }
    }
    bar.finish_and_clear();
    let (_, model, best_epoch) = best.expect("at least one epoch");
    Ok(Trained {
        model,
        model_config: mcfg,
        normalization: norm,
        train_config: *cfg,
        log,
        best_epoch,
    })
}

fn io_err(path: &Path, e: impl std::fmt::Display) -> NnError {
    NnError::Io {
        path: path.display().to_string(),
        message: e.to_string(),
    }
}

/// Writes `dir/model.bpk` (weights), `config.json`, `normalization.json`, `training_log.csv`.
pub fn save(trained: &Trained, dir: &Path) -> Result<(), NnError> {
    std::fs::create_dir_all(dir).map_err(|e| io_err(dir, e))?;
    let cfg = serde_json::json!({ "model": trained.model_config, "training": trained.train_config, "best_epoch": trained.best_epoch });
    std::fs::write(
        dir.join("config.json"),
        serde_json::to_string_pretty(&cfg).expect("serializable") + "\n",
    )
    .map_err(|e| io_err(dir, e))?;
    std::fs::write(
        dir.join("normalization.json"),
        serde_json::to_string_pretty(&trained.normalization).expect("serializable") + "\n",
    )
    .map_err(|e| io_err(dir, e))?;
    let mut w = std::fs::File::create(dir.join("training_log.csv")).map_err(|e| io_err(dir, e))?;
    writeln!(w, "epoch,train_loss,val_loss,val_endpoint_m,lr,elapsed_s")
        .map_err(|e| io_err(dir, e))?;
    for l in &trained.log {
        writeln!(
            w,
            "{},{},{},{},{},{}",
            l.epoch, l.train_loss, l.val_loss, l.val_endpoint_m, l.lr, l.elapsed_s
        )
        .map_err(|e| io_err(dir, e))?;
    }
    trained
        .model
        .clone()
        .into_record()
        .save(dir.join("model.bpk"))
        .map_err(|e| io_err(&dir.join("model.bpk"), e))
}

/// Loads a model folder written by [`save`] onto the CPU device.
pub fn load(dir: &Path) -> Result<(AoiFusionNet, Normalization, ModelConfig), NnError> {
    let read = |name: &str| {
        std::fs::read_to_string(dir.join(name)).map_err(|e| {
            io_err(
                &dir.join(name),
                format!("{e} (is this a model folder written by `aoifusion train`?)"),
            )
        })
    };
    let cfg: serde_json::Value = serde_json::from_str(&read("config.json")?)
        .map_err(|e| io_err(&dir.join("config.json"), e))?;
    let mcfg: ModelConfig = serde_json::from_value(cfg["model"].clone())
        .map_err(|e| io_err(&dir.join("config.json"), e))?;
    let norm: Normalization = serde_json::from_str(&read("normalization.json")?)
        .map_err(|e| io_err(&dir.join("normalization.json"), e))?;
    let record =
        ModuleRecord::load(dir.join("model.bpk")).map_err(|e| io_err(&dir.join("model.bpk"), e))?;
    let model = mcfg.init(&Device::default()).load_record(record);
    Ok((model, norm, mcfg))
}
