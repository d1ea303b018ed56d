//! The evaluation side of a recording: its reference trajectory, on the grid and as the
//! recorded samples, and its dataset scoring hint. Only evaluation and training read it.

use aoifusion_core::{Recording, ScoringHint, TruthSample};
use aoifusion_preprocess::{GridReference, TimeGrid};

/// A recording's reference.
#[derive(Debug, Clone, PartialEq)]
pub struct Reference {
    /// The reference at the grid's step times.
    pub on_grid: GridReference,
    /// The recorded reference samples (for dataset protocols that use them directly).
    pub samples: Vec<TruthSample>,
    /// The recording's dataset scoring hint, if any.
    pub scoring: Option<ScoringHint>,
}

impl Reference {
    /// The reference of `rec` on `grid`, or `None` when the recording has none.
    pub fn of(rec: &Recording, grid: &TimeGrid) -> Option<Self> {
        Self::with_grid(rec, GridReference::from_recording(rec, grid))
    }

    /// The reference of `rec` whose part on the grid is already computed (`on_grid`, e.g.
    /// what the learned methods train on), or `None` when the recording has none.
    pub fn with_grid(rec: &Recording, on_grid: GridReference) -> Option<Self> {
        (!rec.truth.is_empty()).then(|| Self {
            on_grid,
            samples: rec.truth.clone(),
            scoring: rec.meta.scoring.clone(),
        })
    }
}
