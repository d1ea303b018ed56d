//! The sequence-level split of one trajectory into contiguous train, validation and test
//! parts (paper protocol: 70/15/15 in time).

use std::ops::Range;

use crate::PreprocessError;

/// Fractions of the grid steps for train and validation; the rest is test.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SplitFractions {
    /// Share of steps for training (default 0.70).
    pub train: f64,
    /// Share of steps for validation (default 0.15).
    pub val: f64,
}

impl Default for SplitFractions {
    fn default() -> Self {
        Self {
            train: 0.70,
            val: 0.15,
        }
    }
}

/// Step index ranges of the three parts, in time order.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SequenceSplit {
    /// Training steps.
    pub train: Range<usize>,
    /// Validation steps.
    pub val: Range<usize>,
    /// Test steps.
    pub test: Range<usize>,
}

impl SequenceSplit {
    /// Splits `n_steps` contiguous steps by `f`.
    pub fn new(n_steps: usize, f: SplitFractions) -> Result<Self, PreprocessError> {
        if !(f.train > 0.0 && f.val >= 0.0 && f.train + f.val < 1.0) {
            return Err(PreprocessError::InvalidParameter(format!(
                "split fractions train {} and val {} must be > 0, >= 0 and sum below 1",
                f.train, f.val
            )));
        }
        let a = (n_steps as f64 * f.train).round() as usize;
        let b = (n_steps as f64 * (f.train + f.val)).round() as usize;
        Ok(Self {
            train: 0..a,
            val: a..b,
            test: b..n_steps,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seventy_fifteen_fifteen_covers_all_steps_once() {
        let s = SequenceSplit::new(1000, SplitFractions::default()).unwrap();
        assert_eq!(s.train, 0..700);
        assert_eq!(s.val, 700..850);
        assert_eq!(s.test, 850..1000);
        assert!(SequenceSplit::new(
            10,
            SplitFractions {
                train: 0.9,
                val: 0.2
            }
        )
        .is_err());
    }
}
