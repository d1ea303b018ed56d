//! ROS logs as recordings: `aoifusion import rosbag` (ROS 1 bags) and `aoifusion import
//! mcap` (ROS 2 and ROS 1 messages in MCAP files).
//!
//! The message definitions stored in the log are parsed at run time ([`msgdef`]) and drive a
//! decoder of the wire format ([`wire`]: ROS 1 serialization or CDR) into a tree of
//! [`Value`]s, so that any message type decodes without generated code. [`log`] opens the
//! container and lists its topics; [`import`] maps the chosen topics to the recording's
//! ranges, IMU, reference and rangefinder and reports every topic it did not use.

pub mod import;
pub mod log;
pub mod msgdef;
pub mod value;
pub mod wire;

use std::path::PathBuf;

pub use import::{import_log, ImportOptions, ImportReport, Imported, StampSource, UwbFields};
pub use log::{LogFormat, RosLog, Topic};
pub use value::Value;

/// What can go wrong reading a log.
#[derive(Debug, thiserror::Error)]
pub enum RosError {
    /// The file is not a readable log of its format.
    #[error("{}: {message}", path.display())]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A topic's messages cannot be decoded at all (no or an unsupported definition).
    #[error("topic `{topic}`: its messages cannot be decoded: {why}")]
    Undecodable {
        /// The topic.
        topic: String,
        /// Why.
        why: String,
    },
    /// One message does not decode, or lacks a field the import needs.
    #[error("topic `{topic}`, message {index}: field `{field}`: {message}")]
    Decode {
        /// The topic.
        topic: String,
        /// 1-based index of the message within its topic.
        index: usize,
        /// Path of the field.
        field: String,
        /// What is wrong.
        message: String,
    },
    /// The options do not fit the log (a topic that is not there, of the wrong type, ...).
    #[error("{0}")]
    Options(String),
    /// The anchors or tags file.
    #[error("{0}")]
    Input(#[from] aoifusion_io::RecordingError),
}
