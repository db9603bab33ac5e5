//! mcap/decode: decoding robot logs in Rust, as a value tree and by field extraction, against the
//! Python readers of the same file, in rounds that take turns (medians of the rounds).
//!
//! 1. A generated ROS 2 robot log (IMU, joint states, state estimate; 40k steps) against `mcap` +
//!    `mcap-ros2-support`: messages/s, MB/s and the ratio to Python.
//! 2. The same IMU and joint-state content as ROS 2 CDR, ROS 1 and protobuf: per-message decoding
//!    in memory (ratio to CDR), and each format's file against its Python reader (`mcap-ros2-support`,
//!    `mcap-ros1-support`, `mcap-protobuf-support`).
//!
//! `cargo bench --bench mcap_decode` (the Python peers need `.deps/venv`); `ROUNDS=n` sets the rounds.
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
    let paths = |topic: &str| -> &'static [&'static str] {
        match topic {
            "/imu" => &["header.stamp", "orientation", "angular_velocity", "linear_acceleration"],
            "/joint_states" => &["header.stamp", "position", "velocity", "effort"],
            _ => &["header.stamp", "pose.pose", "twist.twist"],
        }
    };
    let (mut tree, mut fast, mut py) = (Vec::new(), Vec::new(), Vec::new());
    let (mut n, mut bytes) = (0, 0);
    for _ in 0..rounds() {
        let (secs, count, b) = rust_tree(&path);
        tree.push(secs);
        (n, bytes) = (count, b);
        fast.push(rust_fields(&path, &paths));
        py.push(python_reader(&path, "mcap_ros2.decoder", n));
    }
    let (tree, fast, py) = (median(tree), median(fast), median(py));
    let mb = bytes as f64 / 1e6;
    println!("\nROS 2 robot log: file {:.1} MB, {n} messages, {mb:.1} MB of payload", s.bytes as f64 / 1e6);
    for (name, secs) in [("rust tree decode", tree), ("rust field extract", fast), ("python mcap_ros2", py)] {
        println!(
            "{name:>20}: {:>10.0} msg/s {:>8.1} MB/s ({secs:.2} s, {:.1}x python)",
            n as f64 / secs,
            mb / secs,
            py / secs
        );
    }
}

fn rounds() -> usize {
    std::env::var("ROUNDS").ok().and_then(|r| r.parse().ok()).unwrap_or(5)
}

fn median(mut xs: Vec<f64>) -> f64 {
    xs.sort_by(f64::total_cmp);
    xs[xs.len() / 2]
}

/// Seconds to decode every message of the file into value trees, the message count and the
/// payload bytes.
fn rust_tree(path: &std::path::Path) -> (f64, usize, u64) {
    let mut log = LogReader::open(path).unwrap();
    let t = std::time::Instant::now();
    let mut n = 0;
    for item in log.decoded() {
        item.unwrap();
        n += 1;
    }
    (t.elapsed().as_secs_f64(), n, log.summary().bytes)
}

/// Seconds to read each topic's `paths` from every message of the file.
fn rust_fields(path: &std::path::Path, paths: &dyn Fn(&str) -> &'static [&'static str]) -> f64 {
    let mut log = LogReader::open(path).unwrap();
    let chans: Vec<_> = log.channels().cloned().collect();
    let mut readers = std::collections::HashMap::new();
    for c in &chans {
        let p = paths(&c.topic);
        readers.insert(c.id, (log.decoder(c).unwrap().fields(p).unwrap(), vec![Vec::new(); p.len()]));
    }
    let t = std::time::Instant::now();
    for m in log.messages() {
        let m = m.unwrap();
        let (r, out) = readers.get_mut(&m.channel.id).unwrap();
        r.extract(&m.data, out).unwrap();
    }
    t.elapsed().as_secs_f64()
}

/// Seconds the Python `mcap` reader with `factory`'s DecoderFactory takes to decode every message
/// (timed inside Python, so interpreter start-up is not counted against it).
fn python_reader(path: &std::path::Path, factory: &str, n: usize) -> f64 {
    let script = format!(
        "import sys, time\nfrom mcap.reader import make_reader\nfrom {factory} import DecoderFactory\nt=time.perf_counter()\nn=0\nfor _ in make_reader(open(sys.argv[1],'rb'),decoder_factories=[DecoderFactory()]).iter_decoded_messages(): n+=1\nprint(n, time.perf_counter()-t)"
    );
    let out = std::process::Command::new(python()).arg("-c").arg(script).arg(path).output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    let mut parts = text.split_whitespace();
    assert_eq!(parts.next(), Some(n.to_string().as_str()), "{}", String::from_utf8_lossy(&out.stderr));
    parts.next().unwrap().parse().unwrap()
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

/// One topic of one format: its decoder, paths and payloads, and how a file declares it.
struct Case {
    format: &'static str,
    decoder: MessageDecoder,
    paths: &'static [&'static str],
    payloads: Vec<Vec<u8>>,
    topic: &'static str,
    /// (name, encoding, data) of the schema.
    schema: (String, &'static str, Vec<u8>),
    message_encoding: &'static str,
}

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
    let msg2 = |name: &str| cassette::mcap::schemas::ros2msg(name).unwrap().into_bytes();
    let case = |format, decoder, paths, payloads, topic, schema, message_encoding| Case {
        format,
        decoder,
        paths,
        payloads,
        topic,
        schema,
        message_encoding,
    };
    let (imu2, js2) = ("sensor_msgs/msg/Imu", "sensor_msgs/msg/JointState");
    vec![
        case("cdr", ros2(imu2), imu_paths, imu_c, "/imu", (imu2.into(), "ros2msg", msg2(imu2)), "cdr"),
        case("cdr", ros2(js2), js_paths, js_c, "/joint_states", (js2.into(), "ros2msg", msg2(js2)), "cdr"),
        case(
            "ros1",
            ros1("sensor_msgs/Imu", &imu1),
            imu_paths,
            imu_r,
            "/imu",
            ("sensor_msgs/Imu".into(), "ros1msg", imu1.clone().into_bytes()),
            "ros1",
        ),
        case(
            "ros1",
            ros1("sensor_msgs/JointState", &js1),
            js_paths,
            js_r,
            "/joint_states",
            ("sensor_msgs/JointState".into(), "ros1msg", js1.clone().into_bytes()),
            "ros1",
        ),
        case("protobuf", pb("b.Imu"), pb_imu, imu_p, "/imu", ("b.Imu".into(), "protobuf", set.clone()), "protobuf"),
        case(
            "protobuf",
            pb("b.JointState"),
            pb_js,
            js_p,
            "/joint_states",
            ("b.JointState".into(), "protobuf", set.clone()),
            "protobuf",
        ),
    ]
}

const FORMATS: [&str; 3] = ["cdr", "ros1", "protobuf"];

/// The same content in each format: decoded in memory (value tree and field reader, rounds taking
/// turns across the formats), then each format's file against its Python reader.
fn formats() {
    let reps = 40_000;
    let cases = cases(reps);
    let of = |fmt: &str| cases.iter().filter(|c| c.format == fmt).collect::<Vec<_>>();
    // The columns of every format agree.
    let cols = |fmt: &str| {
        let mut all = Vec::new();
        for c in of(fmt) {
            let r = c.decoder.fields(c.paths).unwrap();
            let mut out = vec![Vec::new(); c.paths.len()];
            c.payloads.iter().for_each(|p| r.extract(p, &mut out).unwrap());
            all.extend(out);
        }
        all
    };
    let cdr_cols = cols("cdr");
    for fmt in &FORMATS[1..] {
        assert!(cols(fmt) == cdr_cols, "{fmt}'s columns differ from CDR's");
    }
    let (mut tree, mut fields): (Vec<Vec<f64>>, Vec<Vec<f64>>) = (vec![Vec::new(); 3], vec![Vec::new(); 3]);
    for _ in 0..rounds() {
        for (k, fmt) in FORMATS.iter().enumerate() {
            let (mut t_tree, mut t_fields) = (0.0, 0.0);
            for c in of(fmt) {
                let t = std::time::Instant::now();
                for p in &c.payloads {
                    std::hint::black_box(c.decoder.decode(p).unwrap());
                }
                t_tree += t.elapsed().as_secs_f64();
                let r = c.decoder.fields(c.paths).unwrap();
                let mut out = vec![Vec::new(); c.paths.len()];
                let t = std::time::Instant::now();
                for p in &c.payloads {
                    r.extract(p, &mut out).unwrap();
                }
                t_fields += t.elapsed().as_secs_f64();
            }
            tree[k].push(t_tree);
            fields[k].push(t_fields);
        }
    }
    let n = 2.0 * reps as f64;
    let tree: Vec<f64> = tree.into_iter().map(median).collect();
    let fields: Vec<f64> = fields.into_iter().map(median).collect();
    println!("in memory, {n} messages (IMU + 14-joint joint states) per format, medians of {} rounds:", rounds());
    for (k, fmt) in FORMATS.iter().enumerate() {
        println!(
            "{fmt:>9}: tree {:>9.0} msg/s ({:.2}x cdr), field reader {:>9.0} msg/s ({:.2}x cdr)",
            n / tree[k],
            tree[0] / tree[k],
            n / fields[k],
            fields[0] / fields[k]
        );
    }

    // Each format's file, read by cassette and by the format's Python reader, in turns.
    let dir = tempfile::tempdir().unwrap();
    let files: Vec<std::path::PathBuf> = FORMATS.iter().map(|fmt| write_file(dir.path(), fmt, &of(fmt))).collect();
    let factory = ["mcap_ros2.decoder", "mcap_ros1.decoder", "mcap_protobuf.decoder"];
    let (mut rt, mut rf, mut py) = (vec![Vec::new(); 3], vec![Vec::new(); 3], vec![Vec::new(); 3]);
    let paths_of = |fmt: &'static str| {
        let cs = of(fmt);
        move |topic: &str| cs.iter().find(|c| c.topic == topic).unwrap().paths
    };
    for _ in 0..rounds() {
        for (k, fmt) in FORMATS.iter().enumerate() {
            let (secs, count, _) = rust_tree(&files[k]);
            assert_eq!(count as f64, n);
            rt[k].push(secs);
            rf[k].push(rust_fields(&files[k], &paths_of(fmt)));
            py[k].push(python_reader(&files[k], factory[k], count));
        }
    }
    println!("files of the same {n} messages, medians of {} rounds:", rounds());
    for (k, fmt) in FORMATS.iter().enumerate() {
        let (t, f, p) = (median(rt[k].clone()), median(rf[k].clone()), median(py[k].clone()));
        println!(
            "{fmt:>9}: tree {:>9.0} msg/s ({:.1}x python), field reader {:>9.0} msg/s ({:.1}x python), {:<22} {:>8.0} msg/s",
            n / t,
            p / t,
            n / f,
            p / f,
            factory[k],
            n / p
        );
    }
}

/// An MCAP file of one format's cases (both topics, interleaved, zstd chunks), written with the
/// `mcap` crate.
fn write_file(dir: &std::path::Path, fmt: &str, cases: &[&Case]) -> std::path::PathBuf {
    let path = dir.join(format!("{fmt}.mcap"));
    let mut w = mcap::Writer::new(std::io::BufWriter::new(std::fs::File::create(&path).unwrap())).unwrap();
    let mut channels = Vec::new();
    for c in cases {
        let (name, enc, data) = &c.schema;
        let schema = w.add_schema(name, enc, data).unwrap();
        channels.push(w.add_channel(schema, c.topic, c.message_encoding, &Default::default()).unwrap());
    }
    for i in 0..cases[0].payloads.len() {
        for (c, &ch) in cases.iter().zip(&channels) {
            let header = mcap::records::MessageHeader {
                channel_id: ch,
                sequence: i as u32,
                log_time: ns(i as u64),
                publish_time: ns(i as u64),
            };
            w.write_to_known_channel(&header, &c.payloads[i]).unwrap();
        }
    }
    w.finish().unwrap();
    path
}
