//! Timing of an AoI-FusionNet training step and of inference on synthetic inputs of the real
//! shapes (the same shapes as `bench/torch_reference.py`, so that the two can be compared).

use std::time::Instant;

use burn::optim::AdamWConfig;
use burn::prelude::*;
use burn::tensor::{Distribution, TensorData};

use crate::data::Batch;
use crate::model::ModelConfig;
use crate::training::{loss_and_gradients, NetConfig, TrainConfig};

/// Shapes of a benchmark.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BenchShape {
    /// Batch size B.
    pub batch: usize,
    /// Window length T, steps.
    pub window: usize,
    /// Anchors A.
    pub anchors: usize,
    /// Hidden size H.
    pub hidden: usize,
    /// Context steps C before each window (inputs of C + T steps, targets of T).
    pub context: usize,
}

impl Default for BenchShape {
    fn default() -> Self {
        Self {
            batch: 64,
            window: 200,
            anchors: 6,
            hidden: 128,
            context: 0,
        }
    }
}

/// A synthetic batch: random acceleration, ranges and targets, a sparse mask with its AoI.
pub fn synthetic_batch(s: &BenchShape, device: &Device) -> Batch {
    let (b, a) = (s.batch, s.anchors);
    let t = s.window + s.context;
    let mut mask = vec![0.0f32; b * t * a];
    let mut aoi = vec![0.0f32; b * t * a];
    for bi in 0..b {
        for j in 0..a {
            let mut age = 50.0f32;
            for k in 0..t {
                let i = (bi * t + k) * a + j;
                // a deterministic bursty pattern: ranged in 60 % of the steps
                if (k * 7 + j * 13 + bi * 3) % 10 < 6 {
                    mask[i] = 1.0;
                    age = 0.0;
                } else {
                    age += 1.0;
                }
                aoi[i] = age;
            }
        }
    }
    let t3 = |v: Vec<f32>, c: usize| Tensor::<3>::from_data(TensorData::new(v, [b, t, c]), device);
    Batch {
        context: s.context,
        imu: Tensor::random([b, t, 3], Distribution::Normal(0.0, 0.5), device),
        range: Tensor::random([b, t, a], Distribution::Normal(0.0, 1.0), device),
        rate: Tensor::random([b, t, a], Distribution::Normal(0.0, 1.0), device),
        aoi: t3(aoi, a),
        avail: Tensor::ones([b, t, a], device),
        mask: t3(mask, a),
        uwb_pos: Tensor::random([b, t, 3], Distribution::Normal(0.0, 1.0), device),
        target: Tensor::random([b, s.window, 3], Distribution::Normal(0.0, 0.1), device),
        geometry: None,
    }
}

/// The AoI-FusionNet of a benchmark shape.
pub fn aoi_config(s: &BenchShape) -> ModelConfig {
    ModelConfig {
        hidden: s.hidden,
        ..ModelConfig::new(s.anchors, [0.5, 0.5, 0.3], 0.6)
    }
}

/// Seconds of each of `repeats` training steps of `net` (forward, `cfg`'s loss, backward,
/// AdamW with `cfg`'s weight decay), after `warmup` untimed steps.
pub fn train_step_seconds<C: NetConfig>(
    net: &C,
    cfg: &TrainConfig,
    s: &BenchShape,
    warmup: usize,
    repeats: usize,
) -> Vec<f64> {
    let device = crate::device::compute_device().autodiff();
    device.seed(0);
    let mut model = net.build(&device);
    let mut optim = AdamWConfig::new()
        .with_weight_decay(cfg.weight_decay)
        .init();
    let mut out = Vec::with_capacity(repeats);
    for k in 0..warmup + repeats {
        let b = synthetic_batch(s, &device);
        let start = Instant::now();
        let (_, grads) = loss_and_gradients(&model, &b, cfg);
        model = optim.step(cfg.lr, model, grads);
        // wait for the step to finish (a GPU runs asynchronously)
        let _ = model.clone().into_record();
        let _ = device.sync();
        if k >= warmup {
            out.push(start.elapsed().as_secs_f64());
        }
    }
    out
}

/// Seconds of each of `repeats` inference passes of `net` over one batch, after `warmup`, as
/// `predict` runs them (the batch's halves side by side).
pub fn infer_seconds<C: NetConfig>(
    net: &C,
    s: &BenchShape,
    warmup: usize,
    repeats: usize,
) -> Vec<f64> {
    let device = crate::device::compute_device();
    device.seed(0);
    let model = net.build(&device);
    let mut out = Vec::with_capacity(repeats);
    for k in 0..warmup + repeats {
        let b = synthetic_batch(s, &device);
        let start = Instant::now();
        let pass = crate::training::outputs_in_halves(&model, &b);
        let _ = pass.dp.into_data();
        if k >= warmup {
            out.push(start.elapsed().as_secs_f64());
        }
    }
    out
}

/// Median of a non-empty sample.
pub fn median(v: &[f64]) -> f64 {
    let mut v = v.to_vec();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n == 0 {
        return f64::NAN;
    }
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}
