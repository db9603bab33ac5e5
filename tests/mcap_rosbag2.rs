//! Real ROS 2 bags written by rosbag2 (its own test resources): every message of every bag
//! decodes, counts match the summaries, and the values equal what the Python peers decode.
mod mcap_common;

use std::collections::BTreeMap;

use cassette::mcap::Error;
use cassette::mcap::json::to_json;
use cassette::mcap::{LogReader, ReadOptions, Value};
use mcap_common::*;

/// Decodes every message of `path`; returns per-topic counts.
fn decode_all(path: &std::path::Path) -> (BTreeMap<String, u64>, Vec<(String, u64, Value)>) {
    let mut log = LogReader::open(path).unwrap();
    let mut counts = BTreeMap::new();
    let mut values = Vec::new();
    for item in log.decoded() {
        let (m, v) = item.unwrap_or_else(|e| panic!("{e}"));
        *counts.entry(m.channel.topic.clone()).or_default() += 1;
        values.push((m.channel.topic.clone(), m.log_time_ns, v));
    }
    (counts, values)
}

#[test]
fn every_rosbag2_bag_decodes_with_summary_counts() {
    let dir = rosbag2_dir();
    let files = mcap_files(&dir);
    assert!(files.len() >= 20, "expected the rosbag2 test bags in {}", dir.display());
    let mut total = 0;
    for f in &files {
        let log = LogReader::open(f).unwrap();
        let info = log.info().unwrap();
        assert_eq!(info.profile, "ros2", "{}", f.display());
        assert!(info.has_summary && !info.scanned, "{}: answered from the summary", f.display());
        if f.ends_with("wrong_rmw_test_0.mcap") {
            // Message encoding "wrong_format": listed as unsupported, and decoding says so.
            assert!(info.topics.iter().all(|t| t.unsupported.as_deref().is_some_and(|u| u.contains("wrong_format"))));
            let mut log = LogReader::open(f).unwrap();
            let err = log.decoded().next().unwrap().unwrap_err();
            assert!(matches!(err, Error::Unsupported { .. }), "{err}");
            assert!(err.to_string().contains("wrong_rmw_test_0.mcap: topic /"), "{err}");
            let mut log = ReadOptions::new().skip_bad(true).open(f).unwrap();
            assert_eq!(log.decoded().count(), 0);
            assert_eq!(log.summary().skipped, 7);
            continue;
        }
        assert!(info.topics.iter().all(|t| t.unsupported.is_none()), "{}: {:?}", f.display(), info.topics);
        let (counts, _) = decode_all(f);
        for t in &info.topics {
            assert_eq!(counts.get(&t.topic).copied().unwrap_or(0), t.messages, "{}: {}", f.display(), t.topic);
        }
        total += counts.values().sum::<u64>();
    }
    assert_eq!(total, 9775, "messages in all bags but wrong_rmw_test");
}

#[test]
fn known_types_and_values() {
    let dir = rosbag2_dir();
    let info =
        LogReader::open(dir.join("rosbag2_tests/resources/mcap/cdr_test/cdr_test_0.mcap")).unwrap().info().unwrap();
    let types: Vec<(&str, &str, u64)> =
        info.topics.iter().map(|t| (t.topic.as_str(), t.message_type.as_str(), t.messages)).collect();
    assert_eq!(types, [("/array_topic", "test_msgs/msg/Arrays", 4), ("/test_topic", "test_msgs/msg/BasicTypes", 3)]);

    let (_, values) = decode_all(&dir.join("rosbag2_py/test/resources/mcap/talker/talker.mcap"));
    let topic: Vec<&str> = values
        .iter()
        .filter(|(t, _, _)| t == "/topic")
        .map(|(_, _, v)| v.get("data").unwrap().as_str().unwrap())
        .collect();
    assert_eq!(topic.len(), 10);
    assert_eq!(topic[0], "Hello, world! 0");

    // Service events (Python's decoder cannot read these): every response's sum is a + b of the
    // request with the same sequence number.
    let (counts, values) = decode_all(&dir.join("rosbag2_cpp/test/rosbag2_cpp/bags/only_services.mcap"));
    assert_eq!(counts["/add_two_ints/_service_event"], 12);
    let mut requests = BTreeMap::new();
    let mut checked = 0;
    for (_, _, v) in &values {
        let seq = v.get("info.sequence_number").unwrap().as_f64().unwrap() as i64;
        if let Some(r) = v.get("request[0]") {
            requests.insert(seq, r.get("a").unwrap().as_f64().unwrap() + r.get("b").unwrap().as_f64().unwrap());
        }
        if let Some(r) = v.get("response[0]") {
            assert_eq!(Some(&r.get("sum").unwrap().as_f64().unwrap()), requests.get(&seq));
            checked += 1;
        }
    }
    assert!(checked >= 3, "{checked}");
}

#[test]
fn decoded_values_equal_the_python_decoder() {
    let dir = rosbag2_dir();
    let files = mcap_files(&dir);
    let refs: Vec<&std::path::Path> = files.iter().map(|f| f.as_path()).collect();
    // One Python process for all files (start-up dominates otherwise).
    let py = run_py("mcap_dump.py", &refs);
    let rows: Vec<serde_json::Value> = py.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    let mut compared = 0;
    for f in &files {
        let Ok(values) = LogReader::open(f).unwrap().decoded().collect::<Result<Vec<_>, _>>() else {
            continue; // wrong_rmw_test: checked above
        };
        let rows: Vec<&serde_json::Value> = rows.iter().filter(|r| r["file"].as_str() == f.to_str()).collect();
        assert_eq!(rows.len(), values.len(), "{}", f.display());
        for (row, (m, v)) in rows.iter().zip(&values) {
            assert_eq!(row["topic"], m.channel.topic.as_str());
            assert_eq!(row["log_time"].as_u64(), Some(m.log_time_ns));
            let Some(msg) = row.get("msg") else { continue }; // Python cannot decode service events
            json_eq(&to_json(v), msg, &format!("{}: {}", f.display(), m.channel.topic)).unwrap();
            compared += 1;
        }
    }
    // All but the 26 service events, which Python cannot decode.
    assert_eq!(compared, 9749);
}
