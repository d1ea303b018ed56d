//! Scenario configuration (TOML) with validation.

use std::path::Path;

use serde::{Deserialize, Serialize};

/// The embedded default scenario, verbatim (with its comments).
pub const NORDKETTE_TOML: &str = include_str!("../scenarios/nordkette.toml");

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
    #[error("unknown scenario `{0}` (built-in: nordkette)")]
    Unknown(String),
}

/// A whole scenario.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Scenario name, written into the recording's metadata.
    pub name: String,
    /// Path and motion.
    pub path: PathConfig,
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
}

impl Scenario {
    /// A built-in scenario by name.
    pub fn builtin(name: &str) -> Result<Self, ScenarioError> {
        match name {
            "nordkette" => Self::from_toml_str(NORDKETTE_TOML, "nordkette (built-in)"),
            other => Err(ScenarioError::Unknown(other.to_string())),
        }
    }

    /// The TOML text of a built-in scenario, as shipped.
    pub fn builtin_toml(name: &str) -> Result<&'static str, ScenarioError> {
        match name {
            "nordkette" => Ok(NORDKETTE_TOML),
            other => Err(ScenarioError::Unknown(other.to_string())),
        }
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
        let p = &self.path;
        let positive = [
            ("path.horizontal_length_m", p.horizontal_length_m),
            ("path.cruise_speed_mps", p.cruise_speed_mps),
            ("path.ramp_s", p.ramp_s),
            ("path.sway_period_s", p.sway_period_s),
            ("path.pitch_period_s", p.pitch_period_s),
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
        if p.cruise_speed_mps * p.ramp_s > p.horizontal_length_m {
            return bad(
                "path.ramp_s",
                "the two speed ramps are longer than the path; lower ramp_s or cruise_speed_mps",
            );
        }
        if p.rest_start_s < 0.0 || p.rest_end_s < 0.0 {
            return bad("path.rest_start_s", "rests must be >= 0");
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
        let again = Scenario::from_toml_str(&s.to_toml(), "round trip").unwrap();
        assert_eq!(s, again);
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
