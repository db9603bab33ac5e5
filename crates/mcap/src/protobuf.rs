//! Protobuf messages in MCAP: schema encoding "protobuf" (the schema's name is the full message
//! name, its data a binary FileDescriptorSet holding every file it imports) and message encoding
//! "protobuf". Decoded dynamically with `prost-reflect` into the same [`Value`] tree as ROS
//! messages: fields by their proto `name` in declaration order, unset fields as their defaults
//! (proto3 leaves defaults off the wire), enums as numbers, maps as lists of `{key, value}`
//! sorted by key. A `google.protobuf.Timestamp` (`seconds`, `nanos`) gives seconds like a ROS
//! time does.
use std::collections::HashMap;
use std::sync::Arc;

use prost_reflect::{
    DescriptorPool, DynamicMessage, FieldDescriptor, Kind, MessageDescriptor, ReflectMessage, Value as PValue,
};

use super::cdr::{DecodeError, Visits};
use super::field_path::{FieldPathError, PathProblem};
use super::msgdef::{MAX_DEPTH, SchemaError};
use super::value::Value;

/// A message type with the pool it came from.
#[derive(Debug, Clone)]
pub struct ProtoSchema {
    desc: MessageDescriptor,
    /// Field names per message (full name → names in field order), shared by every tree built.
    names: HashMap<String, Arc<[Arc<str>]>>,
    /// The type's wire plan, when it has no map, group or recursion.
    plan: Option<Arc<super::protobuf_wire::MessagePlan>>,
}

impl ProtoSchema {
    /// `name` is the message's full name (`pkg.Msg`), `data` a serialized FileDescriptorSet.
    pub fn parse(name: &str, data: &[u8]) -> Result<ProtoSchema, SchemaError> {
        let error = |reason: String| SchemaError { msg: name.to_string(), line: 0, reason };
        check_imports(data).map_err(error)?;
        // prost-reflect 0.16 can panic while describing some malformed sets (an index out of
        // bounds in its error path, found by fuzz/protobuf_decode): a bad schema is an error.
        let pool = std::panic::catch_unwind(|| DescriptorPool::decode(data))
            .map_err(|_| error("the FileDescriptorSet does not parse (the descriptor reader failed on it)".into()))?
            .map_err(|e| error(format!("the FileDescriptorSet does not parse: {e}")))?;
        let desc = pool.get_message_by_name(name.trim_start_matches('.')).ok_or_else(|| {
            let mut have: Vec<String> = pool.all_messages().map(|m| m.full_name().to_string()).take(20).collect();
            have.sort();
            error(format!("the FileDescriptorSet has no message {name} (it has: {})", have.join(", ")))
        })?;
        // Every type the root uses: an unset field's default is expanded from its own type down.
        let mut used = vec![desc.clone()];
        let mut i = 0;
        while let Some(m) = used.get(i).cloned() {
            for f in m.fields() {
                if let Kind::Message(t) = f.kind()
                    && !used.contains(&t)
                {
                    used.push(t);
                }
            }
            i += 1;
        }
        if used.iter().any(|m| expanded(m, &mut Vec::new(), &mut { super::msgdef::MAX_FIELDS }).is_none()) {
            return Err(error(format!(
                "one message holds more than {} fields once its nested types are expanded (a type used many times over at many levels)",
                super::msgdef::MAX_FIELDS
            )));
        }
        let names = pool
            .all_messages()
            .map(|m| (m.full_name().to_string(), m.fields().map(|f| Arc::from(f.name())).collect()))
            .collect();
        let plan = super::protobuf_wire::tree_plan(&desc);
        Ok(ProtoSchema { desc, names, plan })
    }

    pub fn full_name(&self) -> &str {
        self.desc.full_name()
    }

    /// The message's value tree: by the type's wire plan, or through `DynamicMessage` for a type
    /// with a map, a group or recursion.
    pub fn decode(&self, data: &[u8]) -> Result<Value, DecodeError> {
        match &self.plan {
            Some(plan) => super::protobuf_wire::decode_tree(plan, data),
            None => self.decode_dynamic(data),
        }
    }

    /// Whether [`decode`](Self::decode) reads by the type's wire plan (a type with no map, group
    /// or recursion) rather than through `DynamicMessage`.
    pub fn decodes_by_plan(&self) -> bool {
        self.plan.is_some()
    }

    /// The value tree through prost-reflect's `DynamicMessage` (what the plans are checked against).
    pub fn decode_dynamic(&self, data: &[u8]) -> Result<Value, DecodeError> {
        let msg = DynamicMessage::decode(self.desc.clone(), data).map_err(|e| DecodeError {
            field: String::new(),
            offset: 0,
            reason: format!("invalid protobuf: {e}"),
        })?;
        self.message(&msg, 0, &mut Visits::for_payload(data.len()))
    }

    /// Checks a field path against the message type, so a recipe's typo is caught before any
    /// message is read; the error lists the fields that exist.
    pub fn check_path(&self, path: &str) -> Result<(), FieldPathError> {
        let err = |problem| FieldPathError::new(path, problem);
        let mut msg = Some(self.desc.clone());
        let mut last: Option<FieldDescriptor> = None;
        for part in path.split('.') {
            let (name, index) = super::value::split_index(part)
                .ok_or_else(|| err(PathProblem::BadSegment { segment: part.to_string() }))?;
            let Some(m) = msg.take() else {
                return Err(err(PathProblem::InsideLeaf { name: name.to_string(), inside: None }));
            };
            let f = m.get_field_by_name(name).ok_or_else(|| {
                let fields = m.fields().map(|f| f.name().to_string()).collect();
                err(PathProblem::NoField { message: m.full_name().to_string(), name: name.to_string(), fields })
            })?;
            if index.is_some() && !f.is_list() {
                return Err(err(PathProblem::NotArray { name: name.to_string(), repeated: true }));
            }
            msg = match f.kind() {
                Kind::Message(m) if !f.is_map() && (index.is_some() || !f.is_list()) => Some(m),
                _ => None,
            };
            last = Some(f);
        }
        match last.map(|f| f.kind()) {
            Some(Kind::String) => Err(err(PathProblem::NotNumeric { kind: "string".into() })),
            _ => Ok(()),
        }
    }

    /// The wire plan of a checked path (None: read it from the decoded tree). Only a type that
    /// decodes by plan has path plans, so the field reader and the tree always agree (prost-reflect
    /// reads a map field's record of any wire type as length-delimited; the plans would not).
    pub fn plan(&self, path: &str) -> Option<super::protobuf_wire::PathPlan> {
        self.plan.as_ref()?;
        super::protobuf_wire::compile(&self.desc, path)
    }

    /// Every leaf a field path can name, as `path: type` (`stamp: google.protobuf.Timestamp`,
    /// `cov: double[]`, `pts[].x: double`); a recursive type's second appearance is a leaf.
    pub fn field_paths(&self) -> Vec<String> {
        let mut out = Vec::new();
        list(&self.desc, "", &mut vec![self.desc.full_name().to_string()], &mut out);
        out
    }

    fn field_names(&self, desc: &MessageDescriptor) -> Arc<[Arc<str>]> {
        match self.names.get(desc.full_name()) {
            Some(n) => n.clone(),
            None => desc.fields().map(|f| Arc::from(f.name())).collect(),
        }
    }

    /// `visits`: what the payload may still expand into (an unset message field is a whole tree
    /// of defaults).
    fn message(&self, msg: &DynamicMessage, depth: usize, visits: &mut Visits) -> Result<Value, DecodeError> {
        let desc = msg.descriptor();
        if depth > MAX_DEPTH {
            return Err(too_deep(&desc));
        }
        visits.spend(1 + desc.fields().len(), 0)?;
        let names = self.field_names(&desc);
        let mut out = Vec::with_capacity(names.len());
        for (f, name) in desc.fields().zip(names.iter()) {
            let v = match (f.kind(), f.is_list() || f.is_map(), msg.has_field(&f)) {
                // An unset message field reads as its default, built from the type (not from
                // `get_field`, whose defaults would recurse forever in a recursive type).
                (Kind::Message(m), false, false) => self.default_message(&m, depth + 1, &mut Vec::new(), visits),
                _ => self.value(&f, &msg.get_field(&f), depth, visits),
            }
            .map_err(|e| e.within(name, None))?;
            out.push((name.clone(), v));
        }
        Ok(Value::Struct(out))
    }

    /// The default of an unset message field: every field at its default, and a field whose type
    /// is already being built (a recursive type) as an empty struct, so the tree stays finite.
    fn default_message(
        &self,
        desc: &MessageDescriptor,
        depth: usize,
        building: &mut Vec<String>,
        visits: &mut Visits,
    ) -> Result<Value, DecodeError> {
        if depth > MAX_DEPTH {
            return Err(too_deep(desc));
        }
        visits.spend(1 + desc.fields().len(), 0)?;
        if building.iter().any(|n| n == desc.full_name()) {
            return Ok(Value::Struct(Vec::new()));
        }
        building.push(desc.full_name().to_string());
        let names = self.field_names(desc);
        let mut out = Vec::with_capacity(names.len());
        for (f, name) in desc.fields().zip(names.iter()) {
            let v = match f.kind() {
                Kind::Message(m) if !f.is_list() && !f.is_map() => {
                    self.default_message(&m, depth + 1, building, visits)?
                }
                _ => self.value(&f, &f.default_value(), depth, visits)?,
            };
            out.push((name.clone(), v));
        }
        building.pop();
        Ok(Value::Struct(out))
    }

    fn value(&self, f: &FieldDescriptor, v: &PValue, depth: usize, visits: &mut Visits) -> Result<Value, DecodeError> {
        Ok(match v {
            PValue::Bool(b) => Value::Bool(*b),
            PValue::I32(x) => Value::I64(*x as i64),
            PValue::I64(x) => Value::I64(*x),
            PValue::U32(x) => Value::U64(*x as u64),
            PValue::U64(x) => Value::U64(*x),
            PValue::F32(x) => Value::F32(*x),
            PValue::F64(x) => Value::F64(*x),
            PValue::String(s) => Value::String(s.clone()),
            PValue::Bytes(b) => Value::Bytes(b.to_vec()),
            PValue::EnumNumber(n) => Value::I64(*n as i64),
            PValue::Message(m) => self.message(m, depth + 1, visits)?,
            PValue::List(items) => Value::Array(
                items
                    .iter()
                    .enumerate()
                    .map(|(i, x)| self.value(f, x, depth, visits).map_err(|e| e.within("", Some(i))))
                    .collect::<Result<_, _>>()?,
            ),
            PValue::Map(map) => {
                let Kind::Message(entry) = f.kind() else { unreachable!("a map field's kind is its entry message") };
                let names = self.field_names(&entry);
                let (kf, vf) = (entry.map_entry_key_field(), entry.map_entry_value_field());
                let mut pairs: Vec<_> = map.iter().collect();
                pairs.sort_by(|a, b| a.0.cmp(b.0));
                let mut items = Vec::with_capacity(pairs.len());
                for (k, x) in pairs {
                    let key = self.value(&kf, &PValue::from(k.clone()), depth, visits)?;
                    items.push(Value::Struct(vec![
                        (names[0].clone(), key),
                        (names[1].clone(), self.value(&vf, x, depth + 1, visits)?),
                    ]));
                }
                Value::Array(items)
            }
        })
    }
}

/// Refuses a set whose files import each other in a cycle, or name a public import that is not
/// one of their imports, before prost-reflect reads it: prost-reflect 0.16 follows public imports
/// without checking for a cycle, and overflows the stack on one (found by fuzz/protobuf_decode).
/// protoc refuses both.
fn check_imports(data: &[u8]) -> Result<(), String> {
    use prost_reflect::prost::Message;
    let set = prost_reflect::prost_types::FileDescriptorSet::decode(data)
        .map_err(|e| format!("the FileDescriptorSet does not parse: {e}"))?;
    let name = |i: usize| set.file[i].name().to_string();
    let index: HashMap<&str, usize> = set.file.iter().enumerate().rev().map(|(i, f)| (f.name(), i)).collect();
    for (i, f) in set.file.iter().enumerate() {
        if let Some(&p) =
            f.public_dependency.iter().find(|&&p| usize::try_from(p).map_or(true, |p| p >= f.dependency.len()))
        {
            return Err(format!(
                "file {:?} names public import {p}, but it has {} imports",
                name(i),
                f.dependency.len()
            ));
        }
    }
    // Depth-first over the imports: a file met again while its own imports are being walked
    // closes a cycle.
    #[derive(Clone, Copy, PartialEq)]
    enum Mark {
        New,
        Open,
        Done,
    }
    let mut mark = vec![Mark::New; set.file.len()];
    for root in 0..set.file.len() {
        if mark[root] != Mark::New {
            continue;
        }
        let mut stack = vec![(root, 0usize)];
        mark[root] = Mark::Open;
        while let Some((f, next)) = stack.last_mut() {
            let (f, k) = (*f, *next);
            *next += 1;
            match set.file[f].dependency.get(k) {
                None => {
                    mark[f] = Mark::Done;
                    stack.pop();
                }
                Some(dep) => match index.get(dep.as_str()).map(|&d| (d, mark[d])) {
                    Some((d, Mark::Open)) => {
                        let mut path: Vec<String> = stack.iter().map(|&(x, _)| format!("{:?}", name(x))).collect();
                        let start = stack.iter().position(|&(x, _)| x == d).unwrap_or(0);
                        path.drain(..start);
                        path.push(format!("{:?}", name(d)));
                        return Err(format!("its files import each other in a cycle: {}", path.join(" imports ")));
                    }
                    Some((d, Mark::New)) => {
                        mark[d] = Mark::Open;
                        stack.push((d, 0));
                    }
                    // Done, or not in the set (prost-reflect names a missing import).
                    _ => {}
                },
            }
        }
    }
    Ok(())
}

/// Counts the fields of `desc` with every message field's type expanded (repeated ones once), a
/// type already being expanded above counted as one field, as the default tree and the wire plan
/// are built; None once more than `left` were counted.
fn expanded(desc: &MessageDescriptor, building: &mut Vec<String>, left: &mut usize) -> Option<()> {
    building.push(desc.full_name().to_string());
    for f in desc.fields() {
        *left = left.checked_sub(1)?;
        if let Kind::Message(m) = f.kind()
            && !building.iter().any(|n| n == m.full_name())
        {
            expanded(&m, building, left)?;
        }
    }
    building.pop();
    Some(())
}

fn list(desc: &MessageDescriptor, prefix: &str, building: &mut Vec<String>, out: &mut Vec<String>) {
    for f in desc.fields() {
        if out.len() >= super::msgdef::MAX_LISTED {
            return;
        }
        let dims = if f.is_list() { "[]" } else { "" };
        let path = format!("{prefix}{}", f.name());
        match f.kind() {
            Kind::Message(m) if f.is_map() => {
                let (k, v) = (m.map_entry_key_field(), m.map_entry_value_field());
                out.push(format!("{path}: map<{}, {}> ([].key, [].value)", kind_name(&k.kind()), kind_name(&v.kind())))
            }
            Kind::Message(m)
                if m.full_name() == "google.protobuf.Timestamp"
                    || m.full_name() == "google.protobuf.Duration"
                    || building.iter().any(|n| n == m.full_name()) =>
            {
                out.push(format!("{path}: {}{dims}", m.full_name()))
            }
            Kind::Message(m) => {
                building.push(m.full_name().to_string());
                list(&m, &format!("{path}{dims}."), building, out);
                building.pop();
            }
            k => out.push(format!("{path}: {}{dims}", kind_name(&k))),
        }
    }
}

fn kind_name(k: &Kind) -> String {
    match k {
        Kind::Message(m) => m.full_name().to_string(),
        Kind::Enum(e) => format!("enum {}", e.full_name()),
        k => format!("{k:?}").to_lowercase(),
    }
}

fn too_deep(desc: &MessageDescriptor) -> DecodeError {
    DecodeError {
        field: String::new(),
        offset: 0,
        reason: format!("{} nests deeper than {MAX_DEPTH} levels", desc.full_name()),
    }
}

/// FileDescriptorSets built in code, as `protoc --include_imports --descriptor_set_out` would
/// write them: for tests, benches and fuzz targets that need a schema without protoc.
pub mod build {
    use prost_reflect::prost::Message;
    use prost_reflect::prost_types::field_descriptor_proto::Label;
    pub use prost_reflect::prost_types::field_descriptor_proto::Type;
    use prost_reflect::prost_types::{
        DescriptorProto, FieldDescriptorProto, FileDescriptorProto, FileDescriptorSet, MessageOptions,
    };

    /// A field; `type_name` (`.pkg.Msg`) for message and enum fields.
    pub fn field(name: &str, number: i32, ty: Type, type_name: Option<&str>, repeated: bool) -> FieldDescriptorProto {
        FieldDescriptorProto {
            name: Some(name.into()),
            number: Some(number),
            label: Some(if repeated { Label::Repeated } else { Label::Optional } as i32),
            r#type: Some(ty as i32),
            type_name: type_name.map(str::to_string),
            ..Default::default()
        }
    }

    /// Fields of one type numbered from 1.
    pub fn fields(names: &[&str], ty: Type) -> Vec<FieldDescriptorProto> {
        names.iter().enumerate().map(|(i, n)| field(n, i as i32 + 1, ty, None, false)).collect()
    }

    pub fn message(name: &str, fields: Vec<FieldDescriptorProto>) -> DescriptorProto {
        DescriptorProto { name: Some(name.into()), field: fields, ..Default::default() }
    }

    /// The nested entry message of a `map<K, V>` field named after it.
    pub fn map_entry(name: &str, key: Type, value: Type) -> DescriptorProto {
        let mut m = message(name, vec![field("key", 1, key, None, false), field("value", 2, value, None, false)]);
        m.options = Some(MessageOptions { map_entry: Some(true), ..Default::default() });
        m
    }

    /// A proto3 file of `package`.
    pub fn file(name: &str, package: &str, dependency: &[&str], messages: Vec<DescriptorProto>) -> FileDescriptorProto {
        FileDescriptorProto {
            name: Some(name.into()),
            package: Some(package.into()),
            syntax: Some("proto3".into()),
            dependency: dependency.iter().map(|d| d.to_string()).collect(),
            message_type: messages,
            ..Default::default()
        }
    }

    /// google/protobuf/timestamp.proto's `Timestamp`.
    pub fn timestamp_file() -> FileDescriptorProto {
        let ts = message(
            "Timestamp",
            vec![field("seconds", 1, Type::Int64, None, false), field("nanos", 2, Type::Int32, None, false)],
        );
        file("google/protobuf/timestamp.proto", "google.protobuf", &[], vec![ts])
    }

    pub fn set(files: Vec<FileDescriptorProto>) -> Vec<u8> {
        FileDescriptorSet { file: files }.encode_to_vec()
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use prost_reflect::prost::Message;
    use prost_reflect::prost_types::{EnumDescriptorProto, EnumValueDescriptorProto};

    use super::build::{Type, field, fields, file, map_entry, message, set, timestamp_file};
    use super::*;

    /// `t.Sample`: a Timestamp, a string, a nested message, repeated doubles and messages, a map,
    /// an enum and a recursive type.
    pub(crate) fn descriptor_set() -> Vec<u8> {
        let mut sample = message(
            "Sample",
            vec![
                field("stamp", 1, Type::Message, Some(".google.protobuf.Timestamp"), false),
                field("frame", 2, Type::String, None, false),
                field("accel", 3, Type::Message, Some(".t.Vec3"), false),
                field("cov", 4, Type::Double, None, true),
                field("tags", 5, Type::Message, Some(".t.Sample.TagsEntry"), true),
                field("mode", 6, Type::Enum, Some(".t.Mode"), false),
                field("node", 7, Type::Message, Some(".t.Node"), false),
                field("pts", 8, Type::Message, Some(".t.Vec3"), true),
            ],
        );
        sample.nested_type.push(map_entry("TagsEntry", Type::String, Type::Int32));
        let node = message(
            "Node",
            vec![field("child", 1, Type::Message, Some(".t.Node"), false), field("v", 2, Type::Int32, None, false)],
        );
        let mut t = file(
            "t.proto",
            "t",
            &["google/protobuf/timestamp.proto"],
            vec![message("Vec3", fields(&["x", "y", "z"], Type::Double)), sample, node],
        );
        t.enum_type.push(EnumDescriptorProto {
            name: Some("Mode".into()),
            value: ["IDLE", "RUN"]
                .iter()
                .enumerate()
                .map(|(i, n)| EnumValueDescriptorProto {
                    name: Some(n.to_string()),
                    number: Some(i as i32),
                    ..Default::default()
                })
                .collect(),
            ..Default::default()
        });
        set(vec![timestamp_file(), t])
    }

    /// A `t.Sample` with stamp 12.25 s, accel.y = 2, cov [1, -1], tags {b: 2, a: 1}, mode RUN,
    /// node.child.v = 5 and accel.x, frame and pts left unset.
    pub(crate) fn sample() -> Vec<u8> {
        let s = ProtoSchema::parse("t.Sample", &descriptor_set()).unwrap();
        let pool = s.desc.parent_pool().clone();
        let mut m = DynamicMessage::new(s.desc.clone());
        let mut stamp = DynamicMessage::new(pool.get_message_by_name("google.protobuf.Timestamp").unwrap());
        stamp.set_field_by_name("seconds", PValue::I64(12));
        stamp.set_field_by_name("nanos", PValue::I32(250_000_000));
        m.set_field_by_name("stamp", PValue::Message(stamp));
        let mut accel = DynamicMessage::new(pool.get_message_by_name("t.Vec3").unwrap());
        accel.set_field_by_name("y", PValue::F64(2.0));
        m.set_field_by_name("accel", PValue::Message(accel));
        m.set_field_by_name("cov", PValue::List(vec![PValue::F64(1.0), PValue::F64(-1.0)]));
        let tags = [("b", 2), ("a", 1)]
            .into_iter()
            .map(|(k, v)| (prost_reflect::MapKey::String(k.into()), PValue::I32(v)))
            .collect();
        m.set_field_by_name("tags", PValue::Map(tags));
        m.set_field_by_name("mode", PValue::EnumNumber(1));
        let node_desc = pool.get_message_by_name("t.Node").unwrap();
        let mut child = DynamicMessage::new(node_desc.clone());
        child.set_field_by_name("v", PValue::I32(5));
        let mut node = DynamicMessage::new(node_desc);
        node.set_field_by_name("child", PValue::Message(child));
        m.set_field_by_name("node", PValue::Message(node));
        m.encode_to_vec()
    }

    #[test]
    fn decodes_by_field_name_with_defaults_maps_enums_and_timestamps() {
        let s = ProtoSchema::parse("t.Sample", &descriptor_set()).unwrap();
        let v = s.decode(&sample()).unwrap();
        assert_eq!(v.get("stamp").unwrap().as_f64(), Some(12.25));
        assert_eq!(v.get("accel.x"), Some(&Value::F64(0.0)));
        assert_eq!(v.get("accel.y"), Some(&Value::F64(2.0)));
        assert_eq!(v.get("frame").and_then(Value::as_str), Some(""));
        assert_eq!(v.get("cov").unwrap().to_f64s().unwrap(), [1.0, -1.0]);
        assert_eq!(v.get("tags[0].key").and_then(Value::as_str), Some("a"));
        assert_eq!(v.get("tags[1].value"), Some(&Value::I64(2)));
        assert_eq!(v.get("mode"), Some(&Value::I64(1)));
        assert_eq!(v.get("node.child.v"), Some(&Value::I64(5)));
        // The unset grandchild of a recursive type expands one level, then stops.
        assert_eq!(
            v.get("node.child.child"),
            Some(&Value::Struct(vec![(Arc::from("child"), Value::Struct(vec![])), (Arc::from("v"), Value::I64(0))]))
        );
        assert_eq!(v.get("pts"), Some(&Value::Array(vec![])));

        let dec =
            super::super::MessageDecoder::for_channel("protobuf", Some(("t.Sample", "protobuf", &descriptor_set())))
                .unwrap();
        let paths = ["stamp", "accel", "cov[1]", "mode", "stamp.nanos"];
        let r = dec.fields(&paths).unwrap();
        let mut out = vec![Vec::new(); paths.len()];
        r.extract(&sample(), &mut out).unwrap();
        assert_eq!(out, [vec![12.25], vec![0.0, 2.0, 0.0], vec![-1.0], vec![1.0], vec![250_000_000.0]]);
        for bad in ["nope", "frame", "accel[0]", "accel.w", "cov.x"] {
            assert!(dec.fields(&[bad]).is_err(), "{bad}");
        }
        let listed = s.field_paths();
        for want in [
            "stamp: google.protobuf.Timestamp",
            "accel.y: double",
            "cov: double[]",
            "tags: map<string, int32> ([].key, [].value)",
            "mode: enum t.Mode",
            "node.child: t.Node",
            "node.v: int32",
            "pts[].z: double",
        ] {
            assert!(listed.iter().any(|l| l == want), "{want} not in {listed:?}");
        }
        let r = dec.fields(&["pts[3]"]).unwrap();
        assert!(r.extract(&sample(), &mut [Vec::new()]).is_err());
    }

    #[test]
    fn import_cycles_are_refused_before_the_library_follows_them() {
        // Found by fuzz/protobuf_decode: a nameless file importing "" (itself) publicly, with
        // public imports past its one import; prost-reflect recursed until the stack ran out.
        let found = [0x0a, 0x09, 0x50, 0xe0, 0x00, 0x50, 0x50, 0x50, 0x00, 0x1a, 0x00];
        let e = ProtoSchema::parse("f.Node", &found).unwrap_err();
        assert!(e.reason.contains("public import 96, but it has 1 imports"), "{e}");
        let in_range = [0x0a, 0x04, 0x50, 0x00, 0x1a, 0x00];
        let e = ProtoSchema::parse("f.Node", &in_range).unwrap_err();
        assert!(e.reason.contains(r#"import each other in a cycle: "" imports """#), "{e}");
        // a.proto → b.proto → c.proto → a.proto, publicly.
        let mut files = Vec::new();
        for (name, dep) in [("a.proto", "b.proto"), ("b.proto", "c.proto"), ("c.proto", "a.proto")] {
            let mut f = file(name, "p", &[dep], vec![message(&name[..1].to_uppercase(), vec![])]);
            f.public_dependency = vec![0];
            files.push(f);
        }
        let e = ProtoSchema::parse("p.A", &set(files)).unwrap_err();
        assert!(e.reason.contains(r#"cycle: "a.proto" imports "b.proto" imports "c.proto" imports "a.proto""#), "{e}");
        // Imports that form no cycle (a diamond) are fine.
        let leaf = file("d.proto", "p", &[], vec![message("D", vec![field("x", 1, Type::Double, None, false)])]);
        let b = file(
            "b.proto",
            "p",
            &["d.proto"],
            vec![message("B", vec![field("d", 1, Type::Message, Some(".p.D"), false)])],
        );
        let c = file(
            "c.proto",
            "p",
            &["d.proto"],
            vec![message("C", vec![field("d", 1, Type::Message, Some(".p.D"), false)])],
        );
        let a = file(
            "a.proto",
            "p",
            &["b.proto", "c.proto"],
            vec![message(
                "A",
                vec![
                    field("b", 1, Type::Message, Some(".p.B"), false),
                    field("c", 2, Type::Message, Some(".p.C"), false),
                ],
            )],
        );
        assert!(ProtoSchema::parse("p.A", &set(vec![leaf, b, c, a])).is_ok());
    }

    /// A fuzzed FileDescriptorSet on which prost-reflect panics while building its error.
    #[test]
    fn a_descriptor_set_the_library_panics_on_is_an_error() {
        let set = include_bytes!("../tests/data/descriptor_panic.bin");
        let e = ProtoSchema::parse("f.Node", set).unwrap_err();
        assert!(e.reason.contains("does not parse"), "{e}");
    }

    #[test]
    fn bad_descriptors_and_bad_bytes_are_errors() {
        let e = ProtoSchema::parse("t.Missing", &descriptor_set()).unwrap_err();
        assert!(e.reason.contains("no message t.Missing") && e.reason.contains("t.Sample"), "{e}");
        assert!(ProtoSchema::parse("t.Sample", b"\xff\xff\xff").unwrap_err().reason.contains("does not parse"));
        let s = ProtoSchema::parse("t.Sample", &descriptor_set()).unwrap();
        let good = sample();
        let e = s.decode(&good[..good.len() - 1]).unwrap_err();
        assert!(e.reason.contains("invalid protobuf"), "{e}");
        // A string length past the end of the buffer.
        assert!(s.decode(&[0x12, 0xff, 0x01, b'a']).is_err());
        for i in 0..good.len() {
            let mut bad = good.clone();
            bad[i] ^= 0x5a;
            let _ = s.decode(&bad);
            let _ = s.decode(&good[..i]);
        }
        // Nesting deeper than the limit: node.child.child... 100 levels.
        let mut deep = Vec::new();
        for _ in 0..100 {
            let mut outer = vec![0x0a];
            let mut n = deep.len();
            while n >= 0x80 {
                outer.push((n as u8) | 0x80);
                n >>= 7;
            }
            outer.push(n as u8);
            outer.extend(deep);
            deep = outer;
        }
        let node = ProtoSchema::parse("t.Node", &descriptor_set()).unwrap();
        let e = node.decode(&deep).unwrap_err();
        assert!(e.reason.contains("deeper than") || e.reason.contains("recursion"), "{e}");
    }

    /// `fan` fields of T1 in the root, of T2 in each T1, ... `depth` levels down (`cycle`: the last
    /// type holds the root again, a recursive type).
    fn nested(fan: usize, depth: usize, cycle: bool) -> Vec<u8> {
        let uses = |t: usize| {
            (0..fan)
                .map(|i| field(&format!("f{i}"), i as i32 + 1, Type::Message, Some(&format!(".p.T{t}")), false))
                .collect()
        };
        let mut msgs =
            vec![message("T0", uses(1)), message("Many", vec![field("xs", 1, Type::Message, Some(".p.T1"), true)])];
        for t in 1..depth {
            msgs.push(message(&format!("T{t}"), uses(t + 1)));
        }
        let last = if cycle { uses(0) } else { vec![field("x", 1, Type::Double, None, false)] };
        msgs.push(message(&format!("T{depth}"), last));
        set(vec![file("p.proto", "p", &[], msgs)])
    }

    #[test]
    fn a_type_that_expands_past_the_limit_is_refused_when_read() {
        let t = std::time::Instant::now();
        for cycle in [false, true] {
            let e = ProtoSchema::parse("p.T0", &nested(2, 40, cycle)).unwrap_err();
            assert!(e.reason.contains("more than 65536 fields"), "{e}");
        }
        // Three types each holding the other two twice: a recursive type, refused too.
        let e = ProtoSchema::parse("p.T0", &nested(3, 12, true)).unwrap_err();
        assert!(e.reason.contains("more than 65536 fields"), "{e}");
        assert!(t.elapsed().as_secs_f64() < 1.0, "refused early: {:?}", t.elapsed());
        // 2^10 leaves decode, by plan and through DynamicMessage alike.
        let s = ProtoSchema::parse("p.T0", &nested(2, 10, false)).unwrap();
        let (a, b) = (s.decode(&[]).unwrap(), s.decode_dynamic(&[]).unwrap());
        assert_eq!(a, b);
        let mut leaves = Vec::new();
        a.numbers(&mut leaves);
        assert_eq!(leaves.len(), 1 << 10);
        // 2,000 empty elements of a 2^13-leaf type in 4,000 bytes: 30 million values, refused.
        let s = ProtoSchema::parse("p.Many", &nested(2, 14, false)).unwrap();
        let data: Vec<u8> = [0x0a, 0x00].repeat(2000);
        let t = std::time::Instant::now();
        for e in [s.decode(&data).unwrap_err(), s.decode_dynamic(&data).unwrap_err()] {
            assert!(e.reason.contains("4000-byte message expands into more than"), "{e}");
        }
        assert!(t.elapsed().as_secs_f64() < 1.0, "refused early: {:?}", t.elapsed());
        assert_eq!(s.decode(&[0x0a, 0x00]).unwrap(), s.decode_dynamic(&[0x0a, 0x00]).unwrap());
    }
}
