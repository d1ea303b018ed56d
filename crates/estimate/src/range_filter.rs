//! Range-only tightly coupled filter and smoother (`range-ekf`, `range-rts`) for recordings
//! without an IMU: a constant-velocity model with white-noise acceleration, one scalar
//! update per raw range at its own time with the robust noise model of
//! [`crate::measurement`], an optional height prior and optional range-bias states.
//!
//! State x = [p (3), v (3), b (0, 1 or one per anchor)]. Between epochs
//! F = [I, dt I; 0, I] and the exact white-noise-acceleration Q = q [dt^3/3, dt^2/2; dt^2/2, dt]
//! per axis; biases follow a slow random walk.

use aoifusion_core::method_info::{QAccelChoice, RangeBiasReport, RangeUse};
use aoifusion_core::{MethodInfo, Sensors, Vec3};
use aoifusion_preprocess::TimeGrid;
use nalgebra::{DMatrix, DVector};

use crate::measurement::{HeightPrior, RangeModel, RobustDecision, RobustNoise};
use crate::multilateration::Fix;
use crate::rts::{rts_smooth, SmootherNode};
use crate::Estimate;

/// Which range biases are estimated.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BiasMode {
    /// None (ranges taken as unbiased).
    None,
    /// One bias common to all anchors.
    Common,
    /// One bias per anchor.
    PerAnchor,
}

impl std::fmt::Display for BiasMode {
    /// The name `--range-bias` and `range_filter.bias` read.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            BiasMode::None => "none",
            BiasMode::Common => "common",
            BiasMode::PerAnchor => "anchor",
        })
    }
}

impl std::str::FromStr for BiasMode {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "none" => Ok(BiasMode::None),
            "common" => Ok(BiasMode::Common),
            "anchor" => Ok(BiasMode::PerAnchor),
            other => Err(format!(
                "range bias `{other}` is not one of none, common, anchor"
            )),
        }
    }
}

impl BiasMode {
    /// Number of bias states for `n_anchors`.
    pub fn states(&self, n_anchors: usize) -> usize {
        match self {
            BiasMode::None => 0,
            BiasMode::Common => 1,
            BiasMode::PerAnchor => n_anchors,
        }
    }

    /// Index (within the bias block) of anchor `a`'s bias.
    pub fn index(&self, a: usize) -> Option<usize> {
        match self {
            BiasMode::None => None,
            BiasMode::Common => Some(0),
            BiasMode::PerAnchor => Some(a),
        }
    }
}

/// How ranges enter a tightly coupled filter: noise, robust weighting, height prior and
/// range-bias states (shared by the range-only and the IMU-driven filters).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RangeUpdateConfig {
    /// Range noise sigma, m (default 0.15).
    pub sigma_range_m: f64,
    /// Gate and Huber weighting.
    pub robust: RobustNoise,
    /// Optional height prior applied at every grid step (off by default).
    pub height_prior: Option<HeightPrior>,
    /// Range-bias states (default none).
    pub bias: BiasMode,
    /// Prior sigma of each bias, m (default 0.5).
    pub bias_prior_sigma_m: f64,
    /// Bias random walk, m/sqrt(s) (default 1e-3).
    pub bias_walk: f64,
}

impl Default for RangeUpdateConfig {
    fn default() -> Self {
        Self {
            sigma_range_m: 0.15,
            robust: RobustNoise::default(),
            height_prior: None,
            bias: BiasMode::None,
            bias_prior_sigma_m: 0.5,
            bias_walk: 1e-3,
        }
    }
}

impl RangeUpdateConfig {
    /// Method name suffix of these options.
    pub fn suffix(&self) -> String {
        method_suffix(self.height_prior.is_some(), self.bias)
    }
}

/// Range-only filter settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RangeFilterConfig {
    /// White-noise acceleration PSD q, m^2/s^3 (default 1.0; the starting value when
    /// `q_accel_auto` chooses it).
    pub q_accel: f64,
    /// Choose q from [`Q_ACCEL_CANDIDATES_M2_PER_S3`] by the robust likelihood of the
    /// forward filter's range innovations, i.e. from the ranges alone (default true; see
    /// [`select_q_accel`]).
    pub q_accel_auto: bool,
    /// How ranges enter the filter.
    pub ranges: RangeUpdateConfig,
    /// Initial velocity sigma, m/s (default 3).
    pub sigma_v0_mps: f64,
    /// After this many consecutive rejected ranges the position and velocity uncertainty is
    /// inflated (lost-track recovery, default 8).
    pub reject_streak_reset: usize,
    /// Smoother passes (default 1, the plain RTS): pass n + 1 linearizes every range about
    /// the smoothed trajectory of pass n and reweights it by its whitened residual there (an
    /// iterated, Gauss-Newton-like smoother; on the Hanyang runs it changed the RMSE by
    /// -0.010 to +0.006 m, so it is not the default).
    pub smoother_passes: usize,
    /// Gate on the whitened residual in passes after the first (default 25, i.e. 5 sigma).
    pub robust_gate_in_passes: f64,
}

impl Default for RangeFilterConfig {
    fn default() -> Self {
        Self {
            q_accel: 1.0,
            q_accel_auto: true,
            ranges: RangeUpdateConfig::default(),
            sigma_v0_mps: 3.0,
            reject_streak_reset: 8,
            smoother_passes: 1,
            robust_gate_in_passes: 25.0,
        }
    }
}

/// The process-noise PSDs that [`select_q_accel`] compares first, m^2/s^3: factors of two
/// from 1/64 to 16, wide enough for a cable car at cruise and a vehicle that brakes hard; a
/// best value at an edge extends the set on that side.
pub const Q_ACCEL_CANDIDATES_M2_PER_S3: [f64; 11] = [
    0.015625, 0.03125, 0.0625, 0.125, 0.25, 0.5, 1.0, 2.0, 4.0, 8.0, 16.0,
];

/// The process noise chosen by [`select_q_accel`], with the score of every candidate.
#[derive(Debug, Clone, PartialEq)]
pub struct QSelection {
    /// The chosen white-noise acceleration PSD, m^2/s^3.
    pub q_accel: f64,
    /// (candidate q, robust negative log-likelihood of the range innovations), by q: the
    /// [`Q_ACCEL_CANDIDATES_M2_PER_S3`] and any added beyond an edge.
    pub scores: Vec<(f64, f64)>,
}

/// Maximum-likelihood process noise from the ranges alone: runs the forward filter with each
/// candidate q and keeps the one whose range innovations have the smallest robust negative
/// log-likelihood (sum of 0.5 ln S + Huber rho(nu / sqrt S) over every range, gated ones
/// included, so every candidate is scored on the same ranges). The reference trajectory is
/// never used. Ties keep the smaller q.
pub fn select_q_accel<'a>(
    rec: impl Into<Sensors<'a>>,
    grid: &TimeGrid,
    fixes: &[Option<Fix>],
    cfg: &RangeFilterConfig,
) -> QSelection {
    let rec: Sensors = rec.into();
    let score = |candidates: &[f64]| -> Vec<(f64, f64)> {
        // the candidates are independent: one thread each (the same numbers in any order)
        std::thread::scope(|scope| {
            let runs: Vec<_> = candidates
                .iter()
                .map(|&q| {
                    scope.spawn(move || {
                        let c = RangeFilterConfig { q_accel: q, ..*cfg };
                        (
                            q,
                            forward(rec, grid, fixes, &c, None)
                                .counts
                                .neg_log_likelihood,
                        )
                    })
                })
                .collect();
            runs.into_iter()
                .map(|h| h.join().expect("a q candidate's forward pass panicked"))
                .collect()
        })
    };
    // `min_by` keeps the first of equal minima, i.e. the smaller q
    let best = |scores: &[(f64, f64)]| {
        scores
            .iter()
            .filter(|(_, nll)| nll.is_finite())
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|&(q, _)| q)
    };
    let mut scores = score(&Q_ACCEL_CANDIDATES_M2_PER_S3);
    // a best candidate at an edge of the set says the set is too narrow: extend it by
    // factors of two on that side until the best lies inside (or the bound is reached)
    while let Some(q) = best(&scores) {
        let (lo, hi) = (scores[0].0, scores[scores.len() - 1].0);
        let next = if q == hi && hi * 2.0 <= Q_ACCEL_BOUNDS_M2_PER_S3.1 {
            [hi * 2.0, hi * 4.0]
        } else if q == lo && lo / 2.0 >= Q_ACCEL_BOUNDS_M2_PER_S3.0 {
            [lo / 4.0, lo / 2.0]
        } else {
            break;
        };
        scores.extend(score(&next));
        scores.sort_by(|a, b| a.0.total_cmp(&b.0));
    }
    let q_accel = best(&scores).unwrap_or(cfg.q_accel);
    QSelection { q_accel, scores }
}

/// The widest the candidate set of [`select_q_accel`] grows, m^2/s^3.
pub const Q_ACCEL_BOUNDS_M2_PER_S3: (f64, f64) = (1.0 / 4096.0, 4096.0);

/// A range-only configuration with its process noise settled (chosen or fixed), and the
/// `run.json` lines that say which: what [`range_ekf_resolved`] and [`range_rts_resolved`]
/// run, so that the filter and the smoother of one run share one choice.
#[derive(Debug, Clone, PartialEq)]
pub struct ResolvedRangeFilter {
    /// The configuration, `q_accel_auto` off and `q_accel` the value used.
    pub cfg: RangeFilterConfig,
    /// The value used and, when chosen, every candidate's score (for run.json).
    pub q_accel: QAccelChoice,
}

/// `cfg` with q chosen by [`select_q_accel`] when `q_accel_auto` is set.
pub fn resolve_q_accel<'a>(
    rec: impl Into<Sensors<'a>>,
    grid: &TimeGrid,
    fixes: &[Option<Fix>],
    cfg: &RangeFilterConfig,
) -> ResolvedRangeFilter {
    let rec: Sensors = rec.into();
    if !cfg.q_accel_auto {
        return ResolvedRangeFilter {
            cfg: *cfg,
            q_accel: QAccelChoice {
                value_m2_per_s3: cfg.q_accel,
                fixed: true,
                candidates: Vec::new(),
            },
        };
    }
    let sel = select_q_accel(rec, grid, fixes, cfg);
    ResolvedRangeFilter {
        cfg: RangeFilterConfig {
            q_accel: sel.q_accel,
            q_accel_auto: false,
            ..*cfg
        },
        q_accel: QAccelChoice {
            value_m2_per_s3: sel.q_accel,
            fixed: false,
            candidates: sel.scores,
        },
    }
}

/// Method name suffix of the options: `+z` for a height prior, `+bias` / `+bias-anchor` for
/// range-bias states (shared by the range-only and the IMU-driven filters).
pub fn method_suffix(height_prior: bool, bias: BiasMode) -> String {
    let mut s = String::new();
    if height_prior {
        s.push_str("+z");
    }
    match bias {
        BiasMode::None => {}
        BiasMode::Common => s.push_str("+bias"),
        BiasMode::PerAnchor => s.push_str("+bias-anchor"),
    }
    s
}

impl RangeFilterConfig {
    /// Method name suffix of these options.
    pub fn suffix(&self) -> String {
        self.ranges.suffix()
    }
}

/// A range-bias estimate with its sigma, m.
#[derive(Debug, Clone, PartialEq)]
pub struct BiasEstimate {
    /// `common` or the anchor id.
    pub label: String,
    /// Estimate, m.
    pub value_m: f64,
    /// Sigma, m.
    pub sigma_m: f64,
}

/// Output of a filter or smoother run.
#[derive(Debug, Clone, PartialEq)]
pub struct TightOutput {
    /// Positions on the grid.
    pub estimate: Estimate,
    /// Position covariance per grid step (None before initialization).
    pub cov_m2: Vec<Option<nalgebra::Matrix3<f64>>>,
    /// Range-bias estimates (from all data for the smoother, at the end for the filter).
    pub biases: Vec<BiasEstimate>,
    /// Ranges used, down-weighted by Huber, rejected by the gate.
    pub ranges_used: usize,
    /// Ranges down-weighted.
    pub ranges_downweighted: usize,
    /// Ranges rejected.
    pub ranges_rejected: usize,
    /// Normalized innovation squared of every accepted range (for consistency checks).
    pub nis: Vec<f64>,
}

/// Forward pass plus everything the smoother and the outputs need.
struct Forward {
    nodes: Vec<SmootherNode<DVector<f64>>>,
    /// Node index of each grid step (None before initialization).
    grid_node: Vec<Option<usize>>,
    counts: RangeCounts,
}

fn transition(dim: usize, dt: f64) -> DMatrix<f64> {
    let mut f = DMatrix::identity(dim, dim);
    for i in 0..3 {
        f[(i, 3 + i)] = dt;
    }
    f
}

fn process_noise(dim: usize, dt: f64, cfg: &RangeFilterConfig) -> DMatrix<f64> {
    let mut q = DMatrix::zeros(dim, dim);
    let qa = cfg.q_accel;
    for i in 0..3 {
        q[(i, i)] = qa * dt.powi(3) / 3.0;
        q[(i, 3 + i)] = qa * dt * dt / 2.0;
        q[(3 + i, i)] = qa * dt * dt / 2.0;
        q[(3 + i, 3 + i)] = qa * dt;
    }
    for i in 6..dim {
        q[(i, i)] = cfg.ranges.bias_walk * cfg.ranges.bias_walk * dt;
    }
    q
}

/// Scalar EKF update with measurement row `h`, innovation `nu`, variance `r`; returns the
/// normalized innovation squared. Joseph form keeps P symmetric positive definite.
pub(crate) fn scalar_update(
    x: &mut DVector<f64>,
    p: &mut DMatrix<f64>,
    h: &DVector<f64>,
    nu: f64,
    r: f64,
) -> f64 {
    let ph = &*p * h;
    let s = h.dot(&ph) + r;
    let k = &ph / s;
    *x += &k * nu;
    // the Joseph form (I - k h^T) P (I - k h^T)^T + k r k^T by rank-one steps, O(n^2)
    // instead of two products: A = P - k (h^T P), then A - (A h) k^T, then + r k k^T
    let htp = p.tr_mul(h);
    p.ger(-1.0, &k, &htp, 1.0);
    let ah = &*p * h;
    p.ger(-1.0, &ah, &k, 1.0);
    p.ger(r, &k, &k, 1.0);
    nu * nu / s
}

/// Linearization point at time t from a previous pass's smoothed nodes: the last node at or
/// before t, moved by its velocity.
/// A smoothed node of a previous pass: time, state, position covariance.
type LinNode = (f64, DVector<f64>, nalgebra::Matrix3<f64>);

fn linearization_point(lin: &[LinNode], t: f64) -> Option<(Vec3, nalgebra::Matrix3<f64>)> {
    let i = lin.partition_point(|(tn, _, _)| *tn <= t).checked_sub(1)?;
    let (tn, x, p) = &lin[i];
    let dt = t - tn;
    Some((
        Vec3::new(x[0] + x[3] * dt, x[1] + x[4] * dt, x[2] + x[5] * dt),
        *p,
    ))
}

/// The forward pass over the recording's ranges, initialized at the first fix; with `lin`
/// (a previous pass's smoothed nodes), ranges are linearized about that trajectory.
fn forward(
    rec: Sensors<'_>,
    grid: &TimeGrid,
    fixes: &[Option<Fix>],
    cfg: &RangeFilterConfig,
    lin: Option<&[LinNode]>,
) -> Forward {
    let na = rec.anchors.len();
    let dim = 6 + cfg.ranges.bias.states(na);
    let models = RangeModel::per_anchor(rec.anchors, cfg.ranges.sigma_range_m);
    let mut fw = Forward {
        nodes: Vec::new(),
        grid_node: vec![None; grid.len()],
        counts: RangeCounts::default(),
    };
    let Some(k0) = fixes.iter().position(Option::is_some) else {
        return fw;
    };
    let fix = fixes[k0].expect("a fix at k0");
    let mut x = DVector::zeros(dim);
    x.fixed_rows_mut::<3>(0).copy_from(&fix.pos_m);
    let mut p = DMatrix::identity(dim, dim);
    p.view_mut((0, 0), (3, 3))
        .copy_from(&(fix.cov_m2 + nalgebra::Matrix3::identity() * 0.25));
    for i in 3..6 {
        p[(i, i)] = cfg.sigma_v0_mps.powi(2);
    }
    for i in 6..dim {
        p[(i, i)] = cfg.ranges.bias_prior_sigma_m.powi(2);
    }
    let mut t = grid.t_s[k0];
    let mut last_node: Option<(DVector<f64>, DMatrix<f64>)> = None;
    let mut pending_phi = DMatrix::identity(dim, dim);
    let mut pending_q = DMatrix::zeros(dim, dim);
    let first_range = rec.uwb.partition_point(|r| r.t_s <= t);
    let mut ri = first_range;
    // predict x, p to time t_new, accumulating the transition since the last node
    let predict = |x: &mut DVector<f64>,
                   p: &mut DMatrix<f64>,
                   t: &mut f64,
                   t_new: f64,
                   phi: &mut DMatrix<f64>,
                   qacc: &mut DMatrix<f64>| {
        let dt = t_new - *t;
        if dt <= 0.0 {
            return;
        }
        let f = transition(dim, dt);
        let q = process_noise(dim, dt, cfg);
        *x = &f * &*x;
        *p = &f * &*p * f.transpose() + &q;
        *qacc = &f * &*qacc * f.transpose() + q;
        *phi = &f * &*phi;
        *t = t_new;
    };
    let push_node = |nodes: &mut Vec<SmootherNode<DVector<f64>>>,
                     last: &mut Option<(DVector<f64>, DMatrix<f64>)>,
                     x: &DVector<f64>,
                     p: &DMatrix<f64>,
                     t: f64,
                     phi: &mut DMatrix<f64>,
                     qacc: &mut DMatrix<f64>| {
        let (predicted, p_predicted) = match last.as_ref() {
            // the prediction from the previous node: Phi x_f, Phi P_f Phi^T + Q
            Some((xf, pf)) => (&*phi * xf, &*phi * pf * phi.transpose() + &*qacc),
            None => (x.clone(), p.clone()),
        };
        nodes.push(SmootherNode {
            t_s: t,
            filtered: x.clone(),
            p_filtered: p.clone(),
            predicted,
            p_predicted,
            phi: phi.clone(),
        });
        *last = Some((x.clone(), p.clone()));
        *phi = DMatrix::identity(x.len(), x.len());
        *qacc = DMatrix::zeros(x.len(), x.len());
    };
    for k in k0..grid.len() {
        let tk = grid.t_s[k];
        while ri < rec.uwb.len() && rec.uwb[ri].t_s <= tk {
            let r = rec.uwb[ri];
            ri += 1;
            let Some(a) = rec.anchor_index(r.anchor_id) else {
                continue;
            };
            predict(
                &mut x,
                &mut p,
                &mut t,
                r.t_s,
                &mut pending_phi,
                &mut pending_q,
            );
            let pos = Vec3::new(x[0], x[1], x[2]);
            let bias = cfg.ranges.bias.index(a).map_or(0.0, |i| x[6 + i]);
            // linearize about the previous pass's trajectory when there is one:
            // h(x) ~ h(x_lin) + H (x - x_lin)
            let smoothed = lin.and_then(|l| linearization_point(l, r.t_s));
            let p_lin = smoothed.map_or(pos, |(p, _)| p);
            let mut h = DVector::zeros(dim);
            let u = models[a].jacobian_position(&p_lin);
            h.fixed_rows_mut::<3>(0).copy_from(&u);
            if let Some(i) = cfg.ranges.bias.index(a) {
                h[6 + i] = 1.0;
            }
            let nu = r.range_m - models[a].predict(&p_lin, bias) - u.dot(&(pos - p_lin));
            let r0 = models[a].sigma_m.powi(2);
            let s = h.dot(&(&p * &h)) + r0;
            // first pass: gate and weight on the innovation; later passes: on the residual at
            // the smoothed trajectory, whitened by the range sigma (batch IRLS, as a
            // factor-graph smoother with a Huber kernel does)
            fw.counts.neg_log_likelihood += cfg.ranges.robust.neg_log_likelihood(nu, s);
            let decision = match smoothed {
                Some((pl, ps)) => {
                    // the residual at the smoothed trajectory, against its smoothed variance
                    let res = r.range_m - models[a].predict(&pl, bias);
                    let s_smooth = (u.transpose() * ps * u)[(0, 0)] + r0;
                    RobustNoise {
                        gate_chi2: cfg.robust_gate_in_passes,
                        ..cfg.ranges.robust
                    }
                    .decide(res, s_smooth)
                }
                None => cfg.ranges.robust.decide(nu, s),
            };
            let (reset, counts) = (cfg.reject_streak_reset, &mut fw.counts);
            if robust_range_update(
                counts,
                decision,
                reset,
                &mut x,
                &mut p,
                &mut pending_q,
                &h,
                nu,
                r0,
            ) {
                push_node(
                    &mut fw.nodes,
                    &mut last_node,
                    &x,
                    &p,
                    t,
                    &mut pending_phi,
                    &mut pending_q,
                );
            }
        }
        predict(&mut x, &mut p, &mut t, tk, &mut pending_phi, &mut pending_q);
        if let Some(hp) = cfg.ranges.height_prior {
            let mut h = DVector::zeros(dim);
            h[2] = 1.0;
            let nu = hp.z0_m - x[2];
            scalar_update(&mut x, &mut p, &h, nu, hp.sigma_m.powi(2));
        }
        push_node(
            &mut fw.nodes,
            &mut last_node,
            &x,
            &p,
            t,
            &mut pending_phi,
            &mut pending_q,
        );
        fw.grid_node[k] = Some(fw.nodes.len() - 1);
    }
    fw
}

/// Bias estimates from the states `offset..` of a state vector and its covariance.
pub(crate) fn bias_estimates(
    rec: Sensors<'_>,
    mode: BiasMode,
    offset: usize,
    x: &DVector<f64>,
    p: &DMatrix<f64>,
) -> Vec<BiasEstimate> {
    (0..mode.states(rec.anchors.len()))
        .map(|i| BiasEstimate {
            label: if mode == BiasMode::Common {
                "common".into()
            } else {
                format!("anchor {}", rec.anchors[i].id)
            },
            value_m: x[offset + i],
            sigma_m: p[(offset + i, offset + i)].max(0.0).sqrt(),
        })
        .collect()
}

/// Range counts of a forward pass, and its run of consecutive rejections.
#[derive(Debug, Clone, Default, PartialEq)]
pub(crate) struct RangeCounts {
    pub used: usize,
    pub downweighted: usize,
    pub rejected: usize,
    pub nis: Vec<f64>,
    /// Sum of the robust negative log-likelihood of every range's innovation.
    pub neg_log_likelihood: f64,
    streak: usize,
}

impl RangeCounts {
    /// The counts as reported in `run.json`.
    pub(crate) fn range_use(&self) -> RangeUse {
        RangeUse {
            ranges_used: self.used,
            ranges_downweighted_huber: self.downweighted,
            ranges_rejected_gate: self.rejected,
        }
    }

    /// Counts an accepted range (down-weighted when its variance was inflated).
    pub(crate) fn accept(&mut self, variance_scale: f64) {
        if variance_scale > 1.0 {
            self.downweighted += 1;
        }
        self.used += 1;
        self.streak = 0;
    }

    /// Counts a rejected range. After `limit` consecutive rejections the track is taken as
    /// lost: returns true, and the caller adds [`add_lost_track_inflation`] to P and, so
    /// that the smoother stays consistent, to the process noise since the last node.
    pub(crate) fn reject(&mut self, limit: usize) -> bool {
        self.rejected += 1;
        self.streak += 1;
        if self.streak < limit {
            return false;
        }
        self.streak = 0;
        true
    }
}

/// Adds what a lost track adds to the covariance of a state whose position is at 0..3 and
/// velocity at 3..6 (the range-only filter's state and the IMU filter's error state alike):
/// (2 m)^2 on position and (1 m/s)^2 on velocity.
pub(crate) fn add_lost_track_inflation<M>(m: &mut M)
where
    M: std::ops::IndexMut<(usize, usize), Output = f64>,
{
    for i in 0..3 {
        m[(i, i)] += 4.0;
        m[(3 + i, 3 + i)] += 1.0;
    }
}

/// One range's robust update, shared by the range-only and the IMU-driven filters: a
/// rejection is counted (after a streak, the covariance `p` and `smoother_record` are
/// inflated: the process noise since the last node of the range-only filter, the predicted
/// covariance of the IMU filter, so that the smoother stays consistent); an acceptance
/// updates `x` (the state, or the error state) and `p` with the range variance `r0` scaled
/// by the decision. Returns true when the range was used.
#[allow(clippy::too_many_arguments)]
pub(crate) fn robust_range_update(
    counts: &mut RangeCounts,
    decision: RobustDecision,
    reject_streak_reset: usize,
    x: &mut DVector<f64>,
    p: &mut DMatrix<f64>,
    smoother_record: &mut impl std::ops::IndexMut<(usize, usize), Output = f64>,
    h: &DVector<f64>,
    nu: f64,
    r0: f64,
) -> bool {
    match decision {
        RobustDecision::Reject => {
            if counts.reject(reject_streak_reset) {
                add_lost_track_inflation(p);
                add_lost_track_inflation(smoother_record);
            }
            false
        }
        RobustDecision::Accept { variance_scale } => {
            counts.accept(variance_scale);
            let nis = scalar_update(x, p, h, nu, r0 * variance_scale);
            counts.nis.push(nis);
            true
        }
    }
}

/// Assembles a [`TightOutput`] with its report (counts, biases, and `extra`'s fields).
pub(crate) fn tight_output(
    method: String,
    pos: Vec<Option<Vec3>>,
    cov_m2: Vec<Option<nalgebra::Matrix3<f64>>>,
    biases: Vec<BiasEstimate>,
    counts: &RangeCounts,
    extra: MethodInfo,
) -> TightOutput {
    let covered = pos.iter().map(Option::is_some).collect();
    let info = MethodInfo {
        ranges: Some(counts.range_use()),
        range_biases: biases
            .iter()
            .map(|b| RangeBiasReport {
                label: b.label.clone(),
                value_m: b.value_m,
                sigma_m: b.sigma_m,
            })
            .collect(),
        ..extra
    };
    TightOutput {
        estimate: Estimate {
            method,
            pos_m: pos,
            covered,
            attitude: Vec::new(),
            pos_sigma_m: cov_m2.iter().map(|c| c.as_ref().map(axis_sigmas)).collect(),
            spread_m: Vec::new(),
            info,
        },
        cov_m2,
        biases,
        ranges_used: counts.used,
        ranges_downweighted: counts.downweighted,
        ranges_rejected: counts.rejected,
        nis: counts.nis.clone(),
    }
}

/// The standard deviation per axis of a position covariance, m.
pub fn axis_sigmas(cov_m2: &nalgebra::Matrix3<f64>) -> Vec3 {
    cov_m2.diagonal().map(|v| v.max(0.0).sqrt())
}

fn output(
    method: String,
    fw: &Forward,
    states: &[(DVector<f64>, DMatrix<f64>)],
    biases: Vec<BiasEstimate>,
    extra: MethodInfo,
) -> TightOutput {
    let pos = fw
        .grid_node
        .iter()
        .map(|n| n.map(|i| Vec3::new(states[i].0[0], states[i].0[1], states[i].0[2])))
        .collect::<Vec<_>>();
    let cov = fw
        .grid_node
        .iter()
        .map(|n| n.map(|i| states[i].1.fixed_view::<3, 3>(0, 0).into_owned()))
        .collect();
    tight_output(method, pos, cov, biases, &fw.counts, extra)
}

/// `range-ekf`: the forward filter. `fixes` (e.g. from `uwb-robust`) give the initial position.
pub fn range_ekf<'a>(
    rec: impl Into<Sensors<'a>>,
    grid: &TimeGrid,
    fixes: &[Option<Fix>],
    cfg: &RangeFilterConfig,
) -> TightOutput {
    let rec: Sensors = rec.into();
    range_ekf_resolved(rec, grid, fixes, &resolve_q_accel(rec, grid, fixes, cfg))
}

/// [`range_ekf`] with its process noise already settled.
pub fn range_ekf_resolved<'a>(
    rec: impl Into<Sensors<'a>>,
    grid: &TimeGrid,
    fixes: &[Option<Fix>],
    resolved: &ResolvedRangeFilter,
) -> TightOutput {
    let rec: Sensors = rec.into();
    let cfg = &resolved.cfg;
    let fw = forward(rec, grid, fixes, cfg, None);
    let states: Vec<(DVector<f64>, DMatrix<f64>)> = fw
        .nodes
        .iter()
        .map(|n| (n.filtered.clone(), n.p_filtered.clone()))
        .collect();
    // the forward filter knows the biases best at its end
    let at = states.last();
    resolved_output("range-ekf", rec, resolved, &fw, &states, at)
}

/// `range-rts`: the forward filter followed by the RTS smoother, iterated
/// `cfg.smoother_passes` times.
pub fn range_rts<'a>(
    rec: impl Into<Sensors<'a>>,
    grid: &TimeGrid,
    fixes: &[Option<Fix>],
    cfg: &RangeFilterConfig,
) -> TightOutput {
    let rec: Sensors = rec.into();
    range_rts_resolved(rec, grid, fixes, &resolve_q_accel(rec, grid, fixes, cfg))
}

/// [`range_rts`] with its process noise already settled.
pub fn range_rts_resolved<'a>(
    rec: impl Into<Sensors<'a>>,
    grid: &TimeGrid,
    fixes: &[Option<Fix>],
    resolved: &ResolvedRangeFilter,
) -> TightOutput {
    let rec: Sensors = rec.into();
    let cfg = &resolved.cfg;
    let mut fw = forward(rec, grid, fixes, cfg, None);
    let mut states = rts_smooth(&fw.nodes);
    for _ in 1..cfg.smoother_passes.max(1) {
        let lin: Vec<LinNode> = fw
            .nodes
            .iter()
            .zip(&states)
            .map(|(n, (x, p))| (n.t_s, x.clone(), p.fixed_view::<3, 3>(0, 0).into_owned()))
            .collect();
        fw = forward(rec, grid, fixes, cfg, Some(&lin));
        states = rts_smooth(&fw.nodes);
    }
    // the smoothed start has seen every range
    let at = states.first();
    resolved_output("range-rts", rec, resolved, &fw, &states, at)
}

/// The output of a range-only method `name` (its option suffix added) from its pass `fw`
/// and node states, the range biases read from the state `biases_at`, the process noise
/// choice reported.
fn resolved_output(
    name: &str,
    rec: Sensors<'_>,
    resolved: &ResolvedRangeFilter,
    fw: &Forward,
    states: &[(DVector<f64>, DMatrix<f64>)],
    biases_at: Option<&(DVector<f64>, DMatrix<f64>)>,
) -> TightOutput {
    let cfg = &resolved.cfg;
    let biases = biases_at.map_or(Vec::new(), |(x, p)| {
        bias_estimates(rec, cfg.ranges.bias, 6, x, p)
    });
    output(
        format!("{name}{}", cfg.suffix()),
        fw,
        states,
        biases,
        MethodInfo {
            q_accel: Some(resolved.q_accel.clone()),
            ..MethodInfo::default()
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_rank_one_joseph_update_is_the_dense_one() {
        let n = 7;
        let a = DMatrix::from_fn(n, n, |i, j| ((i * 5 + j * 3) % 7) as f64 * 0.2 - 0.5);
        let p0 = &a * a.transpose() + DMatrix::identity(n, n);
        let h = DVector::from_fn(n, |i, _| if i < 3 { 0.5 - 0.3 * i as f64 } else { 0.0 });
        let (nu, r) = (0.4, 0.0225);
        let (mut x, mut p) = (DVector::zeros(n), p0.clone());
        let nis = scalar_update(&mut x, &mut p, &h, nu, r);
        let s = h.dot(&(&p0 * &h)) + r;
        let k = &p0 * &h / s;
        let ikh = DMatrix::identity(n, n) - &k * h.transpose();
        let want = &ikh * &p0 * ikh.transpose() + &k * k.transpose() * r;
        assert!((p - want).abs().max() < 1e-14);
        assert!((x - k * nu).abs().max() < 1e-15);
        assert!((nis - nu * nu / s).abs() < 1e-15);
    }
}
