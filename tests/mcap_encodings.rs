//! ROS 1, protobuf and ROS 2 IDL MCAP logs written by the Python peers (mcap-ros1-support,
//! mcap-protobuf-support, rosbags): log-info lists their topics and fields, every decoded value
//! equals what the peers decode (mcap-ros2idl-support for the IDL logs), and the Cassie converter
//! reads a ROS 1 or a ROS 2 IDL re-encoding of a cassette hardware-style log into the same dataset
//! parts as the ROS 2 original.
mod common;
mod mcap_common;

use std::path::Path;

use cassette::convert::synthetic;
use cassette::mcap::json::to_json;
use cassette::mcap::{Compression, LogReader};
use common::{ROOT, cassette, parts, stderr, stdout, synthetic_log_recipe};
use mcap_common::{json_eq, run_py};

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn peer(args: &[&Path]) -> String {
    run_py("ros1_protobuf_peer.py", args)
}

fn idl_peer(args: &[&Path]) -> String {
    run_py("ros2idl_peer.py", args)
}

/// `log-info --json` of one file: its topic lines.
fn topics(log: &Path) -> Vec<serde_json::Value> {
    let o = cassette(&["--json", "log-info", s(log)]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_str(stdout(&o).trim()).unwrap();
    v["info"]["topics"].as_array().unwrap().clone()
}

fn has_fields(topic: &serde_json::Value, want: &[&str]) {
    let fields: Vec<&str> = topic["fields"].as_array().unwrap().iter().map(|f| f.as_str().unwrap()).collect();
    for w in want {
        assert!(fields.contains(w), "{}: {w} not in {fields:?}", topic["topic"]);
    }
}

/// `log-info --json` lists each topic decodable, with its type and encoding, 20 messages each.
fn decodable_topics(log: &Path, types: &[&str], encoding: &str) -> Vec<serde_json::Value> {
    let t = topics(log);
    assert_eq!(t.len(), types.len());
    for (line, ty) in t.iter().zip(types) {
        assert_eq!(line["message_type"], *ty);
        assert_eq!(line["message_encoding"], encoding);
        assert_eq!(line["messages"], 20);
        assert!(line["unsupported"].is_null(), "{line}");
    }
    t
}

/// Every message cassette decodes equals, in order, what the Python peers decode.
fn same_values_as_the_peers(log: &Path) -> usize {
    same_values_as(&peer(&[Path::new("dump"), log]), log)
}

/// Every message cassette decodes equals, in order, a peer's dump (JSON lines).
fn same_values_as(dump: &str, log: &Path) -> usize {
    let theirs: Vec<serde_json::Value> = dump.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    let mut reader = LogReader::open(log).unwrap();
    let mut n = 0;
    for (i, item) in reader.decoded().enumerate() {
        let (m, v) = item.unwrap_or_else(|e| panic!("{e}"));
        let t = &theirs[i];
        assert_eq!(t["topic"], m.channel.topic.as_str());
        assert_eq!(t["log_time"].as_u64(), Some(m.log_time_ns));
        json_eq(&to_json(&v), &t["msg"], &format!("message {i} on {}", m.channel.topic)).unwrap();
        n += 1;
    }
    assert_eq!(n, theirs.len());
    n
}

/// The field reader's columns for the log's first message.
fn first_message_fields(log: &Path, paths: &[&str]) -> Result<Vec<Vec<f64>>, String> {
    let mut reader = LogReader::open(log).unwrap();
    let m = reader.messages().next().unwrap().unwrap();
    let fields = reader.decoder(&m.channel).unwrap().fields(paths).map_err(|e| e.to_string())?;
    let mut out = vec![Vec::new(); paths.len()];
    fields.extract(&m.data, &mut out).unwrap();
    Ok(out)
}

#[test]
fn a_ros1_log_from_mcap_ros1_lists_its_fields_and_decodes_as_the_peer_does() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("ros1.mcap");
    peer(&[Path::new("ros1"), &log]);
    let t = decodable_topics(&log, &["sensor_msgs/Imu", "sensor_msgs/JointState"], "ros1");
    assert!(t.iter().all(|l| l["schema_encoding"] == "ros1msg"));
    has_fields(
        &t[0],
        &[
            "header.seq: uint32",
            "header.stamp: time",
            "header.frame_id: string",
            "orientation.w: float64",
            "orientation_covariance: float64[9]",
        ],
    );
    has_fields(&t[1], &["name: string[]", "position: float64[]", "effort: float64[]"]);
    let o = cassette(&["log-info", s(&log), "--fields"]);
    assert!(stdout(&o).contains("      header.stamp: time\n"), "{}", stdout(&o));

    assert_eq!(same_values_as_the_peers(&log), 40);

    // The compiled field reader: a ROS 1 time gives seconds.
    let out = first_message_fields(&log, &["header.stamp", "orientation", "orientation_covariance[8]"]).unwrap();
    assert_eq!(out, [vec![1_700_000_000.0], vec![0.0, 0.0, 0.0, 1.0], vec![0.8]]);
}

#[test]
fn a_protobuf_log_from_mcap_protobuf_lists_its_fields_and_decodes_as_the_peer_does() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("pb.mcap");
    peer(&[Path::new("protobuf"), &log]);
    let t = decodable_topics(&log, &["cassette_test.Imu", "cassette_test.Kinds"], "protobuf");
    assert!(t.iter().all(|l| l["schema_encoding"] == "protobuf"));
    has_fields(
        &t[0],
        &[
            "timestamp: google.protobuf.Timestamp",
            "frame_id: string",
            "linear_acceleration.z: double",
            "orientation_covariance: double[]",
        ],
    );
    has_fields(
        &t[1],
        &[
            "f32: float",
            "i32: sint32",
            "u64: fixed64",
            "blob: bytes",
            "mode: enum cassette_test.Mode",
            "points[].y: double",
            "gains: map<string, double> ([].key, [].value)",
        ],
    );

    assert_eq!(same_values_as_the_peers(&log), 40);

    // Omitted proto3 defaults read as defaults; a Timestamp gives seconds.
    let out = first_message_fields(&log, &["timestamp", "linear_acceleration", "orientation_covariance"]).unwrap();
    assert_eq!(out, [vec![1_700_000_000.0], vec![0.0, 0.0, 0.0], vec![]]);
    let e = first_message_fields(&log, &["timestamp.secs"]).unwrap_err();
    assert!(e.contains("google.protobuf.Timestamp has no field `secs` (fields: seconds, nanos)"), "{e}");
}

fn convert(log: &Path, recipe: &Path, out: &Path) {
    let o = cassette(&["convert", s(log), "--recipe", s(recipe), "--out", s(out)]);
    assert!(o.status.success(), "{}", stderr(&o));
}

#[test]
fn the_cassie_converter_reads_a_ros1_reencoding_into_the_same_parts() {
    let dir = tempfile::tempdir().unwrap();
    let ros2 = dir.path().join("ros2.mcap");
    synthetic::write_log(&ros2, 2.0, Compression::Zstd).unwrap();
    let ros1 = dir.path().join("ros1.mcap");
    peer(&[Path::new("reencode"), &ros2, &ros1]);
    let t = topics(&ros1);
    assert_eq!(t.len(), 5);
    assert!(t.iter().all(|l| l["message_encoding"] == "ros1" && l["unsupported"].is_null()), "{t:?}");
    has_fields(&t[0], &["header.stamp: time", "pd_targets: float64[]"]);

    let recipe = synthetic_log_recipe(dir.path(), "");
    convert(&ros2, &recipe, &dir.path().join("a"));
    convert(&ros1, &recipe, &dir.path().join("b"));
    let (a, b) = (parts(&dir.path().join("a")), parts(&dir.path().join("b")));
    assert!(!a.is_empty());
    assert!(a == b, "the ROS 1 log's parts differ from the ROS 2 log's");

    // Another stack's topics and types, mapped by converters/example-ros1.toml.
    let other = dir.path().join("other.mcap");
    peer(&[Path::new("reencode-other"), &ros2, &other]);
    let text = std::fs::read_to_string(format!("{ROOT}/converters/example-ros1.toml")).unwrap();
    let example = dir.path().join("example.toml");
    std::fs::write(&example, format!("observation_layout = \"apex49\"\ncontrol_hz = 33.333333333333336\n{text}"))
        .unwrap();
    convert(&other, &example, &dir.path().join("c"));
    assert!(a == parts(&dir.path().join("c")), "example-ros1.toml on the other stack's log gives other parts");
}

#[test]
fn a_ros2idl_log_from_rosbags_lists_its_fields_and_decodes_as_mcap_ros2idl_does() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("idl.mcap");
    idl_peer(&[Path::new("write"), &log]);
    let t = topics(&log);
    let types: Vec<&str> = t.iter().map(|l| l["message_type"].as_str().unwrap()).collect();
    assert_eq!(types, ["sensor_msgs/msg/Imu", "sensor_msgs/msg/JointState", "cassette_test/msg/Kinds"]);
    for line in &t {
        assert!(line["schema_encoding"] == "ros2idl" && line["message_encoding"] == "cdr", "{line}");
        assert!(line["unsupported"].is_null() && line["messages"] == 20, "{line}");
    }
    has_fields(&t[0], &["header.stamp: time", "header.frame_id: string", "orientation_covariance: float64[9]"]);
    has_fields(&t[1], &["name: string[]", "position: float64[]"]);
    has_fields(
        &t[2],
        &[
            "ok: bool",
            "raw: byte",
            "i32: int32",
            "u64: uint64",
            "xyz: float32[3]",
            "gains: float64[<=4]",
            "label: string",
            "points[<=3].y: float64",
            "corner.x: float64",
        ],
    );

    assert_eq!(same_values_as(&idl_peer(&[Path::new("dump"), &log]), &log), 60);

    // The compiled field reader: a ROS 2 time gives seconds, a typedef'd array its values.
    let out = first_message_fields(&log, &["header.stamp", "orientation", "orientation_covariance[8]"]).unwrap();
    assert_eq!(out, [vec![1_700_000_000.0], vec![0.0, 0.0, 0.0, 1.0], vec![0.9]]);
}

#[test]
fn the_cassie_converter_reads_a_ros2idl_reencoding_into_the_same_parts() {
    let dir = tempfile::tempdir().unwrap();
    let ros2 = dir.path().join("ros2.mcap");
    synthetic::write_log(&ros2, 2.0, Compression::Zstd).unwrap();
    let idl = dir.path().join("idl.mcap");
    idl_peer(&[Path::new("reencode"), &ros2, &idl]);
    let t = topics(&idl);
    assert_eq!(t.len(), 5);
    assert!(t.iter().all(|l| l["schema_encoding"] == "ros2idl" && l["unsupported"].is_null()), "{t:?}");
    // The restated schemas are ones mcap-ros2idl-support reads, to the same values.
    assert!(same_values_as(&idl_peer(&[Path::new("dump"), &idl]), &idl) > 100);

    let recipe = synthetic_log_recipe(dir.path(), "");
    convert(&ros2, &recipe, &dir.path().join("a"));
    convert(&idl, &recipe, &dir.path().join("b"));
    let (a, b) = (parts(&dir.path().join("a")), parts(&dir.path().join("b")));
    assert!(!a.is_empty());
    assert!(a == b, "the ROS 2 IDL log's parts differ from the ROS 2 .msg log's");
}
