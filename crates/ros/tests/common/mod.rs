//! Writers of small ROS 1 bags and MCAP files for the tests (the formats as documented:
//! wiki.ros.org/Bags/Format/2.0 and mcap.dev/spec), the standard message definitions as the
//! ROS tools store them, and messages built as value trees.

#![allow(dead_code)]

use std::collections::BTreeMap;
use std::path::Path;

use aoifusion_ros::msgdef::parse_definition;
use aoifusion_ros::wire::{encode, Encoding};
use aoifusion_ros::Value;

const SEP: &str =
    "================================================================================\n";

/// The dependency sections shared by the definitions (ROS 1 Header with `time`).
fn ros1_deps(names: &[&str]) -> String {
    names
        .iter()
        .map(|n| {
            let body = match *n {
                "std_msgs/Header" => "uint32 seq\ntime stamp\nstring frame_id\n",
                "geometry_msgs/Quaternion" => "float64 x\nfloat64 y\nfloat64 z\nfloat64 w\n",
                "geometry_msgs/Vector3" | "geometry_msgs/Point" => "float64 x\nfloat64 y\nfloat64 z\n",
                "geometry_msgs/Pose" => "Point position\nQuaternion orientation\n",
                "geometry_msgs/Transform" => "Vector3 translation\nQuaternion rotation\n",
                "geometry_msgs/TransformStamped" => "Header header\nstring child_frame_id # the frame id of the child frame\nTransform transform\n",
                "uwb_driver/AnchorRange" => "uint16 anchor_id\nuint8 tag_id\nuint32 distance_mm\n",
                other => panic!("no definition of {other}"),
            };
            format!("{SEP}MSG: {n}\n{body}")
        })
        .collect()
}

/// The same for ROS 2 (Header with builtin_interfaces/Time, qualified names).
fn ros2_deps(names: &[&str]) -> String {
    names
        .iter()
        .map(|n| {
            let body = match *n {
                "std_msgs/Header" => "builtin_interfaces/Time stamp\nstring frame_id\n",
                "builtin_interfaces/Time" => "int32 sec\nuint32 nanosec\n",
                "geometry_msgs/Quaternion" => {
                    "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n"
                }
                "geometry_msgs/Vector3" | "geometry_msgs/Point" => {
                    "float64 x\nfloat64 y\nfloat64 z\n"
                }
                "geometry_msgs/Pose" => "Point position\nQuaternion orientation\n",
                "geometry_msgs/Transform" => "Vector3 translation\nQuaternion rotation\n",
                "geometry_msgs/TransformStamped" => {
                    "std_msgs/Header header\nstring child_frame_id\nTransform transform\n"
                }
                "uwb_driver/AnchorRange" => "uint16 anchor_id\nuint8 tag_id\nuint32 distance_mm\n",
                other => panic!("no definition of {other}"),
            };
            format!("{SEP}MSG: {n}\n{body}")
        })
        .collect()
}

/// (type name as the log names it, definition text) of a message type.
pub fn definition(ty: &str, ros2: bool) -> (String, String) {
    let (root, deps): (&str, &[&str]) = match ty {
        "sensor_msgs/Imu" => (
            "# This is a message to hold data from an IMU (Inertial Measurement Unit)\nHEADER\ngeometry_msgs/Quaternion orientation\nfloat64[9] orientation_covariance # Row major about x, y, z axes\ngeometry_msgs/Vector3 angular_velocity\nfloat64[9] angular_velocity_covariance\ngeometry_msgs/Vector3 linear_acceleration\nfloat64[9] linear_acceleration_covariance\n",
            &["std_msgs/Header", "geometry_msgs/Quaternion", "geometry_msgs/Vector3"],
        ),
        "geometry_msgs/PoseStamped" => ("HEADER\nPose pose\n", &["std_msgs/Header", "geometry_msgs/Pose", "geometry_msgs/Point", "geometry_msgs/Quaternion"]),
        "geometry_msgs/PoseWithCovarianceStamped" => (
            "HEADER\nPoseWithCovariance pose\n",
            &["std_msgs/Header", "geometry_msgs/PoseWithCovariance", "geometry_msgs/Pose", "geometry_msgs/Point", "geometry_msgs/Quaternion"],
        ),
        "nav_msgs/Odometry" => (
            "HEADER\nstring child_frame_id\ngeometry_msgs/PoseWithCovariance pose\ngeometry_msgs/TwistWithCovariance twist\n",
            &["std_msgs/Header", "geometry_msgs/PoseWithCovariance", "geometry_msgs/Pose", "geometry_msgs/Point", "geometry_msgs/Quaternion", "geometry_msgs/TwistWithCovariance", "geometry_msgs/Twist", "geometry_msgs/Vector3"],
        ),
        "geometry_msgs/TransformStamped" => (
            "HEADER\nstring child_frame_id\nTransform transform\n",
            &["std_msgs/Header", "geometry_msgs/Transform", "geometry_msgs/Vector3", "geometry_msgs/Quaternion"],
        ),
        "tf2_msgs/TFMessage" => (
            "geometry_msgs/TransformStamped[] transforms\n",
            &["geometry_msgs/TransformStamped", "std_msgs/Header", "geometry_msgs/Transform", "geometry_msgs/Vector3", "geometry_msgs/Quaternion"],
        ),
        "sensor_msgs/Range" => (
            "HEADER\nuint8 ULTRASOUND=0\nuint8 INFRARED=1\nuint8 radiation_type\nfloat32 field_of_view\nfloat32 min_range\nfloat32 max_range\nfloat32 range\n",
            &["std_msgs/Header"],
        ),
        "uwb_driver/RangeArray" => ("HEADER\nAnchorRange[] ranges\n", &["std_msgs/Header", "uwb_driver/AnchorRange"]),
        "std_msgs/String" => ("string data\n", &[]),
        other => panic!("no definition of {other}"),
    };
    let extra = |n: &&str| match *n {
        "geometry_msgs/PoseWithCovariance" => Some(format!(
            "{SEP}MSG: {n}\nPose pose\nfloat64[36] covariance\n"
        )),
        "geometry_msgs/TwistWithCovariance" => Some(format!(
            "{SEP}MSG: {n}\nTwist twist\nfloat64[36] covariance\n"
        )),
        "geometry_msgs/Twist" => Some(format!("{SEP}MSG: {n}\nVector3 linear\nVector3 angular\n")),
        _ => None,
    };
    let mut text = root.replace(
        "HEADER",
        if ros2 {
            "std_msgs/Header header"
        } else {
            "Header header"
        },
    );
    for n in deps {
        match extra(n) {
            Some(t) => text += &t,
            None if ros2 => text += &ros2_deps(&[n]),
            None => text += &ros1_deps(&[n]),
        }
    }
    if ros2 && deps.contains(&"std_msgs/Header") {
        text += &ros2_deps(&["builtin_interfaces/Time"]);
    }
    let name = if ros2 {
        ty.replacen('/', "/msg/", 1)
    } else {
        ty.to_string()
    };
    (name, text)
}

/// Serializes `value` as a `ty` message.
pub fn serialize(ty: &str, value: &Value, ros2: bool) -> Vec<u8> {
    let (name, text) = definition(ty, ros2);
    let schema = parse_definition(&name, &text, ros2).expect("test definitions parse");
    encode(
        &schema,
        value,
        if ros2 { Encoding::Cdr } else { Encoding::Ros1 },
    )
    .expect("encodes")
}

pub fn s(fields: Vec<(&str, Value)>) -> Value {
    Value::Struct(
        fields
            .into_iter()
            .map(|(n, v)| (n.to_string(), v))
            .collect(),
    )
}

pub fn xyz(v: [f64; 3]) -> Value {
    s(vec![
        ("x", Value::Float(v[0])),
        ("y", Value::Float(v[1])),
        ("z", Value::Float(v[2])),
    ])
}

pub fn xyzw(q: [f64; 4]) -> Value {
    s(vec![
        ("x", Value::Float(q[0])),
        ("y", Value::Float(q[1])),
        ("z", Value::Float(q[2])),
        ("w", Value::Float(q[3])),
    ])
}

/// A header stamped `ns` since the epoch.
pub fn header(ns: u64, frame: &str, ros2: bool) -> Value {
    let (sec, nsec) = ((ns / 1_000_000_000) as i64, (ns % 1_000_000_000) as i64);
    let stamp = if ros2 {
        s(vec![
            ("sec", Value::Int(sec)),
            ("nanosec", Value::UInt(nsec as u64)),
        ])
    } else {
        Value::Time { sec, nsec }
    };
    let mut fields = vec![("stamp", stamp), ("frame_id", Value::Str(frame.into()))];
    if !ros2 {
        fields.insert(0, ("seq", Value::UInt(0)));
    }
    s(fields)
}

/// One message of a test log: topic, type, log time (ns), value.
pub struct Msg {
    pub topic: String,
    pub ty: String,
    pub log_time_ns: u64,
    pub value: Value,
}

/// The topics of `msgs` in order of first appearance, with their types.
fn topics(msgs: &[Msg]) -> Vec<(String, String)> {
    let mut out: Vec<(String, String)> = Vec::new();
    for m in msgs {
        if !out.iter().any(|(t, _)| *t == m.topic) {
            out.push((m.topic.clone(), m.ty.clone()));
        }
    }
    out
}

fn bag_field(name: &str, value: &[u8]) -> Vec<u8> {
    let mut f = ((name.len() + 1 + value.len()) as u32)
        .to_le_bytes()
        .to_vec();
    f.extend_from_slice(name.as_bytes());
    f.push(b'=');
    f.extend_from_slice(value);
    f
}

fn bag_record(header: &[Vec<u8>], data: &[u8]) -> Vec<u8> {
    let h: Vec<u8> = header.concat();
    let mut r = (h.len() as u32).to_le_bytes().to_vec();
    r.extend_from_slice(&h);
    r.extend_from_slice(&(data.len() as u32).to_le_bytes());
    r.extend_from_slice(data);
    r
}

fn bag_time(ns: u64) -> Vec<u8> {
    let mut t = ((ns / 1_000_000_000) as u32).to_le_bytes().to_vec();
    t.extend_from_slice(&((ns % 1_000_000_000) as u32).to_le_bytes());
    t
}

fn bag_connection(id: u32, topic: &str, ty: &str) -> Vec<u8> {
    let (_, text) = definition(ty, false);
    let data = [
        bag_field("topic", topic.as_bytes()),
        bag_field("type", ty.as_bytes()),
        bag_field("md5sum", "0123456789abcdef0123456789abcdef".as_bytes()),
        bag_field("message_definition", text.as_bytes()),
    ]
    .concat();
    bag_record(
        &[
            bag_field("op", &[0x07]),
            bag_field("conn", &id.to_le_bytes()),
            bag_field("topic", topic.as_bytes()),
        ],
        &data,
    )
}

/// Writes `msgs` as a ROS 1 bag: one uncompressed chunk, then the index section (the
/// connections and one chunk info). `corrupt(i, bytes)` may alter message i's bytes.
pub fn write_bag(path: &Path, msgs: &[Msg], corrupt: impl Fn(usize, &mut Vec<u8>)) {
    let topics = topics(msgs);
    let conn = |t: &str| topics.iter().position(|(n, _)| n == t).unwrap() as u32;
    let mut chunk = Vec::new();
    for (id, (t, ty)) in topics.iter().enumerate() {
        chunk.extend(bag_connection(id as u32, t, ty));
    }
    let mut per_conn = vec![0u32; topics.len()];
    for (i, m) in msgs.iter().enumerate() {
        let mut bytes = serialize(&m.ty, &m.value, false);
        corrupt(i, &mut bytes);
        per_conn[conn(&m.topic) as usize] += 1;
        chunk.extend(bag_record(
            &[
                bag_field("op", &[0x02]),
                bag_field("conn", &conn(&m.topic).to_le_bytes()),
                bag_field("time", &bag_time(m.log_time_ns)),
            ],
            &bytes,
        ));
    }
    let chunk_record = bag_record(
        &[
            bag_field("op", &[0x05]),
            bag_field("compression", b"none"),
            bag_field("size", &(chunk.len() as u32).to_le_bytes()),
        ],
        &chunk,
    );
    const MAGIC: &[u8] = b"#ROSBAG V2.0\n";
    const HEADER_RECORD_LEN: usize = 4096;
    let chunk_pos = (MAGIC.len() + HEADER_RECORD_LEN) as u64;
    let index_pos = chunk_pos + chunk_record.len() as u64;
    let bag_header = |pad: usize| {
        bag_record(
            &[
                bag_field("op", &[0x03]),
                bag_field("index_pos", &index_pos.to_le_bytes()),
                bag_field("conn_count", &(topics.len() as u32).to_le_bytes()),
                bag_field("chunk_count", &1u32.to_le_bytes()),
            ],
            &vec![b' '; pad],
        )
    };
    let unpadded = bag_header(0).len();
    let mut file = MAGIC.to_vec();
    file.extend(bag_header(HEADER_RECORD_LEN - unpadded));
    file.extend(chunk_record);
    for (id, (t, ty)) in topics.iter().enumerate() {
        file.extend(bag_connection(id as u32, t, ty));
    }
    let (start, end) = (
        msgs.iter().map(|m| m.log_time_ns).min().unwrap_or(0),
        msgs.iter().map(|m| m.log_time_ns).max().unwrap_or(0),
    );
    let counts: Vec<u8> = per_conn
        .iter()
        .enumerate()
        .flat_map(|(id, n)| [(id as u32).to_le_bytes(), n.to_le_bytes()].concat())
        .collect();
    file.extend(bag_record(
        &[
            bag_field("op", &[0x06]),
            bag_field("ver", &1u32.to_le_bytes()),
            bag_field("chunk_pos", &chunk_pos.to_le_bytes()),
            bag_field("start_time", &bag_time(start)),
            bag_field("end_time", &bag_time(end)),
            bag_field("count", &(topics.len() as u32).to_le_bytes()),
        ],
        &counts,
    ));
    std::fs::write(path, file).unwrap();
}

/// Writes `msgs` as an MCAP file of ROS 2 messages (ros2msg schemas, CDR), zstd chunks.
pub fn write_mcap(path: &Path, msgs: &[Msg], corrupt: impl Fn(usize, &mut Vec<u8>)) {
    let mut w = mcap::Writer::new(std::io::BufWriter::new(
        std::fs::File::create(path).unwrap(),
    ))
    .unwrap();
    let mut channels = BTreeMap::new();
    for (t, ty) in topics(msgs) {
        let (name, text) = definition(&ty, true);
        let schema = w.add_schema(&name, "ros2msg", text.as_bytes()).unwrap();
        channels.insert(
            t.clone(),
            w.add_channel(schema, &t, "cdr", &BTreeMap::new()).unwrap(),
        );
    }
    for (i, m) in msgs.iter().enumerate() {
        let mut bytes = serialize(&m.ty, &m.value, true);
        corrupt(i, &mut bytes);
        let header = mcap::records::MessageHeader {
            channel_id: channels[&m.topic],
            sequence: i as u32,
            log_time: m.log_time_ns,
            publish_time: m.log_time_ns,
        };
        w.write_to_known_channel(&header, &bytes).unwrap();
    }
    w.finish().unwrap();
}
