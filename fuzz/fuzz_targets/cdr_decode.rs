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
mod msg_paths;

use libfuzzer_sys::fuzz_target;

fn exercise(s: &msgdef::MsgSchema, payload: &[u8]) {
    let _ = cdr::decode(s, payload);
    msg_paths::extract_all(s, payload);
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
            let Some((text, payload)) = msg_paths::schema_and_payload(rest) else { return };
            let name = if sel & 0x80 != 0 { "fuzz/srv/X_Event" } else { "fuzz/msg/X" };
            if let Ok(s) = msgdef::MsgSchema::parse(name, &text) {
                exercise(&s, payload);
            }
        }
    }
});
