//! A recorded message flattened to its primitive fields in order, from its
//! serde form: what the MCAP export encodes (schema and CDR) and what
//! `sea replay` compares field by field. An array is its field repeated; the
//! fixed text type is one string.

use std::fmt::Write as _;

use serde::ser::{self, Serialize, SerializeStruct, SerializeTuple, SerializeTupleStruct};

use crate::record::Frame;

/// One primitive of a message, in field order.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    /// A byte.
    U8(u8),
    /// An unsigned 32-bit integer.
    U32(u32),
    /// An unsigned 64-bit integer.
    U64(u64),
    /// A float.
    F64(f64),
    /// Text.
    Str(String),
}

impl std::fmt::Display for Value {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Value::U8(v) => write!(f, "{v}"),
            Value::U32(v) => write!(f, "{v}"),
            Value::U64(v) => write!(f, "{v}"),
            Value::F64(v) => write!(f, "{v:e}"),
            Value::Str(v) => write!(f, "{v:?}"),
        }
    }
}

impl Value {
    /// Its ROS 2 message type.
    pub fn ros_type(&self) -> &'static str {
        match self {
            Value::U8(_) => "uint8",
            Value::U32(_) => "uint32",
            Value::U64(_) => "uint64",
            Value::F64(_) => "float64",
            Value::Str(_) => "string",
        }
    }
}

/// A message flattened to `(field, value)` in order; an array is its field repeated.
#[derive(Debug, Default)]
pub struct Fields {
    /// The message type (`StateMsg`, ...).
    pub type_name: String,
    field: &'static str,
    /// `(field, value)` in order.
    pub values: Vec<(&'static str, Value)>,
    /// Inside the fixed text type: its bytes.
    text: Option<Vec<u8>>,
}

/// A message shape the MCAP export cannot express.
#[derive(Debug, thiserror::Error)]
#[error("message fields: {0}")]
pub struct Unsupported(String);

impl ser::Error for Unsupported {
    fn custom<T: std::fmt::Display>(msg: T) -> Self {
        Unsupported(msg.to_string())
    }
}

impl Fields {
    fn push(&mut self, v: Value) {
        match (&mut self.text, v) {
            (Some(bytes), Value::U8(b)) => bytes.push(b),
            (_, v) => self.values.push((self.field, v)),
        }
    }

    /// The `ros2msg` definition: one line per field, arrays as `type[N]`.
    pub fn schema(&self) -> String {
        let mut s = String::new();
        let mut i = 0;
        while i < self.values.len() {
            let (name, v) = &self.values[i];
            let n = self.values[i..].iter().take_while(|(m, w)| m == name && w.ros_type() == v.ros_type()).count();
            let _ = if n > 1 {
                writeln!(s, "{}[{n}] {name}", v.ros_type())
            } else {
                writeln!(s, "{} {name}", v.ros_type())
            };
            i += n;
        }
        s
    }

    /// CDR, little endian: the encapsulation header, then each value at its natural alignment.
    pub fn cdr(&self, out: &mut Vec<u8>) {
        out.clear();
        out.extend_from_slice(&[0x00, 0x01, 0x00, 0x00]);
        let align = |out: &mut Vec<u8>, a: usize| {
            while !(out.len() - 4).is_multiple_of(a) {
                out.push(0);
            }
        };
        for (_, v) in &self.values {
            match v {
                Value::U8(b) => out.push(*b),
                Value::U32(x) => {
                    align(out, 4);
                    out.extend_from_slice(&x.to_le_bytes());
                }
                Value::U64(x) => {
                    align(out, 8);
                    out.extend_from_slice(&x.to_le_bytes());
                }
                Value::F64(x) => {
                    align(out, 8);
                    out.extend_from_slice(&x.to_le_bytes());
                }
                Value::Str(s) => {
                    align(out, 4);
                    out.extend_from_slice(&(s.len() as u32 + 1).to_le_bytes());
                    out.extend_from_slice(s.as_bytes());
                    out.push(0);
                }
            }
        }
    }

    /// The message's `t_ns`, if it has one.
    pub fn t_ns(&self) -> Option<u64> {
        self.values.iter().find_map(|(n, v)| match (n, v) {
            (&"t_ns", Value::U64(t)) => Some(*t),
            _ => None,
        })
    }
}

/// Flatten `frame`'s message.
pub fn flatten(frame: &Frame) -> Result<Fields, Unsupported> {
    let mut f = Fields::default();
    frame.serialize(&mut f)?;
    Ok(f)
}

type Res = Result<(), Unsupported>;

macro_rules! unsupported {
    ($($name:ident($($t:ty),*)),* $(,)?) => {
        $(fn $name(self, $(_: $t),*) -> Res { Err(Unsupported(format!("{} in a message", stringify!($name)))) })*
    };
}

impl ser::Serializer for &mut Fields {
    type Ok = ();
    type Error = Unsupported;
    type SerializeSeq = ser::Impossible<(), Unsupported>;
    type SerializeTuple = Self;
    type SerializeTupleStruct = Self;
    type SerializeTupleVariant = ser::Impossible<(), Unsupported>;
    type SerializeMap = ser::Impossible<(), Unsupported>;
    type SerializeStruct = Self;
    type SerializeStructVariant = ser::Impossible<(), Unsupported>;

    fn serialize_u8(self, v: u8) -> Res {
        self.push(Value::U8(v));
        Ok(())
    }
    fn serialize_u32(self, v: u32) -> Res {
        self.push(Value::U32(v));
        Ok(())
    }
    fn serialize_u64(self, v: u64) -> Res {
        self.push(Value::U64(v));
        Ok(())
    }
    fn serialize_f64(self, v: f64) -> Res {
        self.push(Value::F64(v));
        Ok(())
    }
    unsupported!(
        serialize_bool(bool),
        serialize_i8(i8),
        serialize_i16(i16),
        serialize_i32(i32),
        serialize_i64(i64),
        serialize_u16(u16),
        serialize_f32(f32),
        serialize_char(char),
        serialize_str(&str),
        serialize_bytes(&[u8]),
        serialize_none(),
        serialize_unit(),
        serialize_unit_struct(&'static str),
    );
    fn serialize_some<T: ?Sized + Serialize>(self, _: &T) -> Res {
        Err(Unsupported("an optional field".into()))
    }
    fn serialize_unit_variant(self, _: &'static str, _: u32, _: &'static str) -> Res {
        Err(Unsupported("a unit variant".into()))
    }
    fn serialize_newtype_struct<T: ?Sized + Serialize>(self, name: &'static str, value: &T) -> Res {
        if name != "Text" {
            return value.serialize(self);
        }
        // The fixed, NUL-padded text: a string.
        self.text = Some(Vec::new());
        value.serialize(&mut *self)?;
        let bytes = self.text.take().unwrap_or_default();
        let end = bytes.iter().position(|&b| b == 0).unwrap_or(bytes.len());
        self.values.push((self.field, Value::Str(String::from_utf8_lossy(&bytes[..end]).into_owned())));
        Ok(())
    }
    /// A frame: the message of its variant.
    fn serialize_newtype_variant<T: ?Sized + Serialize>(
        self,
        _: &'static str,
        _: u32,
        _: &'static str,
        value: &T,
    ) -> Res {
        value.serialize(self)
    }
    fn serialize_seq(self, _: Option<usize>) -> Result<Self::SerializeSeq, Unsupported> {
        Err(Unsupported("a variable-length sequence".into()))
    }
    fn serialize_tuple(self, _: usize) -> Result<Self, Unsupported> {
        Ok(self)
    }
    fn serialize_tuple_struct(self, _: &'static str, _: usize) -> Result<Self, Unsupported> {
        Ok(self)
    }
    fn serialize_tuple_variant(
        self,
        _: &'static str,
        _: u32,
        _: &'static str,
        _: usize,
    ) -> Result<Self::SerializeTupleVariant, Unsupported> {
        Err(Unsupported("a tuple variant".into()))
    }
    fn serialize_map(self, _: Option<usize>) -> Result<Self::SerializeMap, Unsupported> {
        Err(Unsupported("a map".into()))
    }
    fn serialize_struct(self, name: &'static str, _: usize) -> Result<Self, Unsupported> {
        if self.type_name.is_empty() {
            self.type_name = name.to_string();
        } else if name != "Text" {
            return Err(Unsupported(format!("a nested struct {name}")));
        }
        Ok(self)
    }
    fn serialize_struct_variant(
        self,
        _: &'static str,
        _: u32,
        _: &'static str,
        _: usize,
    ) -> Result<Self::SerializeStructVariant, Unsupported> {
        Err(Unsupported("a struct variant".into()))
    }
}

impl SerializeStruct for &mut Fields {
    type Ok = ();
    type Error = Unsupported;
    fn serialize_field<T: ?Sized + Serialize>(&mut self, key: &'static str, value: &T) -> Res {
        self.field = key;
        value.serialize(&mut **self)
    }
    fn end(self) -> Res {
        Ok(())
    }
}

impl SerializeTuple for &mut Fields {
    type Ok = ();
    type Error = Unsupported;
    fn serialize_element<T: ?Sized + Serialize>(&mut self, value: &T) -> Res {
        value.serialize(&mut **self)
    }
    fn end(self) -> Res {
        Ok(())
    }
}

impl SerializeTupleStruct for &mut Fields {
    type Ok = ();
    type Error = Unsupported;
    fn serialize_field<T: ?Sized + Serialize>(&mut self, value: &T) -> Res {
        value.serialize(&mut **self)
    }
    fn end(self) -> Res {
        Ok(())
    }
}

impl Fields {
    /// The first field where `self` and `other` differ (bit for bit), skipping
    /// `ignore`: its name (`x[2]` for an array element) and both values.
    pub fn first_difference(&self, other: &Fields, ignore: &[&str]) -> Option<(String, Value, Value)> {
        let mut index: std::collections::BTreeMap<&str, usize> = std::collections::BTreeMap::new();
        for ((name, a), (_, b)) in self.values.iter().zip(&other.values) {
            let i = index.entry(name).or_insert(0);
            let label = if self.values.iter().filter(|(n, _)| n == name).count() > 1 {
                format!("{name}[{i}]")
            } else {
                name.to_string()
            };
            *i += 1;
            let same = match (a, b) {
                (Value::F64(x), Value::F64(y)) => x.to_bits() == y.to_bits(),
                _ => a == b,
            };
            if !same && !ignore.contains(name) {
                return Some((label, a.clone(), b.clone()));
            }
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use sea_core::msg::{SafetyMsg, StateMsg, Text};

    #[test]
    fn a_state_flattens_to_its_schema_and_aligned_cdr() {
        let s = StateMsg { seq: 3, t_ns: 1500, x: [1.0, 2.0, 3.0, 4.0], flags: 7, ..Default::default() };
        let f = flatten(&Frame::State(s)).unwrap();
        assert_eq!(f.type_name, "StateMsg");
        let schema = f.schema();
        assert!(schema.starts_with("uint64 seq\nuint64 t_ns\nuint64 due_ns\nfloat64[4] x\n"), "{schema}");
        assert_eq!(f.t_ns(), Some(1500));
        let mut cdr = Vec::new();
        f.cdr(&mut cdr);
        assert_eq!(&cdr[..4], &[0, 1, 0, 0]);
        assert_eq!(u64::from_le_bytes(cdr[4..12].try_into().unwrap()), 3);
        assert_eq!(f64::from_le_bytes(cdr[28..36].try_into().unwrap()), 1.0);
    }

    #[test]
    fn the_fixed_text_is_a_string() {
        let h = SafetyMsg { text: Text::new("link speed"), ..Default::default() };
        let f = flatten(&Frame::Safety(h)).unwrap();
        assert!(f.schema().contains("string text\n"), "{}", f.schema());
        assert!(f.values.iter().any(|(n, v)| *n == "text" && *v == Value::Str("link speed".into())));
    }
}
