//! Training-time residual augmentation (paper, AoI-FusionNet-DGAN): in a selected training
//! window, about 10 % of the valid points get eps_mix = (1 - alpha_gan) eps_real +
//! alpha_gan eps_fake and the range d_aug = r_geom + eps_mix; the sparsity pattern stays.
//! A curriculum raises the probability that a window is selected over the epochs.
//!
//! The fake residuals are drawn once before training ([`FAKES_PER_POINT`] per valid point,
//! conditioned on that point's context) and picked at random per use, so an epoch costs no
//! generator evaluation and the run stays deterministic.

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::context::{grid_point, ResidualSet};
use super::{GeneratorKind, ResidualGenerator};
use crate::data::{Part, RangeOverrides};

/// Fake residuals drawn per valid training point.
pub const FAKES_PER_POINT: usize = 4;

/// Augmentation settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AugmentConfig {
    /// The generator of the fake residuals.
    pub generator: GeneratorKind,
    /// alpha_gan, the weight of the fake residual in the mixture (default 0.5).
    pub alpha_gan: f64,
    /// Share of a selected window's valid points that are perturbed (default 0.1).
    pub point_share: f64,
    /// Probability that a window is selected in the first epoch (default 0.1) ...
    pub window_prob_start: f64,
    /// ... rising linearly to this (default 0.5) ...
    pub window_prob_end: f64,
    /// ... over this many epochs (default 20).
    pub curriculum_epochs: usize,
}

impl AugmentConfig {
    /// Defaults with `generator`.
    pub fn new(generator: GeneratorKind) -> Self {
        Self {
            generator,
            alpha_gan: 0.5,
            point_share: 0.1,
            window_prob_start: 0.1,
            window_prob_end: 0.5,
            curriculum_epochs: 20,
        }
    }

    /// Probability that a window is augmented in `epoch` (0-based).
    pub fn window_probability(&self, epoch: usize) -> f64 {
        let x = if self.curriculum_epochs == 0 {
            1.0
        } else {
            (epoch as f64 / self.curriculum_epochs as f64).min(1.0)
        };
        self.window_prob_start + (self.window_prob_end - self.window_prob_start) * x
    }
}

/// One valid training point with what its augmentation needs.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Point {
    r_geom_m: f64,
    residual_m: f64,
    fakes_m: [f32; FAKES_PER_POINT],
}

/// Perturbs training windows with a generator's residuals.
#[derive(Debug, Clone)]
pub struct Augmenter {
    /// Settings.
    pub config: AugmentConfig,
    /// Per training part: its valid points by `step * anchors + anchor`.
    points: Vec<Vec<Option<Point>>>,
    anchors: usize,
}

/// Training perturbation of windows (implemented by [`Augmenter`]).
pub trait WindowAugment: Sync + std::fmt::Debug {
    /// Replacement ranges for the window of training part `part` whose inputs are the steps
    /// `t0 + 1 ..= t0 + window`, in `epoch`; `None` leaves it as measured.
    fn overrides(
        &self,
        part: usize,
        t0: usize,
        window: usize,
        epoch: usize,
        rng: &mut ChaCha8Rng,
    ) -> Option<RangeOverrides>;
}

/// The residuals of the valid points of the training parts (what a generator trains on).
pub fn training_residuals(parts: &[Part]) -> ResidualSet {
    let set_of = |p: &Part| ResidualSet::from_grid(p.grid, p.reference, p.steps.clone());
    let mut set = set_of(&parts[0]);
    for p in &parts[1..] {
        set.extend(&set_of(p));
    }
    set
}

impl Augmenter {
    /// Draws the fake residuals of every valid point of `parts` from `generator` with `seed`.
    pub fn new(
        parts: &[Part],
        generator: &ResidualGenerator,
        config: AugmentConfig,
        seed: u64,
    ) -> Self {
        let anchors = parts.first().map_or(0, |p| p.grid.anchor_ids.len());
        let mut points = Vec::with_capacity(parts.len());
        for (i, part) in parts.iter().enumerate() {
            let grid = part.grid;
            let mut keys = Vec::new();
            let mut contexts = Vec::new();
            for k in part.steps.clone() {
                for a in 0..anchors {
                    if let Some((r, ctx)) = grid_point(grid, part.reference, k, a) {
                        keys.push((k, a, r));
                        contexts.push(ctx);
                    }
                }
            }
            let mut fakes = Vec::with_capacity(FAKES_PER_POINT);
            for j in 0..FAKES_PER_POINT {
                fakes.push(
                    generator.sample(&contexts, seed ^ ((i * FAKES_PER_POINT + j) as u64) << 20),
                );
            }
            let mut table = vec![None; grid.len() * anchors];
            for (n, &(k, a, r)) in keys.iter().enumerate() {
                table[k * anchors + a] = Some(Point {
                    r_geom_m: r,
                    residual_m: grid.range_m[k][a] - r,
                    fakes_m: std::array::from_fn(|j| fakes[j][n] as f32),
                });
            }
            points.push(table);
        }
        Self {
            config,
            points,
            anchors,
        }
    }
}

impl WindowAugment for Augmenter {
    fn overrides(
        &self,
        part: usize,
        t0: usize,
        window: usize,
        epoch: usize,
        rng: &mut ChaCha8Rng,
    ) -> Option<RangeOverrides> {
        if rng.random::<f64>() >= self.config.window_probability(epoch) {
            return None;
        }
        let table = self.points.get(part)?;
        let alpha = self.config.alpha_gan;
        let mut out = RangeOverrides::new();
        for k in t0 + 1..=t0 + window {
            for a in 0..self.anchors {
                let Some(p) = table.get(k * self.anchors + a).copied().flatten() else {
                    continue;
                };
                if rng.random::<f64>() < self.config.point_share {
                    let fake = p.fakes_m[rng.random_range(0..FAKES_PER_POINT)] as f64;
                    let mix = (1.0 - alpha) * p.residual_m + alpha * fake;
                    out.insert((k, a), p.r_geom_m + mix);
                }
            }
        }
        Some(out)
    }
}
