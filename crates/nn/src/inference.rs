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
    norm.check(grid)?;
    if uwb_fix_m.len() != grid.len() {
        return Err(NnError::Input(format!(
            "{} UWB fixes for a grid of {} steps",
            uwb_fix_m.len(),
            grid.len()
        )));
    }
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
                info: Default::default(),
            },
            alpha,
        });
    }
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
    for group in groups.filter(|g| !g.is_empty()) {
        let items: Vec<(&Part, usize)> = group.iter().map(|&(_, t0)| (&part, t0)).collect();
        let batch = make_batch(&items, norm, window, &device);
        let (dp_g, alpha_g) = model.increments(&batch);
        let dp_g = to_vec(dp_g)?;
        let al_g = alpha_g.map(to_vec).transpose()?;
        for (j, &(w, _)) in group.iter().enumerate() {
            dp[w * window * 3..(w + 1) * window * 3]
                .copy_from_slice(&dp_g[j * window * 3..(j + 1) * window * 3]);
            if let Some(al_g) = &al_g {
                al.get_or_insert_with(|| vec![f32::NAN; starts.len() * window])
                    [w * window..(w + 1) * window]
                    .copy_from_slice(&al_g[j * window..(j + 1) * window]);
            }
        }
    }
    let mut p = start_m;
    pos[segment.start] = Some(p);
    for (w, &t0) in starts.iter().enumerate() {
        for k in 0..window {
            let step = t0 + k + 1;
            if step >= segment.end {
                break;
            }
            let i = (w * window + k) * 3;
            p += Vec3::new(dp[i] as f64, dp[i + 1] as f64, dp[i + 2] as f64);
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
            info: Default::default(),
        },
        alpha,
    })
}
