//! `aoifusion import rosbag` / `import mcap` through the real binary: the listing, an import
//! that `validate` accepts and that reports the topic it left, and a clear error.

mod binary;
#[path = "../../ros/tests/common/mod.rs"]
mod common;

use std::path::Path;

use aoifusion_ros::Value;
use binary::{aoifusion, text};
use common::{header, s, write_bag, write_mcap, xyz, xyzw, Msg};

const T0_NS: u64 = 1_700_000_000_000_000_000;

/// 4 s: a 100 Hz IMU at rest, a 20 Hz pose, a range every 0.125 s to anchors 1-4 in turn,
/// and a status topic.
fn messages(ros2: bool) -> Vec<Msg> {
    let mut out = Vec::new();
    let mut push = |topic: &str, ty: &str, ns: u64, value: Value| {
        out.push(Msg {
            topic: topic.into(),
            ty: ty.into(),
            log_time_ns: ns,
            value,
        });
    };
    for k in 0..400u64 {
        let ns = T0_NS + k * 10_000_000;
        let v = s(vec![
            ("header", header(ns, "imu", ros2)),
            ("orientation", xyzw([0.0, 0.0, 0.0, 1.0])),
            ("angular_velocity", xyz([0.0, 0.0, 0.0])),
            ("linear_acceleration", xyz([0.0, 0.0, 9.80665])),
        ]);
        push("/imu", "sensor_msgs/Imu", ns, v);
    }
    for k in 0..80u64 {
        let ns = T0_NS + 5_000_000 + k * 50_000_000;
        let v = s(vec![
            ("header", header(ns, "world", ros2)),
            (
                "pose",
                s(vec![
                    ("position", xyz([2.0, 1.5, 0.5])),
                    ("orientation", xyzw([0.0, 0.0, 0.0, 1.0])),
                ]),
            ),
        ]);
        push("/pose", "geometry_msgs/PoseStamped", ns, v);
    }
    let anchors = [
        [0.0, 0.0, 2.0],
        [6.0, 0.0, 2.0],
        [6.0, 5.0, 2.0],
        [0.0, 5.0, 2.0],
    ];
    for k in 0..32u64 {
        let ns = T0_NS + 7_000_000 + k * 125_000_000;
        let a = (k % 4) as usize;
        let d = (2.0f64 - anchors[a][0])
            .hypot(1.5 - anchors[a][1])
            .hypot(0.5 - anchors[a][2]);
        let v = s(vec![
            ("header", header(ns, &(a + 1).to_string(), ros2)),
            ("max_range", Value::Float(100.0)),
            ("range", Value::Float(d)),
        ]);
        push("/uwb", "sensor_msgs/Range", ns, v);
    }
    push(
        "/status",
        "std_msgs/String",
        T0_NS,
        s(vec![("data", Value::Str("ok".into()))]),
    );
    out.sort_by_key(|m| m.log_time_ns);
    out
}

fn anchors_file(dir: &Path) -> String {
    let path = dir.join("anchors.csv");
    std::fs::write(&path, "id,x,y,z\n1,0,0,2\n2,6,0,2\n3,6,5,2\n4,0,5,2\n").unwrap();
    path.to_str().unwrap().to_string()
}

#[test]
fn a_bag_lists_imports_and_validates() {
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("day.bag");
    write_bag(&bag, &messages(false), |_, _| {});
    let bag = bag.to_str().unwrap();
    let o = aoifusion(&["import", "rosbag", "--bag", bag, "--list"]);
    assert!(o.status.success(), "{}", text(&o));
    let listing = String::from_utf8_lossy(&o.stdout);
    for line in [
        "/imu",
        "sensor_msgs/Imu",
        "400",
        "/uwb",
        "sensor_msgs/Range",
        "/status",
    ] {
        assert!(listing.contains(line), "{line} missing\n{}", text(&o));
    }
    let anchors = anchors_file(dir.path());
    let rec = dir.path().join("rec");
    let rec = rec.to_str().unwrap();
    let o = aoifusion(&[
        "import",
        "rosbag",
        "--bag",
        bag,
        "--out",
        rec,
        "--uwb-topic",
        "/uwb",
        "--anchors",
        &anchors,
        "--imu-topic",
        "/imu",
        "--truth-topic",
        "/pose",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let report = String::from_utf8_lossy(&o.stderr);
    assert!(
        report.contains("32 ranges to 4 anchors, 400 IMU samples, 80 reference samples"),
        "{}",
        text(&o)
    );
    assert!(
        report.contains("not imported (1 topics):")
            && report.contains("/status (std_msgs/String): 1 messages"),
        "{}",
        text(&o)
    );
    let o = aoifusion(&["validate", rec]);
    assert!(o.status.success(), "{}", text(&o));
    let o = aoifusion(&[
        "import",
        "rosbag",
        "--bag",
        bag,
        "--out",
        rec,
        "--uwb-topic",
        "/ranges",
        "--anchors",
        &anchors,
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("topic `/ranges` is not in"),
        "{}",
        text(&o)
    );
}

#[test]
fn an_mcap_file_lists_and_imports() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("day.mcap");
    write_mcap(&file, &messages(true), |_, _| {});
    let file = file.to_str().unwrap();
    let o = aoifusion(&["import", "mcap", "--file", file, "--list"]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(
        String::from_utf8_lossy(&o.stdout).contains("sensor_msgs/msg/Imu"),
        "{}",
        text(&o)
    );
    let anchors = anchors_file(dir.path());
    let rec = dir.path().join("rec");
    let rec = rec.to_str().unwrap();
    let o = aoifusion(&[
        "import",
        "mcap",
        "--file",
        file,
        "--out",
        rec,
        "--uwb-topic",
        "/uwb",
        "--anchors",
        &anchors,
        "--imu-topic",
        "/imu",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let o = aoifusion(&["validate", rec]);
    assert!(o.status.success(), "{}", text(&o));
}
