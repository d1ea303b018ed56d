//! ROS message definitions (the `.msg` text a ROS 1 bag stores per connection and a ROS 2
//! MCAP file stores per schema, `ros2msg` encoding): the root type's fields followed by every
//! type it uses, each after a line of `=` and `MSG: package/Type`. Constants and ROS 2
//! default values are skipped; they are not on the wire.

use std::collections::HashMap;

/// A primitive field type, as on the wire.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Primitive {
    /// `bool`.
    Bool,
    /// `int8` (`byte` in ROS 1).
    Int8,
    /// `uint8`, `char`, ROS 2 `byte`/`octet`.
    UInt8,
    /// `int16`.
    Int16,
    /// `uint16`.
    UInt16,
    /// `int32`.
    Int32,
    /// `uint32`.
    UInt32,
    /// `int64`.
    Int64,
    /// `uint64`.
    UInt64,
    /// `float32`.
    Float32,
    /// `float64`.
    Float64,
    /// `string` (bounded `string<=N` too).
    String,
    /// ROS 1 `time`: uint32 seconds, uint32 nanoseconds.
    Time,
    /// ROS 1 `duration`: int32 seconds, int32 nanoseconds.
    Duration,
}

impl Primitive {
    fn parse(name: &str, ros2: bool) -> Option<Self> {
        let base = name.split("<=").next().unwrap_or(name);
        Some(match base {
            "bool" => Self::Bool,
            "int8" => Self::Int8,
            "byte" if !ros2 => Self::Int8,
            "uint8" | "char" | "byte" | "octet" => Self::UInt8,
            "int16" => Self::Int16,
            "uint16" => Self::UInt16,
            "int32" => Self::Int32,
            "uint32" => Self::UInt32,
            "int64" => Self::Int64,
            "uint64" => Self::UInt64,
            "float32" => Self::Float32,
            "float64" => Self::Float64,
            "string" => Self::String,
            "time" if !ros2 => Self::Time,
            "duration" if !ros2 => Self::Duration,
            _ => return None,
        })
    }

    /// Bytes on the wire (strings: their length prefix).
    pub fn size(self) -> usize {
        match self {
            Self::Bool | Self::Int8 | Self::UInt8 => 1,
            Self::Int16 | Self::UInt16 => 2,
            Self::Int32 | Self::UInt32 | Self::Float32 | Self::String => 4,
            Self::Int64 | Self::UInt64 | Self::Float64 | Self::Time | Self::Duration => 8,
        }
    }
}

/// What a field holds.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum FieldType {
    /// A primitive.
    Primitive(Primitive),
    /// A message type, by its full name `package/Type`.
    Message(String),
}

/// How many values a field holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Arity {
    /// One.
    One,
    /// A fixed-size array `T[N]`.
    Fixed(usize),
    /// A sequence `T[]` or `T[<=N]`: a length prefix, then the elements.
    Sequence,
}

/// One field of a message type.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Field {
    /// Its name.
    pub name: String,
    /// Its type.
    pub ty: FieldType,
    /// Its arity.
    pub arity: Arity,
}

/// A message type with every type it uses, resolved.
#[derive(Debug, Clone, PartialEq)]
pub struct Schema {
    /// The root type's full name, `package/Type`.
    pub root: String,
    /// The fields of each type by full name.
    pub types: HashMap<String, Vec<Field>>,
}

/// A definition that cannot be parsed, with its line (1-based, in the whole text).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("message definition of `{root}`, line {line}: {message}")]
pub struct DefinitionError {
    /// The root type.
    pub root: String,
    /// Line in the definition text.
    pub line: usize,
    /// What is wrong.
    pub message: String,
}

/// `pkg/msg/Type` (ROS 2) and `pkg/Type` (ROS 1) as one name, `pkg/Type`.
pub fn normalize_type_name(name: &str) -> String {
    name.trim().replacen("/msg/", "/", 1)
}

/// The package of a full type name (`geometry_msgs` of `geometry_msgs/Point`).
fn package_of(name: &str) -> &str {
    name.split('/').next().unwrap_or("")
}

/// Parses the definition `text` of type `root`; `ros2` picks the ROS 2 meaning of `byte`
/// and the absence of `time`/`duration` primitives (ROS 2 has `builtin_interfaces/Time`).
pub fn parse_definition(root: &str, text: &str, ros2: bool) -> Result<Schema, DefinitionError> {
    let root = normalize_type_name(root);
    let fail = |line: usize, message: String| DefinitionError {
        root: root.clone(),
        line,
        message,
    };
    let mut sections = vec![Section {
        name: root.clone(),
        fields: Vec::new(),
    }];
    for (k, raw) in text.lines().enumerate() {
        let line = k + 1;
        let trimmed = raw.trim();
        if trimmed.starts_with("===") {
            sections.push(Section {
                name: String::new(),
                fields: Vec::new(),
            });
            continue;
        }
        if let Some(name) = trimmed.strip_prefix("MSG:") {
            let last = sections.last_mut().expect("sections start non-empty");
            last.name = normalize_type_name(name);
            continue;
        }
        let content = trimmed.split('#').next().unwrap_or("").trim();
        if content.is_empty() {
            continue;
        }
        let mut tokens = content.split_whitespace();
        let (Some(ty), Some(rest)) = (tokens.next(), tokens.next()) else {
            return Err(fail(line, format!("`{content}` is not `type name`")));
        };
        if content.contains('=') && !ty.contains('=') {
            continue; // a constant: `int32 FOO=1`, `string S = a`
        }
        let (base, suffix) = match ty.find('[') {
            Some(i) => (&ty[..i], &ty[i..]),
            None => (ty, ""),
        };
        let section = sections.last_mut().expect("sections start non-empty");
        if section.name.is_empty() {
            return Err(fail(
                line,
                "a type section without its `MSG: package/Type` line".into(),
            ));
        }
        section.fields.push(RawField {
            line,
            base: base.to_string(),
            suffix: suffix.to_string(),
            name: rest.to_string(),
        });
    }
    let names: Vec<String> = sections.iter().map(|s| s.name.clone()).collect();
    let mut types = HashMap::new();
    for Section {
        name: owner,
        fields,
    } in &sections
    {
        let mut resolved = Vec::with_capacity(fields.len());
        for RawField {
            line,
            base,
            suffix,
            name,
        } in fields
        {
            let arity = parse_arity(suffix).ok_or_else(|| {
                fail(
                    *line,
                    format!("array suffix `{suffix}` of field `{name}` is not [], [N] or [<=N]"),
                )
            })?;
            let ty = match Primitive::parse(base, ros2) {
                Some(p) => FieldType::Primitive(p),
                None => FieldType::Message(
                    resolve_type(base, owner, &names, ros2).ok_or_else(|| {
                        fail(*line, format!("type `{base}` of field `{name}` is neither a primitive nor defined in the text"))
                    })?,
                ),
            };
            resolved.push(Field {
                name: name.clone(),
                ty,
                arity,
            });
        }
        types.insert(owner.clone(), resolved);
    }
    Ok(Schema { root, types })
}

/// One type's section of the text.
struct Section {
    /// Full type name.
    name: String,
    fields: Vec<RawField>,
}

/// A field line before its type is resolved.
struct RawField {
    line: usize,
    /// The type token without its array suffix.
    base: String,
    suffix: String,
    name: String,
}

fn parse_arity(suffix: &str) -> Option<Arity> {
    if suffix.is_empty() {
        return Some(Arity::One);
    }
    let inner = suffix.strip_prefix('[')?.strip_suffix(']')?;
    if inner.is_empty() || inner.starts_with("<=") {
        return Some(Arity::Sequence);
    }
    inner.parse().ok().map(Arity::Fixed)
}

/// The full name of a type used in `owner`: as written when qualified, else in the owner's
/// package, else `std_msgs/Header` for ROS 1's `Header`, else the one type of that short name.
fn resolve_type(base: &str, owner: &str, names: &[String], ros2: bool) -> Option<String> {
    let base = normalize_type_name(base);
    if base.contains('/') {
        return names.contains(&base).then_some(base);
    }
    let local = format!("{}/{base}", package_of(owner));
    if names.contains(&local) {
        return Some(local);
    }
    if base == "Header" && !ros2 && names.iter().any(|n| n == "std_msgs/Header") {
        return Some("std_msgs/Header".into());
    }
    let mut same = names
        .iter()
        .filter(|n| n.rsplit('/').next() == Some(base.as_str()));
    match (same.next(), same.next()) {
        (Some(one), None) => Some(one.clone()),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const POINT_STAMPED: &str = "# a point\nHeader header\nPoint point\nint32 KIND=3\n\
        ================================================================================\n\
        MSG: std_msgs/Header\nuint32 seq\ntime stamp\nstring frame_id\n\
        ================================================================================\n\
        MSG: geometry_msgs/Point\nfloat64 x\nfloat64 y\nfloat64 z\n";

    #[test]
    fn resolves_header_package_types_and_skips_constants() {
        let s = parse_definition("geometry_msgs/PointStamped", POINT_STAMPED, false).unwrap();
        let root = &s.types["geometry_msgs/PointStamped"];
        assert_eq!(root.len(), 2);
        assert_eq!(root[0].ty, FieldType::Message("std_msgs/Header".into()));
        assert_eq!(root[1].ty, FieldType::Message("geometry_msgs/Point".into()));
        assert_eq!(
            s.types["std_msgs/Header"][1].ty,
            FieldType::Primitive(Primitive::Time)
        );
    }

    #[test]
    fn arrays_and_ros2_defaults() {
        let text = "float64[9] covariance\nint32[] ids\nstring<=8[<=4] names\nint32 x 5\n";
        let s = parse_definition("a/msg/B", text, true).unwrap();
        let f = &s.types["a/B"];
        assert_eq!(f[0].arity, Arity::Fixed(9));
        assert_eq!(f[1].arity, Arity::Sequence);
        assert_eq!(f[2].arity, Arity::Sequence);
        assert_eq!(f[2].ty, FieldType::Primitive(Primitive::String));
        assert_eq!(f[3].name, "x");
    }

    #[test]
    fn an_undefined_type_names_its_line() {
        let e = parse_definition("a/B", "float64 x\nFoo foo\n", false).unwrap_err();
        assert_eq!(e.line, 2);
        assert!(e.message.contains("`Foo`"), "{e}");
    }
}
