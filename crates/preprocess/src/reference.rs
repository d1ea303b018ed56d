//! The reference trajectory on the time grid: what evaluation scores against and what the
//! learned methods train on. It is kept apart from [`crate::TimeGrid`] so that no
//! estimator input carries it; a recording without `truth.csv` has an empty one.

use aoifusion_core::{Recording, Vec3};

use crate::TimeGrid;

/// Reference position per grid step (linear interpolation of the recording's reference),
/// local frame, m; `None` outside its span or when the recording has none.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct GridReference {
    /// Position per grid step, m.
    pub pos_m: Vec<Option<Vec3>>,
}

impl GridReference {
    /// The recording's reference at the grid's step times.
    pub fn from_recording(rec: &Recording, grid: &TimeGrid) -> Self {
        let truth = rec.truth_trajectory();
        Self {
            pos_m: grid.t_s.iter().map(|&t| truth.interpolate(t)).collect(),
        }
    }

    /// A reference known at every step (tests, simulations).
    pub fn from_points(points: Vec<Vec3>) -> Self {
        Self {
            pos_m: points.into_iter().map(Some).collect(),
        }
    }

    /// The reference at step `k`, if known.
    pub fn at(&self, k: usize) -> Option<Vec3> {
        self.pos_m.get(k).copied().flatten()
    }

    /// True when no step has a reference.
    pub fn is_empty(&self) -> bool {
        self.pos_m.iter().all(Option::is_none)
    }

    /// Number of steps (the grid's).
    pub fn len(&self) -> usize {
        self.pos_m.len()
    }
}
