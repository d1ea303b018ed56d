//! Core types of aoifusion: a [`Recording`] of UWB ranges ([`RangeSample`]), IMU samples
//! ([`ImuSample`]) and a reference trajectory ([`TruthSample`]) to fixed [`Anchor`]s, plus
//! the [`Trajectory`] type every estimator returns.
//!
//! Frames: positions are in a local ENU frame (x east, y north, z up), metres. IMU samples
//! are in the body frame (`_b`): specific force in m/s^2 (reads +9.81 on z when level and at
//! rest), angular rate in rad/s. Times are seconds on one clock shared by all sensors.

pub mod method_info;
pub mod recording;
pub mod rotation;
pub mod stats;
pub mod trajectory;
pub mod twr;
pub mod units;

pub use method_info::{MethodInfo, SolutionSpread, StartReport};
pub use recording::{
    Anchor, AnchorId, HeightSample, ImuNoise, ImuSample, RangeSample, Recording, RecordingMeta,
    ScoringHint, SensorRates, Sensors, Tag, TagId, TwrRaw, Units,
};
pub use trajectory::Trajectory;

/// Every method's name, in table order: the one method order (the typed registry
/// `aoifusion_pipeline::MethodId` names its methods from it; the report colours by it).
/// Options append suffixes (`+z`, `+bias`) to a name.
pub const METHOD_NAMES: [&str; 12] = [
    "uwb-only",
    "uwb-robust",
    "lc-akf",
    "range-ekf",
    "range-rts",
    "tc-eskf",
    "tc-rts",
    "lc-bilstm",
    "aoi-fusionnet",
    "aoi-fusionnet-dgan",
    "tc-eskf+net",
    "tc-rts+net",
];

/// A 3-vector of f64 (position in m, velocity in m/s, ... as the name of the field says).
pub type Vec3 = nalgebra::Vector3<f64>;
/// A 3x3 matrix of f64 (rotations, covariances).
pub type Mat3 = nalgebra::Matrix3<f64>;

/// One reference position sample (RTK-GNSS or simulator truth), local ENU frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruthSample {
    /// Time, s.
    pub t_s: f64,
    /// Position of the platform's reference point (the body origin; the UWB antenna when the
    /// recording has no `tags.csv`), local ENU, m.
    pub pos_m: Vec3,
    /// Attitude, body to local frame, as a unit quaternion `[x, y, z, w]`, when the reference
    /// has one (`truth.csv`'s optional `qx, qy, qz, qw`).
    pub attitude_xyzw: Option<[f64; 4]>,
}
