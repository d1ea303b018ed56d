//! Range residuals eps = d - r_geom of valid measurements on the time grid, with the context
//! the generators are conditioned on (motion, anchor, visibility pattern, range).

use std::ops::Range;

use aoifusion_preprocess::grid::AOI_NEVER;
use aoifusion_preprocess::{GridReference, TimeGrid};
use serde::{Deserialize, Serialize};

/// Ages of the previous range above this many steps count as this many (an anchor seen for
/// the first time, or after a long outage).
pub const AOI_CAP_STEPS: f64 = 50.0;

/// What a residual is conditioned on.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ResidualContext {
    /// Reference speed at the step, m/s (0 for static measurements).
    pub speed_mps: f64,
    /// Magnitude of the reference acceleration at the step, m/s^2.
    pub accel_mps2: f64,
    /// Group index: the anchor's column on a grid, or the condition (LOS, NLOS) for static files.
    pub group: usize,
    /// Share of the anchors ranged in the step (1 for static measurements).
    pub visible_share: f64,
    /// Steps between this range and the anchor's previous one, capped at [`AOI_CAP_STEPS`].
    pub prev_aoi_steps: f64,
    /// Geometric (true) range, m.
    pub range_m: f64,
}

/// Residuals with their contexts and the names of their groups.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ResidualSet {
    /// Group names (`anchor 3`, `LOS`, ...), indexed by [`ResidualContext::group`].
    pub groups: Vec<String>,
    /// Residuals d - r_geom, m.
    pub residual_m: Vec<f64>,
    /// Their contexts, same order.
    pub context: Vec<ResidualContext>,
}

impl ResidualSet {
    /// An empty set with these groups.
    pub fn new(groups: Vec<String>) -> Self {
        Self {
            groups,
            ..Self::default()
        }
    }

    /// Number of residuals.
    pub fn len(&self) -> usize {
        self.residual_m.len()
    }

    /// True without residuals.
    pub fn is_empty(&self) -> bool {
        self.residual_m.is_empty()
    }

    /// Adds one residual.
    pub fn push(&mut self, residual_m: f64, context: ResidualContext) {
        self.residual_m.push(residual_m);
        self.context.push(context);
    }

    /// Appends the residuals of `other` (the same groups).
    pub fn extend(&mut self, other: &ResidualSet) {
        debug_assert_eq!(self.groups, other.groups);
        self.residual_m.extend(&other.residual_m);
        self.context.extend(&other.context);
    }

    /// The residuals of `grid`'s valid measurements (ranged, with a reference) in `steps`,
    /// grouped by anchor.
    pub fn from_grid(grid: &TimeGrid, reference: &GridReference, steps: Range<usize>) -> Self {
        let mut set = Self::new(
            grid.anchor_ids
                .iter()
                .map(|id| format!("anchor {id}"))
                .collect(),
        );
        for k in steps {
            for a in 0..grid.anchor_ids.len() {
                if let Some((r_geom, ctx)) = grid_point(grid, reference, k, a) {
                    set.push(grid.range_m[k][a] - r_geom, ctx);
                }
            }
        }
        set
    }
}

/// The geometric range and the context of anchor `a`'s measurement at grid step `k`, if it
/// was ranged there and the reference is known.
pub fn grid_point(
    grid: &TimeGrid,
    reference: &GridReference,
    k: usize,
    a: usize,
) -> Option<(f64, ResidualContext)> {
    if !grid.mask.get(k)?[a] || !grid.range_m[k][a].is_finite() {
        return None;
    }
    let p = reference.at(k)?;
    let r_geom = (p - grid.anchor_pos_m[a]).norm();
    let (speed, accel) = motion(grid.dt_s, reference, k);
    let na = grid.anchor_ids.len().max(1);
    let prev = match k.checked_sub(1).map(|j| grid.aoi_steps[j][a]) {
        Some(age) if age != AOI_NEVER => (age as f64 + 1.0).min(AOI_CAP_STEPS),
        _ => AOI_CAP_STEPS,
    };
    Some((
        r_geom,
        ResidualContext {
            speed_mps: speed,
            accel_mps2: accel,
            group: a,
            visible_share: grid.mask[k].iter().filter(|&&m| m).count() as f64 / na as f64,
            prev_aoi_steps: prev,
            range_m: r_geom,
        },
    ))
}

/// Reference speed (central difference) and acceleration magnitude (second difference) at
/// step `k`; one-sided or 0 where neighbours lack a reference.
fn motion(dt: f64, reference: &GridReference, k: usize) -> (f64, f64) {
    let at = |j: Option<usize>| j.and_then(|j| reference.at(j));
    let (prev, here, next) = (at(k.checked_sub(1)), at(Some(k)), at(Some(k + 1)));
    match (prev, here, next) {
        (Some(a), Some(b), Some(c)) => (
            (c - a).norm() / (2.0 * dt),
            (c - 2.0 * b + a).norm() / (dt * dt),
        ),
        (Some(a), Some(b), None) => ((b - a).norm() / dt, 0.0),
        (None, Some(b), Some(c)) => ((c - b).norm() / dt, 0.0),
        _ => (0.0, 0.0),
    }
}

/// Standardization of the continuous context features, fitted on training residuals.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ContextScale {
    /// Means of speed, acceleration, visible share, ln(1 + previous AoI), range.
    pub mean: [f64; 5],
    /// Their standard deviations (at least 1e-3).
    pub std: [f64; 5],
    /// Number of groups (one-hot columns).
    pub groups: usize,
}

fn continuous(c: &ResidualContext) -> [f64; 5] {
    [
        c.speed_mps,
        c.accel_mps2,
        c.visible_share,
        (1.0 + c.prev_aoi_steps).ln(),
        c.range_m,
    ]
}

impl ContextScale {
    /// Fits the scale on `set`.
    pub fn fit(set: &ResidualSet) -> Self {
        let n = set.len().max(1) as f64;
        let mut mean = [0.0; 5];
        let mut std = [1.0; 5];
        for c in &set.context {
            for (m, v) in mean.iter_mut().zip(continuous(c)) {
                *m += v / n;
            }
        }
        if set.len() > 1 {
            let mut var = [0.0; 5];
            for c in &set.context {
                for i in 0..5 {
                    var[i] += (continuous(c)[i] - mean[i]).powi(2) / (n - 1.0);
                }
            }
            for i in 0..5 {
                std[i] = var[i].sqrt().max(1e-3);
            }
        }
        Self {
            mean,
            std,
            groups: set.groups.len(),
        }
    }

    /// Feature width: five standardized values and a one-hot group.
    pub fn width(&self) -> usize {
        5 + self.groups
    }

    /// Appends the features of `c` to `out`.
    pub fn features(&self, c: &ResidualContext, out: &mut Vec<f32>) {
        for (i, v) in continuous(c).into_iter().enumerate() {
            out.push(((v - self.mean[i]) / self.std[i]) as f32);
        }
        out.extend((0..self.groups).map(|g| if g == c.group { 1.0 } else { 0.0 }));
    }
}
