//! Training: AdamW, the composite Huber loss, linear warm-up then cosine decay, optional early
//! stopping on the validation endpoint error, the best checkpoint with its config,
//! normalization and per-epoch log.

use std::io::Write;
use std::path::Path;
use std::time::Instant;

use aoifusion_preprocess::{GridReference, SequenceSplit, TimeGrid};
use burn::grad_clipping::GradientClippingConfig;
use burn::optim::{AdamWConfig, GradientsAccumulator, GradientsParams};
use burn::prelude::*;
use burn::store::ModuleRecord;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::checkpoint::Checkpointing;
use crate::data::{
    make_batch, make_batch_with, window_starts, AnchorInput, Batch, Normalization, Part,
    RangeOverrides, RANGE_RATE_BASELINE_STEPS,
};
use crate::model::{AoiFusionNet, ModelConfig};
use crate::residual::augment::WindowAugment;
use crate::NnError;

/// Training settings (defaults from the paper where it gives them).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TrainConfig {
    /// Window length T, steps (default 200).
    pub window: usize,
    /// Stride between training windows, steps (default 20).
    pub stride: usize,
    /// Batch size (default 64).
    pub batch: usize,
    /// Most epochs (default [`DEFAULT_MAX_EPOCHS`]).
    pub max_epochs: usize,
    /// Early-stopping patience on the validation endpoint error, epochs; `None` (the default)
    /// runs the schedule to its end, the best epoch kept: a cosine schedule's best epochs come
    /// at its end, where the rate is low, and a patience of 20 stopped trainings on a plateau
    /// in its middle (docs/results/speed.md, 2026-12-20).
    pub patience: Option<usize>,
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
    /// Training loss (default: the composite Huber loss of AoI-FusionNet).
    pub loss: LossKind,
    /// Cosine decay after the warm-up (default true); false keeps the learning rate constant.
    pub cosine_decay: bool,
    /// Baseline of the held range rate input, grid steps (default
    /// [`RANGE_RATE_BASELINE_STEPS`]; 1 in configs written before it existed).
    #[serde(default = "crate::data::one_step")]
    pub range_rate_baseline_steps: usize,
    /// Decay per optimizer step of the moving average of the weights that is validated and
    /// kept ([`crate::averaging`]; default [`WEIGHT_AVERAGE_DECAY`]); 0 validates and keeps the
    /// raw weights (and is what configs written before it existed did).
    #[serde(default)]
    pub weight_average_decay: f64,
    /// Context steps before every window at inference and validation (default
    /// [`DEFAULT_CONTEXT_STEPS`] for AoI-FusionNet; 0, the paper's windows, for LC-Bi-LSTM and
    /// in configs written before it existed): windows start from an LSTM state that has run
    /// over them ([`crate::data`]). Each training batch draws its own number of context steps,
    /// uniform in 0 ..= this, so that the network also works with fewer (a window at a
    /// recording's start has none).
    #[serde(default)]
    pub context_steps: usize,
    /// Each training batch as two halves side by side, each on its own copy of the network
    /// (see [`loss_and_gradients`]; default true; absent from a saved config: false, what
    /// configs written before it existed did). The gradient is the whole batch's up to
    /// rounding, so a training with it differs from one without in the last digits and then
    /// by the usual seed-to-seed spread; with fewer than two threads a batch runs whole.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub parallel_halves: bool,
}

/// Default context steps before a window (2 s at 20 Hz): from a zero LSTM state a window's
/// first second held its largest errors (docs/results/aoi-fusionnet.md).
pub const DEFAULT_CONTEXT_STEPS: usize = 40;

/// Default most epochs: chosen so that `reproduce` with every default method fits its time
/// budget on a 2-core machine with the batches in halves (timings in docs/results/speed.md).
pub const DEFAULT_MAX_EPOCHS: usize = 180;

/// Default decay of the weight average per optimizer step: a half-life of about 34 steps,
/// three epochs of the default scenario with its 8 extra rides.
pub const WEIGHT_AVERAGE_DECAY: f64 = 0.98;

/// Which loss a network is trained with.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum LossKind {
    /// AoI-FusionNet: Huber on increments, cumulative positions and the endpoint error.
    Composite,
    /// LC-Bi-LSTM: weighted mean squared error of the increments, weights per axis (x, y, z).
    Wmse([f64; 3]),
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            window: 200,
            stride: 20,
            batch: 64,
            max_epochs: DEFAULT_MAX_EPOCHS,
            patience: None,
            lr: 3e-4,
            weight_decay: 1e-4,
            warmup_epochs: 5,
            huber_delta_m: [0.05, 1.0, 1.0],
            loss_weights: [0.1, 0.1],
            seed: 0,
            loss: LossKind::Composite,
            cosine_decay: true,
            range_rate_baseline_steps: RANGE_RATE_BASELINE_STEPS,
            weight_average_decay: WEIGHT_AVERAGE_DECAY,
            context_steps: DEFAULT_CONTEXT_STEPS,
            parallel_halves: true,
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

/// A network trained by [`train`]: windows in, increments out (`Sync`: inference runs a
/// batch's halves on two threads, [`outputs_in_halves`]).
pub trait WindowNet: Module + Sync {
    /// Predicted increments of the window steps `[B, T, 3]`, m, and the IMU gate weight
    /// `[B, T, 1]` if it has one (none for the batch's context steps).
    fn increments(&self, batch: &Batch) -> (Tensor<3>, Option<Tensor<3>>);
    /// The increments, the gate weight and, for a network with a variance head, the variance
    /// of each increment's error `[B, T, 3]`, m^2.
    fn outputs(&self, batch: &Batch) -> WindowOutputs {
        let (dp, alpha) = self.increments(batch);
        WindowOutputs {
            dp,
            alpha,
            var: None,
        }
    }
}

/// `model`'s outputs for `batch`, its two halves computed side by side (each half's
/// element-wise work on its own core, where one batch would run it on one thread between
/// the parallel products). The halves split at a boundary of the LSTM recurrence's chunks of
/// rows, so every window meets the same arithmetic as in the whole batch and gets the same
/// outputs to the bit (no layer mixes windows). A batch of one chunk runs whole, and so does
/// one whose second half would be a single window (measured: a window computed alone rounds
/// differently from the same window inside a larger batch), and any batch on a GPU.
pub fn outputs_in_halves<N: WindowNet>(model: &N, batch: &Batch) -> WindowOutputs {
    let Some(at) = halves_split(batch) else {
        return model.outputs(batch);
    };
    let (a, b) = batch.split_at(at);
    let (oa, ob) = rayon::join(|| model.outputs(&a), || model.outputs(&b));
    let cat = |x: Tensor<3>, y: Tensor<3>| Tensor::cat(vec![x, y], 0);
    WindowOutputs {
        dp: cat(oa.dp, ob.dp),
        alpha: oa.alpha.zip(ob.alpha).map(|(x, y)| cat(x, y)),
        var: oa.var.zip(ob.var).map(|(x, y)| cat(x, y)),
    }
}

/// What a [`WindowNet`] predicts for a batch of windows.
#[derive(Debug, Clone)]
pub struct WindowOutputs {
    /// Increments, m: `[B, T, 3]`.
    pub dp: Tensor<3>,
    /// IMU gate weight `[B, T, 1]`, if the network has a gate.
    pub alpha: Option<Tensor<3>>,
    /// Variance of each increment's error, m^2: `[B, T, 3]`, if it has a variance head.
    pub var: Option<Tensor<3>>,
}

/// Steps of the blocks whose displacements the variance head is trained and calibrated on
/// (and that `tc-rts+net` measures): one second on a 10 Hz grid.
pub const DISPLACEMENT_BLOCK_STEPS: usize = 10;

/// The Gaussian negative log-likelihood of the displacements over consecutive blocks of
/// `block` steps (a trailing partial block left out), each block's variance the sum of its
/// steps' variances: mean over blocks and axes of 0.5 (e^2 / V + ln V), with
/// e = sum(dp) - sum(target) over the block. `dp` `[B, T, 3]`, `var` `[B, T, 3]` (m^2).
pub fn displacement_nll(
    dp: Tensor<3>,
    var: Tensor<3>,
    target: Tensor<3>,
    block: usize,
) -> Tensor<1> {
    let (e, v) = block_errors(dp, var, target, block);
    ((e.clone() * e / v.clone()) + v.log()).mean() * 0.5
}

/// Block displacement errors and variances `[B, T / block, 3]` (see [`displacement_nll`]).
fn block_errors(
    dp: Tensor<3>,
    var: Tensor<3>,
    target: Tensor<3>,
    block: usize,
) -> (Tensor<3>, Tensor<3>) {
    let [b, t, _] = dp.dims();
    let nb = t / block;
    let sum = |x: Tensor<3>| {
        x.narrow(1, 0, nb * block)
            .reshape([b, nb, block, 3])
            .sum_dim(2)
            .reshape([b, nb, 3])
    };
    (sum(dp - target), sum(var) + 1e-12)
}

/// How the variance head's displacement variances fit the validation windows: the mean
/// NEES (sum over axes of e^2 / V) of their blocks, before and after the variances are
/// multiplied by `variance_scale` (= raw NEES / 3, so that it is 3 after).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, serde::Deserialize)]
pub struct DisplacementCalibration {
    /// Steps per block.
    pub block_steps: usize,
    /// Factor on the predicted variances.
    pub variance_scale: f64,
    /// Mean NEES on the validation blocks with the network's own variances.
    pub validation_nees_raw: f64,
    /// Validation blocks it was fitted on.
    pub validation_blocks: usize,
    /// The same per local axis (x, y, z): the mean of e^2 / V over the validation blocks, 1
    /// where that axis' variances fit; the three sum to `validation_nees_raw`. It says which
    /// axes the network over- or understates (`None` in models saved before it was kept).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub validation_nees_axes: Option<[f64; 3]>,
}

/// [`DisplacementCalibration`] of `model` on the validation windows `starts`; `None` for a
/// network without a variance head.
fn calibrate_displacements<N: WindowNet>(
    model: &N,
    norm: &Normalization,
    starts: &[(&Part, usize)],
    cfg: &TrainConfig,
    device: &Device,
) -> Option<DisplacementCalibration> {
    let (mut nees, mut axes, mut blocks) = (0.0, [0.0f64; 3], 0usize);
    for chunk in starts.chunks(cfg.batch) {
        let batch = make_batch(chunk, norm, cfg.window, device);
        let target = batch.target.clone();
        let out = outputs_in_halves(model, &batch);
        let (e, v) = block_errors(out.dp, out.var?, target, DISPLACEMENT_BLOCK_STEPS);
        let [b, nb, _] = e.dims();
        let ratio = e.clone() * e / v;
        for (axis, sum) in axes.iter_mut().enumerate() {
            *sum += ratio.clone().narrow(2, axis, 1).sum().into_scalar::<f32>() as f64;
        }
        nees += ratio.sum().into_scalar::<f32>() as f64;
        blocks += b * nb;
    }
    let raw = nees / blocks.max(1) as f64;
    Some(DisplacementCalibration {
        block_steps: DISPLACEMENT_BLOCK_STEPS,
        variance_scale: if raw.is_finite() && raw > 0.0 {
            raw / 3.0
        } else {
            1.0
        },
        validation_nees_raw: raw,
        validation_blocks: blocks,
        validation_nees_axes: Some(axes.map(|a| a / blocks.max(1) as f64)),
    })
}

/// The configuration of a [`WindowNet`]: what is saved with it and builds it.
pub trait NetConfig: Clone + Serialize + serde::de::DeserializeOwned {
    /// The network it builds.
    type Net: WindowNet;
    /// Method name (written into config.json; a folder of another method is refused).
    const METHOD: &'static str;
    /// The config completed with the data-derived values (anchors, scales).
    fn fitted(self, norm: &Normalization) -> Self;
    /// Builds the network on `device`.
    fn build(&self, device: &Device) -> Self::Net;
    /// What identifies an anchor to the network (its normalization follows it).
    fn anchor_input(&self) -> AnchorInput {
        AnchorInput::Embedding
    }
}

impl WindowNet for AoiFusionNet {
    fn increments(&self, b: &Batch) -> (Tensor<3>, Option<Tensor<3>>) {
        let out = self.outputs(b);
        (out.dp, out.alpha)
    }
    fn outputs(&self, b: &Batch) -> WindowOutputs {
        let out = self.forward_after_context(
            b.context,
            b.imu.clone(),
            b.range.clone(),
            b.rate.clone(),
            b.aoi.clone(),
            b.mask.clone(),
            b.avail.clone(),
            b.geometry.clone(),
        );
        WindowOutputs {
            dp: out.dp,
            alpha: Some(out.alpha),
            var: out.var,
        }
    }
}

impl NetConfig for ModelConfig {
    type Net = AoiFusionNet;
    const METHOD: &'static str = "aoi-fusionnet";
    fn fitted(self, norm: &Normalization) -> Self {
        ModelConfig {
            anchors: norm.anchor_ids.len(),
            step_scale_m: norm.step_scale_m,
            q_prior: norm.q_prior,
            ..self
        }
    }
    fn build(&self, device: &Device) -> AoiFusionNet {
        self.init(device)
    }
    fn anchor_input(&self) -> AnchorInput {
        self.anchor_input
    }
}

/// A trained model with everything needed to apply it.
pub struct Trained<C: NetConfig = ModelConfig> {
    /// The best model (inference device).
    pub model: C::Net,
    /// Its config.
    pub model_config: C,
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

/// The training loss of `cfg.loss`.
pub fn loss(dp: Tensor<3>, target: Tensor<3>, cfg: &TrainConfig) -> Tensor<1> {
    match cfg.loss {
        LossKind::Composite => composite_loss(dp, target, cfg),
        LossKind::Wmse(w) => wmse_loss(dp, target, w),
    }
}

/// Weighted MSE of the increments (paper, LC-Bi-LSTM): mean over steps of
/// w_x e_x^2 + w_y e_y^2 + w_z e_z^2.
pub fn wmse_loss(dp: Tensor<3>, target: Tensor<3>, w: [f64; 3]) -> Tensor<1> {
    let device = dp.device();
    let w = Tensor::<1>::from_floats([w[0] as f32, w[1] as f32, w[2] as f32], &device)
        .reshape([1, 1, 3]);
    let e = dp - target;
    (e.clone() * e * w).sum_dim(2).mean()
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

/// The training loss of `batch`: `cfg`'s loss of the increments, plus the displacement NLL
/// for a network with a variance head (the increments enter it detached: the head learns
/// their uncertainty only).
pub fn batch_loss<N: WindowNet>(model: &N, batch: &Batch, cfg: &TrainConfig) -> Tensor<1> {
    let target = batch.target.clone();
    let out = model.outputs(batch);
    let l = loss(out.dp.clone(), target.clone(), cfg);
    match out.var {
        Some(var) => l + displacement_nll(out.dp.detach(), var, target, DISPLACEMENT_BLOCK_STEPS),
        None => l,
    }
}

/// [`batch_loss`] of `batch` (its value) and its gradients. With `cfg.parallel_halves` on the
/// CPU the batch's two halves (split as [`outputs_in_halves`] splits) run side by side, each
/// on its own fork of `model` and weighted by its share of the windows, and their gradients
/// are summed: forked parameters are new leaves of the autodiff graph, so the two halves'
/// graphs do not meet and their element-wise work, which burn runs on the calling thread,
/// runs on both cores (the same halves on the shared parameters ran one after the other).
pub fn loss_and_gradients<N: WindowNet>(
    model: &N,
    batch: &Batch,
    cfg: &TrainConfig,
) -> (f64, GradientsParams) {
    let whole = |m: &N, b: &Batch, share: f64| {
        let mut l = batch_loss(m, b, cfg);
        // a whole batch keeps exactly its former operations (and outputs)
        if share != 1.0 {
            l = l * share;
        }
        let value = l.clone().into_scalar::<f32>() as f64;
        (value, GradientsParams::from_grads(l.backward(), m))
    };
    let at = match (cfg.parallel_halves, halves_split(batch)) {
        (true, Some(at)) => at,
        _ => return whole(model, batch, 1.0),
    };
    let (a, b) = batch.split_at(at);
    let n = batch.len() as f64;
    let half = |part: &Batch| {
        let fork = model.clone().fork(&part.imu.device());
        whole(&fork, part, part.len() as f64 / n)
    };
    let ((la, ga), (lb, gb)) = rayon::join(|| half(&a), || half(&b));
    let mut sum = GradientsAccumulator::new();
    sum.accumulate(model, ga);
    sum.accumulate(model, gb);
    (la + lb, sum.grads())
}

/// Where [`outputs_in_halves`] splits `batch`: at a boundary of the LSTM recurrence's chunks
/// of rows, leaving no half of one window; `None` where it runs whole (one chunk, a
/// one-window second half, fewer than two threads, a GPU).
fn halves_split(batch: &Batch) -> Option<usize> {
    let rows = crate::fused_lstm::ROWS_PER_CHUNK;
    let at = batch.len().div_ceil(rows).div_ceil(2) * rows;
    let on_cpu = crate::device::is_flex(&batch.imu.device());
    (batch.len() >= at + 2 && rayon::current_num_threads() >= 2 && on_cpu).then_some(at)
}

fn forward_batch<N: WindowNet>(model: &N, b: Batch) -> (Tensor<3>, Tensor<3>) {
    (outputs_in_halves(model, &b).dp, b.target)
}

/// Whether a training stops after `epoch` (1-based) whose best validation came at `best_epoch`
/// (0: none recorded): `patience` epochs without a better one; never without a patience.
pub fn patience_exhausted(epoch: usize, best_epoch: usize, patience: Option<usize>) -> bool {
    patience.is_some_and(|p| epoch.saturating_sub(best_epoch) >= p)
}

/// Learning rate of an epoch (0-based): linear warm-up, then cosine decay to 10 %.
pub fn learning_rate(cfg: &TrainConfig, epoch: usize) -> f64 {
    if epoch < cfg.warmup_epochs {
        return cfg.lr * (epoch + 1) as f64 / cfg.warmup_epochs as f64;
    }
    if !cfg.cosine_decay {
        return cfg.lr;
    }
    let span = (cfg.max_epochs.saturating_sub(cfg.warmup_epochs)).max(1) as f64;
    let x = ((epoch - cfg.warmup_epochs) as f64 / span).min(1.0);
    cfg.lr * (0.1 + 0.9 * 0.5 * (1.0 + (std::f64::consts::PI * x).cos()))
}

/// Validation loss and mean endpoint error over `starts`.
fn validate<N: WindowNet>(
    model: &N,
    norm: &Normalization,
    starts: &[(&Part, usize)],
    cfg: &TrainConfig,
    device: &Device,
) -> (f64, f64) {
    let (mut loss, mut end, mut n) = (0.0, 0.0, 0.0);
    for chunk in starts.chunks(cfg.batch) {
        let batch = make_batch(chunk, norm, cfg.window, device);
        let (dp, target) = forward_batch(model, batch);
        let [b, _, _] = dp.dims();
        loss += self::loss(dp.clone(), target.clone(), cfg).into_scalar::<f32>() as f64 * b as f64;
        let e = (dp.sum_dim(1) - target.sum_dim(1)).reshape([b, 3]);
        let norms = (e.clone() * e).sum_dim(1).sqrt();
        end += norms.sum().into_scalar::<f32>() as f64;
        n += b as f64;
    }
    (loss / n.max(1.0), end / n.max(1.0))
}

/// What a model is trained on: training parts of one or more recordings and one validation
/// part (all with the same grid step, and the same anchors unless the model's anchor input is
/// the geometry: [`Normalization::fit_for`]).
#[derive(Debug, Clone)]
pub struct TrainingData<'a> {
    /// Training parts: windows and normalization come from these only.
    pub train: Vec<Part<'a>>,
    /// Weight of each training part: the share of its windows in each epoch (see
    /// [`epoch_windows`]); empty: every part 1.
    pub weights: Vec<f64>,
    /// Validation part: model selection and early stopping.
    pub val: Part<'a>,
    /// Further validation parts pooled with `val` (extra rides held out for validation).
    pub extra_val: Vec<Part<'a>>,
    /// Residual augmentation of training windows (AoI-FusionNet-DGAN), if any.
    pub augment: Option<&'a dyn WindowAugment>,
}

impl<'a> TrainingData<'a> {
    /// The paper's protocol: the training and validation parts of one recording.
    pub fn single(
        grid: &'a TimeGrid,
        reference: &'a GridReference,
        uwb_fix_m: &'a [Option<aoifusion_core::Vec3>],
        split: &SequenceSplit,
    ) -> Self {
        Self {
            train: vec![Part {
                grid,
                reference,
                uwb_fix_m,
                steps: split.train.clone(),
            }],
            val: Part {
                grid,
                reference,
                uwb_fix_m,
                steps: split.val.clone(),
            },
            extra_val: Vec::new(),
            weights: Vec::new(),
            augment: None,
        }
    }
}

/// Window starts in a part every `stride` steps that have all `context` steps before them.
fn windows_with_context(p: &Part, window: usize, stride: usize, context: usize) -> Vec<usize> {
    window_starts(p.reference, p.steps.clone(), window, stride)
        .into_iter()
        .filter(|&t0| t0 + 1 >= context)
        .collect()
}

/// Validation windows of a part: every quarter window.
fn validation_windows<'b, 'a>(p: &'b Part<'a>, cfg: &TrainConfig) -> Vec<(&'b Part<'a>, usize)> {
    windows_with_context(p, cfg.window, (cfg.window / 4).max(1), cfg.context_steps)
        .into_iter()
        .map(|t0| (p, t0))
        .collect()
}

/// The training parts' weights, checked: one per part, positive and finite (all 1 when
/// none are given).
fn part_weights(data: &TrainingData) -> Result<Vec<f64>, NnError> {
    if data.weights.is_empty() {
        return Ok(vec![1.0; data.train.len()]);
    }
    if data.weights.len() != data.train.len() {
        return Err(NnError::Input(format!(
            "{} weights for {} training parts",
            data.weights.len(),
            data.train.len()
        )));
    }
    if let Some(w) = data.weights.iter().find(|w| !(w.is_finite() && **w > 0.0)) {
        return Err(NnError::Input(format!(
            "a training part's weight must be a positive number, not {w}"
        )));
    }
    Ok(data.weights.clone())
}

/// One epoch's training windows (part index, start), shuffled by `rng`: part i's windows
/// floor(w_i) times each plus a share frac(w_i) of them drawn by `pick` (rounded to whole
/// windows), so that weight 1 is every window once, 2 twice and 0.5 a new half each epoch.
/// With every weight 1 the epoch is `starts` shuffled, and `pick` is not drawn from.
pub fn epoch_windows(
    starts: &[(usize, usize)],
    weights: &[f64],
    rng: &mut ChaCha8Rng,
    pick: &mut ChaCha8Rng,
) -> Vec<(usize, usize)> {
    let mut order: Vec<(usize, usize)> = if weights.iter().all(|&w| w == 1.0) {
        starts.to_vec()
    } else {
        let mut out = Vec::new();
        for (i, &w) in weights.iter().enumerate() {
            let mut own: Vec<(usize, usize)> =
                starts.iter().copied().filter(|s| s.0 == i).collect();
            for _ in 0..w.floor() as usize {
                out.extend_from_slice(&own);
            }
            let share = ((w - w.floor()) * own.len() as f64).round() as usize;
            if share > 0 {
                own.shuffle(pick);
                out.extend_from_slice(&own[..share.min(own.len())]);
            }
        }
        out
    };
    order.shuffle(rng);
    order
}

/// Trains on the training parts and selects on the validation parts.
pub fn train<C: NetConfig>(
    data: &TrainingData,
    model_config: C,
    cfg: &TrainConfig,
    progress: bool,
) -> Result<Trained<C>, NnError> {
    train_with_checkpoints(data, model_config, cfg, progress, None)
}

/// [`train`], writing a checkpoint after every epoch into `checkpoints.dir` (and, with
/// `checkpoints.resume`, going on from the one there): a resumed training ends with the same
/// model as an uninterrupted one.
pub fn train_with_checkpoints<C: NetConfig>(
    data: &TrainingData,
    model_config: C,
    cfg: &TrainConfig,
    progress: bool,
    checkpoints: Option<&Checkpointing>,
) -> Result<Trained<C>, NnError> {
    let norm = Normalization {
        context_steps: cfg.context_steps,
        ..Normalization::fit_for(
            &data.train,
            cfg.range_rate_baseline_steps,
            model_config.anchor_input(),
        )?
    };
    // (part index, window start)
    let train_starts: Vec<(usize, usize)> = data
        .train
        .iter()
        .enumerate()
        .flat_map(|(i, p)| {
            windows_with_context(p, cfg.window, cfg.stride, cfg.context_steps)
                .into_iter()
                .map(move |t0| (i, t0))
        })
        .collect();
    let (vpart, vgrid, vsteps) = (&data.val, data.val.grid, data.val.steps.clone());
    norm.check(vgrid)?;
    let mut val_starts = validation_windows(vpart, cfg);
    if train_starts.is_empty() {
        return Err(NnError::Input(format!(
            "the training parts ({} steps) hold no window of {} steps with a reference",
            data.train.iter().map(|p| p.steps.len()).sum::<usize>(),
            cfg.window
        )));
    }
    if val_starts.is_empty() {
        // a validation part shorter than a window: validate on its end-aligned window
        if vsteps.end > cfg.window
            && (vsteps.end - cfg.window - 1..vsteps.end).all(|k| vpart.reference.at(k).is_some())
        {
            val_starts.push((vpart, vsteps.end - cfg.window - 1));
        } else {
            return Err(NnError::Input(
                "the validation part holds no window with a reference".into(),
            ));
        }
    }
    for p in &data.extra_val {
        norm.check(p.grid)?;
        val_starts.extend(validation_windows(p, cfg));
    }
    let mcfg = model_config.fitted(&norm);
    let device = crate::device::compute_device().autodiff();
    device.seed(cfg.seed);
    let inner = device.clone().inner();
    let mut model = mcfg.build(&device);
    // clipping the gradient norm keeps a rare huge cumulative-position gradient from
    // throwing the weights off (seen as loss spikes without it)
    let mut optim = AdamWConfig::new()
        .with_weight_decay(cfg.weight_decay)
        .with_grad_clipping(Some(GradientClippingConfig::Norm(1.0)))
        .init();
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    // their own streams, so that a run without augmentation or context shuffles exactly as
    // before
    let mut aug_rng = ChaCha8Rng::seed_from_u64(cfg.seed ^ 0xA06_0000);
    let mut context_rng = ChaCha8Rng::seed_from_u64(cfg.seed ^ 0xC0_0000);
    let mut log = Vec::new();
    let mut best: Option<(f64, C::Net, usize)> = None;
    let mut average = (cfg.weight_average_decay > 0.0).then(|| model.valid());
    let mut updates = 0;
    let weights = part_weights(data)?;
    let mut weight_rng = ChaCha8Rng::seed_from_u64(cfg.seed ^ 0x3E16_0000);
    let data_id = checkpoints.map(|c| {
        format!(
            "{} ({} training, {} validation windows)",
            c.data_id,
            train_starts.len(),
            val_starts.len()
        )
    });
    let mut first_epoch = 0;
    let mut elapsed_before = 0.0;
    if let (Some(ck), Some(id)) = (checkpoints.filter(|c| c.resume), &data_id) {
        let r = crate::checkpoint::load(&ck.dir, &mcfg, cfg, id, &device, &inner)?;
        model = r.model;
        optim = optim.load_record(r.optimizer);
        average = r.average;
        best = match (r.best, r.state.best) {
            (Some(net), Some((epoch, end))) => Some((end, net, epoch)),
            _ => None,
        };
        updates = r.state.updates;
        first_epoch = r.state.epochs_done;
        elapsed_before = r.state.log.last().map_or(0.0, |l| l.elapsed_s);
        log = r.state.log;
        let rngs = [&mut rng, &mut aug_rng, &mut context_rng, &mut weight_rng];
        for (g, pos) in rngs.into_iter().zip(&r.state.rng_word_pos) {
            g.set_word_pos(pos.parse().map_err(|_| {
                NnError::Input(format!(
                    "{}: a broken random stream position",
                    ck.dir.display()
                ))
            })?);
        }
    }
    let start = Instant::now();
    let bar = crate::progress_bar(
        progress,
        cfg.max_epochs,
        "training {bar:30} epoch {pos}/{len} {msg} ({elapsed}, eta {eta})",
    );
    bar.set_position(first_epoch as u64);
    let stopped_early = |log: &[EpochLog], best: &Option<(f64, C::Net, usize)>| {
        log.last().is_some_and(|l| {
            patience_exhausted(l.epoch, best.as_ref().map_or(0, |b| b.2), cfg.patience)
        })
    };
    if stopped_early(&log, &best) {
        first_epoch = cfg.max_epochs;
    }
    for epoch in first_epoch..cfg.max_epochs {
        let lr = learning_rate(cfg, epoch);
        let order = epoch_windows(&train_starts, &weights, &mut rng, &mut weight_rng);
        let (mut sum, mut n) = (0.0, 0.0);
        for chunk in order.chunks(cfg.batch) {
            let windows: Vec<(&Part, usize)> =
                chunk.iter().map(|&(i, t0)| (&data.train[i], t0)).collect();
            let overrides: Vec<Option<RangeOverrides>> = match data.augment {
                Some(aug) => chunk
                    .iter()
                    .map(|&(i, t0)| aug.overrides(i, t0, cfg.window, epoch, &mut aug_rng))
                    .collect(),
                None => Vec::new(),
            };
            let context = match cfg.context_steps {
                0 => 0,
                c => context_rng.random_range(0..=c),
            };
            let batch = make_batch_with(&windows, &norm, cfg.window, context, &device, &overrides);
            let (value, grads) = loss_and_gradients(&model, &batch, cfg);
            sum += value * chunk.len() as f64;
            n += chunk.len() as f64;
            model = optim.step(lr, model, grads);
            average = average.map(|avg| {
                crate::averaging::update(avg, &model.valid(), cfg.weight_average_decay, updates)
            });
            updates += 1;
        }
        let valid = match &average {
            Some(avg) => avg.clone(),
            None => model.valid(),
        };
        let (val_loss, val_end) = validate(&valid, &norm, &val_starts, cfg, &inner);
        log.push(EpochLog {
            epoch: epoch + 1,
            train_loss: sum / n.max(1.0),
            val_loss,
            val_endpoint_m: val_end,
            lr,
            elapsed_s: elapsed_before + start.elapsed().as_secs_f64(),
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
        }
        if let (Some(ck), Some(id)) = (checkpoints, &data_id) {
            let state = crate::checkpoint::State {
                epochs_done: epoch + 1,
                updates,
                best: best.as_ref().map(|b| (b.2, b.0)),
                rng_word_pos: [&rng, &aug_rng, &context_rng, &weight_rng]
                    .iter()
                    .map(|g| g.get_word_pos().to_string())
                    .collect(),
                log: log.clone(),
                train_config: *cfg,
                model_config: serde_json::to_value(&mcfg).expect("serializable"),
                data_id: id.clone(),
            };
            let best_net = best.as_ref().map(|b| &b.1);
            crate::checkpoint::save(&ck.dir, &state, &model, average.as_ref(), best_net, &optim)?;
            if ck.stop_after_epochs == Some(epoch + 1) {
                bar.finish_and_clear();
                return Err(NnError::Stopped(format!(
                    "training stopped after epoch {} as asked; its checkpoint is in {}",
                    epoch + 1,
                    ck.dir.display()
                )));
            }
        }
        if !improved && stopped_early(&log, &best) {
            break;
        }
    }
    bar.finish_and_clear();
    let (_, model, best_epoch) = best.expect("at least one epoch");
    let norm = Normalization {
        displacement: calibrate_displacements(&model, &norm, &val_starts, cfg, &inner),
        ..norm
    };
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
pub fn save<C: NetConfig>(trained: &Trained<C>, dir: &Path) -> Result<(), NnError> {
    std::fs::create_dir_all(dir).map_err(|e| io_err(dir, e))?;
    let cfg = serde_json::json!({ "method": C::METHOD, "model": trained.model_config, "training": trained.train_config, "best_epoch": trained.best_epoch });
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

/// The method a model folder written by [`save`] holds (from its config.json).
pub fn saved_method(dir: &Path) -> Result<String, NnError> {
    let path = dir.join("config.json");
    let text = std::fs::read_to_string(&path).map_err(|e| {
        io_err(
            &path,
            format!("{e} (is this a model folder written by `aoifusion train`?)"),
        )
    })?;
    let v: serde_json::Value = serde_json::from_str(&text).map_err(|e| io_err(&path, e))?;
    Ok(v["method"].as_str().unwrap_or("aoi-fusionnet").to_string())
}

/// Loads a model folder written by [`save`] onto the CPU device.
pub fn load<C: NetConfig>(dir: &Path) -> Result<(C::Net, Normalization, C), NnError> {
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
    let method = cfg["method"].as_str().unwrap_or("aoi-fusionnet");
    if method != C::METHOD {
        return Err(io_err(
            &dir.join("config.json"),
            format!("holds a `{method}` model, not `{}`", C::METHOD),
        ));
    }
    let mcfg: C = serde_json::from_value(cfg["model"].clone())
        .map_err(|e| io_err(&dir.join("config.json"), e))?;
    let norm: Normalization = serde_json::from_str(&read("normalization.json")?)
        .map_err(|e| io_err(&dir.join("normalization.json"), e))?;
    let record =
        ModuleRecord::load(dir.join("model.bpk")).map_err(|e| io_err(&dir.join("model.bpk"), e))?;
    let model = mcfg
        .build(&crate::device::compute_device())
        .load_record(record);
    Ok((model, norm, mcfg))
}
