//! Round trips of the recording format and an error for every kind of bad input, each
//! naming file, line and column.

use std::fs;
use std::path::Path;

use aoifusion_core::{
    Anchor, ImuSample, RangeSample, Recording, RecordingMeta, SensorRates, TruthSample, TwrRaw,
    Units, Vec3,
};
use aoifusion_io::{read_recording, summarize, write_recording, RecordingError};

mod common;
use common::{fuzz_cases, mutate, Lcg};

fn sample_recording() -> Recording {
    let anchors = vec![
        Anchor {
            id: 1,
            pos_m: Vec3::new(0.0, 0.0, 1.5),
        },
        Anchor {
            id: 4,
            pos_m: Vec3::new(10.0, 0.1, 2.25),
        },
    ];
    let mut uwb = Vec::new();
    for k in 0..40 {
        let t = k as f64 * 0.05;
        uwb.push(RangeSample {
            t_s: t,
            anchor_id: 1,
            range_m: 3.0 + 0.01 * k as f64,
            raw: Some(TwrRaw {
                ra_s: 3.1e-4,
                rb_s: 3.05e-4,
                da_s: 3.0e-4,
                db_s: 2.9e-4 + k as f64 * 1e-12,
            }),
            tag_id: None,
        });
        if k % 3 != 0 {
            uwb.push(RangeSample {
                t_s: t + 0.002,
                anchor_id: 4,
                range_m: 7.5 - 0.1 / 3.0 * k as f64,
                raw: None,
                tag_id: None,
            });
        }
    }
    let imu = (0..800)
        .map(|k| ImuSample {
            t_s: k as f64 / 400.0,
            accel_b_mps2: Vec3::new(0.01, -0.02, 9.81 + 1e-3 * (k % 7) as f64),
            gyro_b_radps: Vec3::new(1e-3, 0.0, -2e-3 / 3.0),
        })
        .collect();
    let truth = (0..21)
        .map(|k| TruthSample {
            t_s: k as f64 * 0.1,
            pos_m: Vec3::new(0.1 * k as f64, 1.0 / 3.0, 0.0),
            attitude_xyzw: None,
        })
        .collect();
    let meta = RecordingMeta {
        name: "unit".into(),
        frame: "local-enu".into(),
        origin_lla: Some([47.3, 11.38, 1900.0]),
        rates: SensorRates {
            uwb_hz: 20.0,
            imu_hz: 400.0,
            truth_hz: 10.0,
        },
        units: Units::default(),
        has_imu: true,
        imu_yaw0_rad: Some(0.25),
        source: "test".into(),
        scoring: None,
        imu_noise: None,
    };
    Recording {
        meta,
        anchors,
        uwb,
        imu,
        truth,
        tags: Vec::new(),
        height: Vec::new(),
    }
}

fn written() -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    write_recording(dir.path(), &sample_recording()).unwrap();
    dir
}

/// Replaces the `n`-th line (1-based) of a file.
fn set_line(path: &Path, n: usize, text: &str) {
    let content = fs::read_to_string(path).unwrap();
    let mut lines: Vec<String> = content.lines().map(String::from).collect();
    lines[n - 1] = text.to_string();
    fs::write(path, lines.join("\n") + "\n").unwrap();
}

fn errors(dir: &Path) -> RecordingError {
    read_recording(dir).expect_err("the recording should be rejected")
}

/// Asserts one problem names file, line and column and says `what`.
fn assert_problem(
    err: &RecordingError,
    file: &str,
    line: Option<u64>,
    column: Option<&str>,
    what: &str,
) {
    let found = err.problems.iter().any(|p| {
        p.file.ends_with(file)
            && p.line == line
            && p.column.as_deref() == column
            && p.message.contains(what)
    });
    assert!(
        found,
        "no problem {file}:{line:?} {column:?} `{what}` in:\n{err}"
    );
}

#[test]
fn write_then_read_is_exact() {
    let dir = written();
    let back = read_recording(dir.path()).unwrap();
    assert_eq!(back.recording, sample_recording());
}

#[test]
fn ranges_that_disagree_with_their_raw_durations_are_counted_in_a_warning() {
    let dir = written();
    let back = read_recording(dir.path()).unwrap();
    // the sample's raw fields do not match its ranges: every raw row is counted
    assert_eq!(back.warnings.len(), 1, "{:?}", back.warnings);
    assert!(
        back.warnings[0]
            .message
            .starts_with("40 of 40 ranges differ"),
        "{}",
        back.warnings[0]
    );
}

#[test]
fn recording_without_imu_round_trips_and_ignores_a_stray_imu_file_with_a_warning() {
    let mut rec = sample_recording();
    rec.meta.has_imu = false;
    rec.imu.clear();
    let dir = tempfile::tempdir().unwrap();
    write_recording(dir.path(), &rec).unwrap();
    assert_eq!(read_recording(dir.path()).unwrap().recording, rec);
    fs::write(dir.path().join("imu.csv"), "t,ax\n").unwrap();
    let out = read_recording(dir.path()).unwrap();
    assert!(
        out.warnings
            .iter()
            .any(|w| w.message.contains("has_imu = false")),
        "{:?}",
        out.warnings
    );
}

#[test]
fn summary_counts_visible_anchors_and_rates() {
    let rec = sample_recording();
    let s = summarize(&rec, 1.0 / rec.meta.rates.uwb_hz);
    assert_eq!(s.anchors.len(), 2);
    assert!((s.imu.rate_hz - 400.0).abs() < 1e-6);
    // 40 epochs: anchor 4 is missing in 14 of them
    let two = s.visible_share[2];
    let one = s.visible_share[1];
    assert!(two > one && (one + two + s.visible_share[0] - 1.0).abs() < 1e-12);
    let text = format!("{s}");
    assert!(text.contains("valid") && !text.contains("rangefinder"));
    // two anchors can never give a multilateration fix: the summary says so
    assert!(text.contains("never four anchors in one step"), "{text}");
    // a rangefinder is listed with its rate
    let mut rec = rec;
    rec.height = (0..11)
        .map(|i| aoifusion_core::HeightSample {
            t_s: 0.1 * i as f64,
            range_m: 1.0,
        })
        .collect();
    let text = format!("{}", summarize(&rec, 0.05));
    assert!(
        text.contains("rangefinder     11 readings, 10.00 Hz"),
        "{text}"
    );
}

#[test]
fn missing_file() {
    let dir = written();
    fs::remove_file(dir.path().join("uwb.csv")).unwrap();
    assert_problem(&errors(dir.path()), "uwb.csv", None, None, "missing");
}

#[test]
fn a_recording_without_truth_reads_with_a_warning_and_writes_back_without_it() {
    let dir = written();
    fs::remove_file(dir.path().join("truth.csv")).unwrap();
    let out = read_recording(dir.path()).unwrap();
    assert!(out.recording.truth.is_empty());
    assert!(
        out.warnings
            .iter()
            .any(|w| w.file.ends_with("truth.csv") && w.message.contains("not scored")),
        "{:?}",
        out.warnings
    );
    let back = tempfile::tempdir().unwrap();
    write_recording(back.path(), &out.recording).unwrap();
    assert!(!back.path().join("truth.csv").exists());
    assert_eq!(
        read_recording(back.path()).unwrap().recording,
        out.recording
    );
}

#[test]
fn implausible_ranges_and_times_name_file_line_and_column() {
    let dir = written();
    set_line(&dir.path().join("uwb.csv"), 3, "0.05,1,20000,,,,");
    assert_problem(
        &errors(dir.path()),
        "uwb.csv",
        Some(3),
        Some("range_m"),
        "not a plausible UWB range",
    );
    let dir = written();
    set_line(&dir.path().join("truth.csv"), 5, "2e9,0,0,0");
    assert_problem(
        &errors(dir.path()),
        "truth.csv",
        Some(5),
        Some("t"),
        "not a plausible recording time",
    );
    let dir = written();
    let imu = dir.path().join("imu.csv");
    let n = fs::read_to_string(&imu).unwrap().lines().count();
    set_line(&imu, n, "5e9,0.01,-0.02,9.81,0.001,0,0");
    let err = errors(dir.path());
    assert!(
        err.problems
            .iter()
            .any(|p| p.file.ends_with("imu.csv") && p.line == Some(n as u64)),
        "{err}"
    );
}

#[test]
fn mutated_files_never_panic_and_every_problem_names_its_file() {
    let files = [
        "uwb.csv",
        "imu.csv",
        "anchors.csv",
        "truth.csv",
        "recording.toml",
    ];
    let cases = fuzz_cases();
    let mut rng = Lcg(0x5EED);
    let (mut rejected, mut accepted) = (0, 0);
    for case in 0..cases {
        let dir = written();
        let name = files[rng.below(files.len())];
        let path = dir.path().join(name);
        let text = fs::read_to_string(&path).unwrap();
        fs::write(&path, mutate(&text, &mut rng)).unwrap();
        let outcome = std::panic::catch_unwind(|| read_recording(dir.path()));
        let Ok(result) = outcome else {
            panic!("case {case}: reading a mutated {name} panicked");
        };
        match result {
            Ok(_) => accepted += 1,
            Err(err) => {
                rejected += 1;
                for p in &err.problems {
                    assert!(p.file.starts_with(dir.path()), "case {case}: {p}");
                    // a problem inside a table names its line; only whole-file ones may not
                    let whole_file = p.line.is_none()
                        && (p.message.contains("cannot")
                            || p.message.contains("missing")
                            || p.message.contains("empty")
                            || p.message.contains("mean |acceleration|")
                            || p.message.contains("rad/s")
                            || p.message.contains("no rows")
                            || p.message.contains("no data rows")
                            || name == "recording.toml");
                    assert!(p.line.is_some() || whole_file, "case {case} ({name}): {p}");
                }
            }
        }
    }
    assert!(
        rejected > cases / 4,
        "{rejected} rejected, {accepted} accepted"
    );
}

#[test]
fn missing_folder() {
    let err = errors(Path::new("/definitely/not/here"));
    assert!(err.problems[0].message.contains("does not exist"));
}

#[test]
fn missing_column() {
    let dir = written();
    set_line(&dir.path().join("anchors.csv"), 1, "id,x,y");
    assert_problem(
        &errors(dir.path()),
        "anchors.csv",
        Some(1),
        Some("z"),
        "missing",
    );
}

#[test]
fn non_numeric_value() {
    let dir = written();
    set_line(&dir.path().join("imu.csv"), 5, "0.0075,0.01,abc,9.81,0,0,0");
    assert_problem(
        &errors(dir.path()),
        "imu.csv",
        Some(5),
        Some("ay"),
        "not a number",
    );
}

#[test]
fn nan_value() {
    let dir = written();
    set_line(&dir.path().join("truth.csv"), 3, "0.1,NaN,0,0");
    assert_problem(
        &errors(dir.path()),
        "truth.csv",
        Some(3),
        Some("x"),
        "not a finite number",
    );
}

#[test]
fn non_monotonic_time() {
    let dir = written();
    set_line(&dir.path().join("truth.csv"), 4, "0.05,0,0,0");
    assert_problem(
        &errors(dir.path()),
        "truth.csv",
        Some(4),
        Some("t"),
        "times must increase",
    );
}

#[test]
fn unknown_anchor() {
    let dir = written();
    set_line(&dir.path().join("uwb.csv"), 2, "0,9,3.0,,,,");
    assert_problem(
        &errors(dir.path()),
        "uwb.csv",
        Some(2),
        Some("anchor_id"),
        "unknown anchor 9",
    );
}

#[test]
fn negative_range() {
    let dir = written();
    set_line(&dir.path().join("uwb.csv"), 2, "0,1,-3.0,,,,");
    assert_problem(
        &errors(dir.path()),
        "uwb.csv",
        Some(2),
        Some("range_m"),
        "negative range",
    );
}

#[test]
fn duplicate_anchor_id() {
    let dir = written();
    set_line(&dir.path().join("anchors.csv"), 3, "1,10,0,2");
    assert_problem(
        &errors(dir.path()),
        "anchors.csv",
        Some(3),
        Some("id"),
        "duplicate anchor id 1 (first at line 2)",
    );
}

#[test]
fn empty_files() {
    let dir = written();
    fs::write(dir.path().join("uwb.csv"), "").unwrap();
    fs::write(dir.path().join("truth.csv"), "t,x,y,z\n").unwrap();
    fs::write(dir.path().join("anchors.csv"), "id,x,y,z\n").unwrap();
    let err = errors(dir.path());
    assert_problem(&err, "uwb.csv", None, None, "empty");
    assert_problem(&err, "anchors.csv", None, None, "no data rows");
    // a reference with a header and no rows is a recording without reference: a warning
    assert!(
        !err.problems.iter().any(|p| p.file.ends_with("truth.csv")),
        "{err}"
    );
}

#[test]
fn a_recording_without_reference_is_read_with_a_warning() {
    let dir = written();
    fs::write(dir.path().join("truth.csv"), "t,x,y,z\n").unwrap();
    let out = read_recording(dir.path()).unwrap();
    assert!(out.recording.truth.is_empty());
    assert!(
        out.warnings
            .iter()
            .any(|w| w.message.contains("no reference")),
        "{:?}",
        out.warnings
    );
}

#[test]
fn wrong_units_declared_or_detected() {
    let dir = written();
    let meta = fs::read_to_string(dir.path().join("recording.toml"))
        .unwrap()
        .replace("accel = \"m/s^2\"", "accel = \"g\"");
    fs::write(dir.path().join("recording.toml"), meta).unwrap();
    assert_problem(
        &errors(dir.path()),
        "recording.toml",
        None,
        Some("units.accel"),
        "not supported",
    );

    let dir = written();
    let imu = fs::read_to_string(dir.path().join("imu.csv")).unwrap();
    let in_g: Vec<String> = imu
        .lines()
        .enumerate()
        .map(|(i, l)| {
            if i == 0 {
                l.to_string()
            } else {
                l.replace("9.81", "1.0")
            }
        })
        .collect();
    fs::write(dir.path().join("imu.csv"), in_g.join("\n")).unwrap();
    assert_problem(
        &errors(dir.path()),
        "imu.csv",
        None,
        Some("ax/ay/az"),
        "in g?",
    );
}

#[test]
fn bad_toml_names_the_line() {
    let dir = written();
    fs::write(
        dir.path().join("recording.toml"),
        "name = \"x\"\nframe = 3\n",
    )
    .unwrap();
    let err = errors(dir.path());
    assert!(
        err.problems
            .iter()
            .any(|p| p.file.ends_with("recording.toml") && p.line == Some(2)),
        "{err}"
    );
}

#[test]
fn every_problem_is_reported_not_only_the_first() {
    let dir = written();
    set_line(&dir.path().join("uwb.csv"), 2, "0,1,-3.0,,,,");
    set_line(&dir.path().join("uwb.csv"), 4, "0.05,9,3.0,,,,");
    set_line(&dir.path().join("imu.csv"), 5, "0.0075,0.01,abc,9.81,0,0,0");
    let err = errors(dir.path());
    assert!(err.problems.len() >= 3, "{err}");
}

/// The sample with two tags at lever arms, each range naming its tag, a reference attitude, a
/// downward rangefinder and a calibrated IMU noise.
fn tagged_recording() -> Recording {
    let mut rec = sample_recording();
    rec.tags = vec![
        aoifusion_core::Tag {
            id: 10,
            lever_arm_b_m: Vec3::new(0.13, -0.17, -0.05),
        },
        aoifusion_core::Tag {
            id: 11,
            lever_arm_b_m: Vec3::new(-0.175, 0.157, -0.053),
        },
    ];
    for (i, r) in rec.uwb.iter_mut().enumerate() {
        r.tag_id = Some(if i % 2 == 0 { 10 } else { 11 });
    }
    for (k, s) in rec.truth.iter_mut().enumerate() {
        let half = 0.01 * k as f64;
        s.attitude_xyzw = Some([0.0, 0.0, half.sin(), half.cos()]);
    }
    rec.height = (0..20)
        .map(|k| aoifusion_core::HeightSample {
            t_s: 0.1 * k as f64,
            range_m: 0.29 + 0.01 * k as f64,
        })
        .collect();
    rec.meta.imu_noise = Some(aoifusion_core::ImuNoise {
        accel_noise_density: 0.0024,
        gyro_noise_density: 0.00055,
        accel_bias_walk: 0.00023,
        gyro_bias_walk: 3.6e-5,
    });
    rec
}

#[test]
fn tags_lever_arms_attitude_height_and_imu_noise_round_trip() {
    let rec = tagged_recording();
    let dir = tempfile::tempdir().unwrap();
    write_recording(dir.path(), &rec).unwrap();
    assert!(dir.path().join("tags.csv").is_file() && dir.path().join("height.csv").is_file());
    assert_eq!(read_recording(dir.path()).unwrap().recording, rec);
    // without them the files are as before: no tags.csv, no tag_id or attitude columns
    let plain = written();
    assert!(!plain.path().join("tags.csv").exists());
    let header = fs::read_to_string(plain.path().join("uwb.csv")).unwrap();
    assert!(!header.lines().next().unwrap().contains("tag_id"));
}

#[test]
fn bad_tags_attitudes_heights_and_noise_name_file_line_and_column() {
    let dir = tempfile::tempdir().unwrap();
    write_recording(dir.path(), &tagged_recording()).unwrap();
    let uwb = dir.path().join("uwb.csv");
    let line2 = fs::read_to_string(&uwb)
        .unwrap()
        .lines()
        .nth(1)
        .unwrap()
        .to_string();
    let (head, _) = line2.rsplit_once(',').unwrap();
    set_line(&uwb, 2, &format!("{head},12"));
    set_line(
        &dir.path().join("truth.csv"),
        3,
        "0.1,0.1,0.3333333333333333,0,0,0,0.5,0.5",
    );
    set_line(&dir.path().join("tags.csv"), 3, "10,0,0,0");
    set_line(&dir.path().join("height.csv"), 4, "0.3,-0.2");
    let err = errors(dir.path());
    assert_problem(&err, "height.csv", Some(4), Some("range_m"), "negative");
    assert_problem(
        &err,
        "uwb.csv",
        Some(2),
        Some("tag_id"),
        "unknown tag 12 (not in tags.csv)",
    );
    assert_problem(
        &err,
        "truth.csv",
        Some(3),
        Some("qx/qy/qz/qw"),
        "norm 0.707",
    );
    assert_problem(&err, "tags.csv", Some(3), Some("id"), "duplicate tag id 10");
    // a tag id without a tags.csv
    let dir = tempfile::tempdir().unwrap();
    write_recording(dir.path(), &tagged_recording()).unwrap();
    fs::remove_file(dir.path().join("tags.csv")).unwrap();
    assert_problem(
        &errors(dir.path()),
        "uwb.csv",
        Some(2),
        Some("tag_id"),
        "no tags.csv",
    );
    // a noise that is not a positive number
    let dir = tempfile::tempdir().unwrap();
    write_recording(dir.path(), &tagged_recording()).unwrap();
    let meta = dir.path().join("recording.toml");
    let text = fs::read_to_string(&meta).unwrap();
    fs::write(
        &meta,
        text.replace("gyro_noise_density = 0.00055", "gyro_noise_density = -1.0"),
    )
    .unwrap();
    assert_problem(
        &errors(dir.path()),
        "recording.toml",
        None,
        Some("imu_noise.gyro_noise_density"),
        "must be a finite number > 0",
    );
}
