//! Protobuf FileDescriptorSets and messages on arbitrary bytes must return errors, never panic,
//! hang or allocate without bound, and the field reader's wire plans must read what the decoded
//! tree holds wherever the tree decodes: a fixed descriptor (every field kind, a map, a recursive
//! type) with fuzzed messages, or a fuzzed descriptor with a fuzzed message. The decoder comes
//! from cassette-mcap alone.
#![no_main]

use std::sync::OnceLock;

use cassette_mcap::protobuf;
use cassette_mcap::value::Value;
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
    // A type with no map or recursion, which decodes by its wire plan.
    let flat = message(
        "Flat",
        vec![
            field("d", 1, Type::Double, None, false),
            field("f", 2, Type::Float, None, true),
            field("s64", 3, Type::Sint64, None, false),
            field("u32", 4, Type::Uint32, None, true),
            field("name", 5, Type::String, None, false),
            field("tags", 6, Type::String, None, true),
            field("blob", 7, Type::Bytes, None, false),
            field("pt", 8, Type::Message, Some(".f.Pt"), false),
            field("pts", 9, Type::Message, Some(".f.Pt"), true),
            field("flag", 10, Type::Bool, None, false),
            field("x64", 11, Type::Sfixed64, None, true),
        ],
    );
    let pt = message("Pt", vec![field("x", 1, Type::Double, None, false), field("i", 2, Type::Int32, None, false)]);
    set(vec![file("f.proto", "f", &[], vec![node, flat, pt])])
}

/// Paths tried on `f.Node` (and on fuzzed descriptors, parsed as `f.Node`) and on `f.Flat`.
const NODE_PATHS: &[&str] =
    &["child.d", "kids[1].f", "gains", "name", "nope", "d", "f", "u64", "blob", "kids", "child.child.s32"];
const FLAT_PATHS: &[&str] =
    &["d", "f", "f[1]", "s64", "u32", "name", "tags[0]", "blob", "pt", "pt.i", "pts", "pts[1].x", "flag", "x64"];

fn exercise(s: &protobuf::ProtoSchema, payload: &[u8], paths: &[&str]) {
    let tree = s.decode(payload);
    // The tree by wire plan is the tree through DynamicMessage: the same value, or both refused.
    match (&tree, s.decode_dynamic(payload)) {
        (Ok(a), Ok(b)) => assert!(same_tree(a, &b), "plan {a:?}\ndynamic {b:?}"),
        (Err(_), Err(_)) => {}
        (a, b) => panic!("plan {a:?}, dynamic {b:?}"),
    }
    let _ = s.field_paths();
    for &p in paths {
        if s.check_path(p).is_err() {
            continue;
        }
        // Where the tree decodes, the wire plan reads the same numbers from it.
        let (Some(plan), Ok(tree)) = (s.plan(p), &tree) else { continue };
        let mut by_plan = Vec::new();
        let planned = plan.read(payload, &mut by_plan);
        let mut by_tree = Vec::new();
        match tree.get(p) {
            Some(v) => {
                v.numbers(&mut by_tree);
                assert!(planned.is_ok(), "{p}: the tree reads it, the plan fails: {planned:?}");
                let same = by_plan.len() == by_tree.len()
                    && by_plan.iter().zip(&by_tree).all(|(a, b)| a == b || (a.is_nan() && b.is_nan()));
                assert!(same, "{p}: plan {by_plan:?}, tree {by_tree:?}");
            }
            None => assert!(planned.is_err(), "{p}: not in the tree, but the plan reads {by_plan:?}"),
        }
    }
}

/// Equal trees, NaN equal to NaN.
fn same_tree(a: &Value, b: &Value) -> bool {
    match (a, b) {
        (Value::F64(x), Value::F64(y)) => x == y || (x.is_nan() && y.is_nan()),
        (Value::F32(x), Value::F32(y)) => x == y || (x.is_nan() && y.is_nan()),
        (Value::Array(x), Value::Array(y)) => x.len() == y.len() && x.iter().zip(y).all(|(a, b)| same_tree(a, b)),
        (Value::Struct(x), Value::Struct(y)) => {
            x.len() == y.len() && x.iter().zip(y).all(|((n, a), (m, b))| n == m && same_tree(a, b))
        }
        _ => a == b,
    }
}

fuzz_target!(|data: &[u8]| {
    // As in part_read: the schema parser catches prost-reflect's panics on some malformed sets
    // (as the CLI does), so libfuzzer-sys' aborting hook is replaced by a silent one; a panic that
    // escapes (an assertion here included) still ends in libfuzzer-sys' catch_unwind: a finding.
    static HOOK: std::sync::Once = std::sync::Once::new();
    HOOK.call_once(|| std::panic::set_hook(Box::new(|_| {})));
    static NODE: OnceLock<protobuf::ProtoSchema> = OnceLock::new();
    static FLAT: OnceLock<protobuf::ProtoSchema> = OnceLock::new();
    let Some((&sel, rest)) = data.split_first() else { return };
    let known = |cell: &'static OnceLock<protobuf::ProtoSchema>, name: &str| {
        cell.get_or_init(|| protobuf::ProtoSchema::parse(name, &descriptor_set()).expect("known descriptor"))
    };
    match sel % 3 {
        0 => return exercise(known(&NODE, "f.Node"), rest, NODE_PATHS),
        1 => return exercise(known(&FLAT, "f.Flat"), rest, FLAT_PATHS),
        _ => {}
    }
    let (len, rest) = match rest.split_first_chunk::<2>() {
        Some((l, r)) => (u16::from_le_bytes(*l) as usize, r),
        None => return,
    };
    let (set, payload) = rest.split_at(len.min(rest.len()));
    if let Ok(s) = protobuf::ProtoSchema::parse("f.Node", set) {
        exercise(&s, payload, NODE_PATHS);
    }
});
