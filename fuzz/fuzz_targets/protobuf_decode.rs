//! Protobuf FileDescriptorSets and messages on arbitrary bytes must return errors, never panic,
//! hang or allocate without bound: a fixed descriptor (every field kind, a map, a recursive
//! type) with fuzzed messages, or a fuzzed descriptor with a fuzzed message. The decoder comes
//! from cassette-mcap alone.
#![no_main]

use std::sync::OnceLock;

use cassette_mcap::protobuf;
use libfuzzer_sys::fuzz_target;
use protobuf::build::{Type, field, file, map_entry, message, set};

/// `f.Node`: scalars of each wire type, strings, bytes, packed and unpacked repeats, a map and
/// a recursive child.
fn descriptor_set() -> Vec<u8> {
    let mut node = message(
        "Node",
        vec![
            field("child", 1, Type::Message, Some(".f.Node"), false),
            field("d", 2, Type::Double, None, false),
            field("f", 3, Type::Float, None, true),
            field("s32", 4, Type::Sint32, None, false),
            field("u64", 5, Type::Fixed64, None, true),
            field("name", 6, Type::String, None, false),
            field("blob", 7, Type::Bytes, None, false),
            field("kids", 8, Type::Message, Some(".f.Node"), true),
            field("gains", 9, Type::Message, Some(".f.Node.GainsEntry"), true),
            field("flag", 10, Type::Bool, None, false),
        ],
    );
    node.nested_type.push(map_entry("GainsEntry", Type::String, Type::Double));
    set(vec![file("f.proto", "f", &[], vec![node])])
}

fn exercise(s: &protobuf::ProtoSchema, payload: &[u8]) {
    let _ = s.decode(payload);
    let _ = s.field_paths();
    for p in ["child.d", "kids[1].f", "gains", "name", "nope"] {
        let _ = s.check_path(p);
    }
}

fuzz_target!(|data: &[u8]| {
    static KNOWN: OnceLock<protobuf::ProtoSchema> = OnceLock::new();
    let Some((&sel, rest)) = data.split_first() else { return };
    if sel % 2 == 0 {
        let s =
            KNOWN.get_or_init(|| protobuf::ProtoSchema::parse("f.Node", &descriptor_set()).expect("known descriptor"));
        exercise(s, rest);
        return;
    }
    let (len, rest) = match rest.split_first_chunk::<2>() {
        Some((l, r)) => (u16::from_le_bytes(*l) as usize, r),
        None => return,
    };
    let (set, payload) = rest.split_at(len.min(rest.len()));
    if let Ok(s) = protobuf::ProtoSchema::parse("f.Node", set) {
        exercise(&s, payload);
    }
});
