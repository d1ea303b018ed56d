//! Conditional GANs of one standardized residual: WGAN-GP (Gulrajani et al.: critic with a
//! gradient penalty, five critic steps per generator step, Adam with betas 0.5 / 0.9)
//! and CRMS-GAN, our documented reading of the paper's unnamed baseline: a conditional GAN
//! (non-saturating logistic loss) whose generator also matches the residual statistics of
//! the real batch (mean, standard deviation and every order statistic).

use burn::optim::{AdamConfig, GradientsParams};
use burn::prelude::*;
use burn::tensor::activation::softplus;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::nets::{Critic, Mlp3};
use super::{normal_vec, rows_tensor, Batches, GeneratorConfig};

/// WGAN-GP's penalty weight.
pub const GP_LAMBDA: f64 = 10.0;
/// WGAN-GP's critic steps per generator step.
pub const CRITIC_STEPS: usize = 5;
/// WGAN-GP's learning rate (Gulrajani et al.: 1e-4).
pub const WGAN_LR: f64 = 1e-4;
/// CRMS-GAN's weight of the statistics-matching term.
pub const STATS_WEIGHT: f64 = 1.0;

/// Which adversarial game.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Game {
    /// Wasserstein critic with gradient penalty.
    WganGp,
    /// Logistic discriminator plus residual-statistics matching.
    Crms,
}

/// Generator input rows [z, context].
fn generator_rows(z: &[f32], feats: &[&[f32]], noise_dim: usize) -> (Vec<f32>, usize) {
    let width = noise_dim + feats.first().map_or(0, |f| f.len());
    let mut rows = Vec::with_capacity(feats.len() * width);
    for (i, f) in feats.iter().enumerate() {
        rows.extend_from_slice(&z[i * noise_dim..(i + 1) * noise_dim]);
        rows.extend_from_slice(f);
    }
    (rows, width)
}

/// Generated standardized residuals `[N, 1]` for the context rows `feats`.
fn generate(
    g: &Mlp3,
    feats: &[&[f32]],
    noise_dim: usize,
    rng: &mut ChaCha8Rng,
    device: &Device,
) -> Tensor<2> {
    let z = normal_vec(rng, feats.len() * noise_dim);
    let (rows, w) = generator_rows(&z, feats, noise_dim);
    g.forward(rows_tensor(rows, w, device))
}

/// The context rows of a batch as one `[N, width]` tensor (built once per batch, shared by
/// every critic input of that batch).
fn context_tensor(feats: &[&[f32]], device: &Device) -> Tensor<2> {
    let w = feats.first().map_or(0, |f| f.len());
    let c: Vec<f32> = feats.iter().flat_map(|f| f.iter().copied()).collect();
    rows_tensor(c, w, device)
}

/// Critic input `[x, context]` from samples `[N, 1]` and the batch's context tensor.
fn critic_input(x: Tensor<2>, ctx: &Tensor<2>) -> Tensor<2> {
    Tensor::cat(vec![x, ctx.clone()], 1)
}

/// Mean, standard deviation and sorted values matched between two `[N, 1]` batches.
fn statistics_gap(fake: Tensor<2>, real: Tensor<2>) -> Tensor<1> {
    let moments = |x: Tensor<2>| {
        let m = x.clone().mean();
        let d = x - m.clone().reshape([1, 1]);
        (m, (d.clone() * d).mean().sqrt())
    };
    let (mf, sf) = moments(fake.clone());
    let (mr, sr) = moments(real.clone());
    let order = fake.sort(0) - real.sort(0);
    let sq = |t: Tensor<1>| t.clone() * t;
    sq(mf - mr) + sq(sf - sr) + (order.clone() * order).mean()
}

/// Trains a generator by `game` on standardized residuals `x0` with context rows `feats`.
pub(super) fn train(
    game: Game,
    x0: &[f32],
    feats: &[Vec<f32>],
    cfg: &GeneratorConfig,
    rng: &mut ChaCha8Rng,
    bar: &indicatif::ProgressBar,
) -> Mlp3 {
    let device = crate::device::compute_device().autodiff();
    device.seed(cfg.seed);
    let width = feats[0].len();
    let mut g = Mlp3::new(cfg.noise_dim + width, cfg.hidden, &device);
    let mut d = Critic::new(1 + width, cfg.hidden, &device);
    let (lr, beta_2, critic_steps) = match game {
        Game::WganGp => (WGAN_LR, 0.9, CRITIC_STEPS),
        Game::Crms => (2e-4, 0.999, 1),
    };
    let adam = || AdamConfig::new().with_beta_1(0.5).with_beta_2(beta_2);
    let (mut opt_g, mut opt_d) = (adam().init(), adam().init());
    let mut batches = Batches::new(x0.len(), cfg.batch);
    for it in 0..cfg.iterations {
        // critic / discriminator
        let mut d_loss_value = 0.0;
        for _ in 0..critic_steps {
            let idx = batches.next(rng);
            let f: Vec<&[f32]> = idx.iter().map(|&i| feats[i].as_slice()).collect();
            let ctx = context_tensor(&f, &device);
            let real = rows_tensor(idx.iter().map(|&i| x0[i]).collect(), 1, &device);
            let fake = generate(&g, &f, cfg.noise_dim, rng, &device).detach();
            let d_loss = match game {
                Game::WganGp => {
                    let u: Vec<f32> = idx.iter().map(|_| rng.random::<f32>()).collect();
                    let u = rows_tensor(u, 1, &device);
                    let mix = real.clone() * u.clone() + fake.clone() * (u.neg() + 1.0);
                    // the norm over the whole critic input (sample and context; real and
                    // generated share the context), as conditional WGAN-GP implementations
                    // do: with the sample's derivative alone, a one-dimensional critic cannot
                    // turn its slope around without passing |dD/dx| = 0, which the penalty
                    // bars (measured: the critic stayed on the wrong side of the data and the
                    // generator drifted away)
                    let (_, grad) = d.forward_with_input_gradient(critic_input(mix, &ctx));
                    let gap = (grad.clone() * grad).sum_dim(1).sqrt() - 1.0;
                    d.forward(critic_input(fake, &ctx)).mean()
                        - d.forward(critic_input(real, &ctx)).mean()
                        + (gap.clone() * gap).mean() * GP_LAMBDA
                }
                Game::Crms => {
                    softplus(d.forward(critic_input(real, &ctx)).neg(), 1.0).mean()
                        + softplus(d.forward(critic_input(fake, &ctx)), 1.0).mean()
                }
            };
            d_loss_value = d_loss.clone().into_scalar::<f32>();
            let grads = GradientsParams::from_grads(d_loss.backward(), &d);
            d = opt_d.step(lr, d, grads);
        }
        // generator
        let idx = batches.next(rng);
        let f: Vec<&[f32]> = idx.iter().map(|&i| feats[i].as_slice()).collect();
        let fake = generate(&g, &f, cfg.noise_dim, rng, &device);
        let score = d.forward(critic_input(fake.clone(), &context_tensor(&f, &device)));
        let g_loss = match game {
            Game::WganGp => score.mean().neg(),
            Game::Crms => {
                let real = rows_tensor(idx.iter().map(|&i| x0[i]).collect(), 1, &device);
                softplus(score.neg(), 1.0).mean() + statistics_gap(fake, real) * STATS_WEIGHT
            }
        };
        if it % 50 == 0 {
            bar.set_message(format!(
                "critic {d_loss_value:.4} generator {:.4}",
                g_loss.clone().into_scalar::<f32>()
            ));
        }
        let grads = GradientsParams::from_grads(g_loss.backward(), &g);
        g = opt_g.step(lr, g, grads);
        bar.inc(1);
    }
    g.valid()
}

/// One standardized residual per context row from a trained generator.
pub(super) fn sample(
    g: &Mlp3,
    feats: &[Vec<f32>],
    noise_dim: usize,
    rng: &mut ChaCha8Rng,
) -> Vec<f32> {
    let f: Vec<&[f32]> = feats.iter().map(|v| v.as_slice()).collect();
    generate(g, &f, noise_dim, rng, &crate::device::compute_device())
        .into_data()
        .try_to_vec::<f32>()
        .expect("f32 output")
}
