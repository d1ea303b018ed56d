//! The two wire formats, driven by a [`Schema`] at run time: ROS 1 serialization (little
//! endian, packed, `u32` length before strings and sequences) and ROS 2's CDR (XCDR1: a
//! 4-byte encapsulation header, then each primitive aligned to its size counted from the end
//! of that header, strings with a terminating NUL counted in their length). Encoding is the
//! inverse, used to write the tests' files; a field missing from the value is written as
//! zero / empty.

use crate::msgdef::{Arity, Field, FieldType, Primitive, Schema};
use crate::value::Value;

/// A wire format.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Encoding {
    /// ROS 1 serialization (bags).
    Ros1,
    /// CDR, as ROS 2 writes it (MCAP `cdr` message encoding).
    Cdr,
}

/// A message that does not decode (or a value that does not encode): the field path and
/// what went wrong.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("field `{field}`: {message}")]
pub struct WireError {
    /// Path of the field, e.g. `header.frame_id` or `ranges[3].distance`.
    pub field: String,
    /// What is wrong.
    pub message: String,
}

/// The CDR encapsulation header of little-endian XCDR1, the one ROS 2 writes.
const CDR_LE_HEADER: [u8; 4] = [0, 1, 0, 0];
/// Largest sequence length accepted before the bytes are checked (a corrupt length must not
/// allocate gigabytes).
const MAX_SEQUENCE: usize = 1 << 28;

/// Decodes one message of type `schema.root`.
pub fn decode(schema: &Schema, bytes: &[u8], encoding: Encoding) -> Result<Value, WireError> {
    let mut r = Reader {
        data: bytes,
        pos: 0,
        origin: 0,
        big_endian: false,
        encoding,
    };
    if encoding == Encoding::Cdr {
        r.big_endian = match bytes.get(..2) {
            Some([0, 1]) => false,
            Some([0, 0]) => true,
            Some(kind) => {
                return Err(err(
                    "",
                    format!("CDR encapsulation {kind:02x?} is not plain CDR (XCDR1); only that is supported"),
                ))
            }
            None => return Err(err("", "message shorter than its CDR header".into())),
        };
        r.pos = 4;
        r.origin = 4;
    }
    let v = r.message(schema, &schema.root, "")?;
    if r.pos != bytes.len() {
        return Err(err(
            "",
            format!(
                "{} bytes left after the message ({} used)",
                bytes.len() - r.pos,
                r.pos
            ),
        ));
    }
    Ok(v)
}

/// Encodes `value` as a message of type `schema.root`.
pub fn encode(schema: &Schema, value: &Value, encoding: Encoding) -> Result<Vec<u8>, WireError> {
    let mut w = Writer {
        out: Vec::new(),
        origin: 0,
        encoding,
    };
    if encoding == Encoding::Cdr {
        w.out.extend_from_slice(&CDR_LE_HEADER);
        w.origin = 4;
    }
    w.message(schema, &schema.root, Some(value), "")?;
    Ok(w.out)
}

fn err(field: &str, message: String) -> WireError {
    WireError {
        field: field.to_string(),
        message,
    }
}

fn join(path: &str, name: &str) -> String {
    if path.is_empty() {
        name.to_string()
    } else {
        format!("{path}.{name}")
    }
}

fn fields_of<'s>(schema: &'s Schema, ty: &str, path: &str) -> Result<&'s [Field], WireError> {
    schema
        .types
        .get(ty)
        .map(Vec::as_slice)
        .ok_or_else(|| err(path, format!("type `{ty}` is not in the definition")))
}

struct Reader<'a> {
    data: &'a [u8],
    pos: usize,
    origin: usize,
    big_endian: bool,
    encoding: Encoding,
}

impl Reader<'_> {
    fn message(&mut self, schema: &Schema, ty: &str, path: &str) -> Result<Value, WireError> {
        let fields = fields_of(schema, ty, path)?;
        let mut out = Vec::with_capacity(fields.len());
        for f in fields {
            let p = join(path, &f.name);
            let v = match f.arity {
                Arity::One => self.one(schema, &f.ty, &p)?,
                Arity::Fixed(n) => self.many(schema, &f.ty, n, &p)?,
                Arity::Sequence => {
                    let n = self.u32(&p)? as usize;
                    if n > MAX_SEQUENCE || n > self.data.len() - self.pos.min(self.data.len()) {
                        return Err(err(&p, format!("sequence length {n} exceeds the message")));
                    }
                    self.many(schema, &f.ty, n, &p)?
                }
            };
            out.push((f.name.clone(), v));
        }
        Ok(Value::Struct(out))
    }

    fn many(
        &mut self,
        schema: &Schema,
        ty: &FieldType,
        n: usize,
        path: &str,
    ) -> Result<Value, WireError> {
        (0..n)
            .map(|i| self.one(schema, ty, &format!("{path}[{i}]")))
            .collect::<Result<_, _>>()
            .map(Value::Array)
    }

    fn one(&mut self, schema: &Schema, ty: &FieldType, path: &str) -> Result<Value, WireError> {
        match ty {
            FieldType::Message(name) => self.message(schema, name, path),
            FieldType::Primitive(p) => self.primitive(*p, path),
        }
    }

    fn take(&mut self, n: usize, align: usize, path: &str) -> Result<&[u8], WireError> {
        if self.encoding == Encoding::Cdr && align > 1 {
            let misalign = (self.pos - self.origin) % align;
            if misalign != 0 {
                self.pos += align - misalign;
            }
        }
        let end = self.pos + n;
        if end > self.data.len() {
            return Err(err(
                path,
                format!(
                    "message ends early (needs {n} bytes at offset {} of {})",
                    self.pos,
                    self.data.len()
                ),
            ));
        }
        let bytes = &self.data[self.pos..end];
        self.pos = end;
        Ok(bytes)
    }

    fn fixed<const N: usize>(&mut self, path: &str) -> Result<[u8; N], WireError> {
        let mut b: [u8; N] = self
            .take(N, N, path)?
            .try_into()
            .expect("take returns N bytes");
        if self.big_endian {
            b.reverse();
        }
        Ok(b)
    }

    fn u32(&mut self, path: &str) -> Result<u32, WireError> {
        self.fixed::<4>(path).map(u32::from_le_bytes)
    }

    fn primitive(&mut self, p: Primitive, path: &str) -> Result<Value, WireError> {
        Ok(match p {
            Primitive::Bool => Value::Bool(self.fixed::<1>(path)?[0] != 0),
            Primitive::Int8 => Value::Int(i8::from_le_bytes(self.fixed(path)?) as i64),
            Primitive::UInt8 => Value::UInt(self.fixed::<1>(path)?[0] as u64),
            Primitive::Int16 => Value::Int(i16::from_le_bytes(self.fixed(path)?) as i64),
            Primitive::UInt16 => Value::UInt(u16::from_le_bytes(self.fixed(path)?) as u64),
            Primitive::Int32 => Value::Int(i32::from_le_bytes(self.fixed(path)?) as i64),
            Primitive::UInt32 => Value::UInt(self.u32(path)? as u64),
            Primitive::Int64 => Value::Int(i64::from_le_bytes(self.fixed(path)?)),
            Primitive::UInt64 => Value::UInt(u64::from_le_bytes(self.fixed(path)?)),
            Primitive::Float32 => Value::Float(f32::from_le_bytes(self.fixed(path)?) as f64),
            Primitive::Float64 => Value::Float(f64::from_le_bytes(self.fixed(path)?)),
            Primitive::Time => Value::Time {
                sec: self.u32(path)? as i64,
                nsec: self.u32(path)? as i64,
            },
            Primitive::Duration => Value::Time {
                sec: i32::from_le_bytes(self.fixed(path)?) as i64,
                nsec: i32::from_le_bytes(self.fixed(path)?) as i64,
            },
            Primitive::String => {
                let n = self.u32(path)? as usize;
                let cdr = self.encoding == Encoding::Cdr;
                let mut bytes = self.take(n, 1, path)?;
                if cdr {
                    bytes = bytes.strip_suffix(&[0]).unwrap_or(bytes);
                }
                Value::Str(
                    String::from_utf8(bytes.to_vec())
                        .map_err(|_| err(path, "string is not UTF-8".into()))?,
                )
            }
        })
    }
}

struct Writer {
    out: Vec<u8>,
    origin: usize,
    encoding: Encoding,
}

impl Writer {
    fn message(
        &mut self,
        schema: &Schema,
        ty: &str,
        value: Option<&Value>,
        path: &str,
    ) -> Result<(), WireError> {
        if let Some(v) = value {
            if !matches!(v, Value::Struct(_)) {
                return Err(err(path, format!("expected a `{ty}` message, got {v:?}")));
            }
        }
        for f in fields_of(schema, ty, path)? {
            let p = join(path, &f.name);
            let v = value.and_then(|v| v.field(&f.name));
            let items = match v {
                Some(Value::Array(items)) => Some(items.as_slice()),
                Some(other) if f.arity != Arity::One => {
                    return Err(err(&p, format!("expected an array, got {other:?}")))
                }
                _ => None,
            };
            match f.arity {
                Arity::One => self.one(schema, &f.ty, v, &p)?,
                Arity::Fixed(n) => {
                    if items.is_some_and(|i| i.len() != n) {
                        return Err(err(&p, format!("expected {n} elements")));
                    }
                    for i in 0..n {
                        self.one(schema, &f.ty, items.map(|it| &it[i]), &format!("{p}[{i}]"))?;
                    }
                }
                Arity::Sequence => {
                    let items = items.unwrap_or(&[]);
                    self.put(&(items.len() as u32).to_le_bytes());
                    for (i, item) in items.iter().enumerate() {
                        self.one(schema, &f.ty, Some(item), &format!("{p}[{i}]"))?;
                    }
                }
            }
        }
        Ok(())
    }

    fn one(
        &mut self,
        schema: &Schema,
        ty: &FieldType,
        v: Option<&Value>,
        path: &str,
    ) -> Result<(), WireError> {
        match ty {
            FieldType::Message(name) => self.message(schema, name, v, path),
            FieldType::Primitive(p) => self.primitive(*p, v, path),
        }
    }

    fn put(&mut self, bytes: &[u8]) {
        if self.encoding == Encoding::Cdr && bytes.len() > 1 {
            while !(self.out.len() - self.origin).is_multiple_of(bytes.len()) {
                self.out.push(0);
            }
        }
        self.out.extend_from_slice(bytes);
    }

    fn primitive(&mut self, p: Primitive, v: Option<&Value>, path: &str) -> Result<(), WireError> {
        let bad = || err(path, format!("{v:?} is not a {p:?}"));
        let num = || v.map_or(Some(0.0), Value::as_f64).ok_or_else(bad);
        let int = || match v {
            None => Ok(0i128),
            Some(Value::Int(i)) => Ok(*i as i128),
            Some(Value::UInt(u)) => Ok(*u as i128),
            Some(Value::Bool(b)) => Ok(*b as i128),
            _ => Err(bad()),
        };
        match p {
            Primitive::Bool | Primitive::UInt8 => self.put(&[int()? as u8]),
            Primitive::Int8 => self.put(&(int()? as i8).to_le_bytes()),
            Primitive::Int16 => self.put(&(int()? as i16).to_le_bytes()),
            Primitive::UInt16 => self.put(&(int()? as u16).to_le_bytes()),
            Primitive::Int32 => self.put(&(int()? as i32).to_le_bytes()),
            Primitive::UInt32 => self.put(&(int()? as u32).to_le_bytes()),
            Primitive::Int64 => self.put(&(int()? as i64).to_le_bytes()),
            Primitive::UInt64 => self.put(&(int()? as u64).to_le_bytes()),
            Primitive::Float32 => self.put(&(num()? as f32).to_le_bytes()),
            Primitive::Float64 => self.put(&num()?.to_le_bytes()),
            Primitive::Time | Primitive::Duration => {
                let (sec, nsec) = match v {
                    None => (0, 0),
                    Some(Value::Time { sec, nsec }) => (*sec, *nsec),
                    _ => return Err(bad()),
                };
                self.put(&(sec as u32).to_le_bytes());
                self.put(&(nsec as u32).to_le_bytes());
            }
            Primitive::String => {
                let s = match v {
                    None => "",
                    Some(Value::Str(s)) => s.as_str(),
                    _ => return Err(bad()),
                };
                let nul = usize::from(self.encoding == Encoding::Cdr);
                self.put(&((s.len() + nul) as u32).to_le_bytes());
                self.out.extend_from_slice(s.as_bytes());
                if nul == 1 {
                    self.out.push(0);
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msgdef::parse_definition;

    const MIXED: &str = "uint8 flag\nfloat64 x\nstring name\nint16[] small\nfloat32[2] pair\n";

    fn mixed_value() -> Value {
        Value::Struct(vec![
            ("flag".into(), Value::UInt(1)),
            ("x".into(), Value::Float(-2.25)),
            ("name".into(), Value::Str("a1".into())),
            (
                "small".into(),
                Value::Array(vec![Value::Int(-3), Value::Int(4)]),
            ),
            (
                "pair".into(),
                Value::Array(vec![Value::Float(0.5), Value::Float(1.5)]),
            ),
        ])
    }

    #[test]
    fn cdr_aligns_after_its_header_and_counts_the_nul() {
        let s = parse_definition("t/M", MIXED, true).unwrap();
        let bytes = encode(&s, &mixed_value(), Encoding::Cdr).unwrap();
        // header 4 | flag 1 + pad 7 | x 8 | len 4 "a1\0" 3 + pad 1 | len 4 | 2 x i16 | pair 2 x f32
        assert_eq!(bytes.len(), 4 + 8 + 8 + 8 + 4 + 4 + 8);
        assert_eq!(&bytes[20..24], &3u32.to_le_bytes());
        assert_eq!(decode(&s, &bytes, Encoding::Cdr).unwrap(), mixed_value());
    }

    #[test]
    fn ros1_is_packed_and_round_trips() {
        let s = parse_definition("t/M", MIXED, false).unwrap();
        let bytes = encode(&s, &mixed_value(), Encoding::Ros1).unwrap();
        assert_eq!(bytes.len(), 1 + 8 + 4 + 2 + 4 + 4 + 8);
        assert_eq!(decode(&s, &bytes, Encoding::Ros1).unwrap(), mixed_value());
    }

    #[test]
    fn a_short_message_names_the_field() {
        let s = parse_definition("t/M", MIXED, false).unwrap();
        let bytes = encode(&s, &mixed_value(), Encoding::Ros1).unwrap();
        let e = decode(&s, &bytes[..bytes.len() - 2], Encoding::Ros1).unwrap_err();
        assert_eq!(e.field, "pair[1]");
        let e = decode(&s, &bytes[..3], Encoding::Ros1).unwrap_err();
        assert_eq!(e.field, "x");
    }
}
