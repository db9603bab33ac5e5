//! Dynamic CDR decoding (OMG XCDR1 as rosbag2 writes it, plus plain XCDR2) driven by a parsed
//! [`MsgSchema`]. Payloads start with a 4-byte encapsulation header (`00 01 00 00` is little
//! endian); alignment counts from after it. Every read is bounds-checked: bad bytes give a
//! [`DecodeError`] naming the field and byte offset, never a panic or a huge allocation.
//! The same walk reads ROS 1 payloads through a [`Cursor`] in ROS 1 mode (see `ros1.rs`).
//!
//! Depends only on its siblings `msgdef` and `value` (the fuzz crate includes all three by path).
use std::fmt;

use super::msgdef::{Array, Dialect, Field, FieldType, MsgSchema, Prim};
use super::value::Value;

#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DecodeError {
    /// Dotted path of the field being read (`pose.covariance[3]`), empty for the header.
    pub field: String,
    /// Byte offset in the payload (including the 4-byte header).
    pub offset: usize,
    pub reason: String,
}

impl fmt::Display for DecodeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.field.is_empty() {
            write!(f, "byte {}: {}", self.offset, self.reason)
        } else {
            write!(f, "field {} (byte {}): {}", self.field, self.offset, self.reason)
        }
    }
}
impl std::error::Error for DecodeError {}

impl DecodeError {
    fn new(offset: usize, reason: impl Into<String>) -> Self {
        DecodeError { field: String::new(), offset, reason: reason.into() }
    }
    /// Prefixes the field path while the error travels up through nested messages.
    pub(crate) fn within(mut self, name: &str, index: Option<usize>) -> Self {
        let head = match index {
            Some(i) => format!("{name}[{i}]"),
            None => name.to_string(),
        };
        self.field = if self.field.is_empty() {
            head
        } else if self.field.starts_with('[') {
            format!("{head}{}", self.field)
        } else {
            format!("{head}.{}", self.field)
        };
        self
    }
}

/// Byte order and alignment rule taken from the encapsulation header.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Encapsulation {
    pub little_endian: bool,
    /// 8 for XCDR1 (8-byte types align to 8), 4 for XCDR2.
    pub max_align: usize,
}

pub const HEADER_LEN: usize = 4;

pub fn encapsulation(data: &[u8]) -> Result<Encapsulation, DecodeError> {
    if data.len() < HEADER_LEN {
        return Err(DecodeError::new(
            0,
            format!("{} bytes is shorter than the 4-byte CDR encapsulation header", data.len()),
        ));
    }
    if data[0] != 0 {
        return Err(DecodeError::new(
            0,
            format!("encapsulation header starts {:02x} {:02x}, not a CDR payload", data[0], data[1]),
        ));
    }
    let (little_endian, max_align) = match data[1] {
        0x00 => (false, 8),
        0x01 => (true, 8),
        0x06 => (false, 4),
        0x07 => (true, 4),
        k => {
            let what = match k {
                0x02 | 0x03 => "PL_CDR (mutable types)",
                0x08 | 0x09 => "D_CDR2 (appendable types)",
                0x0a | 0x0b => "PL_CDR2 (mutable types)",
                _ => "an unknown kind",
            };
            return Err(DecodeError::new(
                1,
                format!("encapsulation kind {k:#04x} is {what}; only plain CDR and XCDR2 are supported"),
            ));
        }
    };
    Ok(Encapsulation { little_endian, max_align })
}

/// A bounds-checked read position in a CDR payload, or in a ROS 1 one (no header, no alignment,
/// strings without a NUL, empty messages as zero bytes).
pub(crate) struct Cursor<'a> {
    buf: &'a [u8],
    pub(crate) pos: usize,
    little: bool,
    max_align: usize,
    ros1: bool,
    visits: Visits,
}

/// Messages and elements a payload may still expand into: a few per byte, beyond what a
/// schema's fixed part may hold (`msgdef::MAX_FIELDS`). A type of empty messages nested in each
/// other many times over would otherwise make a short payload (ROS 1 encodes an empty message
/// as no bytes, protobuf an unset field as none) expand into billions of values.
pub(crate) struct Visits {
    left: usize,
    len: usize,
}

const VISITS_PER_BYTE: usize = 64;

impl Visits {
    pub(crate) fn for_payload(len: usize) -> Visits {
        Visits { left: Self::budget(len), len }
    }

    fn budget(len: usize) -> usize {
        crate::msgdef::MAX_FIELDS.saturating_add(len.saturating_mul(VISITS_PER_BYTE))
    }

    /// Counts `n` messages or elements; a payload that asks for more than its budget is refused
    /// rather than expanded.
    #[inline]
    pub(crate) fn spend(&mut self, n: usize, at: usize) -> Result<(), DecodeError> {
        match self.left.checked_sub(n) {
            Some(left) => {
                self.left = left;
                Ok(())
            }
            None => Err(DecodeError::new(
                at,
                format!(
                    "a {}-byte message expands into more than {} values (its types nest empty messages many times over)",
                    self.len,
                    Self::budget(self.len)
                ),
            )),
        }
    }
}

macro_rules! read_num {
    ($name:ident, $t:ty) => {
        #[inline]
        pub(crate) fn $name(&mut self) -> Result<$t, DecodeError> {
            const N: usize = std::mem::size_of::<$t>();
            self.align(N)?;
            let bytes: [u8; N] = self.take(N)?.try_into().expect("take returns N bytes");
            Ok(if self.little { <$t>::from_le_bytes(bytes) } else { <$t>::from_be_bytes(bytes) })
        }
    };
}

impl<'a> Cursor<'a> {
    pub(crate) fn new(buf: &'a [u8]) -> Result<Self, DecodeError> {
        let e = encapsulation(buf)?;
        let visits = Visits::for_payload(buf.len());
        Ok(Cursor { buf, pos: HEADER_LEN, little: e.little_endian, max_align: e.max_align, ros1: false, visits })
    }

    /// The cursor for a payload of `schema`'s dialect.
    pub(crate) fn for_schema(schema: &MsgSchema, buf: &'a [u8]) -> Result<Self, DecodeError> {
        match schema.dialect {
            Dialect::Ros2 => Cursor::new(buf),
            Dialect::Ros1 => Ok(Cursor {
                buf,
                pos: 0,
                little: true,
                max_align: 1,
                ros1: true,
                visits: Visits::for_payload(buf.len()),
            }),
        }
    }

    /// A ROS 1 payload must end with its last field; CDR may carry padding after it.
    pub(crate) fn finish(&self) -> Result<(), DecodeError> {
        if self.ros1 && self.remaining() > 0 {
            return Err(DecodeError::new(
                self.pos,
                format!("{} bytes are left after the last field", self.remaining()),
            ));
        }
        Ok(())
    }

    #[inline]
    pub(crate) fn visit(&mut self, n: usize) -> Result<(), DecodeError> {
        self.visits.spend(n, self.pos)
    }

    /// ROS 2 gives an empty message one placeholder byte, ROS 1 none.
    #[inline]
    pub(crate) fn empty_msg(&mut self) -> Result<(), DecodeError> {
        if self.ros1 { Ok(()) } else { self.u8().map(drop) }
    }
    pub(crate) fn little_endian(&self) -> bool {
        self.little
    }

    #[inline]
    pub(crate) fn remaining(&self) -> usize {
        self.buf.len() - self.pos
    }

    #[inline]
    pub(crate) fn align(&mut self, n: usize) -> Result<(), DecodeError> {
        let n = n.min(self.max_align);
        if n > 1 {
            let pad = (n - (self.pos - HEADER_LEN) % n) % n;
            if pad > self.remaining() {
                return Err(self.eof(pad));
            }
            self.pos += pad;
        }
        Ok(())
    }

    fn eof(&self, need: usize) -> DecodeError {
        DecodeError::new(self.pos, format!("needs {need} more bytes but the message ends after {}", self.remaining()))
    }

    #[inline]
    pub(crate) fn take(&mut self, n: usize) -> Result<&'a [u8], DecodeError> {
        if n > self.remaining() {
            return Err(self.eof(n));
        }
        let s = &self.buf[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    read_num!(u16, u16);
    read_num!(u32, u32);
    read_num!(u64, u64);
    read_num!(i16, i16);
    read_num!(i32, i32);
    read_num!(i64, i64);
    read_num!(f32, f32);
    read_num!(f64, f64);

    #[inline]
    pub(crate) fn u8(&mut self) -> Result<u8, DecodeError> {
        Ok(self.take(1)?[0])
    }

    /// A sequence length, rejected when the elements cannot fit in the bytes left.
    pub(crate) fn seq_len(&mut self, min_elem: usize) -> Result<usize, DecodeError> {
        let at = self.pos;
        let n = self.u32()? as usize;
        if n.saturating_mul(min_elem.max(1)) > self.remaining() {
            return Err(DecodeError::new(
                at,
                format!("sequence length {n} cannot fit in the {} bytes left", self.remaining()),
            ));
        }
        Ok(n)
    }

    pub(crate) fn string(&mut self) -> Result<String, DecodeError> {
        let n = self.seq_len(1)?;
        let bytes = self.take(n)?;
        // A CDR length counts a NUL terminator (some writers send 0 for ""); ROS 1 has none.
        let bytes = if self.ros1 { bytes } else { bytes.strip_suffix(&[0]).unwrap_or(bytes) };
        Ok(String::from_utf8_lossy(bytes).into_owned())
    }

    /// ROS 2's wstring: a count of characters, each sent as a 4-byte code point.
    pub(crate) fn wstring(&mut self) -> Result<String, DecodeError> {
        let n = self.seq_len(4)?;
        let mut s = String::with_capacity(n);
        for _ in 0..n {
            let c = self.u32()?;
            if c != 0 {
                s.push(char::from_u32(c).unwrap_or(char::REPLACEMENT_CHARACTER));
            }
        }
        Ok(s)
    }

    /// Skips a value of `prim` (strings read their length).
    #[inline]
    pub(crate) fn skip_prim(&mut self, prim: Prim, count: usize) -> Result<(), DecodeError> {
        match prim {
            Prim::String => (0..count).try_for_each(|_| {
                let n = self.seq_len(1)?;
                self.take(n).map(drop)
            }),
            Prim::WString => (0..count).try_for_each(|_| {
                let n = self.seq_len(4)?;
                self.take(n * 4).map(drop)
            }),
            p if count > 0 => {
                self.align(p.size())?;
                let n = count.checked_mul(p.size()).ok_or_else(|| self.eof(usize::MAX))?;
                self.take(n).map(drop)
            }
            _ => Ok(()),
        }
    }

    /// A numeric primitive as f64 (ints above 2^53 round).
    #[inline]
    pub(crate) fn prim_f64(&mut self, prim: Prim) -> Result<f64, DecodeError> {
        Ok(match prim {
            Prim::Bool | Prim::Byte | Prim::Char | Prim::U8 => self.u8()? as f64,
            Prim::I8 => self.u8()? as i8 as f64,
            Prim::I16 => self.i16()? as f64,
            Prim::U16 => self.u16()? as f64,
            Prim::I32 => self.i32()? as f64,
            Prim::U32 => self.u32()? as f64,
            Prim::I64 => self.i64()? as f64,
            Prim::U64 => self.u64()? as f64,
            Prim::F32 => self.f32()? as f64,
            Prim::F64 => self.f64()?,
            Prim::String | Prim::WString => return Err(DecodeError::new(self.pos, "a string is not a number")),
        })
    }

    fn prim_value(&mut self, prim: Prim) -> Result<Value, DecodeError> {
        Ok(match prim {
            Prim::Bool => Value::Bool(self.u8()? != 0),
            Prim::Byte | Prim::Char | Prim::U8 => Value::U64(self.u8()? as u64),
            Prim::I8 => Value::I64(self.u8()? as i8 as i64),
            Prim::I16 => Value::I64(self.i16()? as i64),
            Prim::U16 => Value::U64(self.u16()? as u64),
            Prim::I32 => Value::I64(self.i32()? as i64),
            Prim::U32 => Value::U64(self.u32()? as u64),
            Prim::I64 => Value::I64(self.i64()?),
            Prim::U64 => Value::U64(self.u64()?),
            Prim::F32 => Value::F32(self.f32()?),
            Prim::F64 => Value::F64(self.f64()?),
            Prim::String => Value::String(self.string()?),
            Prim::WString => Value::String(self.wstring()?),
        })
    }
}

/// The element count of an array field (reading the length prefix if it has one).
pub(crate) fn array_len(cur: &mut Cursor<'_>, f: &Field, min_elem: usize) -> Result<Option<usize>, DecodeError> {
    Ok(match f.array {
        Array::None => None,
        Array::Fixed(n) => Some(n),
        Array::Unbounded => Some(cur.seq_len(min_elem)?),
        Array::Bounded(max) => {
            let at = cur.pos;
            let n = cur.seq_len(min_elem)?;
            if n > max {
                return Err(DecodeError::new(at, format!("{n} elements in an array bounded to {max}")));
            }
            Some(n)
        }
    })
}

/// Smallest wire size of one element, used only to reject impossible lengths early.
fn min_size(f: &Field) -> usize {
    match f.ty {
        FieldType::Prim(Prim::String | Prim::WString) => 4,
        FieldType::Prim(p) => p.size(),
        FieldType::Msg(_) => 1,
    }
}

/// Decodes a whole payload (CDR, or ROS 1 for a ROS 1 schema) into a [`Value`] tree.
pub fn decode(schema: &MsgSchema, data: &[u8]) -> Result<Value, DecodeError> {
    let mut cur = Cursor::for_schema(schema, data)?;
    let v = read_msg(&mut cur, schema, schema.root)?;
    cur.finish()?;
    Ok(v)
}

fn read_msg(cur: &mut Cursor<'_>, schema: &MsgSchema, idx: usize) -> Result<Value, DecodeError> {
    let def = &schema.msgs[idx];
    cur.visit(1 + def.fields.len())?;
    if def.fields.is_empty() {
        cur.empty_msg()?;
        return Ok(Value::Struct(Vec::new()));
    }
    let mut out = Vec::with_capacity(def.fields.len());
    for f in &def.fields {
        let v = read_field(cur, schema, f).map_err(|e| e.within(&f.name, None))?;
        out.push((f.name.clone(), v));
    }
    Ok(Value::Struct(out))
}

fn read_field(cur: &mut Cursor<'_>, schema: &MsgSchema, f: &Field) -> Result<Value, DecodeError> {
    let Some(n) = array_len(cur, f, min_size(f))? else {
        return match f.ty {
            FieldType::Prim(p) => cur.prim_value(p),
            FieldType::Msg(m) => read_msg(cur, schema, m),
        };
    };
    match f.ty {
        FieldType::Prim(Prim::U8 | Prim::Byte | Prim::Char) => Ok(Value::Bytes(cur.take(n)?.to_vec())),
        FieldType::Prim(p) => {
            let mut items = Vec::with_capacity(n.min(cur.remaining()));
            for i in 0..n {
                items.push(cur.prim_value(p).map_err(|e| e.within("", Some(i)))?);
            }
            Ok(Value::Array(items))
        }
        FieldType::Msg(m) => {
            cur.visit(n)?;
            let mut items = Vec::with_capacity(n.min(cur.remaining()));
            for i in 0..n {
                items.push(read_msg(cur, schema, m).map_err(|e| e.within("", Some(i)))?);
            }
            Ok(Value::Array(items))
        }
    }
}

/// Skips one field without building values.
pub(crate) fn skip_field(cur: &mut Cursor<'_>, schema: &MsgSchema, f: &Field) -> Result<(), DecodeError> {
    let n = array_len(cur, f, min_size(f))?;
    match f.ty {
        FieldType::Prim(p) => cur.skip_prim(p, n.unwrap_or(1)),
        FieldType::Msg(m) => (0..n.unwrap_or(1)).try_for_each(|_| skip_msg(cur, schema, m)),
    }
}

pub(crate) fn skip_msg(cur: &mut Cursor<'_>, schema: &MsgSchema, idx: usize) -> Result<(), DecodeError> {
    let def = &schema.msgs[idx];
    cur.visit(1 + def.fields.len())?;
    if def.fields.is_empty() {
        return cur.empty_msg();
    }
    def.fields.iter().try_for_each(|f| skip_field(cur, schema, f).map_err(|e| e.within(&f.name, None)))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn schema(text: &str) -> MsgSchema {
        MsgSchema::parse("t/msg/T", text).unwrap()
    }

    /// A ROS 1 schema whose root holds `fan` of T1, each T1 `fan` of T2 and so on `depth` levels
    /// down to an empty message: `fan^depth` values from no bytes at all.
    pub(crate) fn nested_empties(root_field: &str, fan: usize, depth: usize) -> String {
        let uses = |t: usize| (0..fan).map(|i| format!("p/T{t} f{i}\n")).collect::<String>();
        let mut text = root_field.to_string();
        for t in 1..depth {
            text.push_str(&format!("{}\nMSG: p/T{t}\n{}", "=".repeat(80), uses(t + 1)));
        }
        text.push_str(&format!("{}\nMSG: p/T{depth}\n", "=".repeat(80)));
        text
    }

    #[test]
    fn a_short_payload_cannot_expand_into_billions_of_values() {
        // 2^30 empty messages in one: refused when the schema is read.
        let e = MsgSchema::parse_ros1("p/Root", &nested_empties("p/T1 a\np/T1 b\n", 2, 30)).unwrap_err();
        assert!(e.reason.contains("more than 65536 fields"), "{e}");
        // 2^14 in one element is a schema like any other, but 2,000 such elements in a
        // 2,004-byte payload are 32 million values: refused, decoding and skipping alike.
        let s = MsgSchema::parse_ros1("p/Root", &nested_empties("p/T1[] xs\n", 2, 15)).unwrap();
        let mut data = 2000u32.to_le_bytes().to_vec();
        data.extend([0u8; 2000]);
        let t = std::time::Instant::now();
        let e = decode(&s, &data).unwrap_err();
        assert!(e.reason.contains("expands into more than"), "{e}");
        let mut cur = Cursor::for_schema(&s, &data).unwrap();
        let e = skip_msg(&mut cur, &s, s.root).unwrap_err();
        assert!(e.reason.contains("expands into more than"), "{e}");
        assert!(t.elapsed().as_secs_f64() < 1.0, "refused early: {:?}", t.elapsed());
        // The same schema with no elements decodes.
        let v = decode(&s, &0u32.to_le_bytes()).unwrap();
        assert!(matches!(v.get("xs"), Some(Value::Array(items)) if items.is_empty()), "{v:?}");
    }

    #[test]
    fn aligns_from_after_the_header_in_both_byte_orders() {
        let s = schema("uint8 a\nfloat64 b\nint16 c\nstring d\nint32[] e\n");
        // LE: a at 4, pad to rel 8 (abs 12), b, c at abs 20, pad to rel 20 for the string length.
        let mut le = vec![0, 1, 0, 0, 7];
        le.extend([0; 7]);
        le.extend(2.5f64.to_le_bytes());
        le.extend((-3i16).to_le_bytes());
        le.extend([0, 0]);
        le.extend(3u32.to_le_bytes());
        le.extend(b"hi\0");
        le.extend([0]);
        le.extend(1u32.to_le_bytes());
        le.extend(9i32.to_le_bytes());
        let mut be = vec![0, 0, 0, 0, 7];
        be.extend([0; 7]);
        be.extend(2.5f64.to_be_bytes());
        be.extend((-3i16).to_be_bytes());
        be.extend([0, 0]);
        be.extend(3u32.to_be_bytes());
        be.extend(b"hi\0");
        be.extend([0]);
        be.extend(1u32.to_be_bytes());
        be.extend(9i32.to_be_bytes());
        for data in [le, be] {
            let v = decode(&s, &data).unwrap();
            assert_eq!(v.get("a"), Some(&Value::U64(7)));
            assert_eq!(v.get("b"), Some(&Value::F64(2.5)));
            assert_eq!(v.get("c"), Some(&Value::I64(-3)));
            assert_eq!(v.get("d").and_then(Value::as_str), Some("hi"));
            assert_eq!(v.get("e[0]"), Some(&Value::I64(9)));
        }
    }

    #[test]
    fn truncated_and_hostile_payloads_are_errors() {
        let s = schema("float64 x\nint32[] big\n");
        let mut data = vec![0, 1, 0, 0];
        data.extend(1.0f64.to_le_bytes());
        data.extend(u32::MAX.to_le_bytes());
        let e = decode(&s, &data).unwrap_err();
        assert_eq!(e.field, "big");
        assert!(e.reason.contains("cannot fit"), "{e}");
        let e = decode(&s, &data[..9]).unwrap_err();
        assert_eq!(e.field, "x");
        assert!(decode(&s, &[0, 1]).is_err());
        assert!(decode(&s, &[0, 3, 0, 0]).unwrap_err().reason.contains("PL_CDR"));
    }

    #[test]
    fn xcdr2_aligns_eight_byte_values_to_four() {
        let s = schema("int32 a\nfloat64 b\n");
        let mut data = vec![0, 7, 0, 0];
        data.extend(5i32.to_le_bytes());
        data.extend(1.5f64.to_le_bytes());
        let v = decode(&s, &data).unwrap();
        assert_eq!(v.get("b"), Some(&Value::F64(1.5)));
    }

    /// A deterministic stand-in for the fuzz target that runs in every test pass: mutated and
    /// cut payloads of real schemas decode to errors, never panics.
    #[test]
    fn mutated_payloads_never_panic() {
        use super::super::encode::{Header, JointState, Odometry, RosMessage};
        use super::super::extract::Extractor;
        let cases = [
            (
                "sensor_msgs/msg/JointState",
                JointState {
                    header: Header::new(5, "x"),
                    name: vec!["a".into(); 3],
                    position: vec![1.0; 3],
                    ..Default::default()
                }
                .to_cdr(),
            ),
            ("nav_msgs/msg/Odometry", Odometry::default().to_cdr()),
        ];
        let mut seed = 0x9e3779b97f4a7c15u64;
        let mut rand = move || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            seed
        };
        for (name, good) in cases {
            let s = MsgSchema::parse(name, &super::super::schemas::ros2msg(name).unwrap()).unwrap();
            let x = Extractor::new(&s, &["header.stamp", "header"]).unwrap();
            for _ in 0..3000 {
                let mut data = good.clone();
                for _ in 0..1 + rand() % 4 {
                    let i = rand() as usize % data.len();
                    data[i] = rand() as u8;
                }
                data.truncate(rand() as usize % (good.len() + 1) + 2);
                let _ = decode(&s, &data);
                let _ = x.extract(&data, &mut [Vec::new(), Vec::new()]);
            }
        }
    }
}
