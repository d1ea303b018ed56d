//! Residual generators and augmentation: the critic's sample gradient against a numerical
//! derivative, the noise schedule, each generator learning a conditional shift, the
//! augmentation's mixture formula and sparsity pattern, and the range rate.

use aoifusion_eval::pipeline::{prepare, PipelineConfig};
use aoifusion_nn::data::{range_rate_m_per_step, Part};
use aoifusion_nn::residual::augment::{
    training_residuals, AugmentConfig, Augmenter, WindowAugment,
};
use aoifusion_nn::residual::context::{ResidualContext, ResidualSet};
use aoifusion_nn::residual::diffusion::Schedule;
use aoifusion_nn::residual::nets::Critic;
use aoifusion_nn::residual::{GeneratorConfig, GeneratorKind, ResidualGenerator};
use burn::prelude::*;
use burn::tensor::{Distribution, TensorData};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

#[test]
fn the_critics_input_gradient_equals_a_numerical_derivative() {
    let device = aoifusion_nn::device::compute_device();
    let critic = Critic::new(4, 16, &device);
    let x = Tensor::<2>::random([8, 4], Distribution::Normal(0.0, 1.0), &device);
    let (_, grad) = critic.forward_with_input_gradient(x.clone());
    let g: Vec<f32> = grad.into_data().try_to_vec().unwrap();
    let h = 1e-2f32;
    for col in 0..4 {
        let mut step = vec![0.0f32; 32];
        for r in 0..8 {
            step[r * 4 + col] = h;
        }
        let step = Tensor::<2>::from_data(TensorData::new(step, [8, 4]), &device);
        let numeric = (critic.forward(x.clone() + step.clone()) - critic.forward(x.clone() - step))
            / (2.0 * h);
        let n: Vec<f32> = numeric.into_data().try_to_vec().unwrap();
        for r in 0..8 {
            let (a, b) = (g[r * 4 + col], n[r]);
            // exact up to rounding unless a leaky-ReLU kink lies within +-h
            assert!(
                (a - b).abs() < 2e-2 * (1.0 + b.abs()),
                "row {r} col {col}: {a} vs {b}"
            );
        }
    }
}

#[test]
fn the_cosine_schedule_falls_from_one_to_pure_noise() {
    let s = Schedule::cosine(100);
    assert_eq!(s.len(), 100);
    assert!(s.alpha_bar[0] > 0.99);
    assert!(s.alpha_bar.windows(2).all(|w| w[1] < w[0]));
    assert!(*s.alpha_bar.last().unwrap() < 1e-3);
}

/// Residuals of two groups: N(0, 0.1) for group 0 and 1 + N(0, 0.3) for group 1.
fn two_groups(n: usize, seed: u64) -> ResidualSet {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut set = ResidualSet::new(vec!["a".into(), "b".into()]);
    for i in 0..n {
        let group = i % 2;
        let z: f64 = rng.sample(rand_distr::StandardNormal);
        let r = if group == 0 { 0.1 * z } else { 1.0 + 0.3 * z };
        set.push(
            r,
            ResidualContext {
                speed_mps: rng.random::<f64>(),
                accel_mps2: 0.0,
                group,
                visible_share: 1.0,
                prev_aoi_steps: 1.0,
                range_m: 10.0,
            },
        );
    }
    set
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

#[test]
fn every_generator_learns_the_conditional_shift() {
    let train = two_groups(2000, 1);
    for kind in GeneratorKind::ALL {
        let cfg = GeneratorConfig {
            hidden: 32,
            iterations: if kind == GeneratorKind::Diffusion {
                800
            } else {
                2000
            },
            batch: 256,
            diffusion_steps: 50,
            ..GeneratorConfig::new(kind, 7)
        };
        let g = ResidualGenerator::fit(&train, &cfg, false).unwrap();
        let ctx = |group| ResidualContext {
            group,
            ..train.context[0]
        };
        let a = g.sample(&vec![ctx(0); 400], 3);
        let b = g.sample(&vec![ctx(1); 400], 3);
        let (ma, mb) = (mean(&a), mean(&b));
        assert!(
            ma.abs() < 0.3 && (mb - 1.0).abs() < 0.3,
            "{kind:?}: {ma} {mb}"
        );
        // same seed, same samples
        assert_eq!(a, g.sample(&vec![ctx(0); 400], 3), "{kind:?}");
    }
}

#[test]
fn augmentation_mixes_real_and_fake_residuals_on_valid_points_only() {
    let scenario = aoifusion_sim::Scenario::builtin("nordkette").unwrap();
    let rec = aoifusion_sim::simulate(&scenario, 2).unwrap();
    let prep = prepare(&rec, &PipelineConfig::default()).unwrap();
    let reference = aoifusion_preprocess::GridReference::from_recording(&rec, &prep.grid);
    let grid = &prep.grid;
    let parts = [Part {
        grid,
        reference: &reference,
        uwb_fix_m: &prep.uwb.estimate.pos_m,
        steps: prep.split.train.clone(),
    }];
    let train = training_residuals(&parts);
    assert!(train.len() > 1000);
    let cfg = GeneratorConfig {
        hidden: 16,
        iterations: 20,
        ..GeneratorConfig::new(GeneratorKind::CrmsGan, 0)
    };
    let g = ResidualGenerator::fit(&train, &cfg, false).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    // alpha_gan = 0: the augmented range is r_geom + eps_real, the measured range itself
    let real_only = AugmentConfig {
        alpha_gan: 0.0,
        window_prob_start: 1.0,
        window_prob_end: 1.0,
        ..AugmentConfig::new(GeneratorKind::CrmsGan)
    };
    let aug = Augmenter::new(&parts, &g, real_only, 9);
    let (t0, window) = (prep.split.train.start + 100, 200);
    let over = aug.overrides(0, t0, window, 0, &mut rng).unwrap();
    let valid = (t0 + 1..=t0 + window)
        .flat_map(|k| (0..grid.anchor_ids.len()).map(move |a| (k, a)))
        .filter(|&(k, a)| grid.mask[k][a] && reference.at(k).is_some())
        .count();
    let share = over.len() as f64 / valid as f64;
    assert!((0.04..0.18).contains(&share), "{} of {valid}", over.len());
    for (&(k, a), &d) in &over {
        assert!(grid.mask[k][a], "only ranged points change");
        assert!((d - grid.range_m[k][a]).abs() < 1e-9);
    }
    // alpha_gan = 1: the residual is the fake one, so the ranges change
    let fake_only = AugmentConfig {
        alpha_gan: 1.0,
        ..real_only
    };
    let aug = Augmenter::new(&parts, &g, fake_only, 9);
    let over = aug.overrides(0, t0, window, 0, &mut rng).unwrap();
    assert!(over
        .iter()
        .any(|(&(k, a), &d)| (d - grid.range_m[k][a]).abs() > 1e-6));
    // the curriculum: never selected at probability 0
    let never = Augmenter::new(
        &parts,
        &g,
        AugmentConfig {
            window_prob_start: 0.0,
            window_prob_end: 0.0,
            ..real_only
        },
        9,
    );
    assert!(never.overrides(0, t0, window, 5, &mut rng).is_none());
}

#[test]
fn the_range_rate_is_the_change_over_its_baseline_per_step() {
    let scenario = aoifusion_sim::Scenario::builtin("nordkette").unwrap();
    let rec = aoifusion_sim::simulate(&scenario, 2).unwrap();
    let prep = prepare(&rec, &PipelineConfig::default()).unwrap();
    let g = &prep.grid;
    for baseline in [1, 20] {
        let (mut checked, mut some) = (0, 0);
        for k in 1..g.len() {
            for a in 0..g.anchor_ids.len() {
                // the anchor's last range at or before k, and its last one at least
                // `baseline` steps before that
                let last = (0..=k).rev().find(|&j| g.mask[j][a]);
                let prev =
                    last.and_then(|l| (0..=l.checked_sub(baseline)?).rev().find(|&j| g.mask[j][a]));
                let expect = match (last, prev) {
                    (Some(l), Some(p)) => {
                        Some((g.range_m[l][a] - g.range_m[p][a]) / (l - p) as f64)
                    }
                    _ => None,
                };
                let got = range_rate_m_per_step(g, k, a, baseline);
                match (expect, got) {
                    (Some(e), Some(r)) => {
                        assert!(
                            (e - r).abs() < 1e-9,
                            "baseline {baseline} step {k} anchor {a}"
                        );
                        some += 1;
                    }
                    (None, None) => {}
                    other => panic!("baseline {baseline} step {k} anchor {a}: {other:?}"),
                }
                checked += 1;
            }
            if checked > 3000 {
                break;
            }
        }
        assert!(some > 1000, "baseline {baseline}: only {some} rates");
    }
}
