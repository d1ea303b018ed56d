//! Topics of a ROS log as a recording: the UWB ranges (any message, by a field map), the IMU
//! (`sensor_msgs/Imu`), the reference trajectory (`geometry_msgs/PoseStamped`,
//! `PoseWithCovarianceStamped`, `nav_msgs/Odometry`, `geometry_msgs/TransformStamped` or
//! `tf2_msgs/TFMessage` of a named child frame) and a rangefinder (`sensor_msgs/Range`).
//!
//! Times are the messages' header stamps (or the recorder's log times), in integer
//! nanoseconds until the end, with t = 0 at the earliest imported sample. Every topic that
//! is not imported is listed in the report with its type and count; every sample left out
//! (a range to an id the anchors file lacks, a rangefinder reading outside its limits) is
//! counted there. A message that does not decode, or lacks a field the import needs, is an
//! error naming topic, message index and field.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::str::FromStr;

use aoifusion_core::{
    HeightSample, ImuSample, RangeSample, Recording, RecordingMeta, TruthSample, Units, Vec3,
};
use aoifusion_io::csv_map::{LengthUnit, Unit};
use serde::de::IntoDeserializer;
use serde::Deserialize;

use crate::log::{LogFormat, RosLog};
use crate::{RosError, Value};

/// Which time stamps the samples.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum StampSource {
    /// The message's `header.stamp` (sensor time; the UWB field map's `t`).
    #[default]
    Header,
    /// The time the recorder logged the message.
    Log,
}

impl FromStr for StampSource {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "header" => Ok(Self::Header),
            "log" => Ok(Self::Log),
            _ => Err(format!("`{s}` is not a stamp source (header or log)")),
        }
    }
}

/// Where a UWB message keeps its range, anchor id, time and (optionally) tag id: field
/// paths such as `header.stamp` or `ranges[].distance` (`[]`: one range per element of that
/// array, the other fields taken from the same element or once per message).
#[derive(Debug, Clone, PartialEq)]
pub struct UwbFields {
    /// The range.
    pub range: String,
    /// The anchor id (an integer, or a string of one).
    pub anchor: String,
    /// The time stamp.
    pub time: String,
    /// The tag id, when the platform carries several tags.
    pub tag: Option<String>,
    /// The range's unit.
    pub range_unit: LengthUnit,
}

impl UwbFields {
    /// The map of a `sensor_msgs/Range` message whose frame id names the anchor.
    pub fn of_range_message() -> Self {
        Self {
            range: "range".into(),
            anchor: "header.frame_id".into(),
            time: "header.stamp".into(),
            tag: None,
            range_unit: LengthUnit::Metres,
        }
    }
}

impl FromStr for UwbFields {
    type Err = String;
    /// `range=distance,anchor=anchor_id[,t=header.stamp][,tag=tag_id][,range_unit=mm]`.
    fn from_str(s: &str) -> Result<Self, String> {
        let mut fields = BTreeMap::new();
        for item in s.split(',').map(str::trim).filter(|i| !i.is_empty()) {
            let (k, v) = item
                .split_once('=')
                .ok_or_else(|| format!("`{item}` is not key=field"))?;
            if fields.insert(k.trim(), v.trim().to_string()).is_some() {
                return Err(format!("`{k}` given twice"));
            }
        }
        let mut take = |k: &str| fields.remove(k);
        let range = take("range").ok_or("the field map needs range=FIELD")?;
        let anchor = take("anchor").ok_or("the field map needs anchor=FIELD")?;
        let time = take("t").unwrap_or_else(|| "header.stamp".into());
        let tag = take("tag");
        let range_unit = match take("range_unit") {
            None => LengthUnit::Metres,
            Some(u) => LengthUnit::deserialize(u.as_str().into_deserializer()).map_err(
                |_: serde::de::value::Error| format!("range_unit `{u}` is not m, cm or mm"),
            )?,
        };
        if let Some(k) = fields.keys().next() {
            return Err(format!(
                "unknown key `{k}` (keys: range, anchor, t, tag, range_unit)"
            ));
        }
        Ok(Self {
            range,
            anchor,
            time,
            tag,
            range_unit,
        })
    }
}

/// What to import.
#[derive(Debug, Clone, Default)]
pub struct ImportOptions {
    /// The UWB ranges' topic.
    pub uwb_topic: String,
    /// Its field map (default: that of `sensor_msgs/Range`; required for other types).
    pub uwb_fields: Option<UwbFields>,
    /// The anchors (`anchors.csv` of the recording format), in the reference's frame.
    pub anchors: PathBuf,
    /// The tags' lever arms (`tags.csv` of the recording format), optional.
    pub tags: Option<PathBuf>,
    /// The IMU's topic (`sensor_msgs/Imu`), optional.
    pub imu_topic: Option<String>,
    /// The reference trajectory's topic, optional.
    pub truth_topic: Option<String>,
    /// The child frame of a `TransformStamped` / `TFMessage` reference (required for
    /// `TFMessage`, a filter for `TransformStamped`).
    pub truth_child_frame: Option<String>,
    /// A rangefinder's topic (`sensor_msgs/Range`) for `height.csv`, optional.
    pub height_topic: Option<String>,
    /// Which time stamps the samples.
    pub stamps: StampSource,
    /// The recording's name (default: the log file's name).
    pub name: Option<String>,
}

/// One imported topic.
#[derive(Debug, Clone, PartialEq)]
pub struct TopicUse {
    /// What it became.
    pub role: &'static str,
    /// Topic name.
    pub topic: String,
    /// Message type.
    pub type_name: String,
    /// Messages read.
    pub messages: usize,
    /// Samples kept.
    pub samples: usize,
}

/// What the import did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ImportReport {
    /// The topics imported.
    pub used: Vec<TopicUse>,
    /// The topics not imported: name, type, messages.
    pub not_imported: Vec<(String, String, usize)>,
    /// The stamp that became t = 0, ns since the Unix epoch.
    pub time_origin_ns: i128,
    /// Samples left out or changed, each a sentence with its count.
    pub notes: Vec<String>,
}

impl ImportReport {
    /// The report as lines for the terminal.
    pub fn lines(&self) -> Vec<String> {
        let mut out: Vec<String> = self
            .used
            .iter()
            .map(|u| {
                format!(
                    "{}: {} ({}): {} messages, {} samples",
                    u.role, u.topic, u.type_name, u.messages, u.samples
                )
            })
            .collect();
        out.push(format!(
            "t = 0 at {:.9} s since the Unix epoch",
            self.time_origin_ns as f64 / 1e9
        ));
        out.extend(self.notes.iter().cloned());
        if !self.not_imported.is_empty() {
            out.push(format!(
                "not imported ({} topics):",
                self.not_imported.len()
            ));
            out.extend(
                self.not_imported
                    .iter()
                    .map(|(t, ty, n)| format!("  {t} ({ty}): {n} messages")),
            );
        }
        out
    }
}

/// The recording and what the import did.
#[derive(Debug, Clone)]
pub struct Imported {
    /// The recording (not yet validated by the reader: write and read it back).
    pub recording: Recording,
    /// The report.
    pub report: ImportReport,
}

/// The reference's message kinds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum TruthKind {
    Pose,
    PoseWithCovariance,
    Odometry,
    Transform,
    Tf,
}

impl TruthKind {
    fn of(type_name: &str) -> Option<Self> {
        Some(match type_name {
            "geometry_msgs/PoseStamped" => Self::Pose,
            "geometry_msgs/PoseWithCovarianceStamped" => Self::PoseWithCovariance,
            "nav_msgs/Odometry" => Self::Odometry,
            "geometry_msgs/TransformStamped" => Self::Transform,
            "tf2_msgs/TFMessage" => Self::Tf,
            _ => return None,
        })
    }

    /// Paths of the position and the orientation.
    fn paths(self) -> (&'static str, &'static str) {
        match self {
            Self::Pose => ("pose.position", "pose.orientation"),
            Self::PoseWithCovariance | Self::Odometry => {
                ("pose.pose.position", "pose.pose.orientation")
            }
            Self::Transform | Self::Tf => ("transform.translation", "transform.rotation"),
        }
    }
}

/// What a topic becomes.
#[derive(Debug, Clone)]
enum Role {
    Uwb(UwbFields),
    Imu,
    Truth(TruthKind),
    Height,
}

impl Role {
    /// The samples of `rec` that this role produced.
    fn samples_in(&self, rec: &Recording) -> usize {
        match self {
            Role::Uwb(_) => rec.uwb.len(),
            Role::Imu => rec.imu.len(),
            Role::Truth(_) => rec.truth.len(),
            Role::Height => rec.height.len(),
        }
    }

    fn name(&self) -> &'static str {
        match self {
            Role::Uwb(_) => "ranges",
            Role::Imu => "imu",
            Role::Truth(_) => "reference",
            Role::Height => "rangefinder",
        }
    }
}

/// A field that is missing or of the wrong kind: its path and why.
type FieldError = (String, String);

fn missing(path: &str, what: &str) -> FieldError {
    (path.to_string(), format!("is not {what}"))
}

fn at<'v>(v: &'v Value, path: &str) -> Result<&'v Value, FieldError> {
    v.get(path).map_err(|e| (path.to_string(), e))
}

fn number(v: &Value, path: &str) -> Result<f64, FieldError> {
    at(v, path)?
        .as_f64()
        .ok_or_else(|| missing(path, "a number"))
}

fn xyz(v: &Value, path: &str) -> Result<[f64; 3], FieldError> {
    at(v, path)?
        .as_xyz()
        .ok_or_else(|| missing(path, "a vector with x, y, z"))
}

fn stamp(v: &Value, path: &str, log_time_ns: u64, source: StampSource) -> Result<i128, FieldError> {
    match source {
        StampSource::Log => Ok(log_time_ns as i128),
        StampSource::Header => at(v, path)?
            .as_time_ns()
            .ok_or_else(|| missing(path, "a time stamp")),
    }
}

/// A range before the time origin is known: ns, anchor, m, tag.
type RangeNs = (i128, u32, f64, Option<u32>);
/// An IMU sample: ns, specific force (m/s^2), angular rate (rad/s).
type ImuNs = (i128, [f64; 3], [f64; 3]);
/// A reference pose: ns, position (m), attitude quaternion xyzw.
type PoseNs = (i128, [f64; 3], [f64; 4]);

/// Samples in nanoseconds before the time origin is known.
#[derive(Default)]
struct Streams {
    uwb: Vec<RangeNs>,
    imu: Vec<ImuNs>,
    truth: Vec<PoseNs>,
    height: Vec<(i128, f64)>,
    unknown_anchor: BTreeMap<u32, usize>,
    range_not_finite: usize,
    height_outside: usize,
}

/// Imports the topics `opts` names from `log`.
pub fn import_log(log: &RosLog, opts: &ImportOptions) -> Result<Imported, RosError> {
    let roles = assign_roles(log, opts)?;
    let anchors = aoifusion_io::reader::read_anchors_csv(&opts.anchors)?;
    let tags = match &opts.tags {
        Some(p) => aoifusion_io::reader::read_tags_csv(p)?,
        None => Vec::new(),
    };
    let mut streams = Streams::default();
    let mut messages = vec![0usize; log.topics.len()];
    let known: std::collections::HashSet<u32> = anchors.iter().map(|a| a.id).collect();
    log.for_each(|m| {
        let Some(role) = &roles[m.topic] else {
            return Ok(());
        };
        messages[m.topic] += 1;
        let topic = &log.topics[m.topic];
        let index = messages[m.topic];
        let v = topic.decode(index, m.data)?;
        let take = |(field, message): FieldError| RosError::Decode {
            topic: topic.name.clone(),
            index,
            field,
            message,
        };
        let child = opts.truth_child_frame.as_deref();
        match role {
            Role::Uwb(f) => uwb_samples(&v, f, m.log_time_ns, opts.stamps, &known, &mut streams),
            Role::Imu => imu_sample(&v, m.log_time_ns, opts.stamps).map(|s| streams.imu.push(s)),
            Role::Truth(kind) => truth_samples(
                &v,
                *kind,
                child,
                m.log_time_ns,
                opts.stamps,
                &mut streams.truth,
            ),
            Role::Height => height_sample(&v, m.log_time_ns, opts.stamps, &mut streams),
        }
        .map_err(take)
    })?;
    let mut report = ImportReport::default();
    let recording = assemble(log, opts, anchors, tags, streams, &mut report)?;
    for (t, role) in log.topics.iter().zip(&roles) {
        match role {
            Some(role) => report.used.push(TopicUse {
                role: role.name(),
                topic: t.name.clone(),
                type_name: t.type_name.clone(),
                messages: t.count,
                samples: role.samples_in(&recording),
            }),
            None => report
                .not_imported
                .push((t.name.clone(), t.type_name.clone(), t.count)),
        }
    }
    Ok(Imported { recording, report })
}

/// The role of each topic of the log, checking that the named topics exist and have a type
/// the role understands.
fn assign_roles(log: &RosLog, opts: &ImportOptions) -> Result<Vec<Option<Role>>, RosError> {
    let mut roles: Vec<Option<Role>> = vec![None; log.topics.len()];
    let find = |name: &str| {
        log.topic_index(name).ok_or_else(|| {
            let names: Vec<&str> = log.topics.iter().map(|t| t.name.as_str()).collect();
            RosError::Options(format!(
                "topic `{name}` is not in {} (topics: {})",
                log.path.display(),
                names.join(", ")
            ))
        })
    };
    let mut set = |i: usize, role: Role| -> Result<(), RosError> {
        if let Some(prev) = &roles[i] {
            return Err(RosError::Options(format!(
                "topic `{}` is named for both {} and {}",
                log.topics[i].name,
                prev.name(),
                role.name()
            )));
        }
        roles[i] = Some(role);
        Ok(())
    };
    let wrong = |i: usize, role: &str, expected: &str| {
        RosError::Options(format!(
            "topic `{}` has type `{}`; {role} takes {expected}",
            log.topics[i].name, log.topics[i].type_name
        ))
    };
    let u = find(&opts.uwb_topic)?;
    let fields = match (&opts.uwb_fields, log.topics[u].normalized_type().as_str()) {
        (Some(f), _) => f.clone(),
        (None, "sensor_msgs/Range") => UwbFields::of_range_message(),
        (None, _) => {
            return Err(wrong(
                u,
                "--uwb-topic without --uwb-fields",
                "sensor_msgs/Range (give --uwb-fields 'range=FIELD,anchor=FIELD,t=FIELD' for any other message)",
            ))
        }
    };
    set(u, Role::Uwb(fields))?;
    if let Some(name) = &opts.imu_topic {
        let i = find(name)?;
        if log.topics[i].normalized_type() != "sensor_msgs/Imu" {
            return Err(wrong(i, "--imu-topic", "sensor_msgs/Imu"));
        }
        set(i, Role::Imu)?;
    }
    if let Some(name) = &opts.truth_topic {
        let i = find(name)?;
        let kind = TruthKind::of(&log.topics[i].normalized_type()).ok_or_else(|| {
            wrong(i, "--truth-topic", "geometry_msgs/PoseStamped, PoseWithCovarianceStamped, TransformStamped, nav_msgs/Odometry or tf2_msgs/TFMessage")
        })?;
        if kind == TruthKind::Tf && opts.truth_child_frame.is_none() {
            return Err(RosError::Options(format!(
                "topic `{name}` is a tf2_msgs/TFMessage: name the reference's frame with --truth-child-frame"
            )));
        }
        set(i, Role::Truth(kind))?;
    }
    if let Some(name) = &opts.height_topic {
        let i = find(name)?;
        if log.topics[i].normalized_type() != "sensor_msgs/Range" {
            return Err(wrong(i, "--height-topic", "sensor_msgs/Range"));
        }
        set(i, Role::Height)?;
    }
    Ok(roles)
}

/// The ranges of one UWB message (one per element of the `[]` array when the map has one).
fn uwb_samples(
    v: &Value,
    f: &UwbFields,
    log_time_ns: u64,
    stamps: StampSource,
    known: &std::collections::HashSet<u32>,
    s: &mut Streams,
) -> Result<(), FieldError> {
    let paths: Vec<&str> = [
        Some(&f.range),
        Some(&f.anchor),
        Some(&f.time),
        f.tag.as_ref(),
    ]
    .into_iter()
    .flatten()
    .map(String::as_str)
    .collect();
    let elements = match array_prefix(&paths)? {
        None => vec![None],
        Some(prefix) => match at(v, prefix)? {
            Value::Array(items) => (0..items.len()).map(Some).collect(),
            _ => return Err(missing(prefix, "an array")),
        },
    };
    for element in elements {
        let path = |p: &str| match element {
            Some(i) => p.replacen("[]", &format!("[{i}]"), 1),
            None => p.to_string(),
        };
        let t = stamp(v, &path(&f.time), log_time_ns, stamps)?;
        let anchor_path = path(&f.anchor);
        let anchor = at(v, &anchor_path)?
            .as_id()
            .ok_or_else(|| missing(&anchor_path, "a non-negative integer anchor id"))?;
        let range = number(v, &path(&f.range))? * f.range_unit.factor();
        let tag = match &f.tag {
            Some(p) => {
                let p = path(p);
                Some(
                    at(v, &p)?
                        .as_id()
                        .ok_or_else(|| missing(&p, "a non-negative integer tag id"))?,
                )
            }
            None => None,
        };
        if !known.contains(&anchor) {
            *s.unknown_anchor.entry(anchor).or_default() += 1;
        } else if !range.is_finite() {
            s.range_not_finite += 1;
        } else {
            s.uwb.push((t, anchor, range, tag));
        }
    }
    Ok(())
}

/// The one array (the part before `[]`) that the paths iterate over, if any.
fn array_prefix<'p>(paths: &[&'p str]) -> Result<Option<&'p str>, FieldError> {
    let mut prefix: Option<&str> = None;
    for p in paths {
        if let Some(i) = p.find("[]") {
            if p[i + 2..].contains("[]") {
                return Err((p.to_string(), "only one `[]` per field".into()));
            }
            match prefix {
                Some(q) if q != &p[..i] => {
                    return Err((
                        p.to_string(),
                        format!("iterates another array than `{q}[]`"),
                    ))
                }
                _ => prefix = Some(&p[..i]),
            }
        }
    }
    Ok(prefix)
}

fn imu_sample(v: &Value, log_time_ns: u64, stamps: StampSource) -> Result<ImuNs, FieldError> {
    Ok((
        stamp(v, "header.stamp", log_time_ns, stamps)?,
        xyz(v, "linear_acceleration")?,
        xyz(v, "angular_velocity")?,
    ))
}

fn truth_samples(
    v: &Value,
    kind: TruthKind,
    child: Option<&str>,
    log_time_ns: u64,
    stamps: StampSource,
    out: &mut Vec<PoseNs>,
) -> Result<(), FieldError> {
    let (pos, att) = kind.paths();
    let one = |prefix: &str| -> Result<Option<PoseNs>, FieldError> {
        let p = |s: &str| {
            if prefix.is_empty() {
                s.to_string()
            } else {
                format!("{prefix}.{s}")
            }
        };
        if matches!(kind, TruthKind::Transform | TruthKind::Tf) {
            if let Some(child) = child {
                let frame = at(v, &p("child_frame_id"))?;
                if *frame != Value::Str(child.to_string()) {
                    return Ok(None);
                }
            }
        }
        let q_path = p(att);
        let q = at(v, &q_path)?
            .as_xyzw()
            .ok_or_else(|| missing(&q_path, "a quaternion with x, y, z, w"))?;
        Ok(Some((
            stamp(v, &p("header.stamp"), log_time_ns, stamps)?,
            xyz(v, &p(pos))?,
            q,
        )))
    };
    if kind == TruthKind::Tf {
        let Value::Array(items) = at(v, "transforms")? else {
            return Err(missing("transforms", "an array"));
        };
        for i in 0..items.len() {
            out.extend(one(&format!("transforms[{i}]"))?);
        }
    } else {
        out.extend(one("")?);
    }
    Ok(())
}

fn height_sample(
    v: &Value,
    log_time_ns: u64,
    stamps: StampSource,
    s: &mut Streams,
) -> Result<(), FieldError> {
    let t = stamp(v, "header.stamp", log_time_ns, stamps)?;
    let range = number(v, "range")?;
    let (lo, hi) = (number(v, "min_range")?, number(v, "max_range")?);
    // REP 117: +-inf and readings outside [min_range, max_range] are no measurement.
    if range.is_finite() && range >= lo && range <= hi {
        s.height.push((t, range));
    } else {
        s.height_outside += 1;
    }
    Ok(())
}

/// Refuses a stream whose header stamps are zero: a driver that does not stamp its messages,
/// whose samples would all fall at the epoch.
fn check_stamped(role: &str, stamps_ns: impl Iterator<Item = i128>) -> Result<(), RosError> {
    let (mut zero, mut n) = (0usize, 0usize);
    for t in stamps_ns {
        n += 1;
        zero += usize::from(t == 0);
    }
    if zero == 0 {
        return Ok(());
    }
    Err(RosError::Options(format!(
        "{role}: {zero} of {n} samples have a zero header stamp (the driver does not stamp its messages); import with --stamps log to use the recorder's times"
    )))
}

/// Sorts a stream by time (stable) and returns how many samples were out of order.
fn sort_by_time<T>(v: &mut [T], t: impl Fn(&T) -> i128) -> usize {
    let late = v.windows(2).filter(|w| t(&w[1]) < t(&w[0])).count();
    v.sort_by_key(|x| t(x));
    late
}

/// Largest deviation of a quaternion's norm from 1 accepted as an attitude.
const UNIT_QUATERNION_TOLERANCE: f64 = 1e-3;

fn assemble(
    log: &RosLog,
    opts: &ImportOptions,
    anchors: Vec<aoifusion_core::Anchor>,
    tags: Vec<aoifusion_core::Tag>,
    mut s: Streams,
    report: &mut ImportReport,
) -> Result<Recording, RosError> {
    if opts.stamps == StampSource::Header {
        check_stamped("ranges", s.uwb.iter().map(|x| x.0))?;
        check_stamped("imu", s.imu.iter().map(|x| x.0))?;
        check_stamped("reference", s.truth.iter().map(|x| x.0))?;
        check_stamped("rangefinder", s.height.iter().map(|x| x.0))?;
    }
    let late = [
        ("ranges", sort_by_time(&mut s.uwb, |x| x.0)),
        ("imu", sort_by_time(&mut s.imu, |x| x.0)),
        ("reference", sort_by_time(&mut s.truth, |x| x.0)),
        ("rangefinder", sort_by_time(&mut s.height, |x| x.0)),
    ];
    let origin = [
        s.uwb.first().map(|x| x.0),
        s.imu.first().map(|x| x.0),
        s.truth.first().map(|x| x.0),
        s.height.first().map(|x| x.0),
    ]
    .into_iter()
    .flatten()
    .min()
    .ok_or_else(|| {
        RosError::Options(format!("no ranges on topic `{}` to import", opts.uwb_topic))
    })?;
    let t_s = |ns: i128| (ns - origin) as f64 / 1e9;
    for (role, n) in late {
        if n > 0 {
            report.notes.push(format!("{role}: {n} samples had a stamp before the previous message's; sorted into time order"));
        }
    }
    if !s.unknown_anchor.is_empty() {
        let ids: Vec<String> = s
            .unknown_anchor
            .iter()
            .map(|(id, n)| format!("{id} ({n})"))
            .collect();
        report.notes.push(format!(
            "left out: {} ranges to ids not in {}: {}",
            s.unknown_anchor.values().sum::<usize>(),
            opts.anchors.display(),
            ids.join(", ")
        ));
    }
    if s.range_not_finite > 0 {
        report.notes.push(format!(
            "left out: {} ranges that are not finite",
            s.range_not_finite
        ));
    }
    if s.height_outside > 0 {
        report.notes.push(format!("left out: {} rangefinder readings outside [min_range, max_range] or not finite (no return)", s.height_outside));
    }
    let unit = |q: &[f64; 4]| {
        (q.iter().map(|x| x * x).sum::<f64>().sqrt() - 1.0).abs() <= UNIT_QUATERNION_TOLERANCE
    };
    let with_attitude = s.truth.iter().all(|x| unit(&x.2));
    if !with_attitude {
        let bad = s.truth.iter().filter(|x| !unit(&x.2)).count();
        report.notes.push(format!(
            "reference attitude left out: {bad} of {} orientations are not unit quaternions",
            s.truth.len()
        ));
    }
    let uwb: Vec<RangeSample> = s
        .uwb
        .iter()
        .map(|&(t, anchor_id, range_m, tag_id)| RangeSample {
            t_s: t_s(t),
            anchor_id,
            range_m,
            raw: None,
            tag_id,
        })
        .collect();
    let imu: Vec<ImuSample> = s
        .imu
        .iter()
        .map(|&(t, a, w)| ImuSample {
            t_s: t_s(t),
            accel_b_mps2: Vec3::from(a),
            gyro_b_radps: Vec3::from(w),
        })
        .collect();
    let truth: Vec<TruthSample> = s
        .truth
        .iter()
        .map(|&(t, p, q)| TruthSample {
            t_s: t_s(t),
            pos_m: Vec3::from(p),
            attitude_xyzw: with_attitude.then_some(q),
        })
        .collect();
    let height: Vec<HeightSample> = s
        .height
        .iter()
        .map(|&(t, range_m)| HeightSample {
            t_s: t_s(t),
            range_m,
        })
        .collect();
    report.time_origin_ns = origin;
    let command = match log.format {
        LogFormat::Bag => "rosbag --bag",
        LogFormat::Mcap => "mcap --file",
    };
    let meta = RecordingMeta {
        name: opts.name.clone().unwrap_or_else(|| {
            log.path
                .file_stem()
                .map_or("ros".into(), |s| s.to_string_lossy().into_owned())
        }),
        frame: "local".into(),
        origin_lla: None,
        rates: aoifusion_io::measured_rates(anchors.len(), &uwb, &imu, &truth),
        units: Units::default(),
        has_imu: !imu.is_empty(),
        imu_yaw0_rad: None,
        source: format!(
            "aoifusion import {command} {}; t = 0 at {:.9} s since the Unix epoch",
            log.path.display(),
            origin as f64 / 1e9
        ),
        scoring: None,
        imu_noise: None,
    };
    Ok(Recording {
        meta,
        anchors,
        tags,
        uwb,
        imu,
        height,
        truth,
    })
}
