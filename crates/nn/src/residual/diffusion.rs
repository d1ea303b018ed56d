//! Conditional denoising diffusion (DDPM) of one standardized residual: a cosine noise
//! schedule, a denoiser MLP predicting the added noise from [x_t, context, time embedding],
//! and ancestral sampling.

use burn::optim::{AdamWConfig, GradientsParams};
use burn::prelude::*;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::nets::Mlp3;
use super::{normal_vec, rows_tensor, Batches, GeneratorConfig};

/// Width of the sinusoidal time embedding (8 frequencies, sine and cosine).
pub const TIME_EMBED: usize = 16;

/// The noise schedule: beta_t and the cumulative products alpha_bar_t, t = 0..steps.
#[derive(Debug, Clone, PartialEq)]
pub struct Schedule {
    /// Noise variance added at step t.
    pub beta: Vec<f64>,
    /// prod_{s <= t} (1 - beta_s).
    pub alpha_bar: Vec<f64>,
}

impl Schedule {
    /// Nichol and Dhariwal's cosine schedule (offset 0.008, beta capped at 0.999).
    pub fn cosine(steps: usize) -> Self {
        let f = |t: f64| {
            let s = 0.008;
            (((t / steps as f64) + s) / (1.0 + s) * std::f64::consts::FRAC_PI_2)
                .cos()
                .powi(2)
        };
        let beta: Vec<f64> = (0..steps)
            .map(|t| (1.0 - f(t as f64 + 1.0) / f(t as f64)).clamp(1e-5, 0.999))
            .collect();
        let mut alpha_bar = Vec::with_capacity(steps);
        let mut prod = 1.0;
        for b in &beta {
            prod *= 1.0 - b;
            alpha_bar.push(prod);
        }
        Self { beta, alpha_bar }
    }

    /// Number of steps.
    pub fn len(&self) -> usize {
        self.beta.len()
    }

    /// True for an empty schedule.
    pub fn is_empty(&self) -> bool {
        self.beta.is_empty()
    }
}

/// Sinusoidal embedding of step `t` of `steps`.
fn time_embedding(t: usize, steps: usize, out: &mut Vec<f32>) {
    let x = t as f64 / steps as f64;
    for i in 0..TIME_EMBED / 2 {
        let w = std::f64::consts::PI * (1u32 << i) as f64;
        out.push((w * x).sin() as f32);
        out.push((w * x).cos() as f32);
    }
}

/// Denoiser input rows [x_t, context, embedding(t)].
fn denoiser_rows(x: &[f32], feats: &[&[f32]], ts: &[usize], steps: usize) -> (Vec<f32>, usize) {
    let width = 1 + feats.first().map_or(0, |f| f.len()) + TIME_EMBED;
    let mut rows = Vec::with_capacity(x.len() * width);
    for ((&xi, f), &t) in x.iter().zip(feats).zip(ts) {
        rows.push(xi);
        rows.extend_from_slice(f);
        time_embedding(t, steps, &mut rows);
    }
    (rows, width)
}

/// Trains the denoiser on standardized residuals `x0` with context features `feats`.
pub(super) fn train(
    x0: &[f32],
    feats: &[Vec<f32>],
    cfg: &GeneratorConfig,
    rng: &mut ChaCha8Rng,
    bar: &indicatif::ProgressBar,
) -> (Mlp3, Schedule) {
    let schedule = Schedule::cosine(cfg.diffusion_steps);
    let device = crate::device::compute_device().autodiff();
    device.seed(cfg.seed);
    let width = 1 + feats[0].len() + TIME_EMBED;
    let mut net = Mlp3::new(width, cfg.hidden, &device);
    let mut optim = AdamWConfig::new().with_weight_decay(0.0).init();
    let mut batches = Batches::new(x0.len(), cfg.batch);
    for it in 0..cfg.iterations {
        let idx = batches.next(rng);
        let ts: Vec<usize> = idx
            .iter()
            .map(|_| rng.random_range(0..schedule.len()))
            .collect();
        let noise = normal_vec(rng, idx.len());
        let xt: Vec<f32> = idx
            .iter()
            .zip(&ts)
            .zip(&noise)
            .map(|((&i, &t), &e)| {
                let ab = schedule.alpha_bar[t];
                (ab.sqrt() * x0[i] as f64 + (1.0 - ab).sqrt() * e as f64) as f32
            })
            .collect();
        let f: Vec<&[f32]> = idx.iter().map(|&i| feats[i].as_slice()).collect();
        let (rows, w) = denoiser_rows(&xt, &f, &ts, schedule.len());
        let pred = net.forward(rows_tensor(rows, w, &device));
        let target = rows_tensor(noise, 1, &device);
        let err = pred - target;
        let loss = (err.clone() * err).mean();
        if it % 50 == 0 {
            bar.set_message(format!("loss {:.4}", loss.clone().into_scalar::<f32>()));
        }
        let grads = GradientsParams::from_grads(loss.backward(), &net);
        net = optim.step(cfg.lr, net, grads);
        bar.inc(1);
    }
    (net.valid(), schedule)
}

/// Ancestral sampling: one standardized residual per context row. Each step predicts x_0
/// from the noise estimate, clips it to `x0_range` (the training range: near t = T, where
/// alpha_bar is almost 0, an unclipped estimate is amplified by 1 / sqrt(alpha_bar)) and
/// draws x_{t-1} from the Gaussian posterior q(x_{t-1} | x_t, x_0).
pub(super) fn sample(
    net: &Mlp3,
    schedule: &Schedule,
    feats: &[Vec<f32>],
    x0_range: (f32, f32),
    rng: &mut ChaCha8Rng,
) -> Vec<f32> {
    let device = crate::device::compute_device();
    let n = feats.len();
    let mut x = normal_vec(rng, n);
    let f: Vec<&[f32]> = feats.iter().map(|v| v.as_slice()).collect();
    for t in (0..schedule.len()).rev() {
        let ts = vec![t; n];
        let (rows, w) = denoiser_rows(&x, &f, &ts, schedule.len());
        let eps: Vec<f32> = net
            .forward(rows_tensor(rows, w, &device))
            .into_data()
            .try_to_vec::<f32>()
            .expect("f32 output");
        let (beta, ab) = (schedule.beta[t], schedule.alpha_bar[t]);
        let ab_prev = if t > 0 {
            schedule.alpha_bar[t - 1]
        } else {
            1.0
        };
        let sigma = (beta * (1.0 - ab_prev) / (1.0 - ab)).sqrt();
        let z = if t > 0 {
            normal_vec(rng, n)
        } else {
            vec![0.0; n]
        };
        let c0 = ab_prev.sqrt() * beta / (1.0 - ab);
        let ct = (1.0 - beta).sqrt() * (1.0 - ab_prev) / (1.0 - ab);
        for i in 0..n {
            let x0 = ((x[i] as f64 - (1.0 - ab).sqrt() * eps[i] as f64) / ab.sqrt())
                .clamp(x0_range.0 as f64, x0_range.1 as f64);
            x[i] = (c0 * x0 + ct * x[i] as f64 + sigma * z[i] as f64) as f32;
        }
    }
    x
}
