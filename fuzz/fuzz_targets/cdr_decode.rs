//! Schema parsing and CDR decoding on arbitrary bytes must return errors, never panic, hang or
//! allocate without bound. The decoder's files are included by path: they depend only on each
//! other, so this crate needs neither the main crate nor its heavy dependencies.
#![no_main]
#![allow(dead_code)]

#[path = "../../src/mcap/cdr.rs"]
mod cdr;
#[path = "../../src/mcap/extract.rs"]
mod extract;
#[path = "../../src/mcap/msgdef.rs"]
mod msgdef;
#[path = "../../src/mcap/schemas.rs"]
mod schemas;
#[path = "../../src/mcap/value.rs"]
mod value;

use libfuzzer_sys::fuzz_target;

/// Field paths to try against whatever schema is in play: every top-level field, and one level
/// below the first message-typed field.
fn paths(s: &msgdef::MsgSchema) -> Vec<String> {
    let root = s.root();
    let mut out: Vec<String> = root.fields.iter().map(|f| f.name.to_string()).collect();
    for f in &root.fields {
        if let (msgdef::FieldType::Msg(m), msgdef::Array::None) = (f.ty, f.array) {
            out.extend(s.msgs[m].fields.iter().map(|g| format!("{}.{}", f.name, g.name)));
            break;
        }
    }
    out
}

fn exercise(s: &msgdef::MsgSchema, payload: &[u8]) {
    let _ = cdr::decode(s, payload);
    let paths = paths(s);
    let refs: Vec<&str> = paths.iter().map(String::as_str).collect();
    for chunk in refs.chunks(3) {
        if let Ok(x) = extract::Extractor::new(s, chunk) {
            let mut out = vec![Vec::new(); chunk.len()];
            let _ = x.extract(payload, &mut out);
        }
    }
}

fuzz_target!(|data: &[u8]| {
    let Some((&sel, rest)) = data.split_first() else { return };
    // Known schemas reach deep into the decoder; a fuzzed schema exercises the parser.
    let known = ["sensor_msgs/msg/JointState", "nav_msgs/msg/Odometry", "sensor_msgs/msg/Imu"];
    match sel % 4 {
        k @ 0..=2 => {
            let name = known[k as usize];
            let text = schemas::ros2msg(name).expect("known type");
            let s = msgdef::MsgSchema::parse(name, &text).expect("known schema parses");
            exercise(&s, rest);
        }
        _ => {
            let (len, rest) = match rest.split_first_chunk::<2>() {
                Some((l, r)) => (u16::from_le_bytes(*l) as usize, r),
                None => return,
            };
            let (text, payload) = rest.split_at(len.min(rest.len()));
            let text = String::from_utf8_lossy(text);
            let name = if sel & 0x80 != 0 { "fuzz/srv/X_Event" } else { "fuzz/msg/X" };
            if let Ok(s) = msgdef::MsgSchema::parse(name, &text) {
                exercise(&s, payload);
            }
        }
    }
});
