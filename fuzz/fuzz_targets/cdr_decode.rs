//! Schema parsing and CDR decoding on arbitrary bytes must return errors, never panic, hang or
//! allocate without bound. The decoders come from cassette-mcap alone,
//! without the simulator and the dataset stack.
#![no_main]

mod msg_paths;

use cassette_mcap::{cdr, msgdef, schemas};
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
