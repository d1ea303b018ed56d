//! A ROS log opened for reading: a ROS 1 bag or an MCAP file, as its topics (name, message
//! type, count, how to decode) and a pass over its messages in file order.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use rosbag::{ChunkRecord, IndexRecord, MessageRecord, RosBag};

use crate::msgdef::{normalize_type_name, parse_definition, Schema};
use crate::wire::{decode, Encoding};
use crate::{RosError, Value};

/// The container format.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LogFormat {
    /// ROS 1 bag (format 2.0).
    Bag,
    /// MCAP (ROS 2 with CDR messages, or ROS 1 messages).
    Mcap,
}

/// One topic of a log.
#[derive(Debug, Clone)]
pub struct Topic {
    /// Topic name.
    pub name: String,
    /// Message type as the log names it (`sensor_msgs/Imu`, `sensor_msgs/msg/Imu`).
    pub type_name: String,
    /// Number of messages.
    pub count: usize,
    /// How its messages decode, or why they cannot.
    decoder: Result<(Schema, Encoding), String>,
}

impl Topic {
    /// The type as `package/Type`, the same for ROS 1 and ROS 2.
    pub fn normalized_type(&self) -> String {
        normalize_type_name(&self.type_name)
    }

    /// Why its messages cannot be decoded, if they cannot.
    pub fn decoder_problem(&self) -> Option<&str> {
        self.decoder.as_ref().err().map(String::as_str)
    }

    /// Decodes one message of this topic (`index`: 1-based, for the error).
    pub fn decode(&self, index: usize, bytes: &[u8]) -> Result<Value, RosError> {
        let (schema, encoding) = self.decoder.as_ref().map_err(|why| RosError::Undecodable {
            topic: self.name.clone(),
            why: why.clone(),
        })?;
        decode(schema, bytes, *encoding).map_err(|e| RosError::Decode {
            topic: self.name.clone(),
            index,
            field: e.field,
            message: e.message,
        })
    }
}

/// One message: its topic (index into [`RosLog::topics`]), its log (receive) time, its bytes.
pub struct RawMessage<'a> {
    /// Index of its topic.
    pub topic: usize,
    /// Time the recorder logged it, ns since the Unix epoch.
    pub log_time_ns: u64,
    /// The serialized message.
    pub data: &'a [u8],
}

enum Container {
    Bag {
        bag: RosBag,
        topic_of_connection: HashMap<u32, usize>,
    },
    Mcap {
        bytes: Vec<u8>,
        topic_of_channel: HashMap<u16, usize>,
    },
}

/// An opened log.
pub struct RosLog {
    /// The file.
    pub path: PathBuf,
    /// Its format.
    pub format: LogFormat,
    /// Its topics, in order of first appearance.
    pub topics: Vec<Topic>,
    container: Container,
}

impl RosLog {
    /// Opens `path` as `format`, reading every record once to list the topics and count
    /// their messages (in the same pass).
    pub fn open(path: &Path, format: LogFormat) -> Result<Self, RosError> {
        match format {
            LogFormat::Bag => open_bag(path),
            LogFormat::Mcap => open_mcap(path),
        }
    }

    /// The index of topic `name`.
    pub fn topic_index(&self, name: &str) -> Option<usize> {
        self.topics.iter().position(|t| t.name == name)
    }

    /// Calls `f` on every message in file order.
    pub fn for_each(
        &self,
        mut f: impl FnMut(RawMessage<'_>) -> Result<(), RosError>,
    ) -> Result<(), RosError> {
        let corrupt = |e: String| RosError::Format {
            path: self.path.clone(),
            message: e,
        };
        match &self.container {
            Container::Bag {
                bag,
                topic_of_connection,
            } => {
                for record in bag.chunk_records() {
                    let ChunkRecord::Chunk(chunk) = record.map_err(|e| corrupt(e.to_string()))?
                    else {
                        continue;
                    };
                    for msg in chunk.messages() {
                        let MessageRecord::MessageData(m) =
                            msg.map_err(|e| corrupt(e.to_string()))?
                        else {
                            continue;
                        };
                        let topic = *topic_of_connection.get(&m.conn_id).ok_or_else(|| {
                            corrupt(format!(
                                "a message of connection {} that the bag never defines",
                                m.conn_id
                            ))
                        })?;
                        f(RawMessage {
                            topic,
                            log_time_ns: m.time,
                            data: m.data,
                        })?;
                    }
                }
            }
            Container::Mcap {
                bytes,
                topic_of_channel,
            } => {
                for m in mcap::MessageStream::new(bytes).map_err(|e| corrupt(e.to_string()))? {
                    let m = m.map_err(|e| corrupt(e.to_string()))?;
                    let topic = *topic_of_channel.get(&m.channel.id).ok_or_else(|| {
                        corrupt(format!("channel {} missing from the listing", m.channel.id))
                    })?;
                    f(RawMessage {
                        topic,
                        log_time_ns: m.log_time,
                        data: &m.data,
                    })?;
                }
            }
        }
        Ok(())
    }
}

/// Adds a topic, or checks that a second connection / channel of it has the same type.
fn add_topic(
    topics: &mut Vec<Topic>,
    path: &Path,
    name: &str,
    type_name: &str,
    decoder: impl FnOnce() -> Result<(Schema, Encoding), String>,
) -> Result<usize, RosError> {
    if let Some(i) = topics.iter().position(|t| t.name == name) {
        if normalize_type_name(&topics[i].type_name) != normalize_type_name(type_name) {
            return Err(RosError::Format {
                path: path.to_path_buf(),
                message: format!(
                    "topic `{name}` carries two message types, `{}` and `{type_name}`",
                    topics[i].type_name
                ),
            });
        }
        return Ok(i);
    }
    topics.push(Topic {
        name: name.to_string(),
        type_name: type_name.to_string(),
        count: 0,
        decoder: decoder(),
    });
    Ok(topics.len() - 1)
}

/// The bag header's `index_pos` field: where the index section starts.
fn bag_index_pos(header: &[u8]) -> Option<u64> {
    const MAGIC: &[u8] = b"#ROSBAG V2.0\n";
    let rest = header.strip_prefix(MAGIC)?;
    let len = u32::from_le_bytes(rest.get(..4)?.try_into().ok()?) as usize;
    let mut fields = rest.get(4..4 + len)?;
    while fields.len() >= 4 {
        let n = u32::from_le_bytes(fields[..4].try_into().ok()?) as usize;
        let field = fields.get(4..4 + n)?;
        if let Some(value) = field.strip_prefix(b"index_pos=") {
            return Some(u64::from_le_bytes(value.try_into().ok()?));
        }
        fields = &fields[4 + n..];
    }
    None
}

/// Checks what the bag reader takes on trust: that the file is a bag and holds its index
/// section (a recording cut short has none; `rosbag reindex` writes it).
fn check_bag_file(path: &Path) -> Result<(), RosError> {
    let fail = |message: String| RosError::Format {
        path: path.to_path_buf(),
        message,
    };
    let mut head = Vec::new();
    let file = std::fs::File::open(path).map_err(|e| fail(format!("cannot open: {e}")))?;
    let size = file
        .metadata()
        .map_err(|e| fail(format!("cannot read: {e}")))?
        .len();
    std::io::Read::read_to_end(&mut std::io::Read::take(file, 8192), &mut head)
        .map_err(|e| fail(format!("cannot read: {e}")))?;
    let index_pos = bag_index_pos(&head)
        .ok_or_else(|| fail("not a ROS 1 bag (format 2.0): no bag header".into()))?;
    if index_pos == 0 || index_pos > size {
        return Err(fail(format!(
            "the bag has no index section (it would start at byte {index_pos} of {size}): a recording that was cut short; `rosbag reindex` repairs it"
        )));
    }
    Ok(())
}

/// Lists a bag connection's topic (once per connection id).
fn add_connection(
    topics: &mut Vec<Topic>,
    topic_of_connection: &mut HashMap<u32, usize>,
    path: &Path,
    c: &rosbag::record_types::Connection<'_>,
) -> Result<(), RosError> {
    if topic_of_connection.contains_key(&c.id) {
        return Ok(());
    }
    let i = add_topic(topics, path, c.topic, c.tp, || {
        parse_definition(c.tp, c.message_definition, false)
            .map(|s| (s, Encoding::Ros1))
            .map_err(|e| e.to_string())
    })?;
    topic_of_connection.insert(c.id, i);
    Ok(())
}

fn open_bag(path: &Path) -> Result<RosLog, RosError> {
    check_bag_file(path)?;
    let bag = RosBag::new(path).map_err(|e| RosError::Format {
        path: path.to_path_buf(),
        message: format!("not a ROS 1 bag (format 2.0): {e}"),
    })?;
    let mut topics = Vec::new();
    let mut topic_of_connection = HashMap::new();
    let corrupt = |message: String| RosError::Format {
        path: path.to_path_buf(),
        message,
    };
    // Connections are in the index section, and repeated in the chunks before their first
    // message (a bag whose recording was cut has them only there).
    for record in bag.index_records() {
        if let IndexRecord::Connection(c) = record.map_err(|e| corrupt(e.to_string()))? {
            add_connection(&mut topics, &mut topic_of_connection, path, &c)?;
        }
    }
    for record in bag.chunk_records() {
        let ChunkRecord::Chunk(chunk) = record.map_err(|e| corrupt(e.to_string()))? else {
            continue;
        };
        for msg in chunk.messages() {
            match msg.map_err(|e| corrupt(e.to_string()))? {
                MessageRecord::Connection(c) => {
                    add_connection(&mut topics, &mut topic_of_connection, path, &c)?
                }
                MessageRecord::MessageData(m) => {
                    let topic = *topic_of_connection.get(&m.conn_id).ok_or_else(|| {
                        corrupt(format!(
                            "a message of connection {} that the bag never defines",
                            m.conn_id
                        ))
                    })?;
                    topics[topic].count += 1;
                }
            }
        }
    }
    Ok(RosLog {
        path: path.to_path_buf(),
        format: LogFormat::Bag,
        topics,
        container: Container::Bag {
            bag,
            topic_of_connection,
        },
    })
}

/// The decoder of an MCAP channel: ROS 2 `.msg` text with CDR messages, or ROS 1 `.msg`
/// text with ROS 1 messages.
fn mcap_decoder(channel: &mcap::Channel<'_>) -> Result<(Schema, Encoding), String> {
    let schema = channel.schema.as_ref().ok_or("the channel has no schema")?;
    let text = std::str::from_utf8(&schema.data).map_err(|_| "its schema is not UTF-8 text")?;
    let (ros2, encoding) = match (schema.encoding.as_str(), channel.message_encoding.as_str()) {
        ("ros2msg", "cdr") => (true, Encoding::Cdr),
        ("ros1msg", "ros1") => (false, Encoding::Ros1),
        (s, m) => {
            return Err(format!(
                "schema encoding `{s}` with message encoding `{m}` (supported: ros2msg with cdr, ros1msg with ros1)"
            ))
        }
    };
    parse_definition(&schema.name, text, ros2)
        .map(|s| (s, encoding))
        .map_err(|e| e.to_string())
}

fn open_mcap(path: &Path) -> Result<RosLog, RosError> {
    let bytes = std::fs::read(path).map_err(|e| RosError::Format {
        path: path.to_path_buf(),
        message: format!("cannot open: {e}"),
    })?;
    let corrupt = |e: mcap::McapError| RosError::Format {
        path: path.to_path_buf(),
        message: format!("not a readable MCAP file: {e}"),
    };
    let mut topics = Vec::new();
    let mut topic_of_channel = HashMap::new();
    let add = |topics: &mut Vec<Topic>, c: &mcap::Channel<'_>| -> Result<usize, RosError> {
        let type_name = c.schema.as_ref().map_or("", |s| s.name.as_str());
        add_topic(topics, path, &c.topic, type_name, || mcap_decoder(c))
    };
    for m in mcap::MessageStream::new(&bytes).map_err(corrupt)? {
        let m = m.map_err(corrupt)?;
        let topic = match topic_of_channel.get(&m.channel.id) {
            Some(&i) => i,
            None => {
                let i = add(&mut topics, &m.channel)?;
                topic_of_channel.insert(m.channel.id, i);
                i
            }
        };
        topics[topic].count += 1;
    }
    // channels without a message are only in the summary section, when the file has one
    if let Ok(Some(summary)) = mcap::Summary::read(&bytes) {
        let mut silent: Vec<_> = summary
            .channels
            .values()
            .filter(|c| !topic_of_channel.contains_key(&c.id))
            .collect();
        silent.sort_by_key(|c| c.id);
        for c in silent {
            add(&mut topics, c)?;
        }
    }
    Ok(RosLog {
        path: path.to_path_buf(),
        format: LogFormat::Mcap,
        topics,
        container: Container::Mcap {
            bytes,
            topic_of_channel,
        },
    })
}
