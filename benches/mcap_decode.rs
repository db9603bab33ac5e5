//! mcap/decode/ros2: decoding a generated robot log (IMU, joint states, state estimate; 40k steps)
//! in Rust, as a value tree and by field extraction, against the Python `mcap` + `mcap-ros2-support`
//! decoder reading the same file. Prints messages/s, MB/s and the ratio to Python.
//!
//! Then the same IMU and joint-state content as ROS 2 CDR, ROS 1 and protobuf payloads in memory:
//! messages/s of each decoder (value tree and field reader) and the ratio to CDR.
//!
//! `cargo bench --bench mcap_decode` (the Python peer needs `.deps/venv`).
#[path = "../tests/mcap_common/mod.rs"]
mod mcap_common;

use cassette::mcap::encode::RosMessage;
use cassette::mcap::{LogReader, LogWriter, MessageDecoder};
use mcap_common::*;
use prost_reflect::prost::Message;
use prost_reflect::{DescriptorPool, DynamicMessage, Value as PValue};

fn main() {
    formats();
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
    let mut n = 0;
    for item in log.decoded() {
        item.unwrap();
        n += 1;
    }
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
        println!(
            "{name:>20}: {:>10.0} msg/s {:>8.1} MB/s ({secs:.2} s, {:.1}x python)",
            n as f64 / secs,
            mb / secs,
            py / secs
        );
    }
}

/// ROS 1 bytes: little endian, no alignment, u32 lengths.
#[derive(Default)]
struct Ros1(Vec<u8>);

impl Ros1 {
    fn u32(&mut self, x: u32) -> &mut Self {
        self.0.extend(x.to_le_bytes());
        self
    }
    fn str(&mut self, s: &str) -> &mut Self {
        self.u32(s.len() as u32);
        self.0.extend(s.as_bytes());
        self
    }
    fn f64s(&mut self, xs: &[f64], prefix: bool) -> &mut Self {
        if prefix {
            self.u32(xs.len() as u32);
        }
        xs.iter().for_each(|x| self.0.extend(x.to_le_bytes()));
        self
    }
    fn header(&mut self, stamp_ns: u64, frame: &str) -> &mut Self {
        self.u32(0).u32((stamp_ns / 1_000_000_000) as u32).u32((stamp_ns % 1_000_000_000) as u32).str(frame)
    }
}

const SEP: &str = "================================================================================\n";
const HEADER1: &str = "MSG: std_msgs/Header\nuint32 seq\ntime stamp\nstring frame_id\n";

/// The protobuf types: `b.Imu` and `b.JointState` with a `google.protobuf.Timestamp` stamp.
fn proto_pool() -> Vec<u8> {
    use cassette::mcap::protobuf::build::{Type, field, fields, file, message, set, timestamp_file};
    let stamp = || field("stamp", 1, Type::Message, Some(".google.protobuf.Timestamp"), false);
    let vec3 = |name: &str, n: i32| field(name, n, Type::Message, Some(".b.Vector3"), false);
    let cov = |name: &str, n: i32| field(name, n, Type::Double, None, true);
    let imu = vec![
        stamp(),
        field("frame_id", 2, Type::String, None, false),
        field("orientation", 3, Type::Message, Some(".b.Quaternion"), false),
        cov("orientation_covariance", 4),
        vec3("angular_velocity", 5),
        cov("angular_velocity_covariance", 6),
        vec3("linear_acceleration", 7),
        cov("linear_acceleration_covariance", 8),
    ];
    let joints = vec![
        stamp(),
        field("name", 2, Type::String, None, true),
        cov("position", 3),
        cov("velocity", 4),
        cov("effort", 5),
    ];
    let b = file(
        "b.proto",
        "b",
        &["google/protobuf/timestamp.proto"],
        vec![
            message("Vector3", fields(&["x", "y", "z"], Type::Double)),
            message("Quaternion", fields(&["x", "y", "z", "w"], Type::Double)),
            message("Imu", imu),
            message("JointState", joints),
        ],
    );
    set(vec![timestamp_file(), b])
}

fn pb_msg(pool: &DescriptorPool, name: &str, fields: Vec<(&str, PValue)>) -> DynamicMessage {
    let mut m = DynamicMessage::new(pool.get_message_by_name(name).unwrap());
    for (k, v) in fields {
        m.set_field_by_name(k, v);
    }
    m
}

fn pb_stamp(pool: &DescriptorPool, ns: u64) -> PValue {
    PValue::Message(pb_msg(
        pool,
        "google.protobuf.Timestamp",
        vec![
            ("seconds", PValue::I64((ns / 1_000_000_000) as i64)),
            ("nanos", PValue::I32((ns % 1_000_000_000) as i32)),
        ],
    ))
}

fn pb_doubles(xs: &[f64]) -> PValue {
    PValue::List(xs.iter().map(|&x| PValue::F64(x)).collect())
}

fn pb_vec(pool: &DescriptorPool, name: &str, xs: &[f64]) -> PValue {
    let keys = ["x", "y", "z", "w"];
    PValue::Message(pb_msg(pool, name, xs.iter().zip(keys).map(|(&x, k)| (k, PValue::F64(x))).collect()))
}

/// (format, decoder, paths, payloads) per topic, the same content in each format.
type Case = (&'static str, MessageDecoder, &'static [&'static str], Vec<Vec<u8>>);

fn cases(reps: u64) -> Vec<Case> {
    let imu_paths: &[&str] = &["header.stamp", "orientation", "angular_velocity", "linear_acceleration"];
    let js_paths: &[&str] = &["header.stamp", "position", "velocity", "effort"];
    let pb_imu: &[&str] = &["stamp", "orientation", "angular_velocity", "linear_acceleration"];
    let pb_js: &[&str] = &["stamp", "position", "velocity", "effort"];
    let ros2 = |name: &str| {
        let text = cassette::mcap::schemas::ros2msg(name).unwrap();
        MessageDecoder::for_channel("cdr", Some((name, "ros2msg", text.as_bytes()))).unwrap()
    };
    let imu1 = format!(
        "Header header\ngeometry_msgs/Quaternion orientation\nfloat64[9] orientation_covariance\ngeometry_msgs/Vector3 angular_velocity\n\
         float64[9] angular_velocity_covariance\ngeometry_msgs/Vector3 linear_acceleration\nfloat64[9] linear_acceleration_covariance\n\
         {SEP}{HEADER1}{SEP}MSG: geometry_msgs/Quaternion\nfloat64 x\nfloat64 y\nfloat64 z\nfloat64 w\n{SEP}MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n"
    );
    let js1 = format!(
        "Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n{SEP}{HEADER1}"
    );
    let ros1 =
        |name: &str, text: &str| MessageDecoder::for_channel("ros1", Some((name, "ros1msg", text.as_bytes()))).unwrap();
    let set = proto_pool();
    let pool = DescriptorPool::decode(set.as_slice()).unwrap();
    let pb = |name: &str| MessageDecoder::for_channel("protobuf", Some((name, "protobuf", &set))).unwrap();

    // Payloads per (format, topic): cdr imu, cdr joints, ros1 imu, ros1 joints, pb imu, pb joints.
    let [mut imu_c, mut js_c, mut imu_r, mut js_r, mut imu_p, mut js_p]: [Vec<Vec<u8>>; 6] = Default::default();
    for i in 0..reps {
        let (m, j) = (imu(i), joints(i));
        imu_c.push(m.to_cdr());
        js_c.push(j.to_cdr());
        let mut w = Ros1::default();
        w.header(ns(i), &m.header.frame_id).f64s(&m.orientation, false).f64s(&m.orientation_covariance, false);
        w.f64s(&m.angular_velocity, false).f64s(&m.angular_velocity_covariance, false);
        w.f64s(&m.linear_acceleration, false).f64s(&m.linear_acceleration_covariance, false);
        imu_r.push(w.0);
        let mut w = Ros1::default();
        w.header(ns(i), "").u32(j.name.len() as u32);
        for n in &j.name {
            w.str(n);
        }
        w.f64s(&j.position, true).f64s(&j.velocity, true).f64s(&j.effort, true);
        js_r.push(w.0);
        let pm = pb_msg(
            &pool,
            "b.Imu",
            vec![
                ("stamp", pb_stamp(&pool, ns(i))),
                ("frame_id", PValue::String(m.header.frame_id.clone())),
                ("orientation", pb_vec(&pool, "b.Quaternion", &m.orientation)),
                ("orientation_covariance", pb_doubles(&m.orientation_covariance)),
                ("angular_velocity", pb_vec(&pool, "b.Vector3", &m.angular_velocity)),
                ("angular_velocity_covariance", pb_doubles(&m.angular_velocity_covariance)),
                ("linear_acceleration", pb_vec(&pool, "b.Vector3", &m.linear_acceleration)),
                ("linear_acceleration_covariance", pb_doubles(&m.linear_acceleration_covariance)),
            ],
        );
        imu_p.push(pm.encode_to_vec());
        let pj = pb_msg(
            &pool,
            "b.JointState",
            vec![
                ("stamp", pb_stamp(&pool, ns(i))),
                ("name", PValue::List(j.name.iter().map(|n| PValue::String(n.clone())).collect())),
                ("position", pb_doubles(&j.position)),
                ("velocity", pb_doubles(&j.velocity)),
                ("effort", pb_doubles(&j.effort)),
            ],
        );
        js_p.push(pj.encode_to_vec());
    }
    vec![
        ("cdr", ros2("sensor_msgs/msg/Imu"), imu_paths, imu_c),
        ("cdr", ros2("sensor_msgs/msg/JointState"), js_paths, js_c),
        ("ros1", ros1("sensor_msgs/Imu", &imu1), imu_paths, imu_r),
        ("ros1", ros1("sensor_msgs/JointState", &js1), js_paths, js_r),
        ("protobuf", pb("b.Imu"), pb_imu, imu_p),
        ("protobuf", pb("b.JointState"), pb_js, js_p),
    ]
}

/// Decodes the same content in each format, in memory; the columns of every format agree.
fn formats() {
    let reps = 40_000;
    let cases = cases(reps);
    let mut rows: Vec<(&str, f64, f64, Vec<Vec<f64>>)> = Vec::new();
    for fmt in ["cdr", "ros1", "protobuf"] {
        let (mut tree, mut fields, mut cols) = (0.0, 0.0, Vec::new());
        for (_, dec, paths, payloads) in cases.iter().filter(|c| c.0 == fmt) {
            let t = std::time::Instant::now();
            for p in payloads {
                std::hint::black_box(dec.decode(p).unwrap());
            }
            tree += t.elapsed().as_secs_f64();
            let r = dec.fields(paths).unwrap();
            let mut out = vec![Vec::new(); paths.len()];
            let t = std::time::Instant::now();
            for p in payloads {
                r.extract(p, &mut out).unwrap();
            }
            fields += t.elapsed().as_secs_f64();
            cols.extend(out);
        }
        rows.push((fmt, tree, fields, cols));
    }
    let n = 2.0 * reps as f64;
    let (cdr_tree, cdr_fields) = (rows[0].1, rows[0].2);
    println!("in memory, {n} messages (IMU + 14-joint joint states) per format:");
    for (fmt, tree, fields, cols) in &rows {
        assert!(cols == &rows[0].3, "{fmt}'s columns differ from CDR's");
        println!(
            "{fmt:>9}: tree {:>9.0} msg/s ({:.2}x cdr), field reader {:>9.0} msg/s ({:.2}x cdr)",
            n / tree,
            cdr_tree / tree,
            n / fields,
            cdr_fields / fields
        );
    }
}
