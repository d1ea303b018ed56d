//! The Hanyang dataset authors' scoring, as the protocol `hanyang` (see
//! shared/data/hanyang-outdoor/README.md and docs/protocols.md).
//!
//! Scan the reference in order: for trajectory A the segment starts at the first row with
//! x > 49.3 and y > -5 and ends at the first later row with x <= 12 and y > 3.4; for B it
//! starts at the first row with x < 8.6 and y < -7 and ends at the first later row with
//! x > 8.6 and y < -7. Keep reference rows whose original z (ours minus the 1.0 m antenna
//! height) is within 0.5 m of 0; score every estimate whose time is in [start, end] against
//! the kept reference interpolated linearly at that time; RMSE of the 3D and 2D differences.
//! The `hanyang-lag` variant first shifts every estimate time by `lag_s` (default -0.18 s).

use aoifusion_core::{TruthSample, Vec3};

use aoifusion_io::hanyang::TAG_HEIGHT_ABOVE_REFERENCE_M as TAG_HEIGHT_M;

/// The README's lag correction of the ranges against the reference, s.
pub const DEFAULT_LAG_S: f64 = -0.18;

/// The scored time span of a run, s.
pub fn segment(truth: &[TruthSample], trajectory: &str) -> Option<(f64, f64)> {
    let starts = |p: &Vec3| match trajectory {
        "A" => p.x > 49.3 && p.y > -5.0,
        _ => p.x < 8.6 && p.y < -7.0,
    };
    let ends = |p: &Vec3| match trajectory {
        "A" => p.x <= 12.0 && p.y > 3.4,
        _ => p.x > 8.6 && p.y < -7.0,
    };
    let i = truth.iter().position(|s| starts(&s.pos_m))?;
    let j = truth[i + 1..].iter().position(|s| ends(&s.pos_m))? + i + 1;
    Some((truth[i].t_s, truth[j].t_s))
}

/// The reference rows the authors keep (original |z| < 0.5 m).
pub fn kept_reference(truth: &[TruthSample]) -> Vec<TruthSample> {
    truth
        .iter()
        .copied()
        .filter(|s| (s.pos_m.z - TAG_HEIGHT_M).abs() < 0.5)
        .collect()
}

/// Errors (estimate - reference) of the estimates `(t, p)` under the authors' rule, with
/// every estimate time shifted by `lag_s` first.
pub fn errors(
    estimates: &[(f64, Vec3)],
    truth: &[TruthSample],
    trajectory: &str,
    lag_s: f64,
) -> Vec<Vec3> {
    let Some((start, end)) = segment(truth, trajectory) else {
        return Vec::new();
    };
    let kept = kept_reference(truth);
    let times: Vec<f64> = kept.iter().map(|s| s.t_s).collect();
    let mut out = Vec::new();
    for &(t, p) in estimates {
        let t = t + lag_s;
        if t < start || t > end {
            continue;
        }
        let j = times.partition_point(|&x| x < t);
        if j == 0 || j >= kept.len() {
            continue;
        }
        let (a, b) = (&kept[j - 1], &kept[j]);
        let w = (t - a.t_s) / (b.t_s - a.t_s);
        out.push(p - (a.pos_m + (b.pos_m - a.pos_m) * w));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn segment_rule_and_interpolation() {
        // along x from 60 down to 0 at y = 4, z = 1.0 (original 0)
        let truth: Vec<TruthSample> = (0..61)
            .map(|k| TruthSample {
                t_s: k as f64,
                pos_m: Vec3::new(60.0 - k as f64, 4.0, 1.0),
                attitude_xyzw: None,
            })
            .collect();
        assert_eq!(segment(&truth, "A"), Some((0.0, 48.0)));
        let est = vec![
            (0.5, Vec3::new(59.5, 4.0, 2.0)),
            (10.25, Vec3::new(49.75, 5.0, 1.0)),
            (50.0, Vec3::zeros()),
        ];
        let e = errors(&est, &truth, "A", 0.0);
        assert_eq!(e, vec![Vec3::new(0.0, 0.0, 1.0), Vec3::new(0.0, 1.0, 0.0)]);
    }
}
