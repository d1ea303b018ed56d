//! UWB-only multilateration on the grid: a fix at every step where at least
//! `min_anchors` anchors were ranged in that step; the last fix is held in between and
//! coverage (share of steps with a fresh fix) is reported.

use aoifusion_preprocess::TimeGrid;

use crate::multilateration::{multilaterate, Fix, MultilaterationConfig};
use crate::Estimate;

/// UWB-only output: the held trajectory plus every fresh fix.
#[derive(Debug, Clone, PartialEq)]
pub struct UwbOnly {
    /// Held trajectory (fresh fixes marked in `covered`).
    pub estimate: Estimate,
    /// Fresh fix per step, `None` where fewer anchors were ranged or the solver failed.
    pub fixes: Vec<Option<Fix>>,
}

impl UwbOnly {
    /// The output of a multilateration method named `method`: the held positions `pos`, and
    /// the fresh `fixes`, which give the coverage and the stated sigma (none where a fix is
    /// only held).
    pub fn from_fixes(
        method: String,
        pos: Vec<Option<aoifusion_core::Vec3>>,
        fixes: Vec<Option<Fix>>,
    ) -> Self {
        UwbOnly {
            estimate: Estimate {
                method,
                pos_m: pos,
                covered: fixes.iter().map(Option::is_some).collect(),
                attitude: Vec::new(),
                pos_sigma_m: fixes.iter().map(|f| f.as_ref().map(Fix::sigma_m)).collect(),
                spread_m: Vec::new(),
                info: Default::default(),
            },
            fixes,
        }
    }
}

/// Runs UWB-only multilateration over the grid.
pub fn uwb_only(grid: &TimeGrid, cfg: &MultilaterationConfig) -> UwbOnly {
    let mut fixes = Vec::with_capacity(grid.len());
    let mut pos = Vec::with_capacity(grid.len());
    let mut previous = None;
    for k in 0..grid.len() {
        let (anchors, ranges): (Vec<_>, Vec<_>) = (0..grid.anchor_ids.len())
            .filter(|&a| grid.mask[k][a])
            .map(|a| (grid.anchor_pos_m[a], grid.range_m[k][a]))
            .unzip();
        let fix = if anchors.len() >= cfg.min_anchors {
            multilaterate(&anchors, &ranges, previous, cfg)
        } else {
            None
        };
        if let Some(f) = &fix {
            previous = Some(f.pos_m);
        }
        pos.push(previous);
        fixes.push(fix);
    }
    UwbOnly::from_fixes("uwb-only".into(), pos, fixes)
}
