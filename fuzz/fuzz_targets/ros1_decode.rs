//! ROS 1 schema parsing and decoding on arbitrary bytes must return errors, never panic, hang or
//! allocate without bound. As cdr_decode, the decoders come from cassette-mcap alone.
#![no_main]

mod msg_paths;

use cassette_mcap::{msgdef, ros1};
use libfuzzer_sys::fuzz_target;

const SEP: &str = "================================================================================\n";
const HEADER: &str = "MSG: std_msgs/Header\nuint32 seq\ntime stamp\nstring frame_id\n";

/// ROS 1 definitions as mcap-ros1-support writes them (root text, then `MSG:` sections).
fn known(k: u8) -> (&'static str, String) {
    match k {
        0 => (
            "sensor_msgs/JointState",
            format!(
                "Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n{SEP}{HEADER}"
            ),
        ),
        1 => (
            "sensor_msgs/Imu",
            format!(
                "Header header\ngeometry_msgs/Quaternion orientation\nfloat64[9] orientation_covariance\ngeometry_msgs/Vector3 angular_velocity\n\
                 float64[9] angular_velocity_covariance\ngeometry_msgs/Vector3 linear_acceleration\nfloat64[9] linear_acceleration_covariance\n\
                 {SEP}{HEADER}{SEP}MSG: geometry_msgs/Quaternion\nfloat64 x\nfloat64 y\nfloat64 z\nfloat64 w\n{SEP}MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n"
            ),
        ),
        _ => (
            "p/Mixed",
            format!(
                "byte b\nchar c\nduration d\nEmpty e\nbyte[2] bs\nPair[] pairs\n{SEP}MSG: p/Empty\n{SEP}MSG: p/Pair\nint8 a\nstring s\nuint16[3] u\n"
            ),
        ),
    }
}

fn exercise(s: &msgdef::MsgSchema, payload: &[u8]) {
    let _ = ros1::decode(s, payload);
    let _ = s.field_paths();
    msg_paths::extract_all(s, payload);
}

fuzz_target!(|data: &[u8]| {
    let Some((&sel, rest)) = data.split_first() else { return };
    match sel % 4 {
        k @ 0..=2 => {
            let (name, text) = known(k);
            let s = ros1::parse_schema(name, &text).expect("known schema parses");
            exercise(&s, rest);
        }
        _ => {
            let Some((text, payload)) = msg_paths::schema_and_payload(rest) else { return };
            if let Ok(s) = ros1::parse_schema("fuzz/X", &text) {
                exercise(&s, payload);
            }
        }
    }
});
