//! A run as a library: where the recording comes from ([`source`]), the typed settings
//! ([`config`]), the method registry ([`method`]), the learned methods' setup and training
//! ([`setup`], [`learned`], [`learned_motion`]: the network inside the IMU filters,
//! [`dataset`], [`train`]), the main job ([`run`], [`run_dataset`]: on a dataset's test
//! entries), and the other jobs of the `aoifusion` program ([`ablation`], [`generalize`],
//! [`residual_models`], [`residuals`], [`sweep`], [`bench`], [`import`]). The binary parses
//! arguments, calls these and prints.

pub mod ablation;
pub mod batch;
pub mod bench;
pub mod config;
pub mod dataset;
pub mod estimator;
pub mod export;
pub mod generalize;
pub mod import;
pub mod learned;
pub mod learned_motion;
pub mod memory;
pub mod method;
pub mod residual_models;
pub mod residuals;
pub mod run;
pub mod run_dataset;
pub mod setup;
pub mod source;
pub mod sweep;
pub mod train;

pub use config::RunConfig;
pub use method::{MethodId, MethodSelection};
pub use run::{run, RunOutcome, RunRequest};
pub use source::Source;
