//! Evaluation: [`metrics`] (RMSE, MAE, percentiles, per-axis RMSE), [`protocol`] (the
//! absolute and window-relative protocols of SPEC section 3, on one test segment for every
//! method), [`tables`] (metrics.json / .csv / .md and per-step CSVs) and [`pipeline`]
//! (recording -> grid -> estimators -> rows).

pub mod fidelity;
pub mod hanyang;
pub mod metrics;
pub mod pipeline;
pub mod protocol;
pub mod reference;
pub mod residuals;
pub mod tables;

pub use metrics::ErrorStats;
pub use pipeline::{Method, PipelineConfig, Prepared};
pub use protocol::{MetricsRow, Protocol};
pub use reference::Reference;
