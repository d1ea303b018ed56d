//! Tightly coupled error-state Kalman filter driven by the IMU (`tc-eskf`) and its RTS
//! smoother (`tc-rts`).
//!
//! Nominal state: position p and velocity v (local frame), attitude R_nb, accelerometer and
//! gyro biases b_a, b_g (body frame), optional range biases and, for a learned motion model
//! with [`VelocityBias`], its velocity bias b_v (local frame; d(b_v)' = -b_v / tau + n).
//! Error state dx = [dp, dv, dtheta, db_a, db_g, db_r, db_v] with R_true = R Exp(dtheta).
//! Between IMU samples, with f = f_m - b_a and w = w_m - b_g:
//! p += v dt + a dt^2 / 2, v += a dt, a = R f - g, R = R Exp(w dt), and the error follows
//! dp' = dv, dv' = -R [f]x dtheta - R db_a - R n_a, dtheta' = -[w]x dtheta - db_g - n_g,
//! db_a' = n_ba, db_g' = n_bg. Discretization: Phi = I + F dt + (F dt)^2 / 2 and
//! Q_d = (Phi Q_c Phi^T + Q_c) dt / 2 (trapezoidal). Every range is applied as a scalar
//! update at the first IMU sample at or after its time, through the robust noise model of
//! [`crate::measurement`]. The error is injected into the nominal state after each update
//! (the reset Jacobian is taken as identity, as usual for small errors).

use aoifusion_core::method_info::{LearnedMotionReport, NetworkBiasReport};
use aoifusion_core::rotation::{log_so3, yaw_rad};
use aoifusion_core::units::GRAVITY_MPS2;
use aoifusion_core::{Mat3, MethodInfo, Sensors, SolutionSpread, StartReport, Vec3};
use aoifusion_preprocess::imu::{ImuCalibration, NavSample};
use aoifusion_preprocess::TimeGrid;
use nalgebra::{DMatrix, DVector, Rotation3, SMatrix, SVector};

use crate::imu_start::{attitude_covariance, start_hypotheses, Start};
use crate::measurement::{RangeModel, Rangefinder};
use crate::multilateration::Fix;
use crate::range_filter::{
    add_lost_track_inflation, bias_estimates, robust_range_update, scalar_update, tight_output,
    RangeCounts, RangeUpdateConfig, TightOutput,
};
use crate::rts::{rts_smooth, ErrorState, SmootherNode};
use crate::EstimateError;

/// Error-state indices.
const P: usize = 0;
const V: usize = 3;
const TH: usize = 6;
const BA: usize = 9;
const BG: usize = 12;
/// Size of the error state without range biases.
pub const CORE_DIM: usize = 15;

/// ESKF settings; noise parameters default to an MPU9250-class IMU, inflated by three to
/// cover unmodelled scale-factor and misalignment errors.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EskfConfig {
    /// Accelerometer white noise, (m/s^2)/sqrt(Hz) (default 3 x 0.0029).
    pub accel_noise_density: f64,
    /// Gyro white noise, (rad/s)/sqrt(Hz) (default 3 x 1.75e-4).
    pub gyro_noise_density: f64,
    /// Accelerometer bias random walk, (m/s^2)/sqrt(s) (default 1e-3).
    pub accel_bias_walk: f64,
    /// Gyro bias random walk, (rad/s)/sqrt(s) (default 1e-4).
    pub gyro_bias_walk: f64,
    /// Initial sigmas: velocity m/s (default 0.5), attitude rad (default 0.02), accelerometer
    /// bias m/s^2 (default 0.05), gyro bias rad/s (default 0.002).
    pub sigma_v0_mps: f64,
    /// See `sigma_v0_mps`.
    pub sigma_theta0_rad: f64,
    /// See `sigma_v0_mps`.
    pub sigma_ba0: f64,
    /// See `sigma_v0_mps`.
    pub sigma_bg0: f64,
    /// How ranges enter the filter.
    pub ranges: RangeUpdateConfig,
    /// After this many consecutive rejected ranges, position and velocity uncertainty is
    /// inflated by (2 m)^2 and (1 m/s)^2 as extra process noise (lost-track recovery, default 8).
    pub reject_streak_reset: usize,
    /// Heading hypotheses when the recording does not declare its heading (default 12, 30
    /// degrees apart; 1: the strapdown heading alone). See [`crate::imu_start`].
    pub heading_hypotheses: usize,
    /// Initial sigmas when the recording starts in motion (no rest to calibrate from):
    /// velocity m/s (default 2), attitude rad (default 0.05), accelerometer bias m/s^2
    /// (default 0.3), gyro bias rad/s (default 0.02).
    pub in_motion_sigmas: InitialSigmas,
    /// Zero-velocity updates while the leading rest lasts, their sigma in m/s (default
    /// 0.05; `None`: off).
    pub rest_velocity_sigma_mps: Option<f64>,
    /// The downward rangefinder's readings as height measurements (`None`: not used, the
    /// default; the methods are then named with `+rf`).
    pub rangefinder: Option<Rangefinder>,
    /// `tc-rts`: most smoother passes when the filter starts without a multilateration fix
    /// (sparse ranging; each later pass relinearizes the ranges about the previous smoothed
    /// trajectory; default 20, ending sooner once converged). From a fix, one pass.
    pub smoother_passes: usize,
    /// `tc-rts`: how many of the best start hypotheses (by their forward pass) are smoothed
    /// and scored again (default 4).
    pub refined_starts: usize,
    /// `tc-rts`: share of the way each pass after the second moves its linearization
    /// point towards the last smoothed trajectory (default 0.5; 1: plain Gauss-Newton).
    pub pass_step: f64,
    /// `tc-eskf+net` / `tc-rts+net`: the error the network's velocities share, modelled as
    /// a bias state after the range biases (`None`, the default: each measurement's error
    /// taken as independent).
    pub velocity_bias: Option<VelocityBias>,
}

/// A slowly varying error of the learned motion model's velocities, a first-order
/// Gauss-Markov process per local axis: the blocks of one window come from one network pass
/// and are wrong together.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VelocityBias {
    /// Stationary sigma per local axis, m/s.
    pub sigma_mps: Vec3,
    /// Correlation time, s.
    pub tau_s: f64,
}

/// Initial standard deviations of the filter's error state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InitialSigmas {
    /// Velocity, m/s.
    pub v_mps: f64,
    /// Attitude, rad.
    pub theta_rad: f64,
    /// Accelerometer bias, m/s^2.
    pub ba_mps2: f64,
    /// Gyro bias, rad/s.
    pub bg_radps: f64,
}

impl Default for EskfConfig {
    fn default() -> Self {
        Self {
            accel_noise_density: 3.0 * 0.0029,
            gyro_noise_density: 3.0 * 1.75e-4,
            accel_bias_walk: 1e-3,
            gyro_bias_walk: 1e-4,
            sigma_v0_mps: 0.5,
            sigma_theta0_rad: 0.02,
            sigma_ba0: 0.05,
            sigma_bg0: 0.002,
            ranges: RangeUpdateConfig::default(),
            reject_streak_reset: 8,
            heading_hypotheses: 12,
            in_motion_sigmas: InitialSigmas {
                v_mps: 2.0,
                theta_rad: 0.05,
                ba_mps2: 0.3,
                bg_radps: 0.02,
            },
            rest_velocity_sigma_mps: Some(0.05),
            rangefinder: None,
            smoother_passes: 20,
            refined_starts: 8,
            pass_step: 0.5,
            velocity_bias: None,
        }
    }
}

/// The nominal navigation state.
#[derive(Debug, Clone, PartialEq)]
pub struct NavState {
    /// Position, local frame, m.
    pub p: Vec3,
    /// Velocity, local frame, m/s.
    pub v: Vec3,
    /// Body-to-local rotation.
    pub rot: Rotation3<f64>,
    /// Accelerometer bias, m/s^2.
    pub ba: Vec3,
    /// Gyro bias, rad/s.
    pub bg: Vec3,
    /// The extra states: range biases (m), then the network's velocity bias (m/s) when
    /// modelled.
    pub br: DVector<f64>,
}

fn block(d: &DVector<f64>, i: usize) -> Vec3 {
    Vec3::new(d[i], d[i + 1], d[i + 2])
}

impl ErrorState for NavState {
    fn boxplus(&self, d: &DVector<f64>) -> Self {
        Self {
            p: self.p + block(d, P),
            v: self.v + block(d, V),
            rot: self.rot * Rotation3::from_scaled_axis(block(d, TH)),
            ba: self.ba + block(d, BA),
            bg: self.bg + block(d, BG),
            br: &self.br + d.rows(CORE_DIM, self.br.len()),
        }
    }

    fn boxminus(&self, y: &Self) -> DVector<f64> {
        let mut d = DVector::zeros(CORE_DIM + self.br.len());
        d.fixed_rows_mut::<3>(P).copy_from(&(self.p - y.p));
        d.fixed_rows_mut::<3>(V).copy_from(&(self.v - y.v));
        d.fixed_rows_mut::<3>(TH)
            .copy_from(&log_so3((y.rot.inverse() * self.rot).matrix()));
        d.fixed_rows_mut::<3>(BA).copy_from(&(self.ba - y.ba));
        d.fixed_rows_mut::<3>(BG).copy_from(&(self.bg - y.bg));
        d.rows_mut(CORE_DIM, self.br.len())
            .copy_from(&(&self.br - &y.br));
        d
    }
}

fn skew(w: &Vec3) -> Mat3 {
    Mat3::new(0.0, -w.z, w.y, w.z, 0.0, -w.x, -w.y, w.x, 0.0)
}

/// Nominal propagation over one IMU interval.
pub fn propagate_nominal(x: &NavState, accel_b: &Vec3, gyro_b: &Vec3, dt: f64) -> NavState {
    let mut out = x.clone();
    out.advance(accel_b, gyro_b, dt);
    out
}

impl NavState {
    /// [`propagate_nominal`] in place (no copy of the range biases).
    fn advance(&mut self, accel_b: &Vec3, gyro_b: &Vec3, dt: f64) {
        let f = accel_b - self.ba;
        let w = gyro_b - self.bg;
        let a = self.rot * f - Vec3::new(0.0, 0.0, GRAVITY_MPS2);
        self.p += self.v * dt + a * (dt * dt / 2.0);
        self.v += a * dt;
        self.rot *= Rotation3::from_scaled_axis(w * dt);
    }
}

/// Continuous error-state matrix F at the nominal state and measurements.
pub fn error_dynamics(x: &NavState, accel_b: &Vec3, gyro_b: &Vec3) -> DMatrix<f64> {
    let n = CORE_DIM + x.br.len();
    let mut f = DMatrix::zeros(n, n);
    let r = *x.rot.matrix();
    let fb = accel_b - x.ba;
    let w = gyro_b - x.bg;
    for i in 0..3 {
        f[(P + i, V + i)] = 1.0;
    }
    f.view_mut((V, TH), (3, 3)).copy_from(&(-r * skew(&fb)));
    f.view_mut((V, BA), (3, 3)).copy_from(&(-r));
    f.view_mut((TH, TH), (3, 3)).copy_from(&(-skew(&w)));
    for i in 0..3 {
        f[(TH + i, BG + i)] = -1.0;
    }
    f
}

/// A matrix over the core error state (without range biases).
type CoreMat = SMatrix<f64, CORE_DIM, CORE_DIM>;
/// The diagonal of a core error-state matrix.
type CoreDiag = SVector<f64, CORE_DIM>;

/// Phi = I + F dt + (F dt)^2 / 2 of one IMU interval, held as its 3 x 3 blocks that are
/// neither 0 nor I: the products with Phi touch those only, without the dense 15 x 15 ones.
/// With A = -R [f]x, B = -R and W = -[w]x (block rows and columns P, V, TH, BA, BG):
/// P: [I, I dt, A dt^2/2, B dt^2/2, 0]; V: [0, I, A dt + A W dt^2/2, B dt, -A dt^2/2];
/// TH: [0, 0, I + W dt + W^2 dt^2/2, 0, -I dt - W dt^2/2]; BA, BG: identity rows. The extra
/// states' block is diagonal: 1 for the range biases, exp(-dt / tau) for the network's
/// velocity bias.
struct Transition {
    dt: f64,
    p_th: Mat3,
    p_ba: Mat3,
    v_th: Mat3,
    v_ba: Mat3,
    v_bg: Mat3,
    th_th: Mat3,
    th_bg: Mat3,
}

impl Transition {
    /// The transition at the nominal state and measurements over `dt` s.
    fn new(x: &NavState, accel_b: &Vec3, gyro_b: &Vec3, dt: f64) -> Self {
        let r = *x.rot.matrix();
        let a = -r * skew(&(accel_b - x.ba));
        let b = -r;
        let w = -skew(&(gyro_b - x.bg));
        let half_dt2 = dt * dt / 2.0;
        Self {
            dt,
            p_th: a * half_dt2,
            p_ba: b * half_dt2,
            v_th: a * dt + a * w * half_dt2,
            v_ba: b * dt,
            v_bg: -a * half_dt2,
            th_th: Mat3::identity() + w * dt + w * w * half_dt2,
            th_bg: -Mat3::identity() * dt - w * half_dt2,
        }
    }

    /// Phi m in place for a column-major `m` of `nrows` rows whose first [`CORE_DIM`] are the
    /// core error state's (the range biases' rows stay), column by column.
    fn apply_in_place(&self, m: &mut [f64], nrows: usize) {
        for col in m.chunks_exact_mut(nrows) {
            let block = |b: usize| Vec3::new(col[b], col[b + 1], col[b + 2]);
            let (mp, mv, mth, mba, mbg) = (block(P), block(V), block(TH), block(BA), block(BG));
            let op = mp + mv * self.dt + self.p_th * mth + self.p_ba * mba;
            let ov = mv + self.v_th * mth + self.v_ba * mba + self.v_bg * mbg;
            let oth = self.th_th * mth + self.th_bg * mbg;
            for i in 0..3 {
                col[P + i] = op[i];
                col[V + i] = ov[i];
                col[TH + i] = oth[i];
            }
        }
    }

    /// The covariance carried over this interval, P = Phi P Phi^T + Q_d with the trapezoidal
    /// Q_d = (Phi Q_c Phi^T + Q_c) dt / 2, written as Phi (P + D) Phi^T + D with
    /// D = Q_c dt / 2 on the core (one congruence instead of two); the range biases only
    /// walk, the network's velocity bias decays and gains what keeps it stationary. `p` is
    /// symmetric, `n` x `n` with the extra states (range biases, then the velocity bias)
    /// after the core.
    fn carry_covariance(&self, p: &mut DMatrix<f64>, noise: &ProcessNoise) {
        let n = p.nrows();
        let half_qc_dt = noise.core_psd * (self.dt / 2.0);
        for i in 0..CORE_DIM {
            p[(i, i)] += half_qc_dt[i];
        }
        // Phi (P + D) Phi^T = Phi (Phi (P + D))^T for a symmetric P + D
        self.apply_in_place(p.as_mut_slice(), n);
        p.transpose_mut();
        self.apply_in_place(p.as_mut_slice(), n);
        for i in 0..CORE_DIM {
            p[(i, i)] += half_qc_dt[i];
        }
        for (j, extra) in (CORE_DIM..n).zip(&noise.extra) {
            let a = extra.transition(self.dt);
            if a != 1.0 {
                p.row_mut(j).scale_mut(a);
                p.column_mut(j).scale_mut(a);
            }
            p[(j, j)] += extra.added_variance(a, self.dt);
        }
    }
}

/// The product of the error's transitions since the last node: the core's, and the time
/// since the node, which gives the extra states' diagonal block.
struct SinceNode {
    phi: CoreMat,
    elapsed_s: f64,
}

impl SinceNode {
    /// Nothing since the node yet.
    fn start() -> Self {
        Self {
            phi: CoreMat::identity(),
            elapsed_s: 0.0,
        }
    }

    /// One more IMU interval.
    fn step(&mut self, tr: &Transition) {
        tr.apply_in_place(self.phi.as_mut_slice(), CORE_DIM);
        self.elapsed_s += tr.dt;
    }

    /// The transition as an `n` x `n` matrix (the smoother's).
    fn phi_matrix(&self, n: usize, noise: &ProcessNoise) -> DMatrix<f64> {
        let mut out = DMatrix::identity(n, n);
        out.fixed_view_mut::<CORE_DIM, CORE_DIM>(0, 0)
            .copy_from(&self.phi);
        for (j, extra) in (CORE_DIM..n).zip(&noise.extra) {
            out[(j, j)] = extra.transition(self.elapsed_s);
        }
        out
    }
}

/// The continuous process noise: the diagonal of Q_c over the core error state, and the
/// extra states' noise.
struct ProcessNoise {
    core_psd: CoreDiag,
    /// Per extra state: the range biases, then the network's velocity bias.
    extra: Vec<ExtraNoise>,
}

/// How an extra state's error evolves between IMU samples.
#[derive(Debug, Clone, Copy, PartialEq)]
enum ExtraNoise {
    /// A random walk of `psd` variance per second (a range bias).
    Walk { psd: f64 },
    /// A first-order Gauss-Markov state of stationary `variance`, decaying at `rate_per_s`
    /// (the network's velocity bias).
    GaussMarkov { variance: f64, rate_per_s: f64 },
}

impl ExtraNoise {
    /// Its transition over `dt_s` s (its diagonal entry of Phi).
    fn transition(self, dt_s: f64) -> f64 {
        match self {
            Self::Walk { .. } => 1.0,
            Self::GaussMarkov { rate_per_s, .. } => (-rate_per_s * dt_s).exp(),
        }
    }

    /// The variance it gains over `dt_s` s with transition `a`: a walk's psd dt, exactly
    /// what keeps a Gauss-Markov state at its stationary variance.
    fn added_variance(self, a: f64, dt_s: f64) -> f64 {
        match self {
            Self::Walk { psd } => psd * dt_s,
            Self::GaussMarkov { variance, .. } => variance * (1.0 - a * a),
        }
    }
}

impl ProcessNoise {
    fn new(cfg: &EskfConfig, range_biases: usize, velocity_bias: Option<VelocityBias>) -> Self {
        let mut core_psd = CoreDiag::zeros();
        for i in 0..3 {
            core_psd[V + i] = cfg.accel_noise_density.powi(2);
            core_psd[TH + i] = cfg.gyro_noise_density.powi(2);
            core_psd[BA + i] = cfg.accel_bias_walk.powi(2);
            core_psd[BG + i] = cfg.gyro_bias_walk.powi(2);
        }
        let walk = ExtraNoise::Walk {
            psd: cfg.ranges.bias_walk.powi(2),
        };
        let mut extra = vec![walk; range_biases];
        if let Some(vb) = velocity_bias {
            extra.extend(vb.sigma_mps.iter().map(|s| ExtraNoise::GaussMarkov {
                variance: s * s,
                rate_per_s: 1.0 / vb.tau_s,
            }));
        }
        Self { core_psd, extra }
    }
}

/// Method name suffix for the options (as for the range-only filter).
pub fn suffix(cfg: &EskfConfig) -> String {
    let rf = if cfg.rangefinder.is_some() { "+rf" } else { "" };
    format!("{}{rf}", cfg.ranges.suffix())
}

/// Everything the forward pass produced.
struct Forward {
    nodes: Vec<SmootherNode<NavState>>,
    grid_node: Vec<Option<usize>>,
    counts: RangeCounts,
    /// Times the track was started again from a fix ([`RecentRanges::lost`]).
    reinitializations: usize,
    /// The start kept ([`best_forward`]).
    start: Option<StartReport>,
    /// The other smoothed starts against the kept one, and per grid step the largest
    /// distance to them ([`solution_spread`]).
    spread: Option<(SolutionSpread, Vec<Option<f64>>)>,
    /// How the rangefinder's readings were used.
    heights: RangeCounts,
    /// How the velocity measurements were used.
    velocity: VelocityCounts,
    /// The start this pass ran from.
    start_kept: Option<Start>,
    /// The smoothed trajectory's [`misfit`], once smoothed.
    misfit: Option<f64>,
}

impl Forward {
    /// A pass with no nodes yet, from `start` (none: nothing to start from).
    fn empty(grid_len: usize, start: Option<Start>) -> Self {
        Self {
            nodes: Vec::new(),
            grid_node: vec![None; grid_len],
            counts: RangeCounts::default(),
            reinitializations: 0,
            start: None,
            spread: None,
            heights: RangeCounts::default(),
            velocity: VelocityCounts::default(),
            start_kept: start,
            misfit: None,
        }
    }
}

/// A track is taken as lost when more than a third of the ranges of the last
/// [`LOST_WINDOW_S`] (at least [`LOST_MIN_RANGES`] of them) were rejected.
pub const LOST_WINDOW_S: f64 = 3.0;
/// See [`LOST_WINDOW_S`].
pub const LOST_MIN_RANGES: usize = 6;
/// Standard deviation of the fix a lost track starts again from, m.
const REINIT_SIGMA_M: f64 = 0.5;
/// How old the fix a lost track starts again from may be, s.
const REINIT_FIX_AGE_S: f64 = 1.0;

/// The decisions on the last [`LOST_WINDOW_S`] of ranges.
#[derive(Default)]
struct RecentRanges(std::collections::VecDeque<(f64, bool)>);

impl RecentRanges {
    /// Records the decision on a range at `t_s` (`rejected` or used); true when the track is
    /// lost, after which the window starts empty.
    fn lost(&mut self, t_s: f64, rejected: bool) -> bool {
        self.0.push_back((t_s, rejected));
        while self
            .0
            .front()
            .is_some_and(|&(t, _)| t_s - t > LOST_WINDOW_S)
        {
            self.0.pop_front();
        }
        let n_rejected = self.0.iter().filter(|e| e.1).count();
        let lost = self.0.len() >= LOST_MIN_RANGES && 3 * n_rejected > self.0.len();
        if lost {
            self.0.clear();
        }
        lost
    }
}

/// The predicted range of `model` from state `x` and its Jacobian row over the `n` error
/// states: from the body origin, or with a lever arm from the antenna (then the attitude
/// enters too); `bias` is the index of the range's bias state, if estimated.
fn range_prediction(
    model: &RangeModel,
    x: &NavState,
    lever: Option<Vec3>,
    bias: Option<usize>,
    n: usize,
) -> (DVector<f64>, f64) {
    let b = bias.map_or(0.0, |j| x.br[j]);
    let mut h = DVector::zeros(n);
    let predicted = match lever {
        None => {
            h.fixed_rows_mut::<3>(P)
                .copy_from(&model.jacobian_position(&x.p));
            model.predict(&x.p, b)
        }
        Some(l) => {
            let (dp, dth) = model.jacobian_lever(&x.p, &x.rot, &l);
            h.fixed_rows_mut::<3>(P).copy_from(&dp);
            h.fixed_rows_mut::<3>(TH).copy_from(&dth);
            model.predict_lever(&x.p, &x.rot, &l, b)
        }
    };
    if let Some(j) = bias {
        h[CORE_DIM + j] = 1.0;
    }
    (h, predicted)
}

/// The latest fix at a grid step before `k` and at most [`REINIT_FIX_AGE_S`] before `t_s`.
fn latest_fix(fixes: &[Option<Fix>], grid: &TimeGrid, k: usize, t_s: f64) -> Option<Fix> {
    (0..k.min(fixes.len()))
        .rev()
        .take_while(|&j| t_s - grid.t_s[j] <= REINIT_FIX_AGE_S)
        .find_map(|j| fixes[j])
}

/// Starts the track again at `pos_m`: the position and velocity uncertainty inflated as for a
/// lost track (into the process noise too, so that the smoother stays consistent), then the
/// position updated with the fix.
fn reinitialize(
    x: &mut NavState,
    p: &mut DMatrix<f64>,
    p_predicted: &mut DMatrix<f64>,
    pos_m: &Vec3,
) {
    let n = p.nrows();
    add_lost_track_inflation(p);
    add_lost_track_inflation(p_predicted);
    for axis in 0..3 {
        let mut h = DVector::zeros(n);
        h[P + axis] = 1.0;
        let mut dx = DVector::zeros(n);
        scalar_update(
            &mut dx,
            p,
            &h,
            pos_m[axis] - x.p[axis],
            REINIT_SIGMA_M.powi(2),
        );
        *x = x.boxplus(&dx);
    }
}

/// Inputs of the tightly coupled filter.
pub struct EskfInputs<'a> {
    /// The recording (raw IMU and ranges).
    pub rec: Sensors<'a>,
    /// The grid (output times).
    pub grid: &'a TimeGrid,
    /// Strapdown samples of the calibrated IMU (initial attitude).
    pub nav: &'a [NavSample],
    /// Static calibration (initial biases).
    pub calibration: &'a ImuCalibration,
    /// Position fixes; the filter starts at the first (else from the anchors' layout).
    pub fixes: &'a [Option<Fix>],
    /// True when the recording declares its initial heading (no heading hypotheses).
    pub heading_known: bool,
    /// Velocity measurements (a learned motion model's displacements), in time order; empty
    /// for `tc-eskf` / `tc-rts`.
    pub velocity: &'a [VelocityMeasurement],
}

/// A measurement of the velocity at `t_s`, local frame: a displacement over an interval
/// taken as the mean velocity over it, at the interval's midpoint (exact for constant
/// acceleration; the filter needs no copy of the state at the interval's start).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VelocityMeasurement {
    /// Time, s (the interval's midpoint).
    pub t_s: f64,
    /// Velocity, m/s.
    pub v_mps: Vec3,
    /// Variance per axis, (m/s)^2.
    pub var_m2ps2: Vec3,
}

impl VelocityMeasurement {
    /// The displacement `d_m` from `t0_s` to `t1_s` with variance `var_m2` per axis as a
    /// velocity measurement; `None` for an empty interval.
    pub fn from_displacement(t0_s: f64, t1_s: f64, d_m: Vec3, var_m2: Vec3) -> Option<Self> {
        let dt = t1_s - t0_s;
        (dt > 0.0).then(|| Self {
            t_s: 0.5 * (t0_s + t1_s),
            v_mps: d_m / dt,
            var_m2ps2: var_m2 / (dt * dt),
        })
    }

    /// The measurement predicted from state `x` and its Jacobian over the `n` error states.
    pub fn prediction(x: &NavState, n: usize, bias: Option<usize>) -> (Vec3, DMatrix<f64>) {
        let mut h = DMatrix::zeros(3, n);
        h.view_mut((0, V), (3, 3)).fill_with_identity();
        let Some(b) = bias else {
            return (x.v, h);
        };
        h.view_mut((0, b), (3, 3)).fill_with_identity();
        (x.v + block(&x.br, b - CORE_DIM), h)
    }
}

/// Chi-square bound (3 degrees of freedom, 99.9 %) above which a velocity measurement's
/// innovation is rejected: a network out of its depth must not pull the filter away.
pub const VELOCITY_GATE_NIS: f64 = 16.27;

/// How many of the latest velocity measurements judge the network's consistency (see
/// [`velocity_update`]).
pub const VELOCITY_NIS_WINDOW: usize = 10;
/// The largest normalized innovation squared one measurement adds to that judgement.
const VELOCITY_NIS_CAP: f64 = 300.0;
/// Above this inflation the network is taken as out of its depth and its measurements are
/// not used (counted as rejected) until its recent measurements agree again: errors about
/// twice their stated sigma and more are not noise the filter can average out.
pub const VELOCITY_MAX_INFLATION: f64 = 4.0;

/// How a pass used its velocity measurements.
#[derive(Debug, Clone, Default, PartialEq)]
struct VelocityCounts {
    used: usize,
    rejected: usize,
    /// Sum of the used ones' normalized innovation squared (with the inflated variances).
    nis_sum: f64,
    /// Sum of the used ones' variance inflation.
    inflation_sum: f64,
    /// The latest measurements' normalized innovation squared with their stated variances
    /// (each at most [`VELOCITY_NIS_CAP`]).
    recent: std::collections::VecDeque<f64>,
}

/// Applies velocity measurement `m` to `x` and `p`, its variances inflated by the network's
/// recent inconsistency, unless its normalized innovation squared exceeds
/// [`VELOCITY_GATE_NIS`]; true when used.
///
/// The inflation is the mean normalized innovation squared of the
/// [`VELOCITY_NIS_WINDOW`] measurements before this one (used or not) with their stated
/// variances, over its expected 3, and at least 1; the first half window of a pass only
/// judges the network and is not used: a network on data unlike its training
/// data, whose displacements disagree with the IMU and the ranges beyond what it states, is
/// weighed less until it agrees again (innovation-based adaptive estimation; the gate alone
/// lets a biased network's occasional agreeing measurement through at full weight), and not
/// at all above [`VELOCITY_MAX_INFLATION`].
fn velocity_update(
    m: &VelocityMeasurement,
    bias: Option<usize>,
    x: &mut NavState,
    p: &mut DMatrix<f64>,
    counts: &mut VelocityCounts,
) -> bool {
    let n = p.nrows();
    let (predicted, h) = VelocityMeasurement::prediction(x, n, bias);
    let nu = m.v_mps - predicted;
    let hph = &h * &*p * h.transpose();
    let nis_with = |scale: f64| {
        let s = &hph + Mat3::from_diagonal(&(m.var_m2ps2 * scale));
        nalgebra::Cholesky::new(s)
            .map(|c| nu.dot(&c.solve(&nu)))
            .filter(|v| v.is_finite())
    };
    let Some(stated) = nis_with(1.0) else {
        counts.rejected += 1;
        return false;
    };
    // judged on at least half a window before it is used at all
    let judged = counts.recent.len() >= VELOCITY_NIS_WINDOW / 2;
    let mean = counts.recent.iter().sum::<f64>() / counts.recent.len().max(1) as f64;
    let inflation = (mean / 3.0).max(1.0);
    counts.recent.push_back(stated.min(VELOCITY_NIS_CAP));
    if counts.recent.len() > VELOCITY_NIS_WINDOW {
        counts.recent.pop_front();
    }
    let nis = match nis_with(inflation) {
        Some(v) if judged && v <= VELOCITY_GATE_NIS && inflation <= VELOCITY_MAX_INFLATION => v,
        _ => {
            counts.rejected += 1;
            return false;
        }
    };
    // the axes' noises are independent: three scalar updates are the joint one
    for axis in 0..3 {
        let mut dx = DVector::zeros(n);
        let row = h.row(axis).transpose();
        let (pred, _) = VelocityMeasurement::prediction(x, n, bias);
        scalar_update(
            &mut dx,
            p,
            &row,
            m.v_mps[axis] - pred[axis],
            m.var_m2ps2[axis] * inflation,
        );
        *x = x.boxplus(&dx);
    }
    counts.used += 1;
    counts.nis_sum += nis;
    counts.inflation_sum += inflation;
    true
}

/// Initial velocity at IMU sample `i`: the gravity-compensated (and, where the pipeline
/// fitted it, bias-corrected) acceleration integrated from the leading rest, where v = 0.
/// Far better along the poorly observed vertical than a slope through noisy fixes.
fn initial_velocity(nav: &[NavSample], i: usize) -> Vec3 {
    (0..i)
        .map(|j| nav[j].acc_n_mps2 * (nav[j + 1].t_s - nav[j].t_s))
        .sum()
}

/// The index of the time nearest to `t_s` among `n` increasing times `time(i)` (the earlier
/// of two equally near), `None` when there are none.
fn nearest_in_time(n: usize, time: impl Fn(usize) -> f64, t_s: f64) -> Option<usize> {
    // the first time at or after t_s, by bisection
    let (mut j, mut hi) = (0, n);
    while j < hi {
        let mid = (j + hi) / 2;
        if time(mid) < t_s {
            j = mid + 1;
        } else {
            hi = mid;
        }
    }
    [j.checked_sub(1), (j < n).then_some(j)]
        .into_iter()
        .flatten()
        .min_by(|&a, &b| (time(a) - t_s).abs().total_cmp(&(time(b) - t_s).abs()))
}

/// A smoothed trajectory that a later pass linearizes the ranges about: (time s, position,
/// attitude) per smoother node, in time order.
type Linearization = [(f64, Vec3, Rotation3<f64>)];

/// The state `x` moved to the linearization point nearest in time to `t_s` (position and
/// attitude; velocity and biases stay `x`'s).
fn linearization_point(x: &NavState, lin: &Linearization, t_s: f64) -> Option<NavState> {
    let (_, p, rot) = lin[nearest_in_time(lin.len(), |i| lin[i].0, t_s)?];
    Some(NavState {
        p,
        rot,
        ..x.clone()
    })
}

fn forward(
    inp: &EskfInputs,
    cfg: &EskfConfig,
    start: &Start,
    lin: Option<&Linearization>,
) -> Result<Forward, EstimateError> {
    let (rec, grid) = (inp.rec, inp.grid);
    if rec.imu.is_empty() || inp.nav.len() != rec.imu.len() {
        return Err(EstimateError::MissingInput {
            method: "tc-eskf",
            what: "an IMU",
        });
    }
    let na = rec.anchors.len();
    let nb = cfg.ranges.bias.states(na);
    // the network's velocity bias, after the range biases, where there is a network
    let vbias = cfg.velocity_bias.filter(|_| !inp.velocity.is_empty());
    let vbias_index = vbias.map(|_| CORE_DIM + nb);
    let n = CORE_DIM + nb + if vbias.is_some() { 3 } else { 0 };
    let models = RangeModel::per_anchor(rec.anchors, cfg.ranges.sigma_range_m);
    let noise = ProcessNoise::new(cfg, nb, vbias);
    let mut fw = Forward::empty(grid.len(), Some(*start));
    let mut recent = RecentRanges::default();
    let k0 = start.k0;
    let t0 = grid.t_s[k0];
    let mut i = rec
        .imu
        .partition_point(|s| s.t_s < t0)
        .min(rec.imu.len() - 1);
    let from_rest = inp.calibration.from_rest();
    let sig = if from_rest {
        InitialSigmas {
            v_mps: cfg.sigma_v0_mps,
            theta_rad: cfg.sigma_theta0_rad,
            ba_mps2: cfg.sigma_ba0,
            bg_radps: cfg.sigma_bg0,
        }
    } else {
        cfg.in_motion_sigmas
    };
    let mut x = NavState {
        p: start.pos_m,
        // in motion, the integration from the first sample has no known start velocity
        v: if from_rest {
            initial_velocity(inp.nav, i)
        } else {
            Vec3::zeros()
        },
        rot: Rotation3::from_matrix_unchecked(inp.nav[i].rot_nb),
        ba: inp.calibration.accel_bias_b_mps2,
        bg: inp.calibration.gyro_bias_b_radps,
        br: DVector::zeros(n - CORE_DIM),
    };
    if start.yaw_offset_rad != 0.0 {
        let yaw = Rotation3::from_axis_angle(&Vec3::z_axis(), start.yaw_offset_rad);
        x.rot = yaw * x.rot;
        x.v = yaw * x.v;
    }
    let mut p = DMatrix::zeros(n, n);
    for (b, s) in [(V, sig.v_mps), (BA, sig.ba_mps2), (BG, sig.bg_radps)] {
        for j in 0..3 {
            p[(b + j, b + j)] = s * s;
        }
    }
    p.view_mut((P, P), (3, 3)).copy_from(&start.pos_cov_m2);
    p.view_mut((TH, TH), (3, 3)).copy_from(&attitude_covariance(
        x.rot.matrix(),
        sig.theta_rad,
        start.sigma_yaw_rad,
    ));
    for j in CORE_DIM..CORE_DIM + nb {
        p[(j, j)] = cfg.ranges.bias_prior_sigma_m.powi(2);
    }
    if let Some(vb) = vbias {
        for axis in 0..3 {
            let j = CORE_DIM + nb + axis;
            p[(j, j)] = vb.sigma_mps[axis].powi(2);
        }
    }
    let mut since = SinceNode::start();
    // pred: the state and covariance carried from the last node, None at the first
    let push = |fw: &mut Forward,
                x: &NavState,
                p: &DMatrix<f64>,
                t: f64,
                since: &mut SinceNode,
                pred: Option<(NavState, DMatrix<f64>)>| {
        let (predicted, p_predicted) = pred.unwrap_or_else(|| (x.clone(), p.clone()));
        fw.nodes.push(SmootherNode {
            t_s: t,
            filtered: x.clone(),
            p_filtered: p.clone(),
            predicted,
            p_predicted,
            phi: since.phi_matrix(n, &noise),
        });
        *since = SinceNode::start();
    };
    let mut ri = rec.uwb.partition_point(|r| r.t_s <= rec.imu[i].t_s);
    let mut hi = rec.height.partition_point(|h| h.t_s <= rec.imu[i].t_s);
    let mut vi = inp.velocity.partition_point(|m| m.t_s <= rec.imu[i].t_s);
    let mut k = k0;
    push(&mut fw, &x, &p, rec.imu[i].t_s, &mut since, None);
    fw.grid_node[k0] = Some(0);
    k += 1;
    while i + 1 < rec.imu.len() && k < grid.len() {
        let (s0, s1) = (&rec.imu[i], &rec.imu[i + 1]);
        let dt = s1.t_s - s0.t_s;
        let tr = Transition::new(&x, &s0.accel_b_mps2, &s0.gyro_b_radps, dt);
        tr.carry_covariance(&mut p, &noise);
        since.step(&tr);
        x.advance(&s0.accel_b_mps2, &s0.gyro_b_radps, dt);
        // the velocity bias decays (the range biases, after which it stands, only walk)
        for (b, extra) in x.br.iter_mut().zip(&noise.extra).skip(nb) {
            *b *= extra.transition(dt);
        }
        i += 1;
        let t = s1.t_s;
        let at_grid = t >= grid.t_s[k];
        let ranged = ri < rec.uwb.len() && rec.uwb[ri].t_s <= t;
        // the rangefinder's readings only count where they are used
        let height_read =
            cfg.rangefinder.is_some() && hi < rec.height.len() && rec.height[hi].t_s <= t;
        let velocity_due = vi < inp.velocity.len() && inp.velocity[vi].t_s <= t;
        if !(at_grid || ranged || height_read || velocity_due) {
            continue;
        }
        // the smoother's prediction from the last node: updates happen at nodes only, so
        // the state and covariance before this sample's are it (a lost track's inflation
        // at this sample joins the covariance, as process noise)
        let x_predicted = x.clone();
        let mut p_predicted = p.clone();
        let mut updated = false;
        while ri < rec.uwb.len() && rec.uwb[ri].t_s <= t {
            let r = rec.uwb[ri];
            ri += 1;
            let Some(a) = rec.anchor_index(r.anchor_id) else {
                continue;
            };
            // the range is from the tag's antenna, at its lever arm from the body origin
            let lever = tag_lever(rec, &r);
            let x_lin = lin.and_then(|l| linearization_point(&x, l, t));
            let (h, nu, nu_lin) = match &x_lin {
                // a later smoother pass: the range linearized about the previous pass'
                // trajectory, nu = z - h(x_lin) - H (x [-] x_lin)
                Some(xl) => {
                    let (h, predicted) =
                        range_prediction(&models[a], xl, lever, cfg.ranges.bias.index(a), n);
                    let nu = r.range_m - predicted - h.dot(&x.boxminus(xl));
                    (h, nu, Some(r.range_m - predicted))
                }
                None => {
                    let (h, predicted) =
                        range_prediction(&models[a], &x, lever, cfg.ranges.bias.index(a), n);
                    (h, r.range_m - predicted, None)
                }
            };
            let r0 = cfg.ranges.sigma_range_m.powi(2);
            let s = h.dot(&(&p * &h)) + r0;
            fw.counts.neg_log_likelihood += cfg.ranges.robust.neg_log_likelihood(nu, s);
            // the error state also has position at 0..3 and velocity at 3..6, as the range-only
            // filter's state: a lost track inflates the same blocks
            let mut dx = DVector::zeros(n);
            let decision = match nu_lin {
                // against a smoothed trajectory the residual is that trajectory's own, so it
                // is weighed by the range noise alone, as a batch smoother's robust factor
                // (iteratively reweighted): Huber without the gate, which is relative to
                // the filter's spread and lets the biased (NLOS) ranges of sparse ranging
                // through at full weight
                Some(r_lin) => cfg.ranges.robust.without_gate().decide(r_lin, r0),
                None => cfg.ranges.robust.decide(nu, s),
            };
            let reset = cfg.reject_streak_reset;
            let used = robust_range_update(
                &mut fw.counts,
                decision,
                reset,
                &mut dx,
                &mut p,
                &mut p_predicted,
                &h,
                nu,
                r0,
            );
            if used {
                x = x.boxplus(&dx);
                updated = true;
            }
            if recent.lost(r.t_s, !used) {
                // most recent ranges disagree with the track: start again from the latest
                // robust multilateration fix instead of coasting on the IMU
                if let Some(fix) = latest_fix(inp.fixes, grid, k, r.t_s) {
                    reinitialize(&mut x, &mut p, &mut p_predicted, &fix.pos_m);
                    fw.reinitializations += 1;
                    updated = true;
                }
            }
        }
        while hi < rec.height.len() && rec.height[hi].t_s <= t {
            let reading = rec.height[hi];
            hi += 1;
            if let Some(rf) = cfg
                .rangefinder
                .filter(|rf| reading.range_m > rf.min_range_m)
            {
                let mut h = DVector::zeros(n);
                h[P + 2] = 1.0;
                let nu = rf.height_m(reading.range_m, x.rot.matrix()) - x.p.z;
                let r0 = rf.sigma_m * rf.sigma_m;
                let s = p[(P + 2, P + 2)] + r0;
                fw.counts.neg_log_likelihood += cfg.ranges.robust.neg_log_likelihood(nu, s);
                let mut dx = DVector::zeros(n);
                let decision = cfg.ranges.robust.decide(nu, s);
                if robust_range_update(
                    &mut fw.heights,
                    decision,
                    usize::MAX,
                    &mut dx,
                    &mut p,
                    &mut p_predicted,
                    &h,
                    nu,
                    r0,
                ) {
                    x = x.boxplus(&dx);
                    updated = true;
                }
            }
        }
        while vi < inp.velocity.len() && inp.velocity[vi].t_s <= t {
            let m = inp.velocity[vi];
            vi += 1;
            updated |= velocity_update(&m, vbias_index, &mut x, &mut p, &mut fw.velocity);
        }
        if at_grid && from_rest && t <= inp.calibration.rest_end_s {
            if let Some(sigma) = cfg.rest_velocity_sigma_mps {
                // still in the leading rest: the platform does not move
                for axis in 0..3 {
                    let mut h = DVector::zeros(n);
                    h[V + axis] = 1.0;
                    let mut dx = DVector::zeros(n);
                    scalar_update(&mut dx, &mut p, &h, -x.v[axis], sigma * sigma);
                    x = x.boxplus(&dx);
                }
                updated = true;
            }
        }
        if at_grid {
            if let Some(hp) = cfg.ranges.height_prior {
                let mut h = DVector::zeros(n);
                h[P + 2] = 1.0;
                let mut dx = DVector::zeros(n);
                scalar_update(&mut dx, &mut p, &h, hp.z0_m - x.p.z, hp.sigma_m.powi(2));
                x = x.boxplus(&dx);
                updated = true;
            }
        }
        if updated || at_grid {
            push(
                &mut fw,
                &x,
                &p,
                t,
                &mut since,
                Some((x_predicted, p_predicted)),
            );
            while k < grid.len() && t >= grid.t_s[k] {
                fw.grid_node[k] = Some(fw.nodes.len() - 1);
                k += 1;
            }
        }
    }
    Ok(fw)
}

/// `f` on every item, two at a time on their own threads (the same numbers in any order).
fn in_pairs<I: Send, T: Send>(
    items: Vec<I>,
    f: impl Fn(I) -> Result<T, EstimateError> + Sync,
) -> Result<Vec<T>, EstimateError> {
    if items.len() == 1 {
        // one start (a declared heading and a fix): no thread to spawn
        return items.into_iter().map(f).collect();
    }
    let mut out = Vec::with_capacity(items.len());
    let mut items = items.into_iter().peekable();
    while items.peek().is_some() {
        let pair: Vec<I> = items.by_ref().take(2).collect();
        let f = &f;
        let done: Vec<Result<T, EstimateError>> = std::thread::scope(|scope| {
            let handles: Vec<_> = pair
                .into_iter()
                .map(|item| scope.spawn(move || f(item)))
                .collect();
            handles
                .into_iter()
                .map(|h| h.join().expect("a start hypothesis' pass panicked"))
                .collect()
        });
        for r in done {
            out.push(r?);
        }
    }
    Ok(out)
}

/// Smoothed states, one per forward node.
type Smoothed = Vec<(NavState, DMatrix<f64>)>;

/// What the starts (and the smoother's passes) are compared by: the smoothed trajectory's
/// misfit once smoothed, else the forward pass' robust negative log-likelihood of its
/// innovations.
fn start_score(fw: &Forward) -> f64 {
    fw.misfit.unwrap_or(fw.counts.neg_log_likelihood)
}

/// The best start among [`start_hypotheses`] (lowest robust negative log-likelihood of the
/// range innovations; ties keep the first) with its forward pass and, with `smooth`, its
/// smoothed states: the [`EskfConfig::refined_starts`] best forward passes are each
/// smoothed ([`smoothed_passes`]) and scored again by their last pass. An empty pass when
/// there is nothing to start from.
fn best_run(
    inp: &EskfInputs,
    cfg: &EskfConfig,
    smooth: bool,
) -> Result<(Forward, Smoothed), EstimateError> {
    let starts = start_hypotheses(inp, cfg);
    let mut forwards = in_pairs(starts.iter().collect(), |st| forward(inp, cfg, st, None))?;
    if forwards.is_empty() {
        return Ok((Forward::empty(inp.grid.len(), None), Vec::new()));
    }
    let n = forwards.len();
    let mut runs: Vec<(Forward, Smoothed)> = if smooth {
        forwards.sort_by(|a, b| start_score(a).total_cmp(&start_score(b)));
        forwards.truncate(cfg.refined_starts.max(1));
        in_pairs(forwards, |fw| smoothed_passes(inp, cfg, fw))?
    } else {
        // the filter's output is its filtered states: built below, for the kept start only
        forwards.into_iter().map(|fw| (fw, Vec::new())).collect()
    };
    let best = (0..runs.len())
        .min_by(|&a, &b| start_score(&runs[a].0).total_cmp(&start_score(&runs[b].0)))
        .expect("at least one start");
    let runner_up = (0..runs.len())
        .filter(|&j| j != best)
        .map(|j| start_score(&runs[j].0))
        .min_by(f64::total_cmp);
    let spread = (smooth && runs.len() > 1).then(|| solution_spread(&runs, best));
    let (mut fw, mut states) = runs.swap_remove(best);
    fw.spread = spread;
    if !smooth {
        states = fw
            .nodes
            .iter()
            .map(|n| (n.filtered.clone(), n.p_filtered.clone()))
            .collect();
    }
    let start = fw.start_kept.expect("a run has its start");
    let rot0 = states.first().map(|(x, _)| *x.rot.matrix());
    fw.start = Some(StartReport {
        hypotheses: n,
        from_fix: start.from_fix,
        yaw0_rad: rot0.map_or(f64::NAN, |r| yaw_rad(&r)),
        pos0_m: [start.pos_m.x, start.pos_m.y, start.pos_m.z],
        neg_log_likelihood: start_score(&fw),
        runner_up_neg_log_likelihood: runner_up,
    });
    Ok((fw, states))
}

/// How much larger than the kept start's a smoothed start's misfit may be for it to count
/// as fitting the measurements nearly as well: a likelihood ratio of e^3, about 20.
pub const SPREAD_MISFIT_MARGIN: f64 = 3.0;

/// The smoothed `runs` that fit nearly as well as `runs[best]` (within
/// [`SPREAD_MISFIT_MARGIN`]) and how far they lie from it, with its stated uncertainty; and
/// per grid step the largest distance to them (0 without them, `None` where the kept run has
/// no estimate).
fn solution_spread(
    runs: &[(Forward, Smoothed)],
    best: usize,
) -> (SolutionSpread, Vec<Option<f64>>) {
    let (kept, kept_states) = &runs[best];
    let kept_score = start_score(kept);
    // per grid step: the distance to another run, where both have an estimate
    let distances = |(fw, states): &(Forward, Smoothed)| -> Vec<Option<f64>> {
        kept.grid_node
            .iter()
            .zip(&fw.grid_node)
            .map(|(a, b)| Some((kept_states[(*a)?].0.p - states[(*b)?].0.p).norm()))
            .collect()
    };
    let near: Vec<Vec<Option<f64>>> = (0..runs.len())
        .filter(|&j| j != best && start_score(&runs[j].0) - kept_score <= SPREAD_MISFIT_MARGIN)
        .map(|j| distances(&runs[j]))
        .collect();
    let summary = |d: &Vec<Option<f64>>| {
        let d: Vec<f64> = d.iter().flatten().copied().collect();
        let rms = (d.iter().map(|x| x * x).sum::<f64>() / d.len().max(1) as f64).sqrt();
        (rms, d.iter().copied().fold(0.0, f64::max))
    };
    let steps: Vec<Option<f64>> = kept
        .grid_node
        .iter()
        .enumerate()
        .map(|(k, n)| n.map(|_| near.iter().filter_map(|d| d[k]).fold(0.0, f64::max)))
        .collect();
    let near: Vec<(f64, f64)> = near.iter().map(summary).collect();
    let traces: Vec<f64> = kept
        .grid_node
        .iter()
        .flatten()
        .map(|&i| kept_states[i].1.fixed_view::<3, 3>(P, P).trace())
        .collect();
    let spread = SolutionSpread {
        runs: runs.len(),
        misfit_margin: SPREAD_MISFIT_MARGIN,
        runs_within_margin: near.len(),
        rms_distance_m: near.iter().map(|d| d.0).fold(0.0, f64::max),
        max_distance_m: near.iter().map(|d| d.1).fold(0.0, f64::max),
        stated_sigma_m: (traces.iter().sum::<f64>() / traces.len().max(1) as f64).sqrt(),
    };
    (spread, steps)
}

/// Up to [`EskfConfig::smoother_passes`] smoother passes from the forward pass `fw`: each
/// later one runs the filter again from the same start with the ranges linearized about the
/// previous pass' smoothed trajectory (an iterated smoother: Gauss-Newton on the whole
/// trajectory, with the robust weights and the gate decided again each pass), each damped
/// by [`EskfConfig::pass_step`]. Stops when the trajectory moves less than a millimetre;
/// keeps the pass with the smallest [`misfit`], since the steps may overshoot and oscillate.
fn smoothed_passes(
    inp: &EskfInputs,
    cfg: &EskfConfig,
    fw: Forward,
) -> Result<(Forward, Smoothed), EstimateError> {
    let states = rts_smooth(&fw.nodes);
    let Some(start) = fw.start_kept else {
        return Ok((fw, states));
    };
    let mut best: Option<(Forward, Smoothed, f64)> = None;
    let cost0 = misfit(inp, cfg, &fw, &states);
    let mut current = (fw, states, cost0);
    let mut lin: Option<Vec<(f64, Vec3, Rotation3<f64>)>> = None;
    // from a multilateration fix (dense ranging) one linearization is good enough and the
    // passes, which weigh the fit to the ranges but not the IMU's, cost accuracy on the
    // default scenario; they are for sparse ranging, where no fix exists
    let passes = if start.from_fix {
        1
    } else {
        cfg.smoother_passes
    };
    for _ in 1..passes {
        let smoothed: Vec<(f64, Vec3, Rotation3<f64>)> = current
            .0
            .nodes
            .iter()
            .zip(&current.1)
            .map(|(node, (x, _))| (node.t_s, x.p, x.rot))
            .collect();
        // damped: the next linearization point moves part of the way to the smoothed
        // trajectory (undamped steps overshoot where the ranges are sparse)
        let next_lin = match &lin {
            None => smoothed,
            Some(old) => relax(old, &smoothed, cfg.pass_step),
        };
        let pass_start = recentred(
            current.0.start_kept.as_ref().unwrap_or(&start),
            &current.0,
            &current.1,
        );
        let next = forward(inp, cfg, &pass_start, Some(&next_lin))?;
        lin = Some(next_lin);
        let next_states = rts_smooth(&next.nodes);
        let moved = grid_positions(&next, &next_states)
            .zip(grid_positions(&current.0, &current.1))
            .map(|(a, b)| (a - b).norm())
            .fold(0.0, f64::max);
        let cost = misfit(inp, cfg, &next, &next_states);
        let previous = std::mem::replace(&mut current, (next, next_states, cost));
        if best.as_ref().is_none_or(|b| previous.2 < b.2) {
            best = Some(previous);
        }
        if moved < 1e-3 {
            break;
        }
    }
    let (mut fw, states, cost) = match best {
        Some(b) if b.2 < current.2 => b,
        _ => current,
    };
    fw.misfit = Some(cost);
    Ok((fw, states))
}

/// `start` moved to where the smoothed pass `fw`, `states` puts the first node: its position
/// and heading (the covariance stays). The start hypotheses are points to linearize about,
/// not information: a prior held at a hypothesis would pull every pass towards it, biasing the
/// heading towards the grid; re-centred each pass, at convergence the prior no longer pulls
/// and the ranges and the IMU alone decide, as in a Levenberg-Marquardt step about the last
/// estimate.
fn recentred(start: &Start, fw: &Forward, states: &Smoothed) -> Start {
    let (Some(node), Some((x0, _))) = (fw.nodes.first(), states.first()) else {
        return *start;
    };
    let d = yaw_rad(x0.rot.matrix()) - yaw_rad(node.predicted.rot.matrix());
    Start {
        pos_m: x0.p,
        yaw_offset_rad: start.yaw_offset_rad + d.sin().atan2(d.cos()),
        ..*start
    }
}

/// How badly the smoothed trajectory `states` (one per node of `fw`) fits the measurements:
/// the sum over every range (and, when used, every rangefinder reading) of Huber's rho of its
/// whitened residual at the nearest node, outliers costing linearly. What the passes and the
/// starts of `tc-rts` are compared by: unlike a pass' innovations, it judges the trajectory
/// itself.
fn misfit(inp: &EskfInputs, cfg: &EskfConfig, fw: &Forward, states: &Smoothed) -> f64 {
    if states.is_empty() {
        return f64::INFINITY;
    }
    let rec = inp.rec;
    let n = CORE_DIM + cfg.ranges.bias.states(rec.anchors.len());
    let at = |t_s: f64| {
        let i = nearest_in_time(fw.nodes.len(), |i| fw.nodes[i].t_s, t_s).expect("nodes");
        &states[i].0
    };
    let t0 = fw.nodes[0].t_s;
    let rho = |r: f64| cfg.ranges.robust.rho(r);
    let mut cost = 0.0;
    for r in rec.uwb.iter().filter(|r| r.t_s >= t0) {
        let Some(a) = rec.anchor_index(r.anchor_id) else {
            continue;
        };
        let model = RangeModel {
            anchor_m: rec.anchors[a].pos_m,
            sigma_m: cfg.ranges.sigma_range_m,
        };
        let (_, predicted) = range_prediction(
            &model,
            at(r.t_s),
            tag_lever(rec, r),
            cfg.ranges.bias.index(a),
            n,
        );
        cost += rho((r.range_m - predicted) / cfg.ranges.sigma_range_m);
    }
    if let Some(rf) = cfg.rangefinder {
        for h in rec
            .height
            .iter()
            .filter(|h| h.t_s >= t0 && h.range_m > rf.min_range_m)
        {
            let x = at(h.t_s);
            cost += rho((rf.height_m(h.range_m, x.rot.matrix()) - x.p.z) / rf.sigma_m);
        }
    }
    cost
}

/// The lever arm of the tag a range came from, if it has one.
fn tag_lever(rec: Sensors<'_>, r: &aoifusion_core::RangeSample) -> Option<Vec3> {
    r.tag_id
        .and_then(|id| rec.tags.iter().find(|t| t.id == id))
        .map(|t| t.lever_arm_b_m)
        .filter(|l| *l != Vec3::zeros())
}

/// The linearization `old` moved by `step` (0..1) of the way to `target`, at `target`'s
/// times.
fn relax(
    old: &Linearization,
    target: &Linearization,
    step: f64,
) -> Vec<(f64, Vec3, Rotation3<f64>)> {
    target
        .iter()
        .map(|&(t, p, rot)| {
            let j = old.partition_point(|n| n.0 < t).min(old.len() - 1);
            let (_, p0, r0) = old[j];
            let dtheta = log_so3((r0.inverse() * rot).matrix());
            (
                t,
                p0 + (p - p0) * step,
                r0 * Rotation3::from_scaled_axis(dtheta * step),
            )
        })
        .collect()
}

/// The positions of `states` at the grid steps of `fw` that have one.
fn grid_positions<'a>(fw: &'a Forward, states: &'a Smoothed) -> impl Iterator<Item = Vec3> + 'a {
    fw.grid_node.iter().flatten().map(|&i| states[i].0.p)
}

fn output(
    method: String,
    inp: &EskfInputs,
    cfg: &EskfConfig,
    fw: &Forward,
    states: &[(NavState, DMatrix<f64>)],
    bias_from: Option<&(NavState, DMatrix<f64>)>,
) -> TightOutput {
    let pos: Vec<Option<Vec3>> = fw
        .grid_node
        .iter()
        .map(|n| n.map(|i| states[i].0.p))
        .collect();
    let cov = fw
        .grid_node
        .iter()
        .map(|n| n.map(|i| states[i].1.fixed_view::<3, 3>(P, P).into_owned()))
        .collect();
    let rec = inp.rec;
    let biases = bias_from.map_or(Vec::new(), |(x, p)| {
        let mut full = DVector::zeros(CORE_DIM + x.br.len());
        full.rows_mut(CORE_DIM, x.br.len()).copy_from(&x.br);
        bias_estimates(rec, cfg.ranges.bias, CORE_DIM, &full, p)
    });
    let extra = states
        .last()
        .map_or(MethodInfo::default(), |(x, _)| MethodInfo {
            final_accel_bias_b_mps2: Some([x.ba.x, x.ba.y, x.ba.z]),
            final_gyro_bias_b_radps: Some([x.bg.x, x.bg.y, x.bg.z]),
            reinitializations: Some(fw.reinitializations),
            start: fw.start.clone(),
            solution_spread: fw.spread.as_ref().map(|s| s.0.clone()),
            rangefinder: cfg.rangefinder.map(|_| fw.heights.range_use()),
            learned_motion: (!inp.velocity.is_empty()).then(|| LearnedMotionReport {
                measurements: inp.velocity.len(),
                used: fw.velocity.used,
                rejected_gate: fw.velocity.rejected,
                mean_nis: fw.velocity.nis_sum / fw.velocity.used.max(1) as f64,
                mean_inflation: fw.velocity.inflation_sum / fw.velocity.used.max(1) as f64,
                network_bias: bias_from.and_then(|(x, _)| network_bias_report(cfg, x)),
                ..LearnedMotionReport::default()
            }),
            ..MethodInfo::default()
        });
    let mut out = tight_output(method, pos, cov, biases, &fw.counts, extra);
    out.estimate.attitude = fw
        .grid_node
        .iter()
        .map(|n| {
            n.map(|i| {
                let q = nalgebra::UnitQuaternion::from_rotation_matrix(&states[i].0.rot);
                [q.i, q.j, q.k, q.w]
            })
        })
        .collect();
    out.estimate.spread_m = fw.spread.as_ref().map_or(Vec::new(), |s| s.1.clone());
    out
}

/// The network's velocity bias in `x` as configured, when the filter modelled it (its states
/// follow the range biases').
fn network_bias_report(cfg: &EskfConfig, x: &NavState) -> Option<NetworkBiasReport> {
    let vb = cfg.velocity_bias?;
    let j = x.br.len().checked_sub(3)?;
    Some(NetworkBiasReport {
        sigma_mps: vb.sigma_mps.into(),
        tau_s: vb.tau_s,
        final_mps: block(&x.br, j).into(),
    })
}

/// `tc-eskf`: the forward filter.
pub fn tc_eskf(inp: &EskfInputs, cfg: &EskfConfig) -> Result<TightOutput, EstimateError> {
    let (fw, states) = best_run(inp, cfg, false)?;
    Ok(output(
        format!("tc-eskf{}", suffix(cfg)),
        inp,
        cfg,
        &fw,
        &states,
        states.last(),
    ))
}

/// `tc-rts`: the forward filter and the RTS smoother over it.
pub fn tc_rts(inp: &EskfInputs, cfg: &EskfConfig) -> Result<TightOutput, EstimateError> {
    let (fw, states) = best_run(inp, cfg, true)?;
    Ok(output(
        format!("tc-rts{}", suffix(cfg)),
        inp,
        cfg,
        &fw,
        &states,
        states.first(),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state() -> NavState {
        NavState {
            p: Vec3::new(1.0, 2.0, 3.0),
            v: Vec3::new(4.0, -1.0, 0.5),
            rot: Rotation3::from_euler_angles(0.1, -0.2, 1.2),
            ba: Vec3::new(0.02, -0.01, 0.03),
            bg: Vec3::new(0.001, 0.002, -0.003),
            br: DVector::zeros(0),
        }
    }

    #[test]
    fn the_displacement_measurement_jacobian_matches_a_numerical_derivative() {
        // two range biases, then (in the second case) the network's velocity bias
        for (extra, bias) in [(2, None), (5, Some(CORE_DIM + 2))] {
            let n = CORE_DIM + extra;
            let x = NavState {
                br: DVector::from_fn(extra, |i, _| 0.1 * i as f64 - 0.2),
                ..state()
            };
            let (base, h) = VelocityMeasurement::prediction(&x, n, bias);
            let eps = 1e-6;
            for j in 0..n {
                let mut d = DVector::zeros(n);
                d[j] = eps;
                let (plus, _) = VelocityMeasurement::prediction(&x.boxplus(&d), n, bias);
                let col = (plus - base) / eps;
                for i in 0..3 {
                    assert!(
                        (col[i] - h[(i, j)]).abs() < 1e-6,
                        "H[{i},{j}], bias {bias:?}"
                    );
                }
            }
        }
    }

    #[test]
    fn the_velocity_bias_keeps_its_stationary_variance_and_decays_with_its_correlation_time() {
        let vb = VelocityBias {
            sigma_mps: Vec3::new(0.2, 0.3, 0.1),
            tau_s: 4.0,
        };
        let noise = ProcessNoise::new(&EskfConfig::default(), 1, Some(vb));
        let n = CORE_DIM + 4;
        let mut p = DMatrix::identity(n, n) * 1e-4;
        for j in CORE_DIM + 1..n {
            p[(j, j)] = vb.sigma_mps[j - CORE_DIM - 1].powi(2);
            // correlated with the velocity error
            p[(V, j)] = 1e-3;
            p[(j, V)] = 1e-3;
        }
        let x = state();
        let (fm, wm, dt) = (Vec3::new(0.0, 0.0, GRAVITY_MPS2), Vec3::zeros(), 0.01);
        let mut since = SinceNode::start();
        for _ in 0..200 {
            let tr = Transition::new(&x, &fm, &wm, dt);
            tr.carry_covariance(&mut p, &noise);
            since.step(&tr);
        }
        let decay = (-2.0f64 / vb.tau_s).exp();
        let phi = since.phi_matrix(n, &noise);
        for j in CORE_DIM + 1..n {
            let stationary = vb.sigma_mps[j - CORE_DIM - 1].powi(2);
            assert!((p[(j, j)] - stationary).abs() < 1e-12, "stationary");
            assert!((phi[(j, j)] - decay).abs() < 1e-12);
        }
        // the range bias walks: identity transition, variance grown by psd * 2 s
        assert_eq!(phi[(CORE_DIM, CORE_DIM)], 1.0);
        let walked = 1e-4 + 2.0 * EskfConfig::default().ranges.bias_walk.powi(2);
        assert!((p[(CORE_DIM, CORE_DIM)] - walked).abs() < 1e-12);
        assert!(p[(V, CORE_DIM + 1)] < 1e-3 * decay * 1.01);
    }

    #[test]
    fn a_displacement_on_constant_acceleration_is_the_midpoint_velocity() {
        let (p0, v0, a) = (
            Vec3::new(1.0, -2.0, 0.5),
            Vec3::new(3.0, 0.5, -1.0),
            Vec3::new(0.4, -0.3, 0.2),
        );
        let pos = |t: f64| p0 + v0 * t + a * (0.5 * t * t);
        let (t0, t1) = (2.0, 3.5);
        let var = Vec3::new(0.01, 0.04, 0.09);
        let m = VelocityMeasurement::from_displacement(t0, t1, pos(t1) - pos(t0), var).unwrap();
        assert!((m.t_s - 2.75).abs() < 1e-12);
        assert!((m.v_mps - (v0 + a * 2.75)).norm() < 1e-12);
        assert!((m.var_m2ps2 - var / 2.25).norm() < 1e-12);
        assert!(VelocityMeasurement::from_displacement(t1, t1, Vec3::zeros(), var).is_none());
    }

    /// [`velocity_update`] without a bias state.
    fn update(
        m: &VelocityMeasurement,
        x: &mut NavState,
        p: &mut DMatrix<f64>,
        counts: &mut VelocityCounts,
    ) -> bool {
        velocity_update(m, None, x, p, counts)
    }

    #[test]
    fn a_velocity_update_moves_the_velocity_towards_the_measurement_and_gates_outliers() {
        let mut x = state();
        let mut p = DMatrix::identity(CORE_DIM, CORE_DIM) * 0.25;
        let mut counts = VelocityCounts::default();
        // the first half window only judges the network: agreeing measurements, not used
        let agreeing = VelocityMeasurement {
            t_s: 0.0,
            v_mps: x.v,
            var_m2ps2: Vec3::repeat(0.25),
        };
        for _ in 0..VELOCITY_NIS_WINDOW / 2 {
            assert!(!update(&agreeing, &mut x, &mut p, &mut counts));
        }
        assert_eq!(x, state());
        let m = VelocityMeasurement {
            v_mps: x.v + Vec3::new(0.5, 0.0, 0.0),
            ..agreeing
        };
        assert!(update(&m, &mut x, &mut p, &mut counts));
        // equal prior and measurement variances, no inflation (the judged NIS are 0):
        // half-way, variance halved
        assert!((x.v - (state().v + Vec3::new(0.25, 0.0, 0.0))).norm() < 1e-12);
        assert!((p[(V, V)] - 0.125).abs() < 1e-12);
        assert!((counts.nis_sum - 0.5).abs() < 1e-12);
        let far = VelocityMeasurement {
            v_mps: x.v + Vec3::new(3.0, 0.0, 0.0),
            ..m
        };
        let before = x.clone();
        assert!(!update(&far, &mut x, &mut p, &mut counts));
        assert_eq!(x, before);
        assert_eq!(counts.used, 1);
        // after that disagreement the next measurement's variance is inflated by the mean
        // stated NIS of the seven before it over 3: (0.5 + 9 / 0.375) / 7 / 3
        let p_before = p.clone();
        let next = VelocityMeasurement {
            v_mps: x.v + Vec3::new(0.1, 0.0, 0.0),
            ..m
        };
        assert!(update(&next, &mut x, &mut p, &mut counts));
        let inflation = ((0.5 + 9.0 / 0.375) / 7.0 / 3.0f64).max(1.0);
        assert!(inflation > 1.0);
        assert!((counts.inflation_sum - 1.0 - inflation).abs() < 1e-9);
        let (prior, r) = (p_before[(V, V)], 0.25 * inflation);
        assert!((p[(V, V)] - prior * r / (prior + r)).abs() < 1e-12);
        // a run of disagreements: inflated beyond VELOCITY_MAX_INFLATION, not used at all,
        // even where a measurement agrees
        let farther = VelocityMeasurement {
            v_mps: x.v + Vec3::new(5.0, 0.0, 0.0),
            ..m
        };
        for _ in 0..VELOCITY_NIS_WINDOW {
            update(&farther, &mut x, &mut p, &mut counts);
        }
        let agreeing = VelocityMeasurement { v_mps: x.v, ..m };
        let before = x.clone();
        assert!(!update(&agreeing, &mut x, &mut p, &mut counts));
        assert_eq!(x, before);
    }

    #[test]
    fn error_dynamics_match_a_numerical_derivative_of_the_propagation() {
        // d/d(dx) of (propagate(x [+] dx) [-] propagate(x)) / dt ~ Phi, compared with I + F dt
        let x = state();
        let (fm, wm) = (Vec3::new(0.3, -0.2, 9.9), Vec3::new(0.05, -0.02, 0.1));
        let dt = 1e-3;
        let f = error_dynamics(&x, &fm, &wm);
        let base = propagate_nominal(&x, &fm, &wm, dt);
        let eps = 1e-6;
        for j in 0..CORE_DIM {
            let mut d = DVector::zeros(CORE_DIM);
            d[j] = eps;
            let plus = propagate_nominal(&x.boxplus(&d), &fm, &wm, dt).boxminus(&base);
            let col = plus / eps; // ~ Phi e_j
            for i in 0..CORE_DIM {
                let want = if i == j { 1.0 } else { 0.0 } + f[(i, j)] * dt;
                assert!(
                    (col[i] - want).abs() < 2e-5,
                    "Phi[{i},{j}] = {} vs {want}",
                    col[i]
                );
            }
        }
    }

    /// A symmetric positive definite core matrix with every entry nonzero.
    fn spd() -> CoreMat {
        let a = CoreMat::from_fn(|i, j| ((i * 7 + j * 3) % 11) as f64 * 0.1 - 0.4);
        a * a.transpose() + CoreMat::identity()
    }

    #[test]
    fn the_block_transition_is_the_dense_second_order_one() {
        // Phi = I + F dt + (F dt)^2 / 2 with F from error_dynamics, as the filter had it
        let x = state();
        let (fm, wm, dt) = (Vec3::new(0.3, -0.2, 9.9), Vec3::new(0.5, -0.2, 1.0), 0.01);
        let fdt = error_dynamics(&x, &fm, &wm) * dt;
        let dense = DMatrix::identity(CORE_DIM, CORE_DIM) + &fdt + &fdt * &fdt * 0.5;
        let tr = Transition::new(&x, &fm, &wm, dt);
        let m = spd();
        let want = &dense * DMatrix::from_column_slice(CORE_DIM, CORE_DIM, m.as_slice());
        let mut got = m;
        tr.apply_in_place(got.as_mut_slice(), CORE_DIM);
        for i in 0..CORE_DIM {
            for j in 0..CORE_DIM {
                assert!((got[(i, j)] - want[(i, j)]).abs() < 1e-13, "({i},{j})");
            }
        }
    }

    #[test]
    fn the_covariance_carried_is_the_dense_trapezoidal_one_with_range_biases() {
        // P = Phi P Phi^T + (Phi Q_c Phi^T + Q_c) dt / 2 with dense matrices, as the filter
        // had it, with two range-bias states
        let x = state();
        let noise = ProcessNoise::new(&EskfConfig::default(), 2, None);
        let n = CORE_DIM + 2;
        let mut p = DMatrix::identity(n, n) * 0.5;
        p.fixed_view_mut::<CORE_DIM, CORE_DIM>(0, 0)
            .copy_from(&spd());
        for j in 0..CORE_DIM {
            p[(j, CORE_DIM)] = 0.01 * j as f64;
            p[(CORE_DIM, j)] = 0.01 * j as f64;
        }
        let mut want = p.clone();
        let mut since = SinceNode::start();
        let mut phi_product = DMatrix::identity(n, n);
        for (fm, wm, dt) in [
            (Vec3::new(0.3, -0.2, 9.9), Vec3::new(0.5, -0.2, 1.0), 0.01),
            (Vec3::new(-1.0, 0.4, 9.5), Vec3::new(-0.3, 0.1, 0.2), 0.005),
        ] {
            let tr = Transition::new(&x, &fm, &wm, dt);
            tr.carry_covariance(&mut p, &noise);
            since.step(&tr);
            let mut fdt = DMatrix::zeros(n, n);
            fdt.fixed_view_mut::<CORE_DIM, CORE_DIM>(0, 0)
                .copy_from(&error_dynamics(&x, &fm, &wm).fixed_view::<CORE_DIM, CORE_DIM>(0, 0));
            fdt *= dt;
            let phi = DMatrix::identity(n, n) + &fdt + &fdt * &fdt * 0.5;
            let mut qc = DMatrix::zeros(n, n);
            for j in 0..CORE_DIM {
                qc[(j, j)] = noise.core_psd[j];
            }
            for j in CORE_DIM..n {
                qc[(j, j)] = EskfConfig::default().ranges.bias_walk.powi(2);
            }
            let qd = (&phi * &qc * phi.transpose() + &qc) * (dt / 2.0);
            want = &phi * &want * phi.transpose() + qd;
            phi_product = &phi * phi_product;
        }
        assert!((p - want).abs().max() < 1e-12);
        assert!((since.phi_matrix(n, &noise) - phi_product).abs().max() < 1e-13);
    }

    #[test]
    fn boxplus_and_boxminus_are_inverse() {
        let x = state();
        let d = DVector::from_vec((0..CORE_DIM).map(|k| 0.01 * (k as f64 - 7.0)).collect());
        let back = x.boxplus(&d).boxminus(&x);
        assert!((back - d).norm() < 1e-12);
    }
}
