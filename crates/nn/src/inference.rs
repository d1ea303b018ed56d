//! Inference: increments over consecutive windows of a segment, chained from the true
//! position at the segment's first step (SPEC: absolute protocol), with the gate weights.

use std::ops::Range;

use aoifusion_core::Vec3;
use aoifusion_estimate::Estimate;
use aoifusion_preprocess::{GridReference, TimeGrid};
use burn::prelude::*;

use crate::data::{make_batch, Normalization, Part};
use crate::training::WindowNet;
use crate::NnError;

/// A prediction over a segment.
#[derive(Debug, Clone, PartialEq)]
pub struct Prediction {
    /// Chained positions on the grid (inside the segment), m.
    pub estimate: Estimate,
    /// IMU gate weight alpha_t per grid step (None outside the segment, or for a network
    /// without a gate); w_UWB = 1 - alpha.
    pub alpha: Vec<Option<f64>>,
}

/// Predicts over `segment`: windows of `window` steps tiled from its start (each from a zero
/// LSTM state before its context steps, as in training), positions chained from `start_m`,
/// the position at the segment's first step (the reference there under the evaluation
/// protocols; a classical estimate without one).
#[allow(clippy::too_many_arguments)]
pub fn predict<N: WindowNet>(
    model: &N,
    norm: &Normalization,
    grid: &TimeGrid,
    uwb_fix_m: &[Option<Vec3>],
    start_m: Vec3,
    segment: Range<usize>,
    window: usize,
    method: &str,
) -> Result<Prediction, NnError> {
    check_inputs(norm, grid, uwb_fix_m)?;
    let n = grid.len();
    let mut pos = vec![None; n];
    let mut alpha = vec![None; n];
    if segment.is_empty() {
        return Ok(Prediction {
            estimate: Estimate {
                method: method.into(),
                pos_m: pos,
                covered: vec![false; n],
                attitude: Vec::new(),
                pos_sigma_m: Vec::new(),
                spread_m: Vec::new(),
                info: Default::default(),
            },
            alpha,
        });
    }
    let outs = window_outputs(model, norm, grid, uwb_fix_m, &segment, window)?;
    let (starts, dp, al) = (&outs.starts, &outs.dp, &outs.alpha);
    let mut p = start_m;
    pos[segment.start] = Some(p);
    for (w, &t0) in starts.iter().enumerate() {
        for k in 0..window {
            let step = t0 + k + 1;
            if step >= segment.end {
                break;
            }
            let i = (w * window + k) * 3;
            p += vec3(&dp[i..i + 3]);
            pos[step] = Some(p);
            alpha[step] = al.as_ref().map(|al| al[w * window + k] as f64);
        }
    }
    let covered = pos.iter().map(Option::is_some).collect();
    Ok(Prediction {
        estimate: Estimate {
            method: method.into(),
            pos_m: pos,
            covered,
            attitude: Vec::new(),
            pos_sigma_m: Vec::new(),
            spread_m: Vec::new(),
            info: Default::default(),
        },
        alpha,
    })
}

/// The outputs over windows of `window` steps tiled from the segment's start, flat in window
/// order (`[window][step][axis]`).
struct TiledOutputs {
    /// Window start steps.
    starts: Vec<usize>,
    /// Increments, m.
    dp: Vec<f32>,
    /// Gate weights (per step), for a network with a gate.
    alpha: Option<Vec<f32>>,
    /// Increment variances, m^2, for a network with a variance head.
    var: Option<Vec<f32>>,
}

/// Refuses a grid the model was not trained for and fixes that are not on the grid.
fn check_inputs(
    norm: &Normalization,
    grid: &TimeGrid,
    uwb_fix_m: &[Option<Vec3>],
) -> Result<(), NnError> {
    norm.check(grid)?;
    if uwb_fix_m.len() != grid.len() {
        return Err(NnError::Input(format!(
            "{} UWB fixes for a grid of {} steps",
            uwb_fix_m.len(),
            grid.len()
        )));
    }
    Ok(())
}

fn vec3(v: &[f32]) -> Vec3 {
    Vec3::new(v[0] as f64, v[1] as f64, v[2] as f64)
}

/// Runs `model` over the windows of `window` steps tiled from `segment`'s start (each from a
/// zero LSTM state before its context steps, as in training).
fn window_outputs<N: WindowNet>(
    model: &N,
    norm: &Normalization,
    grid: &TimeGrid,
    uwb_fix_m: &[Option<Vec3>],
    segment: &Range<usize>,
    window: usize,
) -> Result<TiledOutputs, NnError> {
    let device = crate::device::compute_device();
    let starts: Vec<usize> = (segment.start..segment.end)
        .step_by(window.max(1))
        .collect();
    let to_vec = |t: Tensor<3>| {
        t.into_data()
            .try_to_vec::<f32>()
            .map_err(|e| NnError::Input(format!("{e:?}")))
    };
    let none = GridReference::default();
    let part = Part {
        grid,
        reference: &none,
        uwb_fix_m,
        steps: segment.clone(),
    };
    // windows with all their context steps run as one batch; one too close to the grid's
    // start for them (at most the first few) runs alone with the context it has
    let (full, short): (Vec<_>, Vec<_>) = starts
        .iter()
        .copied()
        .enumerate()
        .partition(|&(_, t0)| t0 + 1 >= norm.context_steps);
    let groups = std::iter::once(full).chain(short.into_iter().map(|w| vec![w]));
    let mut dp = vec![0.0f32; starts.len() * window * 3];
    // the gate weights, for a network that has a gate
    let mut al: Option<Vec<f32>> = None;
    let mut var: Option<Vec<f32>> = None;
    for group in groups.filter(|g| !g.is_empty()) {
        let items: Vec<(&Part, usize)> = group.iter().map(|&(_, t0)| (&part, t0)).collect();
        let batch = make_batch(&items, norm, window, &device);
        let out = crate::training::outputs_in_halves(model, &batch);
        let dp_g = to_vec(out.dp)?;
        let al_g = out.alpha.map(to_vec).transpose()?;
        let var_g = out.var.map(to_vec).transpose()?;
        for (j, &(w, _)) in group.iter().enumerate() {
            dp[w * window * 3..(w + 1) * window * 3]
                .copy_from_slice(&dp_g[j * window * 3..(j + 1) * window * 3]);
            if let Some(var_g) = &var_g {
                var.get_or_insert_with(|| vec![f32::NAN; starts.len() * window * 3])
                    [w * window * 3..(w + 1) * window * 3]
                    .copy_from_slice(&var_g[j * window * 3..(j + 1) * window * 3]);
            }
            if let Some(al_g) = &al_g {
                al.get_or_insert_with(|| vec![f32::NAN; starts.len() * window])
                    [w * window..(w + 1) * window]
                    .copy_from_slice(&al_g[j * window..(j + 1) * window]);
            }
        }
    }
    Ok(TiledOutputs {
        starts,
        dp,
        alpha: al,
        var,
    })
}

/// A displacement the network predicts between two grid steps, with its variance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BlockDisplacement {
    /// First grid step.
    pub from_step: usize,
    /// Last grid step (`from_step` + the block's steps).
    pub to_step: usize,
    /// Predicted displacement, m (local frame).
    pub d_m: Vec3,
    /// Its variance per axis, m^2: the sum of the block's increment variances times the
    /// calibration's factor.
    pub var_m2: Vec3,
}

/// The displacements over consecutive blocks of the calibration's steps inside `segment`
/// (windows tiled as by [`predict`]), with their calibrated variances: what a filter fuses.
/// Refuses a model without a variance head.
pub fn predict_displacements<N: WindowNet>(
    model: &N,
    norm: &Normalization,
    grid: &TimeGrid,
    uwb_fix_m: &[Option<Vec3>],
    segment: Range<usize>,
    window: usize,
) -> Result<Vec<BlockDisplacement>, NnError> {
    check_inputs(norm, grid, uwb_fix_m)?;
    let cal = norm.displacement.ok_or_else(|| {
        NnError::Input("the model has no variance head (trained without it)".into())
    })?;
    if segment.is_empty() {
        return Ok(Vec::new());
    }
    let outs = window_outputs(model, norm, grid, uwb_fix_m, &segment, window)?;
    let var = outs
        .var
        .as_ref()
        .ok_or_else(|| NnError::Input("the network predicted no variances".into()))?;
    let block = cal.block_steps.max(1);
    let mut out = Vec::new();
    for (w, &t0) in outs.starts.iter().enumerate() {
        for b in 0..window / block {
            let (from, to) = (t0 + b * block, t0 + (b + 1) * block);
            if to >= segment.end {
                break;
            }
            let (mut d, mut v) = (Vec3::zeros(), Vec3::zeros());
            for k in 0..block {
                let i = (w * window + b * block + k) * 3;
                d += vec3(&outs.dp[i..i + 3]);
                v += vec3(&var[i..i + 3]);
            }
            out.push(BlockDisplacement {
                from_step: from,
                to_step: to,
                d_m: d,
                var_m2: v * cal.variance_scale,
            });
        }
    }
    Ok(out)
}
