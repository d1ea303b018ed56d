//! A decoded message as a tree of values, and the lookups the importer makes on it by a
//! field path such as `header.stamp`, `pose.pose.position` or `ranges[2].distance`.

/// One decoded value.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    /// `bool`.
    Bool(bool),
    /// A signed integer.
    Int(i64),
    /// An unsigned integer.
    UInt(u64),
    /// A float (`float32` widened exactly).
    Float(f64),
    /// A string.
    Str(String),
    /// ROS 1 `time` or `duration`: seconds and nanoseconds.
    Time {
        /// Seconds.
        sec: i64,
        /// Nanoseconds.
        nsec: i64,
    },
    /// An array or sequence.
    Array(Vec<Value>),
    /// A message: its fields in definition order.
    Struct(Vec<(String, Value)>),
}

impl Value {
    /// The field `name` of a message.
    pub fn field(&self, name: &str) -> Option<&Value> {
        match self {
            Value::Struct(fields) => fields.iter().find(|(n, _)| n == name).map(|(_, v)| v),
            _ => None,
        }
    }

    /// The value at `path`: field names joined by `.`, each optionally indexed `name[i]`.
    pub fn get(&self, path: &str) -> Result<&Value, String> {
        let mut v = self;
        for segment in path.split('.') {
            let (name, index) = split_index(segment)?;
            v = v
                .field(name)
                .ok_or_else(|| format!("no field `{name}` (has {})", v.field_names()))?;
            if let Some(i) = index {
                let Value::Array(items) = v else {
                    return Err(format!("`{name}` is not an array"));
                };
                v = items.get(i).ok_or_else(|| {
                    format!("`{name}` has {} elements, not {}", items.len(), i + 1)
                })?;
            }
        }
        Ok(v)
    }

    fn field_names(&self) -> String {
        match self {
            Value::Struct(fields) if !fields.is_empty() => fields
                .iter()
                .map(|(n, _)| format!("`{n}`"))
                .collect::<Vec<_>>()
                .join(", "),
            _ => "no fields".into(),
        }
    }

    /// A number as f64.
    pub fn as_f64(&self) -> Option<f64> {
        match *self {
            Value::Float(x) => Some(x),
            Value::Int(i) => Some(i as f64),
            Value::UInt(u) => Some(u as f64),
            _ => None,
        }
    }

    /// A non-negative integer that fits u32, or a string of one (`"3"`, as drivers that put
    /// the anchor in a frame id write it).
    pub fn as_id(&self) -> Option<u32> {
        match self {
            Value::Int(i) => u32::try_from(*i).ok(),
            Value::UInt(u) => u32::try_from(*u).ok(),
            Value::Str(s) => s.trim().parse().ok(),
            _ => None,
        }
    }

    /// A time in nanoseconds: a ROS 1 `time`, a `builtin_interfaces/Time` (`sec`, `nanosec`),
    /// or a number of seconds.
    pub fn as_time_ns(&self) -> Option<i128> {
        const NS: i128 = 1_000_000_000;
        match self {
            Value::Time { sec, nsec } => Some(*sec as i128 * NS + *nsec as i128),
            Value::Struct(_) => {
                let sec = self.field("sec").or(self.field("secs"))?;
                let nsec = self
                    .field("nanosec")
                    .or(self.field("nsec"))
                    .or(self.field("nsecs"))?;
                Some(int_of(sec)? * NS + int_of(nsec)?)
            }
            Value::Float(s) if s.is_finite() => Some((s * 1e9).round() as i128),
            Value::Int(s) => Some(*s as i128 * NS),
            Value::UInt(s) => Some(*s as i128 * NS),
            _ => None,
        }
    }

    /// The `x`, `y`, `z` fields of a vector or point.
    pub fn as_xyz(&self) -> Option<[f64; 3]> {
        Some([
            self.field("x")?.as_f64()?,
            self.field("y")?.as_f64()?,
            self.field("z")?.as_f64()?,
        ])
    }

    /// The `x`, `y`, `z`, `w` fields of a quaternion.
    pub fn as_xyzw(&self) -> Option<[f64; 4]> {
        let [x, y, z] = self.as_xyz()?;
        Some([x, y, z, self.field("w")?.as_f64()?])
    }
}

fn int_of(v: &Value) -> Option<i128> {
    match *v {
        Value::Int(i) => Some(i as i128),
        Value::UInt(u) => Some(u as i128),
        _ => None,
    }
}

/// `name[3]` as (`name`, Some(3)), `name` as (`name`, None).
fn split_index(segment: &str) -> Result<(&str, Option<usize>), String> {
    let Some(open) = segment.find('[') else {
        return Ok((segment, None));
    };
    let index = segment[open + 1..]
        .strip_suffix(']')
        .and_then(|i| i.parse().ok())
        .ok_or_else(|| format!("`{segment}` is not `name[index]`"))?;
    Ok((&segment[..open], Some(index)))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Value {
        Value::Struct(vec![
            (
                "header".into(),
                Value::Struct(vec![(
                    "stamp".into(),
                    Value::Struct(vec![
                        ("sec".into(), Value::Int(12)),
                        ("nanosec".into(), Value::UInt(5)),
                    ]),
                )]),
            ),
            (
                "ranges".into(),
                Value::Array(vec![
                    Value::Struct(vec![("d".into(), Value::Float(1.5))]),
                    Value::Struct(vec![("d".into(), Value::Float(2.5))]),
                ]),
            ),
        ])
    }

    #[test]
    fn paths_times_and_errors() {
        let v = sample();
        assert_eq!(
            v.get("header.stamp").unwrap().as_time_ns(),
            Some(12_000_000_005)
        );
        assert_eq!(v.get("ranges[1].d").unwrap().as_f64(), Some(2.5));
        assert!(v.get("ranges[2].d").unwrap_err().contains("2 elements"));
        assert!(v.get("header.stomp").unwrap_err().contains("`stamp`"));
        assert_eq!(Value::Str(" 7".into()).as_id(), Some(7));
        assert_eq!(Value::Int(-1).as_id(), None);
    }
}
