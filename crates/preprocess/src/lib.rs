//! Preprocessing (paper, "System Model"): time of flight from raw TWR timestamps ([`twr`]),
//! IMU calibration and strapdown integration ([`imu`]), the acceleration bias optimization
//! ([`bias`]), the common time grid with per-anchor ranges, mask, age of information and
//! causal fill ([`grid`]), and the sequence-level split ([`split`]).

pub mod bias;
pub mod grid;
pub mod imu;
pub mod reference;
pub mod split;
pub mod twr;

pub use grid::{GridConfig, TimeGrid};
pub use reference::GridReference;
pub use split::{SequenceSplit, SplitFractions};

/// Errors of the preprocessing stage.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PreprocessError {
    /// The recording has no samples of a needed kind.
    #[error("the recording has no {0}")]
    Missing(&'static str),
    /// No rest period was found where one is required.
    #[error("no rest period of at least {min_s} s at the {which} of the IMU data (needed for {purpose})")]
    NoRest {
        which: &'static str,
        min_s: f64,
        purpose: &'static str,
    },
    /// A parameter is out of range.
    #[error("{0}")]
    InvalidParameter(String),
    /// A linear system was singular.
    #[error("singular system in {0}")]
    Singular(&'static str),
}
