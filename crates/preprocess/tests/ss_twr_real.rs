//! SS-TWR from real raw DW1000 timestamps (Hanyang static measurements) against the device's
//! own `Distance`. Skips, with a message, when the shared data folder is absent.

use std::path::PathBuf;

use aoifusion_io::hanyang::read_static_file;
use aoifusion_preprocess::twr::ss_twr_distance_m;

/// The shared data folder (`AOIFUSION_DATA`, or `../shared/data` beside the repository),
/// when it holds the Hanyang static files.
fn data_dir() -> Option<PathBuf> {
    let hanyang = aoifusion_io::shared_data::dataset("hanyang-outdoor").ok()?;
    hanyang
        .join("Static_measurements")
        .is_dir()
        .then(|| hanyang.parent().map(PathBuf::from))
        .flatten()
}

fn static_files(root: &std::path::Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for cond in ["LOS", "NLOS"] {
        let Ok(heights) =
            std::fs::read_dir(root.join("hanyang-outdoor/Static_measurements").join(cond))
        else {
            continue;
        };
        for h in heights.flatten() {
            for f in std::fs::read_dir(h.path()).into_iter().flatten().flatten() {
                if f.path().extension().is_some_and(|e| e == "csv") {
                    out.push(f.path());
                }
            }
        }
    }
    out.sort();
    out
}

#[test]
fn ss_twr_on_real_dw1000_timestamps_matches_the_device_distance() {
    let Some(root) = data_dir() else {
        eprintln!("skipped: ../shared/data/hanyang-outdoor not found (set AOIFUSION_DATA)");
        return;
    };
    let files = static_files(&root);
    assert!(
        files.len() > 100,
        "expected the static files, found {}",
        files.len()
    );
    let mut diffs = Vec::new();
    let mut empty = 0;
    let mut garbled = 0;
    for f in &files {
        let file = read_static_file(f).unwrap_or_else(|e| panic!("{e}"));
        assert!(file.true_range_m >= file.horizontal_m);
        garbled += file.bad_rows.len();
        if file.samples.is_empty() {
            empty += 1;
        }
        for s in &file.samples {
            let [rx, ptx, rtx, prx] = s.raw_ts_ticks;
            diffs.push(ss_twr_distance_m(rx, ptx, rtx, prx) - s.distance_m);
        }
    }
    diffs.sort_by(f64::total_cmp);
    let median = diffs[diffs.len() / 2];
    eprintln!("SS-TWR minus device Distance over {} samples of {} files ({} empty, {garbled} garbled rows skipped): median {median:.3} m, P5 {:.3} m, P95 {:.3} m", diffs.len(), files.len(), empty, diffs[diffs.len() / 20], diffs[diffs.len() * 19 / 20]);
    // without the device's clock-offset correction the single-sided result differs by
    // centimetres to decimetres; a wrong tick or counter wrap would be off by kilometres
    assert!(median.abs() < 0.2, "median difference {median} m");
}
