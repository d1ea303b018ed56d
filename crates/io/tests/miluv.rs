//! The MILUV importer on the real experiment in ../shared/data (skipped with a message when
//! absent; set AOIFUSION_DATA to point elsewhere).

use std::path::PathBuf;

use aoifusion_io::miluv::{import_miluv, DEFAULT_CONSTELLATION};
use aoifusion_io::{read_recording, write_recording};

fn data_root() -> Option<PathBuf> {
    aoifusion_io::shared_data::dataset("miluv-cirobstacles")
        .map_err(|why| eprintln!("skipped: {why}"))
        .ok()
}

#[test]
fn every_drone_imports_with_its_tags_imu_noise_and_attitude_and_round_trips() {
    let Some(root) = data_root() else { return };
    for (drone, tags) in [
        ("ifo001", [10, 11]),
        ("ifo002", [20, 21]),
        ("ifo003", [30, 31]),
    ] {
        let imported = import_miluv(&root, drone, DEFAULT_CONSTELLATION).unwrap();
        let rec = &imported.recording;
        assert_eq!(rec.anchors.len(), 6);
        assert_eq!(rec.tags.iter().map(|t| t.id).collect::<Vec<_>>(), tags);
        assert!(rec
            .tags
            .iter()
            .all(|t| (0.2..0.3).contains(&t.lever_arm_b_m.norm())));
        // the README's count: 61-68 tag-to-anchor ranges per drone, each naming its tag
        assert!(
            (61..=68).contains(&rec.uwb.len()),
            "{drone}: {}",
            rec.uwb.len()
        );
        assert!(rec
            .uwb
            .iter()
            .all(|r| r.tag_id.is_some_and(|t| tags.contains(&t))));
        assert!(imported.drone_to_drone > 70, "{drone}");
        assert!(rec.imu.len() > 15_000 && rec.truth.len() > 7_000);
        assert!(rec.truth.iter().all(|s| s.attitude_xyzw.is_some()));
        assert!(
            rec.height.len() > 1_000,
            "{drone}: {} height readings",
            rec.height.len()
        );
        let noise = rec.meta.imu_noise.unwrap();
        assert!(noise.accel_noise_density > 1e-4 && noise.gyro_noise_density > 1e-5);
        // the DS-TWR formula reproduces the dataset's ranges from the real stamps
        let t = imported.tof;
        assert_eq!(t.n, rec.uwb.len());
        assert!(
            t.raw.max_abs_m < 0.005 && t.calibrated.max_abs_m < 0.005,
            "{drone}: {t:?}"
        );
        // and the recording reads back as written
        let dir = tempfile::tempdir().unwrap();
        write_recording(dir.path(), rec).unwrap();
        let back = read_recording(dir.path()).unwrap().recording;
        assert_eq!(&back, rec, "{drone}");
    }
}

#[test]
fn a_drone_that_is_not_there_is_named() {
    let Some(root) = data_root() else { return };
    let err = import_miluv(&root, "ifo009", DEFAULT_CONSTELLATION).unwrap_err();
    assert!(format!("{err}").contains("ifo009"), "{err}");
    let err = import_miluv(&root, "ifo001", "7").unwrap_err();
    assert!(format!("{err}").contains("constellation `7`"), "{err}");
}
