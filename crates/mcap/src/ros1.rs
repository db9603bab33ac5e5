//! ROS 1 messages in MCAP: schema encoding "ros1msg" (the root's `.msg` text, then each
//! dependency after a line of `=` and `MSG: pkg/Type`, as `gendeps --cat` and rosbag write it)
//! and message encoding "ros1". The wire format is CDR's little cousin: little endian, no
//! header, no alignment; strings and variable arrays carry a u32 length, fixed arrays none;
//! `time` is u32 secs + u32 nsecs, `duration` i32 + i32; `Header` starts with a u32 `seq`.
//!
//! Parsing is [`MsgSchema::parse_ros1`] and decoding is the CDR walk with a ROS 1 cursor (so the
//! tree decoder, the skipper and the compiled [`Extractor`](super::Extractor) are shared); this
//! file adds the checks that differ: a payload must end exactly where its last field does.
use super::cdr::{self, DecodeError};
use super::msgdef::{MsgSchema, SchemaError};
use super::value::Value;

pub fn parse_schema(name: &str, text: &str) -> Result<MsgSchema, SchemaError> {
    MsgSchema::parse_ros1(name, text)
}

/// Decodes a whole ROS 1 payload; bytes left after the last field are an error.
pub fn decode(schema: &MsgSchema, data: &[u8]) -> Result<Value, DecodeError> {
    debug_assert_eq!(schema.dialect, super::msgdef::Dialect::Ros1);
    cdr::decode(schema, data)
}

#[cfg(test)]
mod tests {
    use super::super::extract::Extractor;
    use super::super::msgdef::{FieldType, Prim};
    use super::*;

    /// sensor_msgs/JointState as ROS 1 writes it, with `Header` left bare and its section present.
    const JOINT_STATE: &str = "# comment\nHeader header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n\n================================================================================\nMSG: std_msgs/Header\nuint32 seq\ntime stamp\nstring frame_id\n";

    fn payload() -> Vec<u8> {
        let mut b = Vec::new();
        b.extend(7u32.to_le_bytes()); // seq
        b.extend(12u32.to_le_bytes());
        b.extend(250_000_000u32.to_le_bytes());
        b.extend(4u32.to_le_bytes());
        b.extend(b"base");
        b.extend(2u32.to_le_bytes());
        for n in ["j0", "j1"] {
            b.extend(2u32.to_le_bytes());
            b.extend(n.as_bytes());
        }
        b.extend(2u32.to_le_bytes());
        b.extend(1.5f64.to_le_bytes());
        b.extend((-2.0f64).to_le_bytes());
        b.extend(0u32.to_le_bytes());
        b.extend(1u32.to_le_bytes());
        b.extend(0.25f64.to_le_bytes());
        b
    }

    #[test]
    fn decodes_unaligned_little_endian_with_seq_time_and_bare_header() {
        let s = parse_schema("sensor_msgs/JointState", JOINT_STATE).unwrap();
        let v = decode(&s, &payload()).unwrap();
        assert_eq!(v.get("header.seq"), Some(&Value::U64(7)));
        assert_eq!(v.get("header.stamp.secs"), Some(&Value::U64(12)));
        assert_eq!(v.get("header.stamp").unwrap().as_f64(), Some(12.25));
        assert_eq!(v.get("header.frame_id").and_then(Value::as_str), Some("base"));
        assert_eq!(v.get("name[1]").and_then(Value::as_str), Some("j1"));
        assert_eq!(v.get("position").unwrap().to_f64s().unwrap(), [1.5, -2.0]);
        assert_eq!(v.get("velocity"), Some(&Value::Array(vec![])));
        assert_eq!(v.get("effort[0]"), Some(&Value::F64(0.25)));

        let paths = ["header.stamp", "position", "effort", "header.stamp.nsecs", "position[1]"];
        let x = Extractor::new(&s, &paths).unwrap();
        let mut out = vec![Vec::new(); paths.len()];
        x.extract(&payload(), &mut out).unwrap();
        assert_eq!(out, [vec![12.25], vec![1.5, -2.0], vec![0.25], vec![250_000_000.0], vec![-2.0]]);
    }

    #[test]
    fn ros1_builtins_byte_char_duration_and_empty_messages() {
        let s = parse_schema("p/T", "byte b\nchar c\nduration d\nEmpty e\nbyte[2] bs\n===\nMSG: p/Empty\n").unwrap();
        let types: Vec<FieldType> = s.root().fields.iter().map(|f| f.ty).collect();
        assert_eq!(types[..2], [FieldType::Prim(Prim::I8), FieldType::Prim(Prim::U8)]);
        let mut b = vec![0xff, b'A'];
        b.extend((-1i32).to_le_bytes());
        b.extend(500_000_000i32.to_le_bytes());
        b.extend([1, 0xfe]);
        let v = decode(&s, &b).unwrap();
        assert_eq!(v.get("b"), Some(&Value::I64(-1)));
        assert_eq!(v.get("c"), Some(&Value::U64(65)));
        assert_eq!(v.get("d").unwrap().as_f64(), Some(-0.5));
        assert_eq!(v.get("e"), Some(&Value::Struct(vec![])));
        assert_eq!(v.get("bs[1]"), Some(&Value::I64(-2)));
    }

    #[test]
    fn short_long_and_hostile_payloads_are_errors() {
        let s = parse_schema("sensor_msgs/JointState", JOINT_STATE).unwrap();
        let good = payload();
        let x = Extractor::new(&s, &["header.stamp"]).unwrap();
        let mut long = good.clone();
        long.push(0);
        let e = decode(&s, &long).unwrap_err();
        assert!(e.reason.contains("1 bytes are left after the last field"), "{e}");
        assert!(x.extract(&long, &mut [Vec::new()]).is_err());
        let e = decode(&s, &good[..good.len() - 1]).unwrap_err();
        assert_eq!(e.field, "effort", "{e}");
        // The frame_id length claims more than the message holds.
        let mut lying = good.clone();
        lying[12..16].copy_from_slice(&u32::MAX.to_le_bytes());
        let e = decode(&s, &lying).unwrap_err();
        assert_eq!(e.field, "header.frame_id");
        assert!(e.reason.contains("cannot fit"), "{e}");
        // Every cut and every byte flipped: errors or values, never a panic.
        for i in 0..good.len() {
            let _ = decode(&s, &good[..i]);
            let mut bad = good.clone();
            bad[i] ^= 0xa5;
            let _ = decode(&s, &bad);
            let _ = x.extract(&bad, &mut [Vec::new()]);
        }
    }

    #[test]
    fn schema_errors_name_the_message_and_line() {
        let e = parse_schema("p/A", "B b\n===\nMSG: p/B\nA a\n").unwrap_err();
        assert!(e.reason.contains("contains itself"), "{e}");
        let e = parse_schema("p/A", "int32 ok\nfloat64[x] bad\n").unwrap_err();
        assert_eq!(e.line, 2);
        let e = parse_schema("p/A", "Missing m\n").unwrap_err();
        assert!(e.reason.contains("p/Missing"), "{e}");
        let deep: String = (0..100).map(|i| format!("p/M{} m\n===\nMSG: p/M{}\n", i + 1, i + 1)).collect();
        let e = parse_schema("p/M0", &deep).unwrap_err();
        assert!(e.reason.contains("deeper than"), "{e}");
    }
}
