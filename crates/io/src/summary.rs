//! The summary `aoifusion validate` prints for a valid recording.

use std::collections::BTreeSet;
use std::fmt;

use aoifusion_core::{AnchorId, Mat3, Recording, Vec3};

/// Statistics of one sensor stream.
#[derive(Debug, Clone, PartialEq)]
pub struct StreamStats {
    /// Number of samples.
    pub count: usize,
    /// Samples per second over the stream's own span (per anchor for UWB).
    pub rate_hz: f64,
}

/// The anchors' best-fitting plane (least squares): how far they lie from it against how
/// far they spread, and where its normal points.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AnchorPlane {
    /// RMS distance of the anchors from the plane, m.
    pub rms_off_m: f64,
    /// Largest distance of an anchor from it, m.
    pub max_off_m: f64,
    /// Largest distance of an anchor from the anchors' centroid, m.
    pub radius_m: f64,
    /// Angle between the plane's normal and the vertical, degrees.
    pub normal_tilt_deg: f64,
}

impl AnchorPlane {
    /// True when the anchors lie within [`COPLANAR_SHARE`] of their radius of one plane (RMS):
    /// a position's component across the plane is then weakly observed by the ranges near
    /// it, and its mirror image across the plane fits them about as well.
    pub fn nearly_coplanar(&self) -> bool {
        self.rms_off_m < COPLANAR_SHARE * self.radius_m
    }
}

/// See [`AnchorPlane::nearly_coplanar`].
pub const COPLANAR_SHARE: f64 = 0.05;

/// The plane of `anchors`; `None` with fewer than three.
pub fn anchor_plane(anchors: &[Vec3]) -> Option<AnchorPlane> {
    if anchors.len() < 3 {
        return None;
    }
    let centre = anchors.iter().sum::<Vec3>() / anchors.len() as f64;
    let scatter: Mat3 = anchors
        .iter()
        .map(|a| (a - centre) * (a - centre).transpose())
        .sum::<Mat3>()
        / anchors.len() as f64;
    let eig = scatter.symmetric_eigen();
    let (k, &smallest) = eig
        .eigenvalues
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))?;
    let normal: Vec3 = eig.eigenvectors.column(k).into_owned();
    let off = |a: &Vec3| (a - centre).dot(&normal).abs();
    Some(AnchorPlane {
        rms_off_m: smallest.max(0.0).sqrt(),
        max_off_m: anchors.iter().map(off).fold(0.0, f64::max),
        radius_m: anchors
            .iter()
            .map(|a| (a - centre).norm())
            .fold(0.0, f64::max),
        normal_tilt_deg: normal.z.abs().min(1.0).acos().to_degrees(),
    })
}

/// A span without any UWB range, s.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gap {
    /// Last range before the gap, s.
    pub from_s: f64,
    /// First range after it, s.
    pub to_s: f64,
}

/// What `validate` reports about a recording.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordingSummary {
    /// Recording name.
    pub name: String,
    /// Span of all sensor and reference samples, s.
    pub duration_s: f64,
    /// UWB ranges; `rate_hz` is per anchor that was seen.
    pub uwb: StreamStats,
    /// IMU samples (count 0 when absent).
    pub imu: StreamStats,
    /// Reference samples.
    pub truth: StreamStats,
    /// Downward rangefinder readings (count 0 without one).
    pub height: StreamStats,
    /// Anchors with their number of ranges.
    pub anchors: Vec<(AnchorId, [f64; 3], usize)>,
    /// How close the anchors lie to one plane (`None` with fewer than three).
    pub anchor_plane: Option<AnchorPlane>,
    /// Tags with their lever arm (body frame, m) and number of ranges (empty: one tag at the
    /// body origin).
    pub tags: Vec<(u32, [f64; 3], usize)>,
    /// Epoch length used to count visible anchors, s (the step of the grid `run` would use).
    pub epoch_s: f64,
    /// Share of epochs with k distinct anchors ranged, k = 0..=number of anchors.
    pub visible_share: Vec<f64>,
    /// UWB gaps longer than `gap_threshold_s`.
    pub gaps: Vec<Gap>,
    /// Threshold for a gap, s.
    pub gap_threshold_s: f64,
}

/// Summarizes a recording, counting the anchors ranged in epochs of `epoch_s` (the caller's
/// time grid step, s).
pub fn summarize(rec: &Recording, epoch_s: f64) -> RecordingSummary {
    let span = |ts: &[f64]| {
        if ts.len() > 1 {
            ts[ts.len() - 1] - ts[0]
        } else {
            0.0
        }
    };
    let rate = |n: usize, dur: f64| {
        if dur > 0.0 {
            (n.saturating_sub(1)) as f64 / dur
        } else {
            0.0
        }
    };
    let stream = |ts: &[f64]| StreamStats {
        count: ts.len(),
        rate_hz: rate(ts.len(), span(ts)),
    };
    let uwb_t: Vec<f64> = rec.uwb.iter().map(|s| s.t_s).collect();
    let imu_t: Vec<f64> = rec.imu.iter().map(|s| s.t_s).collect();
    let truth_t: Vec<f64> = rec.truth.iter().map(|s| s.t_s).collect();
    let all: Vec<f64> = uwb_t
        .iter()
        .chain(&imu_t)
        .chain(&truth_t)
        .copied()
        .collect();
    let lo = all.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = all.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let duration_s = if hi > lo { hi - lo } else { 0.0 };

    let seen: BTreeSet<AnchorId> = rec.uwb.iter().map(|s| s.anchor_id).collect();
    let uwb_rate = rate(rec.uwb.len(), span(&uwb_t)) / seen.len().max(1) as f64;
    let anchors = rec
        .anchors
        .iter()
        .map(|a| {
            (
                a.id,
                [a.pos_m.x, a.pos_m.y, a.pos_m.z],
                rec.uwb.iter().filter(|s| s.anchor_id == a.id).count(),
            )
        })
        .collect();

    let visible_share = visible_share(rec, lo, hi, epoch_s);
    let gap_threshold_s = 1.0;
    let mut gaps = Vec::new();
    for w in uwb_t.windows(2) {
        if w[1] - w[0] > gap_threshold_s {
            gaps.push(Gap {
                from_s: w[0],
                to_s: w[1],
            });
        }
    }
    RecordingSummary {
        name: rec.meta.name.clone(),
        duration_s,
        uwb: StreamStats {
            count: rec.uwb.len(),
            rate_hz: uwb_rate,
        },
        imu: stream(&imu_t),
        truth: stream(&truth_t),
        height: stream(&rec.height.iter().map(|h| h.t_s).collect::<Vec<f64>>()),
        anchor_plane: anchor_plane(&rec.anchors.iter().map(|a| a.pos_m).collect::<Vec<_>>()),
        anchors,
        tags: rec
            .tags
            .iter()
            .map(|t| {
                let l = t.lever_arm_b_m;
                let n = rec.uwb.iter().filter(|r| r.tag_id == Some(t.id)).count();
                (t.id, [l.x, l.y, l.z], n)
            })
            .collect(),
        epoch_s,
        visible_share,
        gaps,
        gap_threshold_s,
    }
}

/// Share of epochs of length `epoch_s` in [lo, hi] with k distinct anchors ranged.
fn visible_share(rec: &Recording, lo: f64, hi: f64, epoch_s: f64) -> Vec<f64> {
    let n_anchors = rec.anchors.len();
    if hi.partial_cmp(&lo) != Some(std::cmp::Ordering::Greater) {
        return vec![0.0; n_anchors + 1];
    }
    let n_epochs = ((hi - lo) / epoch_s).ceil().max(1.0) as usize;
    let mut seen: Vec<BTreeSet<AnchorId>> = vec![BTreeSet::new(); n_epochs];
    for s in &rec.uwb {
        let k = (((s.t_s - lo) / epoch_s) as usize).min(n_epochs - 1);
        seen[k].insert(s.anchor_id);
    }
    let mut counts = vec![0usize; n_anchors + 1];
    for set in &seen {
        counts[set.len().min(n_anchors)] += 1;
    }
    counts.iter().map(|&c| c as f64 / n_epochs as f64).collect()
}

impl fmt::Display for RecordingSummary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "recording `{}`: valid", self.name)?;
        writeln!(f, "  duration        {:.2} s", self.duration_s)?;
        writeln!(
            f,
            "  uwb             {} ranges, {:.2} Hz per anchor",
            self.uwb.count, self.uwb.rate_hz
        )?;
        if self.imu.count == 0 {
            writeln!(f, "  imu             none")?;
        } else {
            writeln!(
                f,
                "  imu             {} samples, {:.2} Hz",
                self.imu.count, self.imu.rate_hz
            )?;
        }
        if self.height.count > 0 {
            writeln!(
                f,
                "  rangefinder     {} readings, {:.2} Hz (used with --rangefinder)",
                self.height.count, self.height.rate_hz
            )?;
        }
        if self.truth.count == 0 {
            writeln!(
                f,
                "  reference       none (run estimates and scores nothing)"
            )?;
        } else {
            writeln!(
                f,
                "  reference       {} samples, {:.2} Hz",
                self.truth.count, self.truth.rate_hz
            )?;
        }
        writeln!(f, "  anchors         {}", self.anchors.len())?;
        for (id, p, n) in &self.anchors {
            writeln!(
                f,
                "    {id:>4}  ({:9.3}, {:9.3}, {:8.3}) m  {n} ranges",
                p[0], p[1], p[2]
            )?;
        }
        if let Some(plane) = self.anchor_plane.filter(AnchorPlane::nearly_coplanar) {
            writeln!(
                f,
                "    nearly coplanar: within {:.2} m of one plane (RMS {:.2} m, {:.1} % of their \
                 {:.2} m radius; its normal {:.0} deg from the vertical): near that plane a \
                 position across it is weakly observed and its mirror image fits the ranges \
                 about as well (tc-rts' solution_spread says when that happened)",
                plane.max_off_m,
                plane.rms_off_m,
                100.0 * plane.rms_off_m / plane.radius_m,
                plane.radius_m,
                plane.normal_tilt_deg
            )?;
        }
        for (id, l, n) in &self.tags {
            writeln!(
                f,
                "  tag {id:>4}        lever arm ({:6.3}, {:6.3}, {:6.3}) m, {n} ranges",
                l[0], l[1], l[2]
            )?;
        }
        writeln!(
            f,
            "  anchors ranged per {:.3} s step of run's default grid (share of steps):",
            self.epoch_s
        )?;
        for (k, share) in self.visible_share.iter().enumerate() {
            writeln!(f, "    {k}: {:5.1} %", share * 100.0)?;
        }
        if self.visible_share.iter().skip(4).all(|&s| s == 0.0) {
            writeln!(
                f,
                "    never four anchors in one step: no multilateration fix (uwb-only and \
                 lc-akf have no estimate; range-rts and tc-rts use single ranges)"
            )?;
        }
        if self.gaps.is_empty() {
            writeln!(
                f,
                "  gaps            none longer than {:.1} s",
                self.gap_threshold_s
            )?;
        } else {
            writeln!(
                f,
                "  gaps            {} longer than {:.1} s (no range from any anchor):",
                self.gaps.len(),
                self.gap_threshold_s
            )?;
            let shown = longest_gaps(&self.gaps, GAPS_LISTED);
            for g in &shown {
                writeln!(
                    f,
                    "    {:.2} s .. {:.2} s ({:.2} s)",
                    g.from_s,
                    g.to_s,
                    g.to_s - g.from_s
                )?;
            }
            if shown.len() < self.gaps.len() {
                writeln!(
                    f,
                    "    and {} shorter ones (the {} longest are listed, in time order)",
                    self.gaps.len() - shown.len(),
                    shown.len()
                )?;
            }
        }
        Ok(())
    }
}

/// How many gaps the summary lists; a sparse recording has one every second or two.
const GAPS_LISTED: usize = 10;

/// The `n` longest of `gaps`, in time order.
fn longest_gaps(gaps: &[Gap], n: usize) -> Vec<Gap> {
    let mut by_length: Vec<&Gap> = gaps.iter().collect();
    by_length.sort_by(|a, b| (b.to_s - b.from_s).total_cmp(&(a.to_s - a.from_s)));
    let mut kept: Vec<Gap> = by_length.into_iter().take(n).copied().collect();
    kept.sort_by(|a, b| a.from_s.total_cmp(&b.from_s));
    kept
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn anchors_at_one_height_are_coplanar_with_a_vertical_normal() {
        let at = |x: f64, y: f64, z: f64| Vec3::new(x, y, z);
        let flat = [
            at(3.0, 3.0, 1.8),
            at(-3.0, 3.0, 1.8),
            at(-3.0, -3.0, 1.8),
            at(3.0, -3.0, 1.8),
        ];
        let p = anchor_plane(&flat).unwrap();
        assert!(p.rms_off_m < 1e-12 && p.max_off_m < 1e-12, "{p:?}");
        assert!(p.normal_tilt_deg < 1e-6 && (p.radius_m - 18f64.sqrt()).abs() < 1e-12);
        assert!(p.nearly_coplanar());
        // one corner 0.2 m up: the best plane tilts and leaves each anchor 0.2 / 4 off it
        let mut bumped = flat;
        bumped[0].z += 0.2;
        let p = anchor_plane(&bumped).unwrap();
        assert!(
            (p.rms_off_m - 0.05).abs() < 1e-3 && p.nearly_coplanar(),
            "{p:?}"
        );
        // a room with anchors near the floor and the ceiling
        let room = [
            at(3.0, 3.0, 0.2),
            at(-3.0, 3.0, 3.0),
            at(-3.0, -3.0, 0.3),
            at(3.0, -3.0, 3.1),
        ];
        assert!(!anchor_plane(&room).unwrap().nearly_coplanar());
        assert_eq!(anchor_plane(&flat[..2]), None);
    }

    #[test]
    fn the_longest_gaps_are_kept_in_time_order() {
        let gap = |from_s: f64, len: f64| Gap {
            from_s,
            to_s: from_s + len,
        };
        let gaps = [gap(0.0, 1.5), gap(3.0, 4.0), gap(9.0, 1.2), gap(12.0, 2.0)];
        assert_eq!(longest_gaps(&gaps, 2), vec![gap(3.0, 4.0), gap(12.0, 2.0)]);
        assert_eq!(longest_gaps(&gaps, 10), gaps.to_vec());
    }
}
