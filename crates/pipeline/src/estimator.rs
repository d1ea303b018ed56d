//! One estimator interface for every method, in linfa's vocabulary: a method's settings
//! (params) are fitted on training data into a fitted estimator, which predicts
//! trajectories. The classical methods fit nothing (their fit hands back their settings);
//! the learned ones train a network ([`crate::learned::Network`]).

use anyhow::Result;
use aoifusion_core::Sensors;
use aoifusion_estimate::Estimate;
use aoifusion_eval::pipeline::{run_methods, Method, PipelineConfig};

use crate::learned::Labeled;

/// What methods fit on and predict for: the run's prepared recording with its reference, and
/// the extra training rides (empty for the classical methods).
#[derive(Clone, Copy)]
pub struct FitData<'a> {
    /// The run's recording, prepared, with its reference on the grid.
    pub main: &'a Labeled,
    /// Extra rides that train or validate (learned methods only).
    pub extra: &'a [Labeled],
}

/// A method's settings, ready to fit (linfa's params).
pub trait Estimator {
    /// What fitting produces.
    type Fitted: Predictor;
    /// Fits on `data` (classical methods: nothing to fit).
    fn fit(&self, data: &FitData) -> Result<Self::Fitted>;
}

/// A fitted method: predicts trajectories on the run's grid.
pub trait Predictor {
    /// The estimates, one per method this predictor holds.
    fn predict(&self, data: &FitData) -> Result<Vec<Estimate>>;
}

/// The classical methods of a run, run together so that they share the robust fixes and
/// the range-only filters' choice of process noise.
#[derive(Debug, Clone)]
pub struct Classical<'r> {
    /// The recording's sensors (the tightly coupled filters use each range at its own time;
    /// no reference).
    pub rec: Sensors<'r>,
    /// The methods, in output order.
    pub methods: Vec<Method>,
    /// Their settings.
    pub cfg: PipelineConfig,
}

impl<'r> Estimator for Classical<'r> {
    type Fitted = Classical<'r>;

    /// Nothing to learn: the settings are the fitted estimator.
    fn fit(&self, _: &FitData) -> Result<Classical<'r>> {
        Ok(self.clone())
    }
}

impl Predictor for Classical<'_> {
    fn predict(&self, data: &FitData) -> Result<Vec<Estimate>> {
        Ok(run_methods(
            self.rec,
            &data.main.prep,
            &self.methods,
            &self.cfg,
        )?)
    }
}
