//! ROS 1 bags and MCAP files written here import to the same recording as the equivalent
//! files of the recording format; broken messages and options are errors that name topic,
//! message and field; topics not imported are listed.

mod common;

use std::path::Path;

use aoifusion_core::{
    Anchor, HeightSample, ImuSample, RangeSample, Recording, RecordingMeta, SensorRates, Tag,
    TruthSample, Units, Vec3,
};
use aoifusion_ros::{import_log, ImportOptions, LogFormat, RosError, RosLog, StampSource, Value};
use common::{header, s, write_bag, write_mcap, xyz, xyzw, Msg};

/// Header stamps start here (2023-11-14), ns since the epoch.
const EPOCH_NS: u64 = 1_700_000_000_000_000_000;
/// Log times trail the header stamps by this much, ns.
const LOG_DELAY_NS: u64 = 1_000_000;
/// An anchor id that the anchors file lacks (another drone's tag, say).
const STRANGER: u64 = 99;

/// ns after EPOCH_NS of a time that is a multiple of 1/512 s (exact in binary and in whole ns).
fn ns(t_s: f64) -> u64 {
    EPOCH_NS + (t_s * 1e9).round() as u64
}

fn yaw_quaternion(yaw: f64) -> [f64; 4] {
    [0.0, 0.0, (yaw / 2.0).sin(), (yaw / 2.0).cos()]
}

/// The recording the logs hold: 2 s of a platform with two tags, ranging to four anchors.
fn expected() -> Recording {
    let anchors = [
        (1, [0.0, 0.0, 2.0]),
        (2, [8.0, 0.0, 2.5]),
        (5, [8.0, 6.0, 0.5]),
        (7, [0.0, 6.0, 3.0]),
    ]
    .map(|(id, p)| Anchor {
        id,
        pos_m: Vec3::from(p),
    })
    .to_vec();
    let tags = vec![
        Tag {
            id: 0,
            lever_arm_b_m: Vec3::new(0.125, 0.0, 0.0625),
        },
        Tag {
            id: 1,
            lever_arm_b_m: Vec3::new(-0.125, 0.0, 0.0625),
        },
    ];
    let imu = (0..256)
        .map(|k| {
            let t = k as f64 / 128.0;
            ImuSample {
                t_s: t,
                accel_b_mps2: Vec3::new(0.25 * t, -0.5, 9.8125 + 0.001 * k as f64),
                gyro_b_radps: Vec3::new(0.0, 0.01 * k as f64, -0.03125),
            }
        })
        .collect();
    let truth = (0..127)
        .map(|k| {
            let t = (2 * k + 1) as f64 / 128.0;
            TruthSample {
                t_s: t,
                pos_m: Vec3::new(1.0 + 0.5 * t, 2.0 + t * t, 1.5),
                attitude_xyzw: Some(yaw_quaternion(0.3 * t)),
            }
        })
        .collect();
    let mut uwb = Vec::new();
    for k in 0..32 {
        let t = 0.0625 * k as f64 + 1.0 / 512.0;
        for (j, anchor_id) in [1u32, 2, 5, 7]
            .into_iter()
            .enumerate()
            .filter(|(j, _)| (j + k) % 2 == 0)
        {
            uwb.push(RangeSample {
                t_s: t,
                anchor_id,
                range_m: (3000 + 17 * k as u32 + 400 * j as u32) as f64 * 1e-3,
                raw: None,
                tag_id: Some((j % 2) as u32),
            });
        }
    }
    let height = (0..64)
        .map(|k| HeightSample {
            t_s: k as f64 / 32.0 + 1.0 / 256.0,
            range_m: 0.5 + k as f64 / 256.0,
        })
        .collect();
    Recording {
        meta: RecordingMeta {
            name: "equivalent".into(),
            frame: "local".into(),
            origin_lla: None,
            rates: SensorRates {
                uwb_hz: 16.0,
                imu_hz: 128.0,
                truth_hz: 64.0,
            },
            units: Units::default(),
            has_imu: true,
            imu_yaw0_rad: None,
            source: "test".into(),
            scoring: None,
            imu_noise: None,
        },
        anchors,
        tags,
        uwb,
        imu,
        height,
        truth,
    }
}

/// The messages of `rec` as a driver would publish them; `ros2` picks the ROS 2 headers and
/// a `/tf` reference instead of a `PoseStamped` one. Sorted by log time, with a topic that
/// is not imported and a rangefinder reading without a return.
fn messages(rec: &Recording, ros2: bool) -> Vec<Msg> {
    let mut msgs = Vec::new();
    let mut push = |topic: &str, ty: &str, t_s: f64, value: Value| {
        msgs.push(Msg {
            topic: topic.into(),
            ty: ty.into(),
            log_time_ns: ns(t_s) + LOG_DELAY_NS,
            value,
        });
    };
    for m in &rec.imu {
        let v = s(vec![
            ("header", header(ns(m.t_s), "imu", ros2)),
            ("orientation", xyzw([0.0, 0.0, 0.0, 1.0])),
            ("angular_velocity", xyz(m.gyro_b_radps.into())),
            ("linear_acceleration", xyz(m.accel_b_mps2.into())),
        ]);
        push("/imu/data", "sensor_msgs/Imu", m.t_s, v);
    }
    for m in &rec.truth {
        let q = m.attitude_xyzw.unwrap();
        if ros2 {
            let transform = |child: &str, p: [f64; 3]| {
                s(vec![
                    ("header", header(ns(m.t_s), "world", true)),
                    ("child_frame_id", Value::Str(child.into())),
                    (
                        "transform",
                        s(vec![("translation", xyz(p)), ("rotation", xyzw(q))]),
                    ),
                ])
            };
            let v = s(vec![(
                "transforms",
                Value::Array(vec![
                    transform("camera", [9.0, 9.0, 9.0]),
                    transform("base_link", m.pos_m.into()),
                ]),
            )]);
            push("/tf", "tf2_msgs/TFMessage", m.t_s, v);
        } else {
            let v = s(vec![
                ("header", header(ns(m.t_s), "world", false)),
                (
                    "pose",
                    s(vec![
                        ("position", xyz(m.pos_m.into())),
                        ("orientation", xyzw(q)),
                    ]),
                ),
            ]);
            push("/mocap/pose", "geometry_msgs/PoseStamped", m.t_s, v);
        }
    }
    let mut epochs: Vec<f64> = rec.uwb.iter().map(|r| r.t_s).collect();
    epochs.dedup();
    for t in epochs {
        let mut ranges: Vec<Value> = rec
            .uwb
            .iter()
            .filter(|r| r.t_s == t)
            .map(|r| {
                s(vec![
                    ("anchor_id", Value::UInt(r.anchor_id as u64)),
                    ("tag_id", Value::UInt(r.tag_id.unwrap() as u64)),
                    (
                        "distance_mm",
                        Value::UInt((r.range_m * 1000.0).round() as u64),
                    ),
                ])
            })
            .collect();
        ranges.push(s(vec![
            ("anchor_id", Value::UInt(STRANGER)),
            ("distance_mm", Value::UInt(5000)),
        ]));
        let v = s(vec![
            ("header", header(ns(t), "uwb", ros2)),
            ("ranges", Value::Array(ranges)),
        ]);
        push("/uwb/ranges", "uwb_driver/RangeArray", t, v);
    }
    let range = |t: f64, r: f64| {
        s(vec![
            ("header", header(ns(t), "lidar", ros2)),
            ("min_range", Value::Float(0.1)),
            ("max_range", Value::Float(8.0)),
            ("range", Value::Float(r)),
        ])
    };
    for h in &rec.height {
        push(
            "/rangefinder",
            "sensor_msgs/Range",
            h.t_s,
            range(h.t_s, h.range_m),
        );
    }
    push(
        "/rangefinder",
        "sensor_msgs/Range",
        3.0 / 512.0,
        range(3.0 / 512.0, f64::INFINITY),
    );
    push(
        "/status",
        "std_msgs/String",
        0.5,
        s(vec![("data", Value::Str("ok".into()))]),
    );
    msgs.sort_by_key(|m| m.log_time_ns);
    msgs
}

fn options(csv: &Path, ros2: bool) -> ImportOptions {
    ImportOptions {
        uwb_topic: "/uwb/ranges".into(),
        uwb_fields: Some(
            "range=ranges[].distance_mm,anchor=ranges[].anchor_id,tag=ranges[].tag_id,t=header.stamp,range_unit=mm"
                .parse()
                .unwrap(),
        ),
        anchors: csv.join("anchors.csv"),
        tags: Some(csv.join("tags.csv")),
        imu_topic: Some("/imu/data".into()),
        truth_topic: Some(if ros2 { "/tf" } else { "/mocap/pose" }.into()),
        truth_child_frame: ros2.then(|| "base_link".into()),
        height_topic: Some("/rangefinder".into()),
        stamps: StampSource::Header,
        name: None,
    }
}

fn assert_same_data(a: &Recording, b: &Recording) {
    assert_eq!(a.anchors, b.anchors);
    assert_eq!(a.tags, b.tags);
    assert_eq!(a.uwb, b.uwb);
    assert_eq!(a.imu, b.imu);
    assert_eq!(a.truth, b.truth);
    assert_eq!(a.height, b.height);
}

/// Writes the recording-format files of `expected()` and reads them back.
fn csv_recording(dir: &Path) -> Recording {
    aoifusion_io::write_recording(dir, &expected()).unwrap();
    aoifusion_io::read_recording(dir).unwrap().recording
}

fn check_import(format: LogFormat) {
    let ros2 = format == LogFormat::Mcap;
    let tmp = tempfile::tempdir().unwrap();
    let csv_dir = tmp.path().join("csv");
    let from_csv = csv_recording(&csv_dir);
    let file = tmp.path().join(if ros2 { "day1.mcap" } else { "day1.bag" });
    let msgs = messages(&expected(), ros2);
    match format {
        LogFormat::Bag => write_bag(&file, &msgs, |_, _| {}),
        LogFormat::Mcap => write_mcap(&file, &msgs, |_, _| {}),
    }
    let log = RosLog::open(&file, format).unwrap();
    let imported = import_log(&log, &options(&csv_dir, ros2)).unwrap();
    assert_same_data(&imported.recording, &from_csv);
    assert_eq!(imported.report.time_origin_ns, EPOCH_NS as i128);
    assert_eq!(imported.recording.meta.name, "day1");
    // what was not used is said, with counts
    assert_eq!(
        imported.report.not_imported,
        vec![(
            "/status".to_string(),
            if ros2 {
                "std_msgs/msg/String"
            } else {
                "std_msgs/String"
            }
            .to_string(),
            1
        )]
    );
    let notes = imported.report.notes.join("\n");
    assert!(
        notes.contains("left out: 32 ranges to ids not in") && notes.contains("99 (32)"),
        "{notes}"
    );
    assert!(
        notes.contains("left out: 1 rangefinder readings"),
        "{notes}"
    );
    // the imported recording is a valid one and survives the round trip
    let out = tmp.path().join("imported");
    aoifusion_io::write_recording(&out, &imported.recording).unwrap();
    assert_same_data(
        &aoifusion_io::read_recording(&out).unwrap().recording,
        &from_csv,
    );
}

#[test]
fn a_ros1_bag_imports_to_the_recording_of_the_equivalent_csv_files() {
    check_import(LogFormat::Bag);
}

#[test]
fn an_mcap_file_imports_to_the_recording_of_the_equivalent_csv_files() {
    check_import(LogFormat::Mcap);
}

#[test]
fn the_listing_shows_every_topic_with_its_type_and_count() {
    let tmp = tempfile::tempdir().unwrap();
    let file = tmp.path().join("a.bag");
    write_bag(&file, &messages(&expected(), false), |_, _| {});
    let log = RosLog::open(&file, LogFormat::Bag).unwrap();
    let listed: Vec<(&str, &str, usize)> = log
        .topics
        .iter()
        .map(|t| (t.name.as_str(), t.type_name.as_str(), t.count))
        .collect();
    let mut listed = listed;
    listed.sort();
    assert_eq!(
        listed,
        vec![
            ("/imu/data", "sensor_msgs/Imu", 256),
            ("/mocap/pose", "geometry_msgs/PoseStamped", 127),
            ("/rangefinder", "sensor_msgs/Range", 65),
            ("/status", "std_msgs/String", 1),
            ("/uwb/ranges", "uwb_driver/RangeArray", 32),
        ]
    );
}

#[test]
fn an_mcap_channel_without_messages_is_listed_with_count_zero() {
    let tmp = tempfile::tempdir().unwrap();
    let file = tmp.path().join("quiet.mcap");
    let mut w = mcap::Writer::new(std::io::BufWriter::new(
        std::fs::File::create(&file).unwrap(),
    ))
    .unwrap();
    let (name, text) = common::definition("sensor_msgs/Imu", true);
    let schema = w.add_schema(&name, "ros2msg", text.as_bytes()).unwrap();
    w.add_channel(schema, "/imu/silent", "cdr", &Default::default())
        .unwrap();
    w.finish().unwrap();
    drop(w);
    let log = RosLog::open(&file, LogFormat::Mcap).unwrap();
    let listed: Vec<(&str, &str, usize)> = log
        .topics
        .iter()
        .map(|t| (t.name.as_str(), t.type_name.as_str(), t.count))
        .collect();
    assert_eq!(listed, vec![("/imu/silent", "sensor_msgs/msg/Imu", 0)]);
}

#[test]
fn a_message_that_does_not_decode_names_topic_index_and_field() {
    let tmp = tempfile::tempdir().unwrap();
    let csv_dir = tmp.path().join("csv");
    csv_recording(&csv_dir);
    let msgs = messages(&expected(), true);
    // the third IMU message loses its last 4 bytes (half of linear_acceleration_covariance[8])
    let third_imu = msgs
        .iter()
        .enumerate()
        .filter(|(_, m)| m.topic == "/imu/data")
        .nth(2)
        .unwrap()
        .0;
    let file = tmp.path().join("broken.mcap");
    write_mcap(&file, &msgs, |i, bytes| {
        if i == third_imu {
            bytes.truncate(bytes.len() - 4);
        }
    });
    let log = RosLog::open(&file, LogFormat::Mcap).unwrap();
    let e = import_log(&log, &options(&csv_dir, true)).unwrap_err();
    assert!(matches!(e, RosError::Decode { index: 3, .. }), "{e:?}");
    assert_eq!(
        e.to_string().split(" (needs").next().unwrap(),
        "topic `/imu/data`, message 3: field `linear_acceleration_covariance[8]`: message ends early"
    );
}

#[test]
fn a_field_map_that_misses_names_the_field_and_what_the_message_has() {
    let tmp = tempfile::tempdir().unwrap();
    let csv_dir = tmp.path().join("csv");
    csv_recording(&csv_dir);
    let file = tmp.path().join("a.bag");
    write_bag(&file, &messages(&expected(), false), |_, _| {});
    let log = RosLog::open(&file, LogFormat::Bag).unwrap();
    let mut opts = options(&csv_dir, false);
    opts.uwb_fields = Some(
        "range=ranges[].distance,anchor=ranges[].anchor_id"
            .parse()
            .unwrap(),
    );
    let e = import_log(&log, &opts).unwrap_err().to_string();
    assert_eq!(
        e,
        "topic `/uwb/ranges`, message 1: field `ranges[0].distance`: no field `distance` (has `anchor_id`, `tag_id`, `distance_mm`)"
    );
    opts.uwb_fields = None;
    let e = import_log(&log, &opts).unwrap_err().to_string();
    assert!(
        e.contains("has type `uwb_driver/RangeArray`") && e.contains("--uwb-fields"),
        "{e}"
    );
    opts = options(&csv_dir, false);
    opts.imu_topic = Some("/imu".into());
    let e = import_log(&log, &opts).unwrap_err().to_string();
    assert!(
        e.starts_with("topic `/imu` is not in") && e.contains("/imu/data"),
        "{e}"
    );
    opts = options(&csv_dir, false);
    opts.truth_topic = Some("/status".into());
    let e = import_log(&log, &opts).unwrap_err().to_string();
    assert!(
        e.contains("`/status` has type `std_msgs/String`; --truth-topic takes"),
        "{e}"
    );
    for (map, why) in [
        ("anchor=id", "needs range=FIELD"),
        ("range=r,anchor=a,speed=v", "unknown key `speed`"),
        ("range=r,anchor=a,range_unit=inch", "range_unit `inch`"),
    ] {
        let e = map.parse::<aoifusion_ros::UwbFields>().unwrap_err();
        assert!(e.contains(why), "{map}: {e}");
    }
}

#[test]
fn log_times_shift_every_sample_by_the_recorder_delay() {
    let tmp = tempfile::tempdir().unwrap();
    let csv_dir = tmp.path().join("csv");
    let from_csv = csv_recording(&csv_dir);
    let file = tmp.path().join("a.bag");
    write_bag(&file, &messages(&expected(), false), |_, _| {});
    let log = RosLog::open(&file, LogFormat::Bag).unwrap();
    let mut opts = options(&csv_dir, false);
    opts.stamps = StampSource::Log;
    let imported = import_log(&log, &opts).unwrap();
    assert_eq!(
        imported.report.time_origin_ns,
        (EPOCH_NS + LOG_DELAY_NS) as i128
    );
    assert_eq!(imported.recording.imu.len(), from_csv.imu.len());
    for (a, b) in imported.recording.imu.iter().zip(&from_csv.imu) {
        assert!((a.t_s - b.t_s).abs() < 1e-12);
    }
}

#[test]
fn unstamped_messages_ask_for_the_recorders_times() {
    let tmp = tempfile::tempdir().unwrap();
    let csv_dir = tmp.path().join("csv");
    csv_recording(&csv_dir);
    let mut msgs = messages(&expected(), false);
    for m in msgs.iter_mut().filter(|m| m.topic == "/imu/data") {
        if let Value::Struct(fields) = &mut m.value {
            fields[0].1 = header(0, "imu", false);
        }
    }
    let file = tmp.path().join("unstamped.bag");
    write_bag(&file, &msgs, |_, _| {});
    let log = RosLog::open(&file, LogFormat::Bag).unwrap();
    let mut opts = options(&csv_dir, false);
    let e = import_log(&log, &opts).unwrap_err().to_string();
    assert!(
        e.starts_with("imu: 256 of 256 samples have a zero header stamp")
            && e.contains("--stamps log"),
        "{e}"
    );
    opts.stamps = StampSource::Log;
    assert_eq!(import_log(&log, &opts).unwrap().recording.imu.len(), 256);
}

/// Each reference message kind gives the same positions and attitudes.
#[test]
fn every_reference_message_kind_reads_the_same_pose() {
    let tmp = tempfile::tempdir().unwrap();
    let csv_dir = tmp.path().join("csv");
    let from_csv = csv_recording(&csv_dir);
    let base = messages(&expected(), false);
    for (ty, child) in [
        ("geometry_msgs/PoseWithCovarianceStamped", None),
        ("nav_msgs/Odometry", None),
        ("geometry_msgs/TransformStamped", Some("base_link")),
    ] {
        let msgs: Vec<Msg> = base
            .iter()
            .map(|m| {
                if m.topic != "/mocap/pose" {
                    return Msg {
                        topic: m.topic.clone(),
                        ty: m.ty.clone(),
                        log_time_ns: m.log_time_ns,
                        value: m.value.clone(),
                    };
                }
                let (hdr, pose) = (
                    m.value.field("header").unwrap().clone(),
                    m.value.field("pose").unwrap().clone(),
                );
                let value = match ty {
                    "geometry_msgs/TransformStamped" => s(vec![
                        ("header", hdr),
                        ("child_frame_id", Value::Str("base_link".into())),
                        (
                            "transform",
                            s(vec![
                                ("translation", pose.field("position").unwrap().clone()),
                                ("rotation", pose.field("orientation").unwrap().clone()),
                            ]),
                        ),
                    ]),
                    _ => s(vec![("header", hdr), ("pose", s(vec![("pose", pose)]))]),
                };
                Msg {
                    topic: "/ref".into(),
                    ty: ty.into(),
                    log_time_ns: m.log_time_ns,
                    value,
                }
            })
            .collect();
        let file = tmp.path().join("ref.bag");
        write_bag(&file, &msgs, |_, _| {});
        let log = RosLog::open(&file, LogFormat::Bag).unwrap();
        let mut opts = options(&csv_dir, false);
        opts.truth_topic = Some("/ref".into());
        opts.truth_child_frame = child.map(String::from);
        let imported = import_log(&log, &opts).unwrap();
        assert_eq!(imported.recording.truth, from_csv.truth, "{ty}");
    }
}

/// `sensor_msgs/Range` on the UWB topic needs no field map: the frame id names the anchor.
#[test]
fn range_messages_name_their_anchor_in_the_frame_id() {
    let tmp = tempfile::tempdir().unwrap();
    let anchors = tmp.path().join("anchors.csv");
    std::fs::write(&anchors, "id,x,y,z\n3,0,0,1\n4,5,0,1\n").unwrap();
    let msgs: Vec<Msg> = (0..6)
        .map(|k| Msg {
            topic: "/uwb".into(),
            ty: "sensor_msgs/Range".into(),
            log_time_ns: ns(k as f64 * 0.25),
            value: s(vec![
                (
                    "header",
                    header(
                        ns(k as f64 * 0.25),
                        if k % 2 == 0 { "3" } else { "4" },
                        true,
                    ),
                ),
                ("max_range", Value::Float(100.0)),
                ("range", Value::Float(2.0 + k as f64 * 0.5)),
            ]),
        })
        .collect();
    let file = tmp.path().join("u.mcap");
    write_mcap(&file, &msgs, |_, _| {});
    let log = RosLog::open(&file, LogFormat::Mcap).unwrap();
    let opts = ImportOptions {
        uwb_topic: "/uwb".into(),
        anchors,
        ..Default::default()
    };
    let rec = import_log(&log, &opts).unwrap().recording;
    let got: Vec<(f64, u32, f64)> = rec
        .uwb
        .iter()
        .map(|r| (r.t_s, r.anchor_id, r.range_m))
        .collect();
    assert_eq!(
        got,
        (0..6)
            .map(|k| (k as f64 * 0.25, 3 + k % 2, 2.0 + k as f64 * 0.5))
            .collect::<Vec<_>>()
    );
    assert!(rec.imu.is_empty() && rec.truth.is_empty() && !rec.meta.has_imu);
}
