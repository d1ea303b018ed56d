//! Windows of the time grid for the learned methods (AoI-FusionNet, LC-Bi-LSTM), and the
//! normalization fitted on the training parts only.
//!
//! A window starting at grid step t0 holds the inputs of steps t0+1 ..= t0+T and the target
//! increments dp_k = p(t0+k+1) - p(t0+k), k = 0..T: the increment into step t0+k+1 is
//! predicted from data known at that step (causal), and the trajectory is the true p(t0)
//! plus the cumulative sum. With C context steps (`Normalization::context_steps`) the
//! inputs of steps t0+1-C ..= t0 come first: the network runs over them, so that its state
//! at the window's first step has seen the recent past, and predicts nothing for them.

use std::collections::HashMap;
use std::ops::Range;

use aoifusion_core::Vec3;
use aoifusion_preprocess::grid::AOI_NEVER;
use aoifusion_preprocess::{GridReference, TimeGrid};
use burn::prelude::*;
use burn::tensor::TensorData;
use serde::{Deserialize, Serialize};

use crate::NnError;

/// What identifies an anchor to the anchor encoder.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum AnchorInput {
    /// The paper's learned per-anchor embedding (and per-anchor range normalization and AoI
    /// decay): the model knows each anchor by its id and works on that layout only.
    #[default]
    Embedding,
    /// Geometry instead of identity: the anchor's distance and direction from the held
    /// UWB-only fix and the range's residual against that fix, normalized over all anchors,
    /// with one AoI decay for all; the model applies to any anchor layout.
    Geometry,
}

impl AnchorInput {
    /// Its name on the command line and in model folders.
    pub fn name(self) -> &'static str {
        match self {
            AnchorInput::Embedding => "embedding",
            AnchorInput::Geometry => "geometry",
        }
    }
}

impl std::fmt::Display for AnchorInput {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for AnchorInput {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "embedding" => Ok(AnchorInput::Embedding),
            "geometry" => Ok(AnchorInput::Geometry),
            other => Err(format!(
                "unknown anchor input `{other}` (embedding or geometry)"
            )),
        }
    }
}

/// Per-anchor geometry inputs of [`AnchorInput::Geometry`]: distance over its scale, the unit
/// direction from the fix to the anchor (3), and 1 where a fix is held.
pub const GEOMETRY_FEATURES: usize = 5;

/// Normalization and scales fitted on the training part, saved with the model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Normalization {
    /// Anchor ids in column order (a model works only on recordings with the same ones).
    pub anchor_ids: Vec<u32>,
    /// Per-anchor mean of the held range on the training part, m.
    pub range_mean_m: Vec<f64>,
    /// Per-anchor standard deviation of the held range on the training part, m.
    pub range_std_m: Vec<f64>,
    /// Step scale s per axis: 1.5 x the 99th percentile of |dp| on the training part, m.
    pub step_scale_m: [f64; 3],
    /// q_prior: per-anchor training availability averaged over anchors.
    pub q_prior: f64,
    /// AoI values above this (steps) are clipped (exp(-tau/lambda) is 0 there anyway).
    pub aoi_cap_steps: f64,
    /// Grid step, s (the model is tied to it).
    pub dt_s: f64,
    /// Per-axis mean of the held UWB-only fixes on the training parts, m.
    pub uwb_mean_m: [f64; 3],
    /// Per-axis standard deviation of the held UWB-only fixes on the training parts, m.
    pub uwb_std_m: [f64; 3],
    /// Standard deviation of the held range rate over all anchors on the training parts,
    /// m per step (0 in folders written before the range rate existed: no rate input).
    #[serde(default)]
    pub range_rate_std_m: f64,
    /// Baseline of the held range rate, grid steps (1 in folders written before it existed).
    #[serde(default = "one_step")]
    pub range_rate_baseline_steps: usize,
    /// Context steps: the network runs over this many steps of sensor input before each
    /// window's first step and predicts no increments for them (0 in folders written before
    /// it existed).
    #[serde(default)]
    pub context_steps: usize,
    /// What identifies an anchor to the model (`embedding` in folders written before it
    /// existed).
    #[serde(default)]
    pub anchor_input: AnchorInput,
    /// Geometry input: standard deviation of the ranges' residuals against the held fix
    /// over all anchors of the training parts, m.
    #[serde(default = "one_metre")]
    pub residual_std_m: f64,
    /// Geometry input: mean distance from the held fix to the anchors on the training
    /// parts, m.
    #[serde(default = "one_metre")]
    pub distance_scale_m: f64,
    /// Anchor positions of the (first) training recording, m, in `anchor_ids`' order (empty in
    /// folders written before it existed): an embedding model knows its anchors there.
    #[serde(default)]
    pub anchor_pos_m: Vec<[f64; 3]>,
    /// How well a variance head's displacement variances fit the validation windows, and the
    /// factor that calibrates them (none without a variance head).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub displacement: Option<crate::training::DisplacementCalibration>,
}

/// Serde default of the geometry scales in folders written before them.
fn one_metre() -> f64 {
    1.0
}

/// The range of `anchor` at the step it was measured against the distance from the held fix
/// of that step to the anchor (`range_at` gives a step's range), m.
fn geometry_residual(
    part: &Part,
    step: usize,
    anchor: usize,
    range_at: &dyn Fn(usize) -> f64,
) -> Option<f64> {
    let k = last_range_step(part.grid, step, anchor)?;
    let fix = part.uwb_fix_m.get(k).copied().flatten()?;
    let r = range_at(k) - (part.grid.anchor_pos_m[anchor] - fix).norm();
    r.is_finite().then_some(r)
}

/// Serde default of fields added after model folders existed: one step.
pub(crate) fn one_step() -> usize {
    1
}

/// Default baseline of the range rate, grid steps (1 s at 20 Hz): over one step the range
/// noise (about 0.1 m) is as large as the step's range change (about 0.3 m), over twenty
/// steps it is a fortieth of it.
pub const RANGE_RATE_BASELINE_STEPS: usize = 20;

/// Replacement ranges of one window, m, by (grid step, anchor column): residual augmentation
/// replaces measured ranges and the held values and rates follow them.
pub type RangeOverrides = HashMap<(usize, usize), f64>;

/// The step of `anchor`'s last range at or before `step`, if any.
fn last_range_step(grid: &TimeGrid, step: usize, anchor: usize) -> Option<usize> {
    if !grid.held_available(step, anchor) {
        return None;
    }
    step.checked_sub(grid.aoi_steps[step][anchor] as usize)
}

/// Held range rate of `anchor` at `step`, m per grid step: the change from its last range
/// at or before `baseline_steps` steps before its latest range to that latest range, divided
/// by the steps between them, held until the next range; `None` while no such earlier range
/// exists. It gives the network the speed along each anchor's line of sight, which the held
/// range (standardized by a spread of about 100 m) carries only as a 1e-3 change per step.
pub fn range_rate_m_per_step(
    grid: &TimeGrid,
    step: usize,
    anchor: usize,
    baseline_steps: usize,
) -> Option<f64> {
    range_rate_with(grid, step, anchor, baseline_steps, &|k| {
        grid.held_range_m[k][anchor]
    })
}

/// [`range_rate_m_per_step`] with the range measured at step k given by `range_at(k)`.
fn range_rate_with(
    grid: &TimeGrid,
    step: usize,
    anchor: usize,
    baseline_steps: usize,
    range_at: &dyn Fn(usize) -> f64,
) -> Option<f64> {
    let last = last_range_step(grid, step, anchor)?;
    let prev = last_range_step(grid, last.checked_sub(baseline_steps.max(1))?, anchor)?;
    let rate = (range_at(last) - range_at(prev)) / (last - prev) as f64;
    rate.is_finite().then_some(rate)
}

/// Normalized rates are clipped to this many standard deviations (NLOS jumps).
const RATE_CLIP: f64 = 5.0;

/// Normalized residuals of the geometry input are clipped to this many standard deviations
/// (NLOS, and a fix that is far off).
const RESIDUAL_CLIP: f64 = 5.0;

/// Grid steps of one recording: its grid, its held UWB-only fixes and the steps used.
#[derive(Debug, Clone)]
pub struct Part<'a> {
    /// The recording's time grid.
    pub grid: &'a TimeGrid,
    /// Its reference on the grid (the training targets; empty for inference).
    pub reference: &'a GridReference,
    /// Held UWB-only multilateration fix per grid step, local frame, m (LC-Bi-LSTM's input).
    pub uwb_fix_m: &'a [Option<Vec3>],
    /// The steps of this part.
    pub steps: Range<usize>,
}

/// The share of (step, anchor) pairs of `parts` with a range, over every part's own anchors.
fn pooled_availability(parts: &[Part]) -> f64 {
    let (mut ranged, mut pairs) = (0usize, 0usize);
    for p in parts {
        for k in p.steps.clone() {
            ranged += p.grid.mask[k].iter().filter(|&&m| m).count();
            pairs += p.grid.anchor_ids.len();
        }
    }
    ranged as f64 / pairs.max(1) as f64
}

impl Normalization {
    /// Fits the statistics on the grid steps of the training `parts` (all with the same
    /// anchors and grid step as the first), with the range rate over `rate_baseline_steps`.
    pub fn fit(parts: &[Part], rate_baseline_steps: usize) -> Result<Self, NnError> {
        Self::fit_layouts(parts, rate_baseline_steps, false)
    }

    /// The normalization of a model with anchor input `input` fitted on the training `parts`:
    /// [`Normalization::fit`] for the embedding input; for the geometry input, which has no
    /// per-anchor parameters, the parts may have different anchors (several layouts and
    /// routes in one training): its scales pool every part's anchors ([`Self::with_geometry`]),
    /// the gate prior q every part's anchor availability, and the per-anchor range statistics
    /// (which it does not use) are the first layout's.
    pub fn fit_for(
        parts: &[Part],
        rate_baseline_steps: usize,
        input: AnchorInput,
    ) -> Result<Self, NnError> {
        match input {
            AnchorInput::Embedding => Self::fit(parts, rate_baseline_steps),
            AnchorInput::Geometry => {
                Ok(Self::fit_layouts(parts, rate_baseline_steps, true)?.with_geometry(parts))
            }
        }
    }

    fn fit_layouts(
        parts: &[Part],
        rate_baseline_steps: usize,
        any_layout: bool,
    ) -> Result<Self, NnError> {
        let Some(first) = parts.first() else {
            return Err(NnError::Input("no training data".into()));
        };
        let grid = first.grid;
        let na = grid.anchor_ids.len();
        if na == 0 {
            return Err(NnError::Input(
                "the learned methods need at least one anchor".into(),
            ));
        }
        for p in parts {
            if p.grid.imu.is_none() {
                return Err(NnError::Input("aoi-fusionnet needs an IMU".into()));
            }
            if (p.grid.anchor_ids != grid.anchor_ids && !any_layout)
                || (p.grid.dt_s - grid.dt_s).abs() > 1e-9
            {
                return Err(NnError::Input(
                    "every training recording needs the same anchors and grid step".into(),
                ));
            }
        }
        let one_layout = parts.iter().all(|p| p.grid.anchor_ids == grid.anchor_ids);
        // every (part, step) pair of the training data with the first part's anchors
        let steps = || {
            parts
                .iter()
                .filter(|p| p.grid.anchor_ids == grid.anchor_ids)
                .flat_map(|p| p.steps.clone().map(move |k| (p.grid, k)))
        };
        let total = steps().count().max(1) as f64;
        let mut mean = vec![0.0; na];
        let mut std = vec![1.0; na];
        let mut avail = vec![0.0; na];
        for a in 0..na {
            let vals: Vec<f64> = steps()
                .filter(|&(g, k)| g.held_available(k, a))
                .map(|(g, k)| g.held_range_m[k][a])
                .collect();
            avail[a] = steps().filter(|&(g, k)| g.mask[k][a]).count() as f64 / total;
            if vals.len() > 1 {
                let m = vals.iter().sum::<f64>() / vals.len() as f64;
                let s = (vals.iter().map(|v| (v - m).powi(2)).sum::<f64>()
                    / (vals.len() - 1) as f64)
                    .sqrt();
                mean[a] = m;
                std[a] = s.max(1e-3);
            }
        }
        let fixes: Vec<Vec3> = parts
            .iter()
            .flat_map(|p| {
                p.steps
                    .clone()
                    .filter_map(|k| p.uwb_fix_m.get(k).copied().flatten())
            })
            .collect();
        let (mut uwb_mean, mut uwb_std) = ([0.0; 3], [1.0; 3]);
        if fixes.len() > 1 {
            for i in 0..3 {
                let n = fixes.len() as f64;
                let m = fixes.iter().map(|f| f[i]).sum::<f64>() / n;
                let v = fixes.iter().map(|f| (f[i] - m).powi(2)).sum::<f64>() / (n - 1.0);
                uwb_mean[i] = m;
                uwb_std[i] = v.sqrt().max(1e-3);
            }
        }
        let rates: Vec<f64> = parts
            .iter()
            .flat_map(|p| p.steps.clone().map(move |k| (p.grid, k)))
            .flat_map(|(g, k)| {
                (0..g.anchor_ids.len())
                    .filter_map(move |a| range_rate_m_per_step(g, k, a, rate_baseline_steps))
            })
            .collect();
        let rate_std = if rates.len() > 1 {
            (rates.iter().map(|r| r * r).sum::<f64>() / (rates.len() - 1) as f64)
                .sqrt()
                .max(1e-3)
        } else {
            1.0
        };
        let mut scale = [1.0; 3];
        for (i, s) in scale.iter_mut().enumerate() {
            let v: Vec<f64> = parts
                .iter()
                .flat_map(|p| p.steps.clone().map(move |k| (p.reference, k)))
                .filter_map(|(r, k)| Some((r.at(k + 1)? - r.at(k)?)[i].abs()))
                .collect();
            let p = aoifusion_core::stats::nearest_rank(v, 99.0);
            if p.is_finite() && p > 0.0 {
                *s = 1.5 * p;
            }
        }
        Ok(Self {
            anchor_ids: grid.anchor_ids.clone(),
            range_mean_m: mean,
            range_std_m: std,
            step_scale_m: scale,
            q_prior: if one_layout {
                avail.iter().sum::<f64>() / na.max(1) as f64
            } else {
                pooled_availability(parts)
            },
            aoi_cap_steps: 1000.0,
            dt_s: grid.dt_s,
            uwb_mean_m: uwb_mean,
            uwb_std_m: uwb_std,
            range_rate_std_m: rate_std,
            range_rate_baseline_steps: rate_baseline_steps.max(1),
            context_steps: 0,
            anchor_input: AnchorInput::Embedding,
            residual_std_m: 1.0,
            distance_scale_m: 1.0,
            anchor_pos_m: grid.anchor_pos_m.iter().map(|p| [p.x, p.y, p.z]).collect(),
            displacement: None,
        })
    }

    /// The anchors of `grid` (same ids) that lie more than `tolerance_m` from where an
    /// embedding model learned them, with the distance, m: such a model takes the recording
    /// but was never trained on that layout. Empty for the geometry input and for folders
    /// without the positions.
    pub fn moved_anchors(&self, grid: &TimeGrid, tolerance_m: f64) -> Vec<(u32, f64)> {
        if self.anchor_input != AnchorInput::Embedding
            || self.anchor_pos_m.len() != self.anchor_ids.len()
        {
            return Vec::new();
        }
        self.anchor_ids
            .iter()
            .zip(&self.anchor_pos_m)
            .filter_map(|(id, p)| {
                let j = grid.anchor_ids.iter().position(|g| g == id)?;
                let d = (grid.anchor_pos_m[j] - aoifusion_core::Vec3::from(*p)).norm();
                (d > tolerance_m).then_some((*id, d))
            })
            .collect()
    }

    /// Fits the geometry input's scales on the training `parts` and switches to it.
    pub fn with_geometry(self, parts: &[Part]) -> Self {
        let (mut sq, mut n, mut dist, mut nd) = (0.0, 0.0, 0.0, 0.0);
        for p in parts {
            for k in p.steps.clone() {
                let fix = p.uwb_fix_m.get(k).copied().flatten();
                for a in 0..p.grid.anchor_ids.len() {
                    if let Some(f) = fix {
                        dist += (p.grid.anchor_pos_m[a] - f).norm();
                        nd += 1.0;
                    }
                    if p.grid.mask[k][a] {
                        let at = |j: usize| p.grid.held_range_m[j][a];
                        if let Some(r) = geometry_residual(p, k, a, &at) {
                            sq += r * r;
                            n += 1.0;
                        }
                    }
                }
            }
        }
        Self {
            anchor_input: AnchorInput::Geometry,
            residual_std_m: if n > 1.0 {
                (sq / (n - 1.0)).sqrt().max(1e-3)
            } else {
                1.0
            },
            distance_scale_m: if nd > 0.0 { (dist / nd).max(1e-3) } else { 1.0 },
            ..self
        }
    }

    /// Checks that a grid has the same anchors and step as the model was trained with.
    pub fn check(&self, grid: &TimeGrid) -> Result<(), NnError> {
        if self.anchor_input == AnchorInput::Embedding && grid.anchor_ids != self.anchor_ids {
            return Err(NnError::Input(format!(
                "the model was trained with anchors {:?}, the recording has {:?} (a model \
                 trained with --anchor-input geometry applies to any layout)",
                self.anchor_ids, grid.anchor_ids
            )));
        }
        if (grid.dt_s - self.dt_s).abs() > 1e-9 {
            return Err(NnError::Input(format!(
                "the model was trained on a {} s grid, this one is {} s (use the same --grid-hz)",
                self.dt_s, grid.dt_s
            )));
        }
        if grid.imu.is_none() {
            return Err(NnError::Input(
                "aoi-fusionnet needs an IMU, which this recording does not have".into(),
            ));
        }
        Ok(())
    }
}

/// One batch: inputs `[batch, C + T, ...]` (C context steps, then the T window steps) and,
/// for training, the target increments of the window steps.
#[derive(Debug, Clone)]
pub struct Batch {
    /// Context steps C before each window's first step (inputs only, no targets).
    pub context: usize,
    /// Gravity-compensated acceleration, local frame, m/s^2: `[B, C + T, 3]`.
    pub imu: Tensor<3>,
    /// Normalized held range (0 where no value is held yet): `[B, C + T, A]`.
    pub range: Tensor<3>,
    /// Held range rate over its training standard deviation, clipped to +-5 (0 before an
    /// anchor's second range, and everywhere for models without the rate input):
    /// `[B, C + T, A]`.
    pub rate: Tensor<3>,
    /// AoI in steps (clipped): `[B, C + T, A]`.
    pub aoi: Tensor<3>,
    /// 1 where the anchor was ranged in the step: `[B, C + T, A]`.
    pub mask: Tensor<3>,
    /// 1 where a held value exists: `[B, C + T, A]`.
    pub avail: Tensor<3>,
    /// Held UWB-only fix, standardized per axis (0 before the first fix): `[B, C + T, 3]`.
    pub uwb_pos: Tensor<3>,
    /// Geometry input ([`GEOMETRY_FEATURES`] per anchor, zeros where no fix is held):
    /// `[B, C + T, A, 5]`; with it `range` holds the residual against the fix over its
    /// standard deviation. `None` for the embedding input.
    pub geometry: Option<Tensor<4>>,
    /// Target increments of the window steps, m: `[B, T, 3]` (zeros where unknown at
    /// inference).
    pub target: Tensor<3>,
}

impl Batch {
    /// Windows in the batch.
    pub fn len(&self) -> usize {
        self.imu.dims()[0]
    }

    /// Whether the batch holds no window.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The batch's windows `0..at` and `at..`, as two batches.
    pub fn split_at(&self, at: usize) -> (Batch, Batch) {
        let n = self.len();
        let part = |r: Range<usize>| Batch {
            context: self.context,
            imu: self.imu.clone().narrow(0, r.start, r.len()),
            range: self.range.clone().narrow(0, r.start, r.len()),
            rate: self.rate.clone().narrow(0, r.start, r.len()),
            aoi: self.aoi.clone().narrow(0, r.start, r.len()),
            mask: self.mask.clone().narrow(0, r.start, r.len()),
            avail: self.avail.clone().narrow(0, r.start, r.len()),
            uwb_pos: self.uwb_pos.clone().narrow(0, r.start, r.len()),
            geometry: self.geometry.clone().map(|g| g.narrow(0, r.start, r.len())),
            target: self.target.clone().narrow(0, r.start, r.len()),
        };
        (part(0..at), part(at..n))
    }
}

/// Window starts t0 in `segment` with all T + 1 reference points known, every `stride`.
pub fn window_starts(
    reference: &GridReference,
    segment: Range<usize>,
    t: usize,
    stride: usize,
) -> Vec<usize> {
    let mut out = Vec::new();
    let mut t0 = segment.start;
    while t0 + t < segment.end {
        if (t0..=t0 + t).all(|k| reference.at(k).is_some()) {
            out.push(t0);
        }
        t0 += stride.max(1);
    }
    out
}

/// The window steps of a `[B, C + T, ...]` tensor: the T steps after its `context` (C) steps.
pub fn window_steps(x: Tensor<3>, context: usize) -> Tensor<3> {
    let steps = x.dims()[1];
    x.narrow(1, context, steps - context)
}

/// The context steps a batch of windows starting at `starts` gets: `context`, or fewer where
/// a window starts too close to its grid's start to have them all.
pub fn batch_context(context: usize, starts: &[(&Part, usize)]) -> usize {
    starts
        .iter()
        .map(|&(_, t0)| t0 + 1)
        .fold(context, usize::min)
}

/// Builds a batch of windows of length `t` starting at the steps `starts` of their parts'
/// grids: the inputs of the normalization's context steps before t0+1 (or as many as every
/// window has, [`batch_context`]) and of steps t0+1 ..= t0+t, the targets of the latter.
/// Steps past a grid's end are padded with its last step (only for inference).
pub fn make_batch(
    starts: &[(&Part, usize)],
    norm: &Normalization,
    t: usize,
    device: &Device,
) -> Batch {
    make_batch_with(starts, norm, t, norm.context_steps, device, &[])
}

/// [`make_batch`] with at most `context` context steps and replacement ranges for some
/// windows (`overrides[i]` for window i; missing entries leave a window as measured).
pub fn make_batch_with(
    starts: &[(&Part, usize)],
    norm: &Normalization,
    t: usize,
    context: usize,
    device: &Device,
    overrides: &[Option<RangeOverrides>],
) -> Batch {
    let geometry = norm.anchor_input == AnchorInput::Geometry;
    // the embedding input needs the model's anchors (checked); geometry takes any, windows
    // with fewer anchors padded with never-ranged ones
    let na = if geometry {
        starts
            .iter()
            .map(|(p, _)| p.grid.anchor_ids.len())
            .max()
            .unwrap_or(0)
    } else {
        norm.anchor_ids.len()
    };
    let mut geom = Vec::with_capacity(if geometry {
        starts.len() * (context + t) * na * GEOMETRY_FEATURES
    } else {
        0
    });
    let baseline = norm.range_rate_baseline_steps;
    let b = starts.len();
    let context = batch_context(context, starts);
    let steps = context + t;
    let mut uwb = Vec::with_capacity(b * steps * 3);
    let mut rate = Vec::with_capacity(b * steps * na);
    let (mut imu, mut range, mut aoi, mut mask, mut avail, mut target) = (
        Vec::with_capacity(b * steps * 3),
        Vec::with_capacity(b * steps * na),
        Vec::with_capacity(b * steps * na),
        Vec::with_capacity(b * steps * na),
        Vec::with_capacity(b * steps * na),
        Vec::with_capacity(b * t * 3),
    );
    for (w, &(part, t0)) in starts.iter().enumerate() {
        let grid = part.grid;
        let over = overrides.get(w).and_then(|o| o.as_ref());
        let imu_steps = grid.imu.as_ref().expect("checked by Normalization::check");
        let n = grid.len();
        // k counts from the first context step; batch_context keeps t0 + 1 >= context
        for k in 0..steps {
            let s = (t0 + k + 1 - context).min(n - 1);
            let a = imu_steps[s].acc_n_mps2;
            imu.extend([a.x as f32, a.y as f32, a.z as f32]);
            match part.uwb_fix_m.get(s).copied().flatten() {
                Some(p) => uwb.extend(
                    (0..3).map(|i| ((p[i] - norm.uwb_mean_m[i]) / norm.uwb_std_m[i]) as f32),
                ),
                None => uwb.extend([0.0f32; 3]),
            }
            let fix = part.uwb_fix_m.get(s).copied().flatten();
            for j in 0..na {
                if j >= grid.anchor_ids.len() {
                    // padding (geometry input, fewer anchors than the batch): never ranged
                    range.push(0.0);
                    rate.push(0.0);
                    aoi.push(norm.aoi_cap_steps as f32);
                    mask.push(0.0);
                    avail.push(0.0);
                    geom.extend([0.0f32; GEOMETRY_FEATURES]);
                    continue;
                }
                let range_at = |k: usize| match over.and_then(|o| o.get(&(k, j))) {
                    Some(&r) => r,
                    None => grid.held_range_m[k][j],
                };
                let held = grid.held_available(s, j);
                if geometry {
                    range.push(match geometry_residual(part, s, j, &range_at) {
                        Some(r) => {
                            (r / norm.residual_std_m).clamp(-RESIDUAL_CLIP, RESIDUAL_CLIP) as f32
                        }
                        None => 0.0,
                    });
                    match fix {
                        Some(f) => {
                            let d = grid.anchor_pos_m[j] - f;
                            let n = d.norm().max(1e-6);
                            geom.extend([
                                (n / norm.distance_scale_m) as f32,
                                (d.x / n) as f32,
                                (d.y / n) as f32,
                                (d.z / n) as f32,
                                1.0,
                            ]);
                        }
                        None => geom.extend([0.0f32; GEOMETRY_FEATURES]),
                    }
                } else {
                    range.push(match last_range_step(grid, s, j) {
                        Some(k) => {
                            ((range_at(k) - norm.range_mean_m[j]) / norm.range_std_m[j]) as f32
                        }
                        None => 0.0,
                    });
                }
                rate.push(match range_rate_with(grid, s, j, baseline, &range_at) {
                    Some(r) if norm.range_rate_std_m > 0.0 => {
                        (r / norm.range_rate_std_m).clamp(-RATE_CLIP, RATE_CLIP) as f32
                    }
                    _ => 0.0,
                });
                let age = grid.aoi_steps[s][j];
                aoi.push(if age == AOI_NEVER {
                    norm.aoi_cap_steps as f32
                } else {
                    (age as f64).min(norm.aoi_cap_steps) as f32
                });
                mask.push(if grid.mask[s][j] { 1.0 } else { 0.0 });
                avail.push(if held { 1.0 } else { 0.0 });
            }
            let Some(k) = k.checked_sub(context) else {
                continue; // a context step: no target
            };
            let dp = match (part.reference.at(t0 + k + 1), part.reference.at(t0 + k)) {
                (Some(p1), Some(p0)) if t0 + k + 1 < n => p1 - p0,
                _ => Vec3::zeros(),
            };
            target.extend([dp.x as f32, dp.y as f32, dp.z as f32]);
        }
    }
    let t3 = |v: Vec<f32>, c: usize, len: usize| {
        Tensor::<3>::from_data(TensorData::new(v, [b, len, c]), device)
    };
    Batch {
        context,
        imu: t3(imu, 3, steps),
        range: t3(range, na, steps),
        rate: t3(rate, na, steps),
        aoi: t3(aoi, na, steps),
        mask: t3(mask, na, steps),
        avail: t3(avail, na, steps),
        uwb_pos: t3(uwb, 3, steps),
        target: t3(target, 3, t),
        geometry: geometry.then(|| {
            Tensor::<4>::from_data(
                TensorData::new(geom, [b, steps, na, GEOMETRY_FEATURES]),
                device,
            )
        }),
    }
}
