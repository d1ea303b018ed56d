//! Scenario configuration (TOML) with validation.

use std::path::Path;

use serde::{Deserialize, Serialize};

/// The embedded default scenario, verbatim (with its comments).
pub const NORDKETTE_TOML: &str = include_str!("../scenarios/nordkette.toml");
/// The indoor drone with sparse ranging (about one range a second, like MILUV).
pub const DRONE_LAB_TOML: &str = include_str!("../scenarios/drone-lab.toml");
/// The indoor drone with dense ranging (every anchor at 10 Hz).
pub const DRONE_LAB_DENSE_TOML: &str = include_str!("../scenarios/drone-lab-dense.toml");
/// The default route with every anchor moved (generalization protocol).
pub const NORDKETTE_MOVED_TOML: &str = include_str!("../scenarios/nordkette-moved.toml");
/// A second cable-car route (generalization protocol).
pub const CABLECAR_B_TOML: &str = include_str!("../scenarios/cablecar-b.toml");
/// The default route with two anchors removed (generalization protocol).
pub const NORDKETTE_REMOVED_TOML: &str = include_str!("../scenarios/nordkette-removed.toml");
/// The indoor drone's flight with every anchor moved (generalization protocol).
pub const DRONE_LAB_MOVED_TOML: &str = include_str!("../scenarios/drone-lab-moved.toml");

/// The built-in scenarios: (name, one-line summary, TOML text).
pub const BUILTIN: [(&str, &str, &str); 7] = [
    (
        "nordkette",
        "the AvaRange cable-car experiment (default)",
        NORDKETTE_TOML,
    ),
    (
        "drone-lab",
        "an indoor quadcopter, two tags, about one range a second (like MILUV)",
        DRONE_LAB_TOML,
    ),
    (
        "drone-lab-dense",
        "the same flight with every anchor ranged at 10 Hz",
        DRONE_LAB_DENSE_TOML,
    ),
    (
        "nordkette-moved",
        "the default route with every anchor moved by 15-25 m (an unseen layout)",
        NORDKETTE_MOVED_TOML,
    ),
    (
        "cablecar-b",
        "a second cable-car route: shorter, half the slope, slower, five anchors",
        CABLECAR_B_TOML,
    ),
    (
        "nordkette-removed",
        "the default route with anchors 2 and 5 removed (a layout with fewer anchors)",
        NORDKETTE_REMOVED_TOML,
    ),
    (
        "drone-lab-moved",
        "the drone-lab flight with every anchor moved (an unseen indoor layout)",
        DRONE_LAB_MOVED_TOML,
    ),
];

/// Errors in a scenario file.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// The file could not be read.
    #[error("cannot read scenario file {path}: {source}")]
    Read {
        path: String,
        source: std::io::Error,
    },
    /// The TOML did not parse or a field has the wrong type.
    #[error("scenario {origin}: {message}")]
    Parse { origin: String, message: String },
    /// A value is out of its range.
    #[error("scenario {origin}: field `{field}`: {message}")]
    Invalid {
        origin: String,
        field: String,
        message: String,
    },
    /// No built-in scenario of that name.
    #[error(
        "unknown scenario `{0}` (built-in: nordkette, drone-lab, drone-lab-dense, nordkette-moved, cablecar-b, nordkette-removed, drone-lab-moved)"
    )]
    Unknown(String),
}

/// A whole scenario.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Scenario name, written into the recording's metadata.
    pub name: String,
    /// The cable car's path and motion (exactly one of `path` and `drone`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub path: Option<PathConfig>,
    /// The indoor drone's flight.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub drone: Option<DroneConfig>,
    /// UWB tags with their lever arms (none: one tag at the body origin).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub tags: Vec<TagConfig>,
    /// Fixed anchors.
    pub anchors: Vec<AnchorConfig>,
    /// Which anchors are seen when.
    pub visibility: VisibilityConfig,
    /// UWB ranging error model.
    pub ranging: RangingConfig,
    /// IMU error model.
    pub imu: ImuConfig,
    /// Reference (RTK-GNSS) model.
    pub reference: ReferenceConfig,
}

/// An indoor drone's flight: a rest on the floor, take-off, hover, circles, random smooth
/// 3D motion, hover, landing and a rest; yaw swings about its start value, and roll and
/// pitch follow the thrust (body z along the acceleration plus gravity).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DroneConfig {
    /// Body origin at the start, on the floor, m.
    pub start_m: [f64; 3],
    /// Heading of the body x axis at the start, degrees from east towards north; absent:
    /// drawn uniformly from the run's seed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub yaw0_deg: Option<f64>,
    /// Write the start heading into the recording (default false: the estimators find it).
    #[serde(default)]
    pub declare_heading: bool,
    /// Rest before the take-off, s.
    pub rest_start_s: f64,
    /// Duration of the climb, s.
    pub takeoff_s: f64,
    /// Hover height of the body origin, m.
    pub hover_height_m: f64,
    /// Hover after the take-off and before the landing, s.
    pub hover_s: f64,
    /// Radius of the circles, m.
    pub circle_radius_m: f64,
    /// Period of one circle, s.
    pub circle_period_s: f64,
    /// Number of circles.
    pub circles: u32,
    /// Duration of the random motion, s.
    pub random_s: f64,
    /// Amplitude of the random motion per axis, m (three sinusoids per axis with periods
    /// of 5 to 25 s drawn from the seed, so the speed stays below about 1.3 x amplitude).
    pub random_amplitude_m: [f64; 3],
    /// Amplitude of the yaw swing in flight, degrees.
    pub yaw_amplitude_deg: f64,
    /// Period of the yaw swing, s.
    pub yaw_period_s: f64,
    /// Duration of the descent, s.
    pub land_s: f64,
    /// Rest after the landing, s.
    pub rest_end_s: f64,
}

/// A UWB tag on the platform.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TagConfig {
    /// Tag id, written into `uwb.csv`'s `tag_id` column.
    pub id: u32,
    /// Antenna position in the body frame, m.
    pub lever_m: [f64; 3],
}

/// Which anchors a ranging epoch ranges.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RangingSchedule {
    /// The nearest `max_visible` of the anchors that can be seen.
    #[default]
    Nearest,
    /// The next `max_visible` anchors in id order after the last epoch's, of those that can
    /// be seen (a tag that cycles through its anchors).
    RoundRobin,
}

/// Cable-car path and speed profile.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PathConfig {
    /// Horizontal heading of travel, degrees from east towards north.
    pub heading_deg: f64,
    /// Horizontal length of the span, m.
    pub horizontal_length_m: f64,
    /// Height gained over the span, m.
    pub vertical_rise_m: f64,
    /// Sag of the cable below the chord at mid-span, m.
    pub sag_m: f64,
    /// Rest before the motion, s.
    pub rest_start_s: f64,
    /// Rest after the motion, s.
    pub rest_end_s: f64,
    /// Horizontal cruise speed, m/s.
    pub cruise_speed_mps: f64,
    /// Duration of each raised-cosine speed ramp, s.
    pub ramp_s: f64,
    /// Lateral sway amplitude at cruise, m.
    pub sway_amplitude_m: f64,
    /// Sway period, s.
    pub sway_period_s: f64,
    /// Roll amplitude at cruise, degrees.
    pub roll_amplitude_deg: f64,
    /// Pitch amplitude at cruise, degrees.
    pub pitch_amplitude_deg: f64,
    /// Pitch period, s.
    pub pitch_period_s: f64,
}

/// One anchor of the scenario.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AnchorConfig {
    /// Anchor id.
    pub id: u32,
    /// Position, local ENU, m.
    pub pos_m: [f64; 3],
    /// Constant range bias of this anchor (antenna delay), m (default 0).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub range_bias_m: f64,
}

fn is_zero(v: &f64) -> bool {
    *v == 0.0
}

/// Visibility model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VisibilityConfig {
    /// Maximum ranging distance, m.
    pub range_limit_m: f64,
    /// Most anchors ranged in one epoch.
    pub max_visible: usize,
    /// Dropout chain: probability per epoch of entering the bad state.
    pub p_good_to_bad: f64,
    /// Dropout chain: probability per epoch of leaving the bad state.
    pub p_bad_to_good: f64,
    /// Terrain occlusion segments.
    #[serde(default)]
    pub occlusions: Vec<Occlusion>,
}

/// An anchor hidden over a fraction of the horizontal path.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Occlusion {
    /// Anchor id.
    pub anchor: u32,
    /// Start, fraction of the horizontal path (0..1).
    pub from: f64,
    /// End, fraction of the horizontal path (0..1).
    pub to: f64,
}

/// Ranging error model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RangingConfig {
    /// Ranging epochs per second (each visible anchor once per epoch).
    pub rate_hz: f64,
    /// Time between anchor slots inside an epoch, s.
    pub slot_s: f64,
    /// Constant LOS bias, m.
    pub los_bias_m: f64,
    /// LOS noise sigma at zero distance, m.
    pub sigma_los_m: f64,
    /// Growth of the LOS sigma per 100 m of distance, m.
    pub sigma_los_per_100m: f64,
    /// LOS -> NLOS probability per epoch.
    pub p_los_to_nlos: f64,
    /// NLOS -> LOS probability per epoch.
    pub p_nlos_to_los: f64,
    /// Median of the log-normal NLOS excess path, m.
    pub nlos_median_m: f64,
    /// Log-sigma of the NLOS excess path.
    pub nlos_log_sigma: f64,
    /// Probability of a gross outlier per range.
    pub outlier_prob: f64,
    /// Outlier excess range, lower bound, m.
    pub outlier_min_m: f64,
    /// Outlier excess range, upper bound, m.
    pub outlier_max_m: f64,
    /// Whether to write raw AltDS-TWR durations.
    pub raw_twr: bool,
    /// Nominal reply delay of both devices, s.
    pub reply_delay_s: f64,
    /// Sigma of each device's clock frequency offset, ppm.
    pub clock_drift_ppm_sigma: f64,
    /// Which anchors an epoch ranges (default `nearest`).
    #[serde(default, skip_serializing_if = "is_default")]
    pub schedule: RangingSchedule,
}

fn is_default<T: Default + PartialEq>(v: &T) -> bool {
    *v == T::default()
}

/// IMU error model (body frame).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ImuConfig {
    /// Sample rate, Hz.
    pub rate_hz: f64,
    /// Accelerometer white-noise density, (m/s^2)/sqrt(Hz).
    pub accel_noise_density: f64,
    /// Accelerometer turn-on bias sigma, m/s^2.
    pub accel_bias_sigma_mps2: f64,
    /// Accelerometer bias random walk, (m/s^2)/sqrt(s).
    pub accel_bias_walk: f64,
    /// Accelerometer scale-factor error sigma (fraction).
    pub accel_scale_sigma: f64,
    /// Gyro white-noise density, (rad/s)/sqrt(Hz).
    pub gyro_noise_density: f64,
    /// Gyro turn-on bias sigma, rad/s.
    pub gyro_bias_sigma_radps: f64,
    /// Gyro bias random walk, (rad/s)/sqrt(s).
    pub gyro_bias_walk: f64,
    /// Gyro scale-factor error sigma (fraction).
    pub gyro_scale_sigma: f64,
    /// Axis misalignment sigma, rad.
    pub misalignment_sigma_rad: f64,
    /// Extra accelerometer white noise while the platform vibrates (a drone's motors
    /// running), (m/s^2)/sqrt(Hz) (default 0).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub vibration_accel_density: f64,
    /// Extra gyro white noise while it vibrates, (rad/s)/sqrt(Hz) (default 0).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub vibration_gyro_density: f64,
}

/// Reference (RTK-GNSS) model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReferenceConfig {
    /// Sample rate, Hz.
    pub rate_hz: f64,
    /// Horizontal noise sigma, m.
    pub sigma_horizontal_m: f64,
    /// Vertical noise sigma, m.
    pub sigma_vertical_m: f64,
    /// Write the true attitude with the reference (motion capture; default false).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub attitude: bool,
}

fn invalid(origin: &str, field: &str, message: &str) -> ScenarioError {
    ScenarioError::Invalid {
        origin: origin.into(),
        field: field.into(),
        message: message.into(),
    }
}

/// A field name and what is wrong with it.
type FieldProblem = (&'static str, &'static str);

fn validate_path(p: &PathConfig) -> Result<(), FieldProblem> {
    let positive = [
        ("path.horizontal_length_m", p.horizontal_length_m),
        ("path.cruise_speed_mps", p.cruise_speed_mps),
        ("path.ramp_s", p.ramp_s),
        ("path.sway_period_s", p.sway_period_s),
        ("path.pitch_period_s", p.pitch_period_s),
    ];
    if let Some((field, _)) = positive.iter().find(|(_, v)| !(v.is_finite() && *v > 0.0)) {
        return Err((field, "must be a number > 0"));
    }
    if p.cruise_speed_mps * p.ramp_s > p.horizontal_length_m {
        return Err((
            "path.ramp_s",
            "the two speed ramps are longer than the path; lower ramp_s or cruise_speed_mps",
        ));
    }
    if p.rest_start_s < 0.0 || p.rest_end_s < 0.0 {
        return Err(("path.rest_start_s", "rests must be >= 0"));
    }
    Ok(())
}

fn validate_drone(d: &DroneConfig) -> Result<(), FieldProblem> {
    let positive = [
        ("drone.takeoff_s", d.takeoff_s),
        ("drone.circle_period_s", d.circle_period_s),
        ("drone.yaw_period_s", d.yaw_period_s),
        ("drone.land_s", d.land_s),
    ];
    if let Some((field, _)) = positive.iter().find(|(_, v)| !(v.is_finite() && *v > 0.0)) {
        return Err((field, "must be a number > 0"));
    }
    let non_negative = [
        ("drone.rest_start_s", d.rest_start_s),
        ("drone.hover_s", d.hover_s),
        ("drone.circle_radius_m", d.circle_radius_m),
        ("drone.random_s", d.random_s),
        ("drone.rest_end_s", d.rest_end_s),
        ("drone.yaw_amplitude_deg", d.yaw_amplitude_deg),
    ];
    if let Some((field, _)) = non_negative
        .iter()
        .find(|(_, v)| !(v.is_finite() && *v >= 0.0))
    {
        return Err((field, "must be a number >= 0"));
    }
    if d.random_amplitude_m
        .iter()
        .any(|v| !(v.is_finite() && *v >= 0.0))
    {
        return Err((
            "drone.random_amplitude_m",
            "amplitudes must be numbers >= 0",
        ));
    }
    if d.start_m.iter().any(|v| !v.is_finite()) || !d.hover_height_m.is_finite() {
        return Err(("drone.start_m", "start and hover height must be finite"));
    }
    if d.yaw0_deg.is_some_and(|y| !y.is_finite()) {
        return Err(("drone.yaw0_deg", "must be a finite number"));
    }
    Ok(())
}

impl Scenario {
    /// A built-in scenario by name.
    pub fn builtin(name: &str) -> Result<Self, ScenarioError> {
        let text = Self::builtin_toml(name)?;
        Self::from_toml_str(text, &format!("{name} (built-in)"))
    }

    /// The TOML text of a built-in scenario, as shipped.
    pub fn builtin_toml(name: &str) -> Result<&'static str, ScenarioError> {
        BUILTIN
            .iter()
            .find(|(n, _, _)| *n == name)
            .map(|(_, _, text)| *text)
            .ok_or_else(|| ScenarioError::Unknown(name.to_string()))
    }

    /// Reads and validates a scenario file.
    pub fn from_path(path: &Path) -> Result<Self, ScenarioError> {
        let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Read {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    /// Parses and validates TOML text; `origin` names it in errors.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, ScenarioError> {
        let scenario: Scenario = toml::from_str(text).map_err(|e| {
            let line = e.span().map(|s| text[..s.start].lines().count().max(1));
            let at = line.map(|l| format!("line {l}: ")).unwrap_or_default();
            ScenarioError::Parse {
                origin: origin.to_string(),
                message: format!("{at}{}", e.message()),
            }
        })?;
        scenario.validate(origin)?;
        Ok(scenario)
    }

    /// Checks ranges of values.
    pub fn validate(&self, origin: &str) -> Result<(), ScenarioError> {
        let bad = |field: &str, message: &str| {
            Err(ScenarioError::Invalid {
                origin: origin.into(),
                field: field.into(),
                message: message.into(),
            })
        };
        let platforms = usize::from(self.path.is_some()) + usize::from(self.drone.is_some());
        if platforms != 1 {
            return bad("path", "give exactly one of [path] (cable car) and [drone]");
        }
        let positive = [
            ("visibility.range_limit_m", self.visibility.range_limit_m),
            ("ranging.rate_hz", self.ranging.rate_hz),
            ("imu.rate_hz", self.imu.rate_hz),
            ("reference.rate_hz", self.reference.rate_hz),
        ];
        for (field, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return bad(field, "must be a number > 0");
            }
        }
        if let Some(p) = &self.path {
            validate_path(p).map_err(|(f, m)| invalid(origin, f, m))?;
        }
        if let Some(d) = &self.drone {
            validate_drone(d).map_err(|(f, m)| invalid(origin, f, m))?;
        }
        for (i, t) in self.tags.iter().enumerate() {
            if self.tags[..i].iter().any(|u| u.id == t.id) {
                return bad("tags.id", &format!("duplicate tag id {}", t.id));
            }
            if t.lever_m.iter().any(|v| !v.is_finite()) {
                return bad(
                    "tags.lever_m",
                    &format!("tag {} has a non-finite lever arm", t.id),
                );
            }
        }
        let probs = [
            ("visibility.p_good_to_bad", self.visibility.p_good_to_bad),
            ("visibility.p_bad_to_good", self.visibility.p_bad_to_good),
            ("ranging.p_los_to_nlos", self.ranging.p_los_to_nlos),
            ("ranging.p_nlos_to_los", self.ranging.p_nlos_to_los),
            ("ranging.outlier_prob", self.ranging.outlier_prob),
        ];
        for (field, v) in probs {
            if !(0.0..=1.0).contains(&v) {
                return bad(field, "must be a probability in [0, 1]");
            }
        }
        let sigmas = [
            ("ranging.sigma_los_m", self.ranging.sigma_los_m),
            (
                "ranging.sigma_los_per_100m",
                self.ranging.sigma_los_per_100m,
            ),
            ("ranging.nlos_log_sigma", self.ranging.nlos_log_sigma),
            (
                "ranging.clock_drift_ppm_sigma",
                self.ranging.clock_drift_ppm_sigma,
            ),
            ("imu.accel_noise_density", self.imu.accel_noise_density),
            ("imu.gyro_noise_density", self.imu.gyro_noise_density),
            (
                "imu.vibration_accel_density",
                self.imu.vibration_accel_density,
            ),
            (
                "imu.vibration_gyro_density",
                self.imu.vibration_gyro_density,
            ),
            (
                "reference.sigma_horizontal_m",
                self.reference.sigma_horizontal_m,
            ),
            (
                "reference.sigma_vertical_m",
                self.reference.sigma_vertical_m,
            ),
        ];
        for (field, v) in sigmas {
            if !(v.is_finite() && v >= 0.0) {
                return bad(field, "must be a number >= 0");
            }
        }
        if self.ranging.outlier_max_m < self.ranging.outlier_min_m {
            return bad("ranging.outlier_max_m", "must be >= outlier_min_m");
        }
        if self.anchors.is_empty() {
            return bad("anchors", "at least one anchor is needed");
        }
        for (i, a) in self.anchors.iter().enumerate() {
            if self.anchors[..i].iter().any(|b| b.id == a.id) {
                return bad("anchors.id", &format!("duplicate anchor id {}", a.id));
            }
            if a.pos_m.iter().any(|v| !v.is_finite()) {
                return bad(
                    "anchors.pos_m",
                    &format!("anchor {} has a non-finite coordinate", a.id),
                );
            }
        }
        for o in &self.visibility.occlusions {
            if !self.anchors.iter().any(|a| a.id == o.anchor) {
                return bad(
                    "visibility.occlusions.anchor",
                    &format!("unknown anchor {}", o.anchor),
                );
            }
            if o.from.is_nan() || o.to.is_nan() || o.from > o.to {
                return bad("visibility.occlusions", "from must be <= to");
            }
        }
        if self.visibility.max_visible == 0 {
            return bad("visibility.max_visible", "must be >= 1");
        }
        Ok(())
    }

    /// The scenario as TOML (without the comments of the shipped file).
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).expect("a scenario always serializes")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builtin_parses_and_round_trips() {
        let s = Scenario::builtin("nordkette").unwrap();
        assert_eq!(s.anchors.len(), 6);
        for (name, _, _) in BUILTIN {
            let s = Scenario::builtin(name).unwrap();
            let again = Scenario::from_toml_str(&s.to_toml(), "round trip").unwrap();
            assert_eq!(s, again, "{name}");
        }
        let drone = Scenario::builtin("drone-lab").unwrap();
        assert!(drone.path.is_none() && drone.drone.is_some() && drone.tags.len() == 2);
    }

    #[test]
    fn a_scenario_has_exactly_one_platform() {
        let both = format!(
            "{NORDKETTE_TOML}\n{}",
            &DRONE_LAB_TOML
                [DRONE_LAB_TOML.find("[drone]").unwrap()..DRONE_LAB_TOML.find("[[tags]]").unwrap()]
        );
        let err = Scenario::from_toml_str(&both, "both.toml")
            .unwrap_err()
            .to_string();
        assert!(err.contains("exactly one of [path]"), "{err}");
        let text = DRONE_LAB_TOML.replace("takeoff_s = 3.0", "takeoff_s = 0.0");
        let err = Scenario::from_toml_str(&text, "d.toml")
            .unwrap_err()
            .to_string();
        assert!(err.contains("drone.takeoff_s"), "{err}");
    }

    #[test]
    fn bad_values_are_named() {
        let text = NORDKETTE_TOML.replace("range_limit_m = 380.0", "range_limit_m = -1.0");
        let err = Scenario::from_toml_str(&text, "x.toml")
            .unwrap_err()
            .to_string();
        assert!(err.contains("visibility.range_limit_m"), "{err}");
        let text = NORDKETTE_TOML.replace("sag_m = 15.0", "sag_m = \"a\"");
        let err = Scenario::from_toml_str(&text, "x.toml")
            .unwrap_err()
            .to_string();
        assert!(err.contains("line"), "{err}");
        assert!(matches!(
            Scenario::builtin("nope"),
            Err(ScenarioError::Unknown(_))
        ));
    }
}
