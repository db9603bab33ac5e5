//! Protobuf messages read by plan: the message descriptors compiled into plans of field numbers,
//! read off the wire with prost's decoding primitives (as prost-reflect re-exports them).
//!
//! A type with no map, group or recursion decodes into its value tree by plan (what
//! `DynamicMessage` then a conversion build, in one pass and without the intermediate message),
//! and a recipe's numeric path in it is read by plan without building a tree. That reads what the
//! tree walk (`ProtoSchema::decode`, then `Value::get` and `Value::numbers`) reads: unset fields
//! as their defaults, repeated scalars packed or not, a singular message sent in several pieces
//! as their merge, a time-shaped message as seconds, `bytes` as one number per byte and strings
//! as nothing. Other types go through `DynamicMessage` and the tree walk. Unlike the tree, a
//! message malformed only inside a field no path reads is not an error for the field reader.
use std::sync::Arc;

use prost_reflect::prost::encoding::{DecodeContext, WireType, decode_key, decode_varint, skip_field};
use prost_reflect::{FieldDescriptor, Kind, MessageDescriptor, Value as PValue};
use smallvec::SmallVec;

use super::cdr::{DecodeError, Visits};
use super::value::Value;

/// The plan of one (checked) path, or None when it needs the tree walk.
pub fn compile(root: &MessageDescriptor, path: &str) -> Option<PathPlan> {
    let mut steps = Vec::new();
    let mut msg = root.clone();
    let mut seen = vec![root.full_name().to_string()];
    let parts: Vec<&str> = path.split('.').collect();
    for (i, part) in parts.iter().enumerate() {
        let (name, index) = super::value::split_index(part)?;
        let f = msg.get_field_by_name(name)?;
        if i + 1 == parts.len() {
            return Some(PathPlan { steps, leaf: FieldPlan::of(&f, &mut Vec::new())?, index });
        }
        let Kind::Message(next) = f.kind() else { return None };
        // A type met again on the way down is recursive: the tree walk stops below its unset
        // second appearance, so it reads such a path.
        if f.is_map() || f.is_group() || seen.iter().any(|m| m == next.full_name()) {
            return None;
        }
        seen.push(next.full_name().to_string());
        steps.push(Step { number: f.number(), index });
        msg = next;
    }
    None
}

pub struct PathPlan {
    /// The messages on the way down (each singular, or repeated with an index).
    steps: Vec<Step>,
    leaf: FieldPlan,
    /// The element of a repeated leaf the path names.
    index: Option<usize>,
}

struct Step {
    number: u32,
    index: Option<usize>,
}

#[derive(Debug, Clone)]
struct FieldPlan {
    number: u32,
    repeated: bool,
    value: ValuePlan,
    name: Arc<str>,
    /// The value of a singular scalar, string or bytes field that is not on the wire.
    default: Value,
}

#[derive(Debug, Clone)]
enum ValuePlan {
    Scalar(Scalar),
    /// One number per byte.
    Bytes,
    /// No numbers.
    Text,
    Message(Arc<MessagePlan>),
}

#[derive(Debug)]
pub struct MessagePlan {
    fields: Vec<FieldPlan>,
    /// (seconds, nanos) field positions of a time-shaped message, read as seconds.
    time: Option<(usize, usize)>,
    /// Every field a singular scalar (a vector, a quaternion, a timestamp): read in one pass.
    flat: bool,
}

/// The most fields a flat message may have (its values live on the stack).
const MAX_FLAT: usize = 16;

#[derive(Debug, Clone, Copy)]
enum Scalar {
    Double,
    Float,
    Int32,
    Int64,
    Uint32,
    Uint64,
    Sint32,
    Sint64,
    Fixed32,
    Fixed64,
    Sfixed32,
    Sfixed64,
    Bool,
    Enum,
}

impl FieldPlan {
    /// `building`: the messages being planned above this field (a repeat is a recursive type).
    fn of(f: &FieldDescriptor, building: &mut Vec<String>) -> Option<FieldPlan> {
        if f.is_map() || f.is_group() {
            return None;
        }
        let scalar = ValuePlan::Scalar;
        let value = match f.kind() {
            Kind::Double => scalar(Scalar::Double),
            Kind::Float => scalar(Scalar::Float),
            Kind::Int32 => scalar(Scalar::Int32),
            Kind::Int64 => scalar(Scalar::Int64),
            Kind::Uint32 => scalar(Scalar::Uint32),
            Kind::Uint64 => scalar(Scalar::Uint64),
            Kind::Sint32 => scalar(Scalar::Sint32),
            Kind::Sint64 => scalar(Scalar::Sint64),
            Kind::Fixed32 => scalar(Scalar::Fixed32),
            Kind::Fixed64 => scalar(Scalar::Fixed64),
            Kind::Sfixed32 => scalar(Scalar::Sfixed32),
            Kind::Sfixed64 => scalar(Scalar::Sfixed64),
            Kind::Bool => scalar(Scalar::Bool),
            Kind::Enum(_) => scalar(Scalar::Enum),
            Kind::String => ValuePlan::Text,
            Kind::Bytes => ValuePlan::Bytes,
            Kind::Message(m) => ValuePlan::Message(Arc::new(MessagePlan::of(&m, building)?)),
        };
        let default = match f.default_value() {
            PValue::Bool(b) => Value::Bool(b),
            PValue::I32(x) | PValue::EnumNumber(x) => Value::I64(x as i64),
            PValue::I64(x) => Value::I64(x),
            PValue::U32(x) => Value::U64(x as u64),
            PValue::U64(x) => Value::U64(x),
            PValue::F32(x) => Value::F32(x),
            PValue::F64(x) => Value::F64(x),
            PValue::String(s) => Value::String(s),
            PValue::Bytes(b) => Value::Bytes(b.to_vec()),
            _ => Value::Null,
        };
        Some(FieldPlan { number: f.number(), repeated: f.is_list(), value, name: Arc::from(f.name()), default })
    }
}

impl MessagePlan {
    fn of(desc: &MessageDescriptor, building: &mut Vec<String>) -> Option<MessagePlan> {
        if building.iter().any(|n| n == desc.full_name()) || building.len() > super::msgdef::MAX_DEPTH {
            return None;
        }
        building.push(desc.full_name().to_string());
        let fields: Option<Vec<FieldPlan>> = desc.fields().map(|f| FieldPlan::of(&f, building)).collect();
        building.pop();
        let fields = fields?;
        // As `Value::as_f64`: the first of these name pairs the message has makes it a time.
        let names: Vec<String> = desc.fields().map(|f| f.name().to_string()).collect();
        let pos = |n: &str| names.iter().position(|x| x == n);
        let time = [("sec", "nanosec"), ("secs", "nsecs"), ("seconds", "nanos")]
            .into_iter()
            .find_map(|(s, n)| Some((pos(s)?, pos(n)?)));
        if let Some((s, n)) = time {
            let singular_number = |i: usize| !fields[i].repeated && matches!(fields[i].value, ValuePlan::Scalar(_));
            if !(singular_number(s) && singular_number(n)) {
                return None; // a time-shaped name on something else: leave it to the tree walk
            }
        }
        let flat =
            fields.len() <= MAX_FLAT && fields.iter().all(|f| !f.repeated && matches!(f.value, ValuePlan::Scalar(_)));
        Some(MessagePlan { fields, time, flat })
    }
}

/// One record of a message on the wire: its field number and its value's bytes (a varint's
/// value for varints).
#[derive(Clone, Copy)]
pub enum Raw<'a> {
    Varint(u64),
    Fixed64([u8; 8]),
    Fixed32([u8; 4]),
    Len(&'a [u8]),
    /// A (proto2) group, skipped: no plan reads one, and for any other field it is the wrong
    /// wire type.
    Group,
}

fn bad(reason: String) -> DecodeError {
    DecodeError { field: String::new(), offset: 0, reason: format!("invalid protobuf: {reason}") }
}

/// Where a field's records are read from: a message's bytes (or the pieces of one sent split),
/// or a message already split into its records (the top level, split once for every path).
#[derive(Clone, Copy)]
pub enum Src<'s, 'a> {
    Pieces(&'s [&'a [u8]]),
    Records(&'s [(u32, Raw<'a>)]),
}

/// Calls `f` with the records of the message in `pieces`, in wire order: split once, on the
/// stack up to 48 records (the usual message), so each field then picks its
/// records by number without decoding the wire again.
pub fn with_records<R>(
    pieces: &[&[u8]],
    f: impl FnOnce(&[(u32, Raw)]) -> Result<R, DecodeError>,
) -> Result<R, DecodeError> {
    let mut records: SmallVec<[(u32, Raw); 48]> = SmallVec::new();
    for piece in pieces {
        let mut buf: &[u8] = piece;
        while !buf.is_empty() {
            records.push(next_record(&mut buf)?);
        }
    }
    f(&records)
}

/// Calls `f` with each record of field `number` in `src`, in wire order; other fields are
/// skipped.
fn each<'a>(
    src: Src<'_, 'a>,
    number: u32,
    mut f: impl FnMut(Raw<'a>) -> Result<(), DecodeError>,
) -> Result<(), DecodeError> {
    let pieces = match src {
        Src::Records(recs) => {
            for &(tag, raw) in recs {
                if tag == number {
                    f(raw)?;
                }
            }
            return Ok(());
        }
        Src::Pieces(p) => p,
    };
    for piece in pieces {
        let mut buf: &'a [u8] = piece;
        while !buf.is_empty() {
            let (tag, raw) = next_record(&mut buf)?;
            if tag == number {
                f(raw)?;
            }
        }
    }
    Ok(())
}

/// The next record of a message: its field number and value.
fn next_record<'a>(buf: &mut &'a [u8]) -> Result<(u32, Raw<'a>), DecodeError> {
    let (tag, wire) = decode_key(buf).map_err(|e| bad(e.to_string()))?;
    let raw = match wire {
        WireType::Varint => Raw::Varint(decode_varint(buf).map_err(|e| bad(e.to_string()))?),
        WireType::SixtyFourBit => {
            let (b, rest) = buf.split_first_chunk::<8>().ok_or_else(|| bad("a fixed64 runs past the end".into()))?;
            *buf = rest;
            Raw::Fixed64(*b)
        }
        WireType::ThirtyTwoBit => {
            let (b, rest) = buf.split_first_chunk::<4>().ok_or_else(|| bad("a fixed32 runs past the end".into()))?;
            *buf = rest;
            Raw::Fixed32(*b)
        }
        WireType::LengthDelimited => {
            let n = decode_varint(buf).map_err(|e| bad(e.to_string()))?;
            let n = usize::try_from(n).ok().filter(|&n| n <= buf.len());
            let n = n.ok_or_else(|| bad(format!("field {tag}: a length runs past the end")))?;
            let (v, rest) = buf.split_at(n);
            *buf = rest;
            Raw::Len(v)
        }
        WireType::StartGroup | WireType::EndGroup => {
            skip_field(wire, tag, buf, DecodeContext::default()).map_err(|e| bad(e.to_string()))?;
            Raw::Group
        }
    };
    Ok((tag, raw))
}

impl Scalar {
    /// The value of one scalar record, if its wire type is this scalar's.
    fn read(self, raw: Raw) -> Option<f64> {
        Some(match (self, raw) {
            (Scalar::Double, Raw::Fixed64(b)) => f64::from_le_bytes(b),
            (Scalar::Fixed64, Raw::Fixed64(b)) => u64::from_le_bytes(b) as f64,
            (Scalar::Sfixed64, Raw::Fixed64(b)) => i64::from_le_bytes(b) as f64,
            (Scalar::Float, Raw::Fixed32(b)) => f32::from_le_bytes(b) as f64,
            (Scalar::Fixed32, Raw::Fixed32(b)) => u32::from_le_bytes(b) as f64,
            (Scalar::Sfixed32, Raw::Fixed32(b)) => i32::from_le_bytes(b) as f64,
            (Scalar::Int32 | Scalar::Enum, Raw::Varint(v)) => v as i32 as f64,
            (Scalar::Int64, Raw::Varint(v)) => v as i64 as f64,
            (Scalar::Uint32, Raw::Varint(v)) => v as u32 as f64,
            (Scalar::Uint64, Raw::Varint(v)) => v as f64,
            (Scalar::Sint32, Raw::Varint(v)) => (((v as u32) >> 1) as i32 ^ -((v & 1) as i32)) as f64,
            (Scalar::Sint64, Raw::Varint(v)) => ((v >> 1) as i64 ^ -((v & 1) as i64)) as f64,
            (Scalar::Bool, Raw::Varint(v)) => (v != 0) as u8 as f64,
            _ => return None,
        })
    }

    /// The value of one scalar record as the tree holds it, if its wire type is this scalar's.
    fn value(self, raw: Raw) -> Option<Value> {
        let x = self.read(raw)?;
        Some(match (self, raw) {
            (Scalar::Double, _) => Value::F64(x),
            (Scalar::Float, Raw::Fixed32(b)) => Value::F32(f32::from_le_bytes(b)),
            (Scalar::Bool, _) => Value::Bool(x != 0.0),
            (Scalar::Uint64, Raw::Varint(v)) => Value::U64(v),
            (Scalar::Fixed64, Raw::Fixed64(b)) => Value::U64(u64::from_le_bytes(b)),
            (Scalar::Uint32, Raw::Varint(v)) => Value::U64(v as u32 as u64),
            (Scalar::Fixed32, Raw::Fixed32(b)) => Value::U64(u32::from_le_bytes(b) as u64),
            (Scalar::Int64, Raw::Varint(v)) => Value::I64(v as i64),
            (Scalar::Sint64, Raw::Varint(v)) => Value::I64((v >> 1) as i64 ^ -((v & 1) as i64)),
            (Scalar::Sfixed64, Raw::Fixed64(b)) => Value::I64(i64::from_le_bytes(b)),
            // Every other kind is a 32-bit signed integer, exact in an f64.
            _ => Value::I64(x as i64),
        })
    }

    /// Calls `f` with each record of a packed run.
    fn packed_each<'a>(self, mut bytes: &'a [u8], mut f: impl FnMut(Raw<'a>)) -> Result<(), DecodeError> {
        let short = || bad("a packed field ends inside a value".into());
        while !bytes.is_empty() {
            f(match self {
                Scalar::Double | Scalar::Fixed64 | Scalar::Sfixed64 => {
                    let (b, rest) = bytes.split_first_chunk::<8>().ok_or_else(short)?;
                    bytes = rest;
                    Raw::Fixed64(*b)
                }
                Scalar::Float | Scalar::Fixed32 | Scalar::Sfixed32 => {
                    let (b, rest) = bytes.split_first_chunk::<4>().ok_or_else(short)?;
                    bytes = rest;
                    Raw::Fixed32(*b)
                }
                _ => Raw::Varint(decode_varint(&mut bytes).map_err(|e| bad(e.to_string()))?),
            });
        }
        Ok(())
    }

    /// The values of a packed run.
    fn packed(self, bytes: &[u8], out: &mut Vec<f64>) -> Result<(), DecodeError> {
        // The common case (covariances, joint positions) without a match per value.
        if let Scalar::Double = self {
            let values = bytes.chunks_exact(8);
            if !values.remainder().is_empty() {
                return Err(bad("a packed field ends inside a value".into()));
            }
            out.extend(values.map(|b| f64::from_le_bytes(b.try_into().expect("8 bytes"))));
            return Ok(());
        }
        self.packed_each(bytes, |r| out.push(self.read(r).expect("the raw kind is the scalar's")))
    }
}

/// The occurrences of a length-delimited field; no allocation for zero or one.
#[derive(Default)]
struct Pieces<'a> {
    first: Option<&'a [u8]>,
    more: Vec<&'a [u8]>,
}

impl<'a> Pieces<'a> {
    fn push(&mut self, b: &'a [u8]) {
        match (self.first, self.more.is_empty()) {
            (None, _) => self.first = Some(b),
            (Some(f), true) => self.more.extend([f, b]),
            (Some(_), false) => self.more.push(b),
        }
    }
    fn all(&self) -> &[&'a [u8]] {
        match &self.first {
            Some(_) if !self.more.is_empty() => &self.more,
            Some(f) => std::slice::from_ref(f),
            None => &[],
        }
    }
}

fn wrong_wire(number: u32) -> DecodeError {
    bad(format!("field {number} has a wire type its declared type does not take"))
}

/// The length-delimited records of field `number`.
fn records<'a>(src: Src<'_, 'a>, number: u32) -> Result<Pieces<'a>, DecodeError> {
    let mut out = Pieces::default();
    each(src, number, |raw| match raw {
        Raw::Len(b) => {
            out.push(b);
            Ok(())
        }
        _ => Err(wrong_wire(number)),
    })?;
    Ok(out)
}

impl FieldPlan {
    /// The number of an unset singular scalar.
    fn default_number(&self) -> f64 {
        self.default.as_f64().unwrap_or(0.0)
    }

    /// Every value of a repeated scalar field, packed or not.
    fn scalars(&self, s: Scalar, src: Src, out: &mut Vec<f64>) -> Result<(), DecodeError> {
        each(src, self.number, |raw| match (raw, s.read(raw)) {
            (_, Some(v)) => {
                out.push(v);
                Ok(())
            }
            (Raw::Len(b), None) => s.packed(b, out),
            _ => Err(wrong_wire(self.number)),
        })
    }

    /// The occurrences of a message or bytes field (each a length-delimited record).
    fn records<'a>(&self, src: Src<'_, 'a>) -> Result<Pieces<'a>, DecodeError> {
        records(src, self.number)
    }

    /// Appends the numbers of this field of the message in `pieces`.
    fn numbers(&self, src: Src, out: &mut Vec<f64>) -> Result<(), DecodeError> {
        match &self.value {
            ValuePlan::Scalar(s) if !self.repeated => {
                let mut last = self.default_number();
                each(src, self.number, |raw| {
                    last = s.read(raw).ok_or_else(|| wrong_wire(self.number))?;
                    Ok(())
                })?;
                out.push(last);
            }
            ValuePlan::Scalar(s) => self.scalars(*s, src, out)?,
            ValuePlan::Text => {}
            ValuePlan::Bytes => {
                let recs = self.records(src)?;
                let recs = recs.all();
                match recs.last() {
                    None if !self.repeated => self.default.numbers(out),
                    Some(last) if !self.repeated => out.extend(last.iter().map(|&b| b as f64)),
                    _ => recs.iter().for_each(|r| out.extend(r.iter().map(|&b| b as f64))),
                }
            }
            ValuePlan::Message(m) => {
                let recs = self.records(src)?;
                if self.repeated {
                    for r in recs.all() {
                        m.numbers(std::slice::from_ref(r), out)?;
                    }
                } else {
                    m.numbers(recs.all(), out)?;
                }
            }
        }
        Ok(())
    }

    /// The `i`-th value of this repeated field, if there is one.
    fn element(&self, src: Src, i: usize, out: &mut Vec<f64>) -> Result<bool, DecodeError> {
        match &self.value {
            ValuePlan::Scalar(s) => {
                let mut all = Vec::new();
                self.scalars(*s, src, &mut all)?;
                Ok(all.get(i).map(|&v| out.push(v)).is_some())
            }
            ValuePlan::Text => Ok(i < self.records(src)?.all().len()),
            ValuePlan::Bytes | ValuePlan::Message(_) => {
                let recs = self.records(src)?;
                let Some(r) = recs.all().get(i) else { return Ok(false) };
                match &self.value {
                    ValuePlan::Message(m) => m.numbers(std::slice::from_ref(r), out)?,
                    _ => out.extend(r.iter().map(|&b| b as f64)),
                }
                Ok(true)
            }
        }
    }
}

impl MessagePlan {
    fn numbers(&self, pieces: &[&[u8]], out: &mut Vec<f64>) -> Result<(), DecodeError> {
        if self.flat {
            return self.flat_numbers(pieces, out);
        }
        if let Some((s, n)) = self.time {
            let mut t = Vec::with_capacity(2);
            self.fields[s].numbers(Src::Pieces(pieces), &mut t)?;
            self.fields[n].numbers(Src::Pieces(pieces), &mut t)?;
            out.push(t[0] + t[1] * 1e-9);
            return Ok(());
        }
        with_records(pieces, |records| self.fields.iter().try_for_each(|f| f.numbers(Src::Records(records), out)))
    }
}

impl MessagePlan {
    /// Calls `f` with each record of a flat message that is one of its fields, in wire order:
    /// the field's position and scalar kind.
    fn flat_each<'a>(
        &self,
        pieces: &[&'a [u8]],
        mut f: impl FnMut(usize, Scalar, Raw<'a>) -> Result<(), DecodeError>,
    ) -> Result<(), DecodeError> {
        for piece in pieces {
            let mut buf: &'a [u8] = piece;
            while !buf.is_empty() {
                let (tag, raw) = next_record(&mut buf)?;
                if let Some(k) = self.fields.iter().position(|f| f.number == tag) {
                    let ValuePlan::Scalar(s) = self.fields[k].value else { unreachable!("flat: scalars only") };
                    f(k, s, raw)?;
                }
            }
        }
        Ok(())
    }

    /// One pass over the records, each scalar's last value kept (or its default).
    fn flat_numbers(&self, pieces: &[&[u8]], out: &mut Vec<f64>) -> Result<(), DecodeError> {
        let mut vals = [0.0f64; MAX_FLAT];
        for (v, f) in vals.iter_mut().zip(&self.fields) {
            *v = f.default_number();
        }
        self.flat_each(pieces, |k, s, raw| {
            vals[k] = s.read(raw).ok_or_else(|| wrong_wire(self.fields[k].number))?;
            Ok(())
        })?;
        match self.time {
            Some((s, n)) => out.push(vals[s] + vals[n] * 1e-9),
            None => out.extend_from_slice(&vals[..self.fields.len()]),
        }
        Ok(())
    }
}

/// A path's index past what this message holds, in the tree walk's words.
pub(crate) fn not_here() -> DecodeError {
    let reason = "not in this message (an index past the end of a repeated field, or below an unset recursive field)";
    DecodeError { field: String::new(), offset: 0, reason: reason.into() }
}

impl PathPlan {
    /// Appends the path's numbers in `msg` to `out`.
    pub fn read(&self, msg: &[u8], out: &mut Vec<f64>) -> Result<(), DecodeError> {
        self.read_from(Src::Pieces(&[msg]), out)
    }

    /// Appends the path's numbers in the message `root` to `out`.
    pub fn read_from(&self, root: Src, out: &mut Vec<f64>) -> Result<(), DecodeError> {
        let mut pieces: Option<Pieces> = None;
        for step in &self.steps {
            let src = pieces.as_ref().map_or(root, |p| Src::Pieces(p.all()));
            let recs = records(src, step.number)?;
            pieces = Some(match step.index {
                Some(i) => Pieces { first: Some(*recs.all().get(i).ok_or_else(not_here)?), more: Vec::new() },
                None => recs,
            });
        }
        let src = pieces.as_ref().map_or(root, |p| Src::Pieces(p.all()));
        match self.index {
            None => self.leaf.numbers(src, out),
            Some(i) if self.leaf.element(src, i, out)? => Ok(()),
            Some(_) => Err(not_here()),
        }
    }
}

/// The plan of a whole message type, for decoding its tree; None when it holds a map, a group
/// or a recursive type (those go through `DynamicMessage`).
pub fn tree_plan(desc: &MessageDescriptor) -> Option<Arc<MessagePlan>> {
    MessagePlan::of(desc, &mut Vec::new()).map(Arc::new)
}

/// The tree of one message by its plan.
pub fn decode_tree(plan: &MessagePlan, data: &[u8]) -> Result<Value, DecodeError> {
    plan.tree(&[data], &mut Visits::for_payload(data.len()))
}

impl MessagePlan {
    /// `visits`: what the payload may still expand into (an unset message field is a whole
    /// tree of defaults).
    fn tree(&self, pieces: &[&[u8]], visits: &mut Visits) -> Result<Value, DecodeError> {
        visits.spend(1 + self.fields.len(), 0)?;
        if self.flat {
            return self.flat_tree(pieces);
        }
        if let [one] = pieces
            && let Some(tree) = self.one_pass_tree(one, visits)?
        {
            return Ok(tree);
        }
        with_records(pieces, |records| {
            let mut out = Vec::with_capacity(self.fields.len());
            for f in &self.fields {
                out.push((f.name.clone(), f.tree(Src::Records(records), visits)?));
            }
            Ok(Value::Struct(out))
        })
    }

    /// The tree of a message sent in one piece, its records read once in wire order into their
    /// fields' slots. None when a singular message field comes twice (their merge is read by
    /// the general path) or the message has more fields than the mask of seen ones holds.
    fn one_pass_tree(&self, data: &[u8], visits: &mut Visits) -> Result<Option<Value>, DecodeError> {
        if self.fields.len() > 64 {
            return Ok(None);
        }
        let mut out: Vec<(Arc<str>, Value)> = self
            .fields
            .iter()
            .map(|f| (f.name.clone(), if f.repeated { Value::Array(Vec::new()) } else { f.default.clone() }))
            .collect();
        let mut seen = 0u64;
        let mut buf = data;
        while !buf.is_empty() {
            let (tag, raw) = next_record(&mut buf)?;
            let Some(k) = self.fields.iter().position(|f| f.number == tag) else { continue };
            let f = &self.fields[k];
            let slot = &mut out[k].1;
            match (&f.value, f.repeated, raw) {
                (ValuePlan::Scalar(s), false, _) => *slot = s.value(raw).ok_or_else(|| wrong_wire(tag))?,
                (ValuePlan::Scalar(s), true, _) => {
                    let Value::Array(items) = slot else { unreachable!("a repeated field's slot is an array") };
                    f.push_scalars(*s, raw, items)?;
                }
                (ValuePlan::Text, repeated, Raw::Len(b)) => match slot {
                    Value::Array(items) if repeated => items.push(f.text(b)?),
                    _ => *slot = f.text(b)?,
                },
                (ValuePlan::Bytes, repeated, Raw::Len(b)) => match slot {
                    Value::Array(items) if repeated => items.push(Value::Bytes(b.to_vec())),
                    _ => *slot = Value::Bytes(b.to_vec()),
                },
                (ValuePlan::Message(m), true, Raw::Len(b)) => {
                    let Value::Array(items) = slot else { unreachable!("a repeated field's slot is an array") };
                    items.push(m.tree(&[b], visits)?);
                }
                (ValuePlan::Message(m), false, Raw::Len(b)) => {
                    if seen & (1 << k) != 0 {
                        return Ok(None);
                    }
                    seen |= 1 << k;
                    *slot = m.tree(&[b], visits)?;
                }
                _ => return Err(wrong_wire(tag)),
            }
        }
        // An unset singular message reads as its fields' defaults.
        for (k, f) in self.fields.iter().enumerate() {
            if let (ValuePlan::Message(m), false) = (&f.value, f.repeated)
                && seen & (1 << k) == 0
            {
                out[k].1 = m.tree(&[], visits)?;
            }
        }
        Ok(Some(Value::Struct(out)))
    }

    /// A message of singular scalars (a vector, a quaternion, a timestamp) in one pass.
    fn flat_tree(&self, pieces: &[&[u8]]) -> Result<Value, DecodeError> {
        // Every occurrence is checked (a wrong wire type anywhere fails), the last one kept.
        let mut last: [Option<Value>; MAX_FLAT] = std::array::from_fn(|_| None);
        self.flat_each(pieces, |k, s, raw| {
            last[k] = Some(s.value(raw).ok_or_else(|| wrong_wire(self.fields[k].number))?);
            Ok(())
        })?;
        let fields = self.fields.iter().zip(last);
        Ok(Value::Struct(fields.map(|(f, v)| (f.name.clone(), v.unwrap_or_else(|| f.default.clone()))).collect()))
    }
}

impl FieldPlan {
    /// A string record as the tree holds it; every occurrence must be UTF-8 (`DynamicMessage`
    /// checks each).
    fn text(&self, b: &[u8]) -> Result<Value, DecodeError> {
        String::from_utf8(b.to_vec())
            .map(Value::String)
            .map_err(|_| bad(format!("field {}: a string is not valid UTF-8", self.number)))
    }

    /// Appends the values of one record of this repeated scalar field, packed or not.
    fn push_scalars(&self, s: Scalar, raw: Raw, items: &mut Vec<Value>) -> Result<(), DecodeError> {
        match (s, raw, s.value(raw)) {
            (_, _, Some(v)) => items.push(v),
            // The common packed run (covariances, joint positions) without a match per value.
            (Scalar::Double, Raw::Len(b), None) => {
                let values = b.chunks_exact(8);
                if !values.remainder().is_empty() {
                    return Err(bad("a packed field ends inside a value".into()));
                }
                items.extend(values.map(|b| Value::F64(f64::from_le_bytes(b.try_into().expect("8 bytes")))));
            }
            (_, Raw::Len(b), None) => {
                s.packed_each(b, |r| items.push(s.value(r).expect("the raw kind is the scalar's")))?
            }
            _ => return Err(wrong_wire(self.number)),
        }
        Ok(())
    }

    fn tree(&self, src: Src, visits: &mut Visits) -> Result<Value, DecodeError> {
        let wrong = || wrong_wire(self.number);
        Ok(match (&self.value, self.repeated) {
            (ValuePlan::Scalar(s), false) => {
                let mut last = None;
                each(src, self.number, |raw| {
                    last = Some(s.value(raw).ok_or_else(wrong)?);
                    Ok(())
                })?;
                last.unwrap_or_else(|| self.default.clone())
            }
            (ValuePlan::Scalar(s), true) => {
                let mut items = Vec::new();
                each(src, self.number, |raw| self.push_scalars(*s, raw, &mut items))?;
                Value::Array(items)
            }
            (ValuePlan::Text, false) => {
                // Every occurrence must be UTF-8 (DynamicMessage checks each); the last is kept.
                let mut last = None;
                for b in self.records(src)?.all() {
                    last = Some(self.text(b)?);
                }
                last.unwrap_or_else(|| self.default.clone())
            }
            (ValuePlan::Text, true) => {
                Value::Array(self.records(src)?.all().iter().map(|b| self.text(b)).collect::<Result<_, _>>()?)
            }
            (ValuePlan::Bytes, false) => match self.records(src)?.all().last() {
                Some(b) => Value::Bytes(b.to_vec()),
                None => self.default.clone(),
            },
            (ValuePlan::Bytes, true) => {
                Value::Array(self.records(src)?.all().iter().map(|b| Value::Bytes(b.to_vec())).collect())
            }
            (ValuePlan::Message(m), false) => m.tree(self.records(src)?.all(), visits)?,
            (ValuePlan::Message(m), true) => Value::Array(
                self.records(src)?
                    .all()
                    .iter()
                    .map(|b| m.tree(std::slice::from_ref(b), visits))
                    .collect::<Result<_, _>>()?,
            ),
        })
    }
}

#[cfg(test)]
mod tests {
    use crate::decoder::MessageDecoder;
    use crate::protobuf::ProtoSchema;
    use crate::protobuf::build::{Type, field, file, message, set};
    use crate::protobuf::tests::{descriptor_set, sample};

    /// The numbers of `path` read by its wire plan and by the tree walk.
    fn both(s: &ProtoSchema, data: &[u8], path: &str) -> (Result<Vec<f64>, String>, Result<Vec<f64>, String>) {
        let mut by_plan = Vec::new();
        let plan = s.plan(path).unwrap_or_else(|| panic!("{path} has no plan"));
        let plan = plan.read(data, &mut by_plan).map(|_| by_plan).map_err(|e| e.reason);
        let by_tree = s.decode(data).map_err(|e| e.reason).and_then(|v| {
            let mut out = Vec::new();
            v.get(path).ok_or_else(|| "not in this message".to_string())?.numbers(&mut out);
            Ok(out)
        });
        (plan, by_tree)
    }

    #[test]
    fn plans_read_what_the_tree_walk_reads() {
        // A type with a map and a recursive type has no plans: its field reader walks the tree,
        // so both read alike even where DynamicMessage is lenient (the map `tags`, field 5, sent
        // with an end-group wire type, found by the protobuf_decode fuzz target).
        let s = ProtoSchema::parse("t.Sample", &descriptor_set()).unwrap();
        assert!(!s.decodes_by_plan());
        let dec = MessageDecoder::Protobuf(std::sync::Arc::new(s.clone()));
        for data in [sample(), vec![0x2c, 0x00]] {
            for path in ["stamp", "accel", "accel.y", "cov", "mode", "pts", "node.v", "tags"] {
                assert!(s.plan(path).is_none(), "{path}");
                let mut out = vec![Vec::new()];
                dec.fields(&[path]).unwrap().extract(&data, &mut out).unwrap();
                let mut want = Vec::new();
                s.decode(&data).unwrap().get(path).unwrap().numbers(&mut want);
                assert_eq!(out[0], want, "{path}");
            }
        }
        // Plans: what the tree walk reads, and an index past the end refused alike.
        let k = kinds();
        let (plan, tree) = both(&k, &[], "r_f64[2]");
        assert!(plan.unwrap_err().contains("not in this message") && tree.is_err());
        assert_eq!(both(&k, &[], "pt"), (Ok(vec![0.0, 0.0]), Ok(vec![0.0, 0.0])));
        // A group where a known field has another type (found by the same target): both refuse.
        let group_for_u32 = [0x2b, 0x2c]; // field 5 start group, end group
        assert!(k.decode(&group_for_u32).is_err() && k.decode_dynamic(&group_for_u32).is_err());
        assert!(k.plan("u32").unwrap().read(&group_for_u32, &mut Vec::new()).is_err());
        // A flat message's field first with a wrong wire type, then a right one: all refuse.
        let mut pt = Vec::new();
        key(1, 0, &mut pt); // x is a double: a varint is the wrong wire type
        varint(1, &mut pt);
        key(1, 1, &mut pt);
        pt.extend(2.0f64.to_le_bytes());
        let mut m = Vec::new();
        len(40, &pt, &mut m);
        assert!(k.decode(&m).is_err() && k.decode_dynamic(&m).is_err());
        assert!(k.plan("pt").unwrap().read(&m, &mut Vec::new()).is_err());
    }

    /// A message with every scalar kind, singular and repeated, and a nested message.
    fn kinds() -> ProtoSchema {
        let kinds = [
            ("f64", Type::Double),
            ("f32", Type::Float),
            ("i32", Type::Int32),
            ("i64", Type::Int64),
            ("u32", Type::Uint32),
            ("u64", Type::Uint64),
            ("s32", Type::Sint32),
            ("s64", Type::Sint64),
            ("x32", Type::Fixed32),
            ("x64", Type::Fixed64),
            ("sx32", Type::Sfixed32),
            ("sx64", Type::Sfixed64),
            ("ok", Type::Bool),
            ("blob", Type::Bytes),
            ("label", Type::String),
        ];
        let mut fields: Vec<_> =
            kinds.iter().enumerate().map(|(i, (n, t))| field(n, i as i32 + 1, *t, None, false)).collect();
        fields.extend(
            kinds.iter().enumerate().map(|(i, (n, t))| field(&format!("r_{n}"), i as i32 + 20, *t, None, true)),
        );
        fields.push(field("pt", 40, Type::Message, Some(".k.Pt"), false));
        let pt =
            message("Pt", vec![field("x", 1, Type::Double, None, false), field("y", 2, Type::Sint32, None, false)]);
        let set = set(vec![file("k.proto", "k", &[], vec![message("All", fields), pt])]);
        ProtoSchema::parse("k.All", &set).unwrap()
    }

    fn varint(mut v: u64, out: &mut Vec<u8>) {
        while v >= 0x80 {
            out.push(v as u8 | 0x80);
            v >>= 7;
        }
        out.push(v as u8);
    }
    fn key(number: u32, wire: u8, out: &mut Vec<u8>) {
        varint(((number as u64) << 3) | wire as u64, out);
    }
    fn len(number: u32, bytes: &[u8], out: &mut Vec<u8>) {
        key(number, 2, out);
        varint(bytes.len() as u64, out);
        out.extend_from_slice(bytes);
    }

    #[test]
    fn every_scalar_kind_packed_or_not_split_messages_and_last_wins() {
        let s = kinds();
        let mut m = Vec::new();
        key(1, 1, &mut m);
        m.extend((-2.5f64).to_le_bytes());
        key(2, 5, &mut m);
        m.extend(1.25f32.to_le_bytes());
        key(3, 0, &mut m);
        varint(-7i64 as u64, &mut m); // int32 -7, sign-extended to ten bytes
        key(4, 0, &mut m);
        varint(-(1i64 << 40) as u64, &mut m);
        key(5, 0, &mut m);
        varint(u32::MAX as u64, &mut m);
        key(6, 0, &mut m);
        varint(1 << 62, &mut m);
        key(7, 0, &mut m);
        varint(5, &mut m); // sint32 -3
        key(8, 0, &mut m);
        varint(6, &mut m); // sint64 3
        key(9, 5, &mut m);
        m.extend(7u32.to_le_bytes());
        key(10, 1, &mut m);
        m.extend(8u64.to_le_bytes());
        key(11, 5, &mut m);
        m.extend((-9i32).to_le_bytes());
        key(12, 1, &mut m);
        m.extend((-10i64).to_le_bytes());
        key(13, 0, &mut m);
        varint(1, &mut m);
        len(14, &[3, 4], &mut m);
        // Repeated: doubles packed, then one more unpacked; int32 unpacked; sint64 packed.
        let mut packed = Vec::new();
        packed.extend(1.0f64.to_le_bytes());
        packed.extend(2.0f64.to_le_bytes());
        len(20, &packed, &mut m);
        key(20, 1, &mut m);
        m.extend(3.0f64.to_le_bytes());
        key(22, 0, &mut m);
        varint(-1i64 as u64, &mut m);
        key(22, 0, &mut m);
        varint(4, &mut m);
        len(27, &[1, 2, 3], &mut m); // sint64 [-1, 1, -2]
        len(33, &[9], &mut m);
        len(33, &[8, 7], &mut m);
        // The nested message in two pieces (merged), then a later `i32` that wins.
        let mut a = Vec::new();
        key(1, 1, &mut a);
        a.extend(0.5f64.to_le_bytes());
        len(40, &a, &mut m);
        let mut b = Vec::new();
        key(2, 0, &mut b);
        varint(3, &mut b);
        len(40, &b, &mut m);
        key(3, 0, &mut m);
        varint(11, &mut m);

        let paths = [
            "f64",
            "f32",
            "i32",
            "i64",
            "u32",
            "u64",
            "s32",
            "s64",
            "x32",
            "x64",
            "sx32",
            "sx64",
            "ok",
            "blob",
            "r_f64",
            "r_i32",
            "r_s64",
            "r_blob",
            "r_blob[1]",
            "r_f64[2]",
            "pt",
            "pt.y",
            "r_u32",
        ];
        for path in paths {
            let (plan, tree) = both(&s, &m, path);
            assert_eq!(plan, tree, "{path}");
        }
        let read = |p: &str| both(&s, &m, p).0.unwrap();
        assert_eq!(read("i32"), [11.0]);
        assert_eq!(read("s32"), [-3.0]);
        assert_eq!(read("r_f64"), [1.0, 2.0, 3.0]);
        assert_eq!(read("r_s64"), [-1.0, 1.0, -2.0]);
        assert_eq!(read("pt"), [0.5, -2.0]);

        // The tree by plan is the tree through DynamicMessage, for this message, an empty one,
        // and one with a bad UTF-8 string or a wrong wire type (both refused).
        assert_eq!(s.decode(&m).unwrap(), s.decode_dynamic(&m).unwrap());
        assert_eq!(s.decode(&[]).unwrap(), s.decode_dynamic(&[]).unwrap());
        // Each singular message in one piece (the tree's one pass over the records).
        let mut one_piece = Vec::new();
        len(40, &b, &mut one_piece);
        len(20, &packed, &mut one_piece);
        len(33, &[9], &mut one_piece);
        len(15, b"ok", &mut one_piece);
        len(34, b"a", &mut one_piece);
        key(3, 0, &mut one_piece);
        varint(11, &mut one_piece);
        assert!(s.decode(&one_piece).unwrap().get("pt.y").is_some());
        assert_eq!(s.decode(&one_piece).unwrap(), s.decode_dynamic(&one_piece).unwrap());
        let mut with_text = m.clone();
        len(41, b"abc", &mut with_text); // an unknown field: skipped by both
        len(15, "zwölf".as_bytes(), &mut with_text);
        len(34, b"a", &mut with_text);
        len(34, b"b", &mut with_text);
        assert_eq!(s.decode(&with_text).unwrap(), s.decode_dynamic(&with_text).unwrap());
        let mut not_utf8 = m.clone();
        len(15, &[0xff, 0xfe], &mut not_utf8);
        assert!(s.decode(&not_utf8).is_err() && s.decode_dynamic(&not_utf8).is_err());
        // Not UTF-8, then a good string later (found by the protobuf_decode fuzz target): refused.
        len(15, b"ok", &mut not_utf8);
        assert!(s.decode(&not_utf8).is_err() && s.decode_dynamic(&not_utf8).is_err());
        let mut wrong = m.clone();
        key(1, 0, &mut wrong);
        varint(1, &mut wrong);
        assert!(s.decode(&wrong).is_err() && s.decode_dynamic(&wrong).is_err());

        // Through the decoder's field reader, columns as the tree walk gives them.
        let dec = MessageDecoder::Protobuf(std::sync::Arc::new(s.clone()));
        let r = dec.fields(&["pt", "r_f64[1]"]).unwrap();
        let mut out = vec![Vec::new(); 2];
        r.extract(&m, &mut out).unwrap();
        assert_eq!(out, [vec![0.5, -2.0], vec![2.0]]);
        // A wrong wire type for a field the path reads fails and appends nothing.
        let mut bad = m.clone();
        key(40, 0, &mut bad);
        varint(1, &mut bad);
        let e = r.extract(&bad, &mut out).unwrap_err();
        assert!(e.field == "pt" && e.reason.contains("wire type"), "{e:?}");
        assert_eq!(out, [vec![0.5, -2.0], vec![2.0]]);
    }
}
