//! Generative models of UWB range residuals (paper, section "AoI-FusionNet-DGAN"): a
//! conditional denoising diffusion model (the paper's "DGAN"), WGAN-GP and CRMS-GAN, each
//! trained on training residuals only and sampled conditioned on the context of a point
//! ([`context`]); [`augment`] uses them to perturb training windows.
//!
//! Every generator models the residual standardized by the training mean and standard
//! deviation; the context enters as five standardized features and a one-hot group.

pub mod augment;
pub mod context;
pub mod diffusion;
pub mod gan;
pub mod nets;

use std::time::Instant;

use burn::prelude::*;
use burn::tensor::TensorData;
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::NnError;
use context::{ContextScale, ResidualContext, ResidualSet};

/// Which residual generator.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum GeneratorKind {
    /// Conditional denoising diffusion (the paper's DGAN).
    Diffusion,
    /// Conditional WGAN with gradient penalty.
    WganGp,
    /// Conditional GAN with residual-statistics matching (our reading of CRMS-GAN).
    CrmsGan,
}

impl std::str::FromStr for GeneratorKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Self::parse(s.trim())
            .ok_or_else(|| format!("unknown generator `{s}` (diffusion, wgan-gp or crms-gan)"))
    }
}

impl GeneratorKind {
    /// All generators, in report order.
    pub const ALL: [GeneratorKind; 3] = [Self::Diffusion, Self::WganGp, Self::CrmsGan];

    /// Command-line name: `diffusion`, `wgan-gp`, `crms-gan`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Diffusion => "diffusion",
            Self::WganGp => "wgan-gp",
            Self::CrmsGan => "crms-gan",
        }
    }

    /// Parses a command-line name.
    pub fn parse(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|k| k.name() == s)
    }
}

/// Generator training settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GeneratorConfig {
    /// Which generator.
    pub kind: GeneratorKind,
    /// Hidden width of every network (default 128).
    pub hidden: usize,
    /// Training iterations (generator steps; default 3000).
    pub iterations: usize,
    /// Mini-batch size (default 512).
    pub batch: usize,
    /// Learning rate of the diffusion denoiser (AdamW; default 1e-3; the GANs use their own).
    pub lr: f64,
    /// Diffusion steps of the noise schedule (default 100).
    pub diffusion_steps: usize,
    /// Width of the GAN generators' noise input (default 4).
    pub noise_dim: usize,
    /// Seed of initialization, batches and noise.
    pub seed: u64,
}

impl GeneratorConfig {
    /// Defaults for `kind`.
    pub fn new(kind: GeneratorKind, seed: u64) -> Self {
        Self {
            kind,
            hidden: 128,
            iterations: 3000,
            batch: 512,
            lr: 1e-3,
            diffusion_steps: 100,
            noise_dim: 4,
            seed,
        }
    }
}

/// The trained network of a generator.
#[derive(Debug)]
enum Fitted {
    /// Denoiser, schedule and the range of the standardized training residuals.
    Diffusion(nets::Mlp3, diffusion::Schedule, (f32, f32)),
    Gan(nets::Mlp3),
}

/// A trained residual generator.
#[derive(Debug)]
pub struct ResidualGenerator {
    /// Its settings.
    pub config: GeneratorConfig,
    /// Context standardization (training residuals).
    pub scale: ContextScale,
    /// Mean of the training residuals, m.
    pub residual_mean_m: f64,
    /// Standard deviation of the training residuals, m.
    pub residual_std_m: f64,
    /// Wall time of training, s.
    pub fit_seconds: f64,
    fitted: Fitted,
}

/// Rows sampled without replacement, reshuffled after each pass.
pub(crate) struct Batches {
    order: Vec<usize>,
    at: usize,
    batch: usize,
}

impl Batches {
    pub(crate) fn new(n: usize, batch: usize) -> Self {
        Self {
            order: (0..n).collect(),
            at: n,
            batch: batch.min(n).max(1),
        }
    }

    pub(crate) fn next(&mut self, rng: &mut ChaCha8Rng) -> Vec<usize> {
        if self.at + self.batch > self.order.len() {
            self.order.shuffle(rng);
            self.at = 0;
        }
        self.at += self.batch;
        self.order[self.at - self.batch..self.at].to_vec()
    }
}

/// `n` standard normal values.
pub(crate) fn normal_vec(rng: &mut ChaCha8Rng, n: usize) -> Vec<f32> {
    (0..n)
        .map(|_| <StandardNormal as Distribution<f32>>::sample(&StandardNormal, rng))
        .collect()
}

/// A `[rows, width]` tensor from row-major values.
pub(crate) fn rows_tensor(v: Vec<f32>, width: usize, device: &Device) -> Tensor<2> {
    let rows = v.len() / width.max(1);
    Tensor::from_data(TensorData::new(v, [rows, width]), device)
}

/// Contexts sampled per chunk (bounds the memory of the denoiser's activations).
const SAMPLE_CHUNK: usize = 8192;

impl ResidualGenerator {
    /// Trains a generator on the residuals of `train` (`progress`: a bar on stderr).
    pub fn fit(
        train: &ResidualSet,
        cfg: &GeneratorConfig,
        progress: bool,
    ) -> Result<Self, NnError> {
        if train.len() < 2 {
            return Err(NnError::Input(format!(
                "{} needs at least two training residuals, got {}",
                cfg.kind.name(),
                train.len()
            )));
        }
        let start = Instant::now();
        let scale = ContextScale::fit(train);
        let n = train.len() as f64;
        let mean = train.residual_m.iter().sum::<f64>() / n;
        let std = (train
            .residual_m
            .iter()
            .map(|r| (r - mean).powi(2))
            .sum::<f64>()
            / (n - 1.0))
            .sqrt()
            .max(1e-4);
        let x0: Vec<f32> = train
            .residual_m
            .iter()
            .map(|r| ((r - mean) / std) as f32)
            .collect();
        let feats = features(&scale, &train.context);
        let bar = crate::progress_bar(
            progress,
            cfg.iterations,
            &format!(
                "{} {{bar:30}} {{pos}}/{{len}} {{msg}} ({{elapsed}}, eta {{eta}})",
                cfg.kind.name()
            ),
        );
        let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
        let fitted = match cfg.kind {
            GeneratorKind::Diffusion => {
                let (net, schedule) = diffusion::train(&x0, &feats, cfg, &mut rng, &bar);
                let lo = x0.iter().copied().fold(f32::INFINITY, f32::min);
                let hi = x0.iter().copied().fold(f32::NEG_INFINITY, f32::max);
                let margin = 0.1 * (hi - lo);
                Fitted::Diffusion(net, schedule, (lo - margin, hi + margin))
            }
            GeneratorKind::WganGp | GeneratorKind::CrmsGan => {
                let game = if cfg.kind == GeneratorKind::WganGp {
                    gan::Game::WganGp
                } else {
                    gan::Game::Crms
                };
                Fitted::Gan(gan::train(game, &x0, &feats, cfg, &mut rng, &bar))
            }
        };
        bar.finish_and_clear();
        Ok(Self {
            config: *cfg,
            scale,
            residual_mean_m: mean,
            residual_std_m: std,
            fit_seconds: start.elapsed().as_secs_f64(),
            fitted,
        })
    }

    /// One residual, m, per context, drawn with `seed`.
    pub fn sample(&self, contexts: &[ResidualContext], seed: u64) -> Vec<f64> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut out = Vec::with_capacity(contexts.len());
        for chunk in contexts.chunks(SAMPLE_CHUNK) {
            let feats = features(&self.scale, chunk);
            let x = match &self.fitted {
                Fitted::Diffusion(net, schedule, range) => {
                    diffusion::sample(net, schedule, &feats, *range, &mut rng)
                }
                Fitted::Gan(g) => gan::sample(g, &feats, self.config.noise_dim, &mut rng),
            };
            out.extend(
                x.iter()
                    .map(|&v| self.residual_mean_m + self.residual_std_m * v as f64),
            );
        }
        out
    }
}

/// Feature rows of `contexts`.
fn features(scale: &ContextScale, contexts: &[ResidualContext]) -> Vec<Vec<f32>> {
    contexts
        .iter()
        .map(|c| {
            let mut v = Vec::with_capacity(scale.width());
            scale.features(c, &mut v);
            v
        })
        .collect()
}
