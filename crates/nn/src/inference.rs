//! Inference: increments over consecutive windows of a segment, chained from the true
//! position at the segment's first step (SPEC: absolute protocol), with the gate weights.

use std::ops::Range;

use aoifusion_core::Vec3;
use aoifusion_estimate::Estimate;
use aoifusion_preprocess::TimeGrid;
use burn::prelude::*;

use crate::data::{make_batch, Normalization};
use crate::model::AoiFusionNet;
use crate::NnError;

/// A prediction over a segment.
#[derive(Debug, Clone, PartialEq)]
pub struct Prediction {
    /// Chained positions on the grid (inside the segment), m.
    pub estimate: Estimate,
    /// IMU gate weight alpha_t per grid step (None outside the segment); w_UWB = 1 - alpha.
    pub alpha: Vec<Option<f64>>,
}

/// Predicts over `segment`: windows of `window` steps tiled from its start (the LSTM state is
/// reset per window, as in training), positions chained from the reference at the segment's
/// first step (or the origin when it has none).
pub fn predict(
    model: &AoiFusionNet,
    norm: &Normalization,
    grid: &TimeGrid,
    segment: Range<usize>,
    window: usize,
    method: &str,
) -> Result<Prediction, NnError> {
    norm.check(grid)?;
    if model.anchors() != grid.anchor_ids.len() {
        return Err(NnError::Input(format!(
            "the model has {} anchors, the recording {}",
            model.anchors(),
            grid.anchor_ids.len()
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
                info: Vec::new(),
            },
            alpha,
        });
    }
    let device = Device::default();
    let starts: Vec<usize> = (segment.start..segment.end)
        .step_by(window.max(1))
        .collect();
    let batch = make_batch(grid, norm, &starts, window, &device);
    let out = model.forward(batch.imu, batch.range, batch.aoi, batch.mask, batch.avail);
    let dp: Vec<f32> = out
        .dp
        .into_data()
        .try_to_vec::<f32>()
        .map_err(|e| NnError::Input(format!("{e:?}")))?;
    let al: Vec<f32> = out
        .alpha
        .into_data()
        .try_to_vec::<f32>()
        .map_err(|e| NnError::Input(format!("{e:?}")))?;
    let mut p = grid.truth_m[segment.start].unwrap_or_else(Vec3::zeros);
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
            alpha[step] = Some(al[w * window + k] as f64);
        }
    }
    let covered = pos.iter().map(Option::is_some).collect();
    Ok(Prediction {
        estimate: Estimate {
            method: method.into(),
            pos_m: pos,
            covered,
            info: Vec::new(),
        },
        alpha,
    })
}
