//! mcap/decode/ros2: decoding a generated robot log (IMU, joint states, state estimate; 40k steps)
//! in Rust, as a value tree and by field extraction, against the Python `mcap` + `mcap-ros2-support`
//! decoder reading the same file. Prints messages/s, MB/s and the ratio to Python.
//!
//! `cargo bench --bench mcap_decode` (the Python peer needs `.deps/venv`).
#[path = "../tests/mcap_common/mod.rs"]
mod mcap_common;

use cassette::mcap::{LogReader, LogWriter};
use mcap_common::*;

fn main() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("big.mcap");
    let mut w = LogWriter::create(&path).unwrap();
    let reps = 40_000;
    for i in 0..reps {
        w.write_msg("/imu", ns(i), &imu(i)).unwrap();
        w.write_msg("/joint_states", ns(i), &joints(i)).unwrap();
        if i % 4 == 0 {
            w.write_msg("/state_estimate", ns(i), &odom(i)).unwrap();
        }
    }
    let s = w.finish().unwrap();
    let mut log = LogReader::open(&path).unwrap();
    let t = std::time::Instant::now();
    let n = log.decoded().map(|r| r.unwrap()).count();
    let tree = t.elapsed().as_secs_f64();
    let payload = log.summary().bytes as f64;
    let mut log = LogReader::open(&path).unwrap();
    let chans: Vec<_> = log.channels().cloned().collect();
    let mut readers = std::collections::HashMap::new();
    for c in &chans {
        let paths: &[&str] = match c.topic.as_str() {
            "/imu" => &["header.stamp", "orientation", "angular_velocity", "linear_acceleration"],
            "/joint_states" => &["header.stamp", "position", "velocity", "effort"],
            _ => &["header.stamp", "pose.pose", "twist.twist"],
        };
        readers.insert(c.id, (log.decoder(c).unwrap().fields(paths).unwrap(), vec![Vec::new(); paths.len()]));
    }
    let t = std::time::Instant::now();
    for m in log.messages() {
        let m = m.unwrap();
        let (r, out) = readers.get_mut(&m.channel.id).unwrap();
        r.extract(&m.data, out).unwrap();
    }
    let fast = t.elapsed().as_secs_f64();
    // Timed inside Python, so interpreter start-up is not counted against it.
    let script = "import sys, time\nfrom mcap.reader import make_reader\nfrom mcap_ros2.decoder import DecoderFactory\nt=time.perf_counter()\nn=0\nfor _ in make_reader(open(sys.argv[1],'rb'),decoder_factories=[DecoderFactory()]).iter_decoded_messages(): n+=1\nprint(n, time.perf_counter()-t)";
    let out = std::process::Command::new(python()).arg("-c").arg(script).arg(&path).output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    let mut parts = text.split_whitespace();
    assert_eq!(parts.next(), Some(n.to_string().as_str()), "{}", String::from_utf8_lossy(&out.stderr));
    let py: f64 = parts.next().unwrap().parse().unwrap();
    let mb = payload / 1e6;
    println!("file {:.1} MB, {n} messages, {mb:.1} MB of payload", s.bytes as f64 / 1e6);
    for (name, secs) in [("rust tree decode", tree), ("rust field extract", fast), ("python mcap_ros2", py)] {
        println!("{name:>20}: {:>10.0} msg/s {:>8.1} MB/s ({secs:.2} s, {:.1}x python)", n as f64 / secs, mb / secs, py / secs);
    }
}
