//! The method registry: one typed identifier per method, what it needs from a recording, its
//! output name (option suffixes built in one place) and the settings section it reads.

use std::fmt;
use std::str::FromStr;

use aoifusion_estimate::range_filter::{method_suffix, BiasMode};
use aoifusion_eval::pipeline::Method;

use crate::config::RunConfig;

/// Every method `--methods` can name, in table order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum MethodId {
    /// UWB-only multilateration.
    UwbOnly,
    /// Robust multilateration (held ranges, gate, Huber, optional height prior).
    UwbRobust,
    /// The paper's loosely coupled adaptive Kalman filter.
    LcAkf,
    /// Range-only tightly coupled EKF.
    RangeEkf,
    /// Its RTS smoother.
    RangeRts,
    /// IMU-driven tightly coupled error-state Kalman filter.
    TcEskf,
    /// Its RTS smoother.
    TcRts,
    /// The paper's learned loose-coupling baseline.
    LcBiLstm,
    /// The paper's network.
    AoiFusionNet,
    /// AoI-FusionNet trained with residual augmentation.
    AoiFusionNetDgan,
    /// `tc-eskf` with a learned motion model: AoI-FusionNet's displacements, with their
    /// uncertainty from its variance head, as measurements beside the IMU and ranges.
    TcEskfNet,
    /// Its RTS smoother (`tc-rts` with the learned motion model).
    TcRtsNet,
}

/// What a method needs from a recording before it can run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Needs {
    /// UWB ranges to anchors (every method).
    pub ranges: bool,
    /// A calibrated IMU.
    pub imu: bool,
    /// A trained model (trained in the run, or loaded by `predict`).
    pub trained_model: bool,
    /// A reference trajectory to train on (when it trains in the run).
    pub reference_for_training: bool,
}

/// The settings section of [`RunConfig`] a method reads (besides `[grid]` and `[ranges]`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SettingsSection {
    /// `[uwb_robust]`.
    UwbRobust,
    /// The LC-AKF has no settings of its own.
    None,
    /// `[range_filter]`.
    RangeFilter,
    /// `[learning]` and `[aoi_fusionnet]`.
    AoiFusionNet,
    /// `[learning]` and `[lc_bilstm]`.
    LcBiLstm,
    /// `[learning]`, `[aoi_fusionnet]` and `[augment]`.
    AoiFusionNetDgan,
    /// `[learning]`, `[aoi_fusionnet]` and `[range_filter]`.
    LearnedMotion,
}

impl MethodId {
    /// All methods, in table order.
    pub const ALL: [MethodId; 12] = [
        MethodId::UwbOnly,
        MethodId::UwbRobust,
        MethodId::LcAkf,
        MethodId::RangeEkf,
        MethodId::RangeRts,
        MethodId::TcEskf,
        MethodId::TcRts,
        MethodId::LcBiLstm,
        MethodId::AoiFusionNet,
        MethodId::AoiFusionNetDgan,
        MethodId::TcEskfNet,
        MethodId::TcRtsNet,
    ];

    /// The default list of `reproduce`: every method but the two learned ones that add
    /// another 8-15 minutes each.
    pub const REPRODUCE: [MethodId; 8] = [
        MethodId::UwbOnly,
        MethodId::UwbRobust,
        MethodId::LcAkf,
        MethodId::RangeEkf,
        MethodId::RangeRts,
        MethodId::TcEskf,
        MethodId::TcRts,
        MethodId::AoiFusionNet,
    ];

    /// The name `--methods` reads (without option suffixes): its entry of
    /// [`aoifusion_core::METHOD_NAMES`], whose order is [`MethodId::ALL`]'s.
    pub fn name(self) -> &'static str {
        aoifusion_core::METHOD_NAMES[self as usize]
    }

    /// The classical estimator behind this method, if it is one.
    pub fn classical(self) -> Option<Method> {
        Some(match self {
            MethodId::UwbOnly => Method::UwbOnly,
            MethodId::UwbRobust => Method::UwbRobust,
            MethodId::LcAkf => Method::LcAkf,
            MethodId::RangeEkf => Method::RangeEkf,
            MethodId::RangeRts => Method::RangeRts,
            MethodId::TcEskf => Method::TcEskf,
            MethodId::TcRts => Method::TcRts,
            _ => return None,
        })
    }

    /// True for the methods that train a network.
    pub fn is_learned(self) -> bool {
        self.classical().is_none()
    }

    /// What the method needs from a recording.
    pub fn needs(self) -> Needs {
        let learned = self.is_learned();
        Needs {
            ranges: true,
            imu: !matches!(
                self,
                MethodId::UwbOnly | MethodId::UwbRobust | MethodId::RangeEkf | MethodId::RangeRts
            ),
            trained_model: learned,
            reference_for_training: learned,
        }
    }

    /// The settings section the method reads.
    pub fn settings(self) -> SettingsSection {
        match self {
            MethodId::UwbOnly | MethodId::LcAkf => SettingsSection::None,
            MethodId::UwbRobust => SettingsSection::UwbRobust,
            MethodId::RangeEkf | MethodId::RangeRts => SettingsSection::RangeFilter,
            MethodId::TcEskf | MethodId::TcRts => SettingsSection::RangeFilter,
            MethodId::LcBiLstm => SettingsSection::LcBiLstm,
            MethodId::AoiFusionNet => SettingsSection::AoiFusionNet,
            MethodId::AoiFusionNetDgan => SettingsSection::AoiFusionNetDgan,
            MethodId::TcEskfNet | MethodId::TcRtsNet => SettingsSection::LearnedMotion,
        }
    }

    /// The name of its outputs under `cfg`: the method name with the option suffixes
    /// (`+z` for a height prior, `+bias` / `+bias-anchor` for estimated range biases, `+rf`
    /// for the rangefinder).
    pub fn output_name(self, cfg: &RunConfig) -> String {
        let height = cfg.ranges.height_prior.is_some();
        let suffix = match self {
            MethodId::UwbRobust => method_suffix(height, BiasMode::None),
            MethodId::RangeEkf | MethodId::RangeRts => method_suffix(height, cfg.range_filter.bias),
            m if m.uses_rangefinder() => {
                let rf = if cfg.imu_filter.rangefinder {
                    "+rf"
                } else {
                    ""
                };
                format!("{}{rf}", method_suffix(height, cfg.range_filter.bias))
            }
            _ => String::new(),
        };
        format!("{}{suffix}", self.name())
    }

    /// Whether `--rangefinder` applies to it: the tightly coupled IMU filters, with or
    /// without a learned motion model.
    pub fn uses_rangefinder(self) -> bool {
        matches!(
            self,
            MethodId::TcEskf | MethodId::TcRts | MethodId::TcEskfNet | MethodId::TcRtsNet
        )
    }

    /// The IMU filter a learned motion model runs in (`tc-eskf+net`, `tc-rts+net`).
    pub fn motion_filter(self) -> Option<Method> {
        match self {
            MethodId::TcEskfNet => Some(Method::TcEskf),
            MethodId::TcRtsNet => Some(Method::TcRts),
            _ => None,
        }
    }

    /// The names of every method, comma-separated (for messages).
    pub fn list() -> String {
        Self::ALL.map(MethodId::name).join(", ")
    }
}

impl fmt::Display for MethodId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for MethodId {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let s = s.trim();
        MethodId::ALL
            .into_iter()
            .find(|m| m.name() == s)
            .ok_or_else(|| format!("unknown method `{s}` (available: {})", MethodId::list()))
    }
}

/// What `--methods` asked for: a list, or every (classical) method the recording can run.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum MethodSelection {
    /// These methods, each once, in the order given.
    List(Vec<MethodId>),
    /// `all`: every method the recording can run; the others are listed as skipped.
    All,
    /// `classical`: every method that learns nothing and that the recording can run (those
    /// that need what it lacks are listed as skipped); seconds, no training.
    Classical,
}

impl MethodSelection {
    /// Parses `--methods` values (`all`, `classical`, or method names; repeats are dropped).
    pub fn parse(names: &[String]) -> Result<Self, String> {
        let names: Vec<&str> = names
            .iter()
            .map(|s| s.trim())
            .filter(|s| !s.is_empty())
            .collect();
        match names.as_slice() {
            ["all"] => return Ok(MethodSelection::All),
            ["classical"] => return Ok(MethodSelection::Classical),
            _ => {}
        }
        let mut out = Vec::new();
        for n in names {
            let m: MethodId = n.parse()?;
            if !out.contains(&m) {
                out.push(m);
            }
        }
        if out.is_empty() {
            return Err("--methods names no method".into());
        }
        Ok(MethodSelection::List(out))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_name_parses_back_and_unknown_names_list_the_methods() {
        for m in MethodId::ALL {
            assert_eq!(m.name().parse::<MethodId>().unwrap(), m);
        }
        let err = "kalman".parse::<MethodId>().unwrap_err();
        assert!(
            err.contains("uwb-only") && err.contains("aoi-fusionnet-dgan"),
            "{err}"
        );
    }

    #[test]
    fn the_registry_follows_the_one_method_order() {
        let names: Vec<&str> = MethodId::ALL.into_iter().map(MethodId::name).collect();
        assert_eq!(names, aoifusion_core::METHOD_NAMES);
        for (i, m) in MethodId::ALL.into_iter().enumerate() {
            assert_eq!(m as usize, i);
        }
    }

    #[test]
    fn needs_match_the_estimators() {
        let imu: Vec<&str> = MethodId::ALL
            .into_iter()
            .filter(|m| m.needs().imu)
            .map(MethodId::name)
            .collect();
        assert_eq!(
            imu,
            [
                "lc-akf",
                "tc-eskf",
                "tc-rts",
                "lc-bilstm",
                "aoi-fusionnet",
                "aoi-fusionnet-dgan",
                "tc-eskf+net",
                "tc-rts+net"
            ]
        );
        assert!(MethodId::ALL.iter().all(|m| m.needs().ranges));
        for m in MethodId::ALL {
            assert_eq!(m.needs().trained_model, m.is_learned(), "{m}");
            assert_eq!(m.needs().reference_for_training, m.is_learned(), "{m}");
        }
    }

    #[test]
    fn suffixes_follow_the_options() {
        let mut cfg = RunConfig::default();
        assert_eq!(MethodId::TcRts.output_name(&cfg), "tc-rts");
        cfg.ranges.height_prior = Some(crate::config::HeightPrior {
            z_m: 1.0,
            sigma_m: 0.1,
        });
        cfg.range_filter.bias = BiasMode::PerAnchor;
        assert_eq!(MethodId::UwbRobust.output_name(&cfg), "uwb-robust+z");
        assert_eq!(
            MethodId::RangeRts.output_name(&cfg),
            "range-rts+z+bias-anchor"
        );
        assert_eq!(MethodId::TcEskf.output_name(&cfg), "tc-eskf+z+bias-anchor");
        assert_eq!(MethodId::LcAkf.output_name(&cfg), "lc-akf");
        assert_eq!(MethodId::AoiFusionNet.output_name(&cfg), "aoi-fusionnet");
        cfg.range_filter.bias = BiasMode::Common;
        assert_eq!(MethodId::RangeEkf.output_name(&cfg), "range-ekf+z+bias");
        cfg.imu_filter.rangefinder = true;
        assert_eq!(MethodId::TcRts.output_name(&cfg), "tc-rts+z+bias+rf");
        assert_eq!(MethodId::RangeRts.output_name(&cfg), "range-rts+z+bias");
        // the estimator names its output the same way
        let eskf = cfg.pipeline(None).eskf;
        assert_eq!(
            format!("tc-rts{}", aoifusion_estimate::eskf::suffix(&eskf)),
            "tc-rts+z+bias+rf"
        );
    }

    #[test]
    fn selection_parses_all_and_drops_repeats() {
        let s = |v: &[&str]| {
            MethodSelection::parse(&v.iter().map(|s| s.to_string()).collect::<Vec<_>>())
        };
        assert_eq!(s(&["all"]).unwrap(), MethodSelection::All);
        assert_eq!(s(&["classical"]).unwrap(), MethodSelection::Classical);
        // the two words are whole selections, not names to mix with a list
        assert!(s(&["classical", "tc-rts"])
            .unwrap_err()
            .contains("unknown method `classical`"));
        assert_eq!(
            s(&["tc-rts", "uwb-only", "tc-rts"]).unwrap(),
            MethodSelection::List(vec![MethodId::TcRts, MethodId::UwbOnly])
        );
        assert!(s(&[]).is_err());
        assert!(s(&["nope"]).unwrap_err().contains("unknown method `nope`"));
    }
}
