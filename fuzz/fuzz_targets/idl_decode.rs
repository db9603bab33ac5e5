//! ROS 2 IDL ("ros2idl") schema parsing and CDR decoding on arbitrary bytes must return errors,
//! never panic, hang or allocate without bound. The inputs are rosidl-style IDL (a known schema
//! with a fuzzed payload) or fuzzed IDL text with its payload.
#![no_main]

mod msg_paths;

use cassette_mcap::{cdr, idl, msgdef};
use libfuzzer_sys::fuzz_target;

const IMU: &str = "================================================================================
IDL: sensor_msgs/msg/Imu
#include \"std_msgs/msg/Header.idl\"
module sensor_msgs { module msg {
  typedef double double__9[9];
  @verbatim (language=\"comment\", text=\"Row major\" \"\\n\")
  struct Imu {
    std_msgs::msg::Header header;
    geometry_msgs::msg::Quaternion orientation;
    double__9 orientation_covariance;
    sequence<geometry_msgs::msg::Quaternion, 2> extra;
    string<8> tag;
  };
}; };
================================================================================
IDL: geometry_msgs/msg/Quaternion
module geometry_msgs { module msg { struct Quaternion { @default (value=1.0) double x; double y, z, w; }; }; };
";

fn exercise(s: &msgdef::MsgSchema, payload: &[u8]) {
    let _ = cdr::decode(s, payload);
    let _ = s.field_paths();
    msg_paths::extract_all(s, payload);
}

fuzz_target!(|data: &[u8]| {
    let Some((&sel, rest)) = data.split_first() else { return };
    if sel % 2 == 0 {
        let s = idl::parse("sensor_msgs/msg/Imu", IMU).expect("known schema parses");
        exercise(&s, rest);
    } else {
        let Some((text, payload)) = msg_paths::schema_and_payload(rest) else { return };
        if let Ok(s) = idl::parse("fuzz/msg/X", &text) {
            exercise(&s, payload);
        }
    }
});
