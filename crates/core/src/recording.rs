//! The in-memory form of a recording (see docs/recording-format.md for the files).

use serde::{Deserialize, Serialize};

use crate::{TruthSample, Vec3};

/// Anchor identifier: a non-negative integer, unique within a recording.
pub type AnchorId = u32;

/// A fixed UWB anchor, local ENU frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Anchor {
    /// Identifier used in `uwb.csv`.
    pub id: AnchorId,
    /// Antenna position, m.
    pub pos_m: Vec3,
}

/// UWB tag identifier: a non-negative integer, unique within a recording.
pub type TagId = u32;

/// A UWB tag (antenna) on the platform, at a lever arm from the body origin.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tag {
    /// Identifier used in `uwb.csv`'s `tag_id` column.
    pub id: TagId,
    /// Antenna position in the body frame, m.
    pub lever_arm_b_m: Vec3,
}

/// Raw AltDS-TWR durations of one exchange (Neirynck et al.), seconds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TwrRaw {
    /// Round-trip time measured at the initiator (poll tx to response rx), s.
    pub ra_s: f64,
    /// Round-trip time measured at the responder (response tx to final rx), s.
    pub rb_s: f64,
    /// Reply delay at the initiator (response rx to final tx), s.
    pub da_s: f64,
    /// Reply delay at the responder (poll rx to response tx), s.
    pub db_s: f64,
}

/// One UWB two-way-ranging result.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RangeSample {
    /// Time of the range, s.
    pub t_s: f64,
    /// Anchor ranged to.
    pub anchor_id: AnchorId,
    /// Measured distance, m.
    pub range_m: f64,
    /// Optional raw AltDS-TWR durations behind `range_m`.
    pub raw: Option<TwrRaw>,
    /// The tag that ranged, when the recording names its tags (`tags.csv`); `None`: the one
    /// tag at the body origin.
    pub tag_id: Option<TagId>,
}

/// One IMU sample in the body frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuSample {
    /// Time, s.
    pub t_s: f64,
    /// Specific force, body frame, m/s^2 (+g on the up axis at rest).
    pub accel_b_mps2: Vec3,
    /// Angular rate, body frame, rad/s.
    pub gyro_b_radps: Vec3,
}

/// One reading of a downward rangefinder: the distance to the floor along the body's down
/// axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeightSample {
    /// Time, s.
    pub t_s: f64,
    /// Distance to the floor, m.
    pub range_m: f64,
}

/// Nominal sensor rates, Hz (0 where a sensor is absent).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SensorRates {
    /// UWB ranging rate per anchor, Hz.
    pub uwb_hz: f64,
    /// IMU rate, Hz (0 when the recording has no IMU).
    pub imu_hz: f64,
    /// Reference trajectory rate, Hz.
    pub truth_hz: f64,
}

/// Units declared by a recording; only these values are accepted.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Units {
    /// Must be "s".
    pub time: String,
    /// Must be "m" (ranges and positions).
    pub length: String,
    /// Must be "m/s^2".
    pub accel: String,
    /// Must be "rad/s".
    pub gyro: String,
}

impl Default for Units {
    fn default() -> Self {
        Self {
            time: "s".into(),
            length: "m".into(),
            accel: "m/s^2".into(),
            gyro: "rad/s".into(),
        }
    }
}

/// Continuous-time noise of the IMU (an Allan-variance calibration), used by the IMU filters
/// instead of their defaults.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ImuNoise {
    /// Accelerometer noise density, m/s^2/sqrt(Hz).
    pub accel_noise_density: f64,
    /// Gyroscope noise density, rad/s/sqrt(Hz).
    pub gyro_noise_density: f64,
    /// Accelerometer bias random walk, m/s^3/sqrt(Hz).
    pub accel_bias_walk: f64,
    /// Gyroscope bias random walk, rad/s^2/sqrt(Hz).
    pub gyro_bias_walk: f64,
}

/// Contents of `recording.toml`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecordingMeta {
    /// Human-readable name.
    pub name: String,
    /// Frame of positions: "local-enu", or "local" for any right-handed Cartesian frame with
    /// z up (e.g. a dataset's anchor frame rotated from ENU).
    pub frame: String,
    /// Optional geodetic origin of the local frame: [lat_deg, lon_deg, alt_m].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub origin_lla: Option<[f64; 3]>,
    /// Nominal rates.
    pub rates: SensorRates,
    /// Declared units.
    #[serde(default)]
    pub units: Units,
    /// Whether `imu.csv` is present.
    pub has_imu: bool,
    /// Known initial heading of the body x axis, rad from east towards north (optional;
    /// estimated from UWB fixes when absent).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub imu_yaw0_rad: Option<f64>,
    /// Free text: where the data came from (simulator scenario and seed, importer, ...).
    #[serde(default)]
    pub source: String,
    /// A dataset-specific scoring protocol to report beside ours (set by importers).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scoring: Option<ScoringHint>,
    /// The IMU's noise, when calibrated (the IMU filters' defaults otherwise).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub imu_noise: Option<ImuNoise>,
}

/// Names a dataset's own scoring protocol, e.g. the Hanyang authors' segment rule.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScoringHint {
    /// Protocol name, e.g. "hanyang".
    pub protocol: String,
    /// Protocol parameter, e.g. the Hanyang trajectory "A" or "B".
    pub variant: String,
}

/// A whole recording: metadata, anchors and the three sensor streams, each sorted by time.
#[derive(Debug, Clone, PartialEq)]
pub struct Recording {
    /// Metadata from `recording.toml`.
    pub meta: RecordingMeta,
    /// Anchors, in file order.
    pub anchors: Vec<Anchor>,
    /// The platform's UWB tags with their lever arms (`tags.csv`); empty: one tag at the body
    /// origin.
    pub tags: Vec<Tag>,
    /// UWB ranges, non-decreasing time.
    pub uwb: Vec<RangeSample>,
    /// IMU samples, strictly increasing time (empty when `meta.has_imu` is false).
    pub imu: Vec<ImuSample>,
    /// Downward rangefinder readings (`height.csv`), strictly increasing time; empty without
    /// one.
    pub height: Vec<HeightSample>,
    /// Reference positions, strictly increasing time.
    pub truth: Vec<TruthSample>,
}

/// What a recording's sensors measured, without its reference: the estimators' view of a
/// recording (preprocessing and every estimator take this, so none can read the truth).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sensors<'a> {
    /// Metadata.
    pub meta: &'a RecordingMeta,
    /// Anchors, in file order.
    pub anchors: &'a [Anchor],
    /// Tags with their lever arms (empty: one tag at the body origin).
    pub tags: &'a [Tag],
    /// UWB ranges, non-decreasing time.
    pub uwb: &'a [RangeSample],
    /// IMU samples, strictly increasing time.
    pub imu: &'a [ImuSample],
    /// Downward rangefinder readings (empty without one).
    pub height: &'a [HeightSample],
}

impl<'a> From<&'a Recording> for Sensors<'a> {
    fn from(rec: &'a Recording) -> Self {
        Self {
            meta: &rec.meta,
            anchors: &rec.anchors,
            tags: &rec.tags,
            uwb: &rec.uwb,
            imu: &rec.imu,
            height: &rec.height,
        }
    }
}

impl Sensors<'_> {
    /// Index of an anchor id in `anchors`, if present.
    pub fn anchor_index(&self, id: AnchorId) -> Option<usize> {
        self.anchors.iter().position(|a| a.id == id)
    }

    /// Time span covered by UWB and IMU samples together, s (start, end).
    pub fn sensor_span_s(&self) -> Option<(f64, f64)> {
        let times = self
            .uwb
            .iter()
            .map(|s| s.t_s)
            .chain(self.imu.iter().map(|s| s.t_s));
        let mut span: Option<(f64, f64)> = None;
        for t in times {
            span = Some(match span {
                None => (t, t),
                Some((a, b)) => (a.min(t), b.max(t)),
            });
        }
        span
    }
}

impl Recording {
    /// The sensors' view of the recording (everything but the reference).
    pub fn sensors(&self) -> Sensors<'_> {
        self.into()
    }

    /// Index of an anchor id in `anchors`, if present.
    pub fn anchor_index(&self, id: AnchorId) -> Option<usize> {
        self.sensors().anchor_index(id)
    }

    /// The reference as a [`crate::Trajectory`].
    pub fn truth_trajectory(&self) -> crate::Trajectory {
        crate::Trajectory::new(
            self.truth.iter().map(|s| s.t_s).collect(),
            self.truth.iter().map(|s| s.pos_m).collect(),
        )
    }

    /// Time span covered by UWB and IMU samples together, s (start, end).
    pub fn sensor_span_s(&self) -> Option<(f64, f64)> {
        self.sensors().sensor_span_s()
    }
}
