//! The scenario simulator: a [`Scenario`] (TOML) describes the path, anchors, visibility
//! and sensor error models; [`path::CableCarPath`] gives the truth as functions of time;
//! [`simulate`] runs seeded sensor runners over it and returns a
//! [`aoifusion_core::Recording`].
//!
//! ```
//! let scenario = aoifusion_sim::Scenario::builtin("nordkette").unwrap();
//! let rec = aoifusion_sim::simulate(&scenario, 7).unwrap();
//! assert_eq!(rec.anchors.len(), 6);
//! ```

pub mod path;
pub mod runner;
pub mod scenario;

pub use runner::simulate;
pub use scenario::{Scenario, ScenarioError};
