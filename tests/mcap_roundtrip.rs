//! Round trips: cassette's encoder → writer → our reader and decoder, and the Python peers
//! (mcap + mcap-ros2-support) reading the same file; and a bag written by Python `rosbags`
//! decoding in Rust.
mod mcap_common;

use cassette::mcap::encode::{Action, Command, Header};
use cassette::mcap::json::to_json;
use cassette::mcap::{LogReader, LogWriter, LogWriterOptions};
use mcap_common::*;

const N: u64 = 300;

fn write_log(path: &std::path::Path, opts: LogWriterOptions) -> cassette::mcap::WriteSummary {
    let mut w = opts.create(path).unwrap();
    for i in 0..N {
        w.write_msg("/imu", ns(i), &imu(i)).unwrap();
        w.write_msg("/joint_states", ns(i), &joints(i)).unwrap();
        if i % 3 == 0 {
            w.write_msg("/state_estimate", ns(i), &odom(i)).unwrap();
            let cmd = Command { header: Header::new(ns(i), ""), speed: i as f64 * 0.01, turn_rate: -0.2 };
            w.write_msg("/command", ns(i), &cmd).unwrap();
            let act =
                Action { header: Header::new(ns(i), ""), pd_targets: (0..10).map(|k| k as f64 - i as f64).collect() };
            w.write_msg("/action", ns(i), &act).unwrap();
        }
    }
    w.finish().unwrap()
}

#[test]
fn our_logs_read_back_in_rust_and_python_with_equal_values() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.mcap");
    let summary = write_log(&path, LogWriterOptions::new().chunk_size(64 << 10));
    assert_eq!(summary.messages, 2 * N + 3 * N.div_ceil(3));
    assert_eq!(summary.topics["/imu"], N);
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1, "no temporary file left behind");

    let mut log = LogReader::open(&path).unwrap();
    let info = log.info().unwrap();
    assert_eq!(info.profile, "ros2");
    assert!(info.has_summary && !info.scanned, "cassette's own logs are answered from their summary");
    let types: Vec<(&str, &str, u64)> =
        info.topics.iter().map(|t| (t.topic.as_str(), t.message_type.as_str(), t.messages)).collect();
    assert_eq!(
        types,
        [
            ("/action", "cassette_msgs/msg/Action", 100),
            ("/command", "cassette_msgs/msg/Command", 100),
            ("/imu", "sensor_msgs/msg/Imu", N),
            ("/joint_states", "sensor_msgs/msg/JointState", N),
            ("/state_estimate", "nav_msgs/msg/Odometry", 100)
        ]
    );
    assert!(info.topics.iter().all(|t| t.message_encoding == "cdr" && t.schema_encoding == "ros2msg"));

    let ours: Vec<_> = log.decoded().collect::<Result<_, _>>().unwrap();
    assert_eq!(ours.len() as u64, summary.messages);
    // Values: the decoder gives back what the encoder was given.
    let (_, v) = ours.iter().find(|(m, _)| m.channel.topic == "/imu" && m.index == 7).unwrap();
    assert_eq!(v.get("linear_acceleration.z").unwrap().as_f64(), Some(imu(7).linear_acceleration[2]));
    assert_eq!(v.get("header.stamp").unwrap().as_f64(), Some(cassette::mcap::encode::Time::from_ns(ns(7)).seconds()));
    let act = ours.iter().find(|(m, _)| m.channel.topic == "/action" && m.index == 5).unwrap();
    assert_eq!(
        act.1.get("pd_targets").unwrap().to_f64s().unwrap(),
        (0..10).map(|k| k as f64 - 15.0).collect::<Vec<_>>()
    );

    // The Python peers read the same values.
    let py = run_py("mcap_dump.py", &[&path]);
    let rows: Vec<serde_json::Value> = py.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(rows.len(), ours.len());
    for (row, (m, v)) in rows.iter().zip(&ours) {
        assert_eq!(row["topic"], m.channel.topic.as_str());
        assert_eq!(row["log_time"].as_u64(), Some(m.log_time_ns));
        let msg = row.get("msg").unwrap_or_else(|| panic!("python failed on {}: {}", m.channel.topic, row["error"]));
        json_eq(&to_json(v), msg, &m.channel.topic).unwrap();
    }
}

#[test]
fn field_extraction_matches_the_encoded_structs() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.mcap");
    write_log(&path, LogWriterOptions::new().compression(cassette::mcap::Compression::Lz4));
    let mut log = LogReader::open(&path).unwrap();
    let ch = log.channels().find(|c| c.topic == "/joint_states").unwrap().clone();
    let fields = log.decoder(&ch).unwrap().fields(&["header.stamp", "position", "velocity[3]", "effort"]).unwrap();
    let ch = log.channels().find(|c| c.topic == "/state_estimate").unwrap().clone();
    let odom_fields = log
        .decoder(&ch)
        .unwrap()
        .fields(&["pose.pose.position", "twist.twist.angular.z", "pose.covariance[35]"])
        .unwrap();
    let (mut js, mut od) = (vec![Vec::new(); 4], vec![Vec::new(); 3]);
    for m in log.messages() {
        let m = m.unwrap();
        match m.channel.topic.as_str() {
            "/joint_states" => fields.extract(&m.data, &mut js).unwrap(),
            "/state_estimate" => odom_fields.extract(&m.data, &mut od).unwrap(),
            _ => {}
        }
    }
    assert_eq!(js[0].len(), N as usize);
    assert_eq!(js[1].len(), 14 * N as usize);
    assert_eq!(js[1][14 * 9..14 * 10], joints(9).position[..]);
    assert_eq!(js[2][9], joints(9).velocity[3]);
    assert_eq!(js[3].len(), 10 * N as usize);
    assert_eq!(od[0][3..6], odom(3).position);
    assert_eq!(od[1][1], odom(3).angular[2]);
    assert_eq!(od[2][0], 35.0);
}

#[test]
fn a_rosbags_written_bag_decodes() {
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("bag");
    let n = 200;
    run_py("rosbags_write.py", &[&bag, std::path::Path::new(&n.to_string())]);
    let file = mcap_files(&bag).pop().expect("rosbags wrote an .mcap file");
    let mut log = LogReader::open(&file).unwrap();
    let info = log.info().unwrap();
    let types: Vec<(&str, &str, u64)> =
        info.topics.iter().map(|t| (t.topic.as_str(), t.message_type.as_str(), t.messages)).collect();
    assert_eq!(types, [("/imu", "sensor_msgs/msg/Imu", n), ("/joint_states", "sensor_msgs/msg/JointState", n)]);
    let mut seen = 0;
    for item in log.decoded() {
        let (m, v) = item.unwrap();
        let i = m.index as f64;
        assert_eq!(v.get("header.frame_id").unwrap().as_str(), Some("pelvis"));
        let stamp = cassette::mcap::encode::Time::from_ns(1_000_000_000 + m.index * 2_000_000).seconds();
        assert_eq!(v.get("header.stamp").unwrap().as_f64(), Some(stamp), "{}", m.index);
        if m.channel.topic == "/joint_states" {
            assert_eq!(v.get("position").unwrap().to_f64s().unwrap(), [i, i + 0.25, i + 0.5]);
            assert_eq!(v.get("velocity[0]").unwrap().as_f64(), Some(-i * 0.5));
            assert_eq!(v.get("name[2]").unwrap().as_str(), Some("j2"));
            assert_eq!(v.get("effort").unwrap().to_f64s().unwrap(), Vec::<f64>::new());
        } else {
            assert!((v.get("orientation.z").unwrap().as_f64().unwrap() - (i * 0.01).sin()).abs() < 1e-15);
            assert_eq!(v.get("orientation_covariance[8]").unwrap().as_f64(), Some(8.0));
            assert_eq!(v.get("angular_velocity.x").unwrap().as_f64(), Some(0.1 * i));
        }
        seen += 1;
    }
    assert_eq!(seen, 2 * n);
}

#[test]
fn writer_refuses_mixed_types_and_unknown_types_and_cleans_up() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("x.mcap");
    let mut w = LogWriter::create(&path).unwrap();
    w.write_msg("/imu", 1, &imu(0)).unwrap();
    let e = w.write_msg("/imu", 2, &joints(0)).unwrap_err();
    assert!(e.to_string().contains("carries sensor_msgs/msg/Imu"), "{e}");
    let e = w.write("/img", "sensor_msgs/msg/Image", 3, &[0, 1, 0, 0]).unwrap_err();
    assert!(e.to_string().contains("add_type"), "{e}");
    w.add_type("my_msgs/msg/Tick", "uint32 n\n");
    w.write("/tick", "my_msgs/msg/Tick", 4, &[0, 1, 0, 0, 7, 0, 0, 0]).unwrap();
    drop(w);
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0, "an unfinished log leaves nothing behind");
}
