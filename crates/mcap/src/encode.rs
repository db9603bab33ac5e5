//! CDR encoding (XCDR1, little endian, as rosbag2 writes) of the messages cassette records in
//! hardware-style logs. Field order follows the `.msg` texts in [`super::schemas`]; a test decodes
//! every message with the dynamic decoder to keep the two in step.

/// Appends CDR values with alignment counted from after the 4-byte encapsulation header.
pub struct CdrWriter {
    buf: Vec<u8>,
}

impl Default for CdrWriter {
    fn default() -> Self {
        Self::new()
    }
}

macro_rules! write_num {
    ($name:ident, $t:ty) => {
        pub fn $name(&mut self, x: $t) {
            self.align(std::mem::size_of::<$t>());
            self.buf.extend_from_slice(&x.to_le_bytes());
        }
    };
}

impl CdrWriter {
    pub fn new() -> Self {
        Self::with_capacity(256)
    }
    pub fn with_capacity(n: usize) -> Self {
        let mut buf = Vec::with_capacity(n);
        buf.extend_from_slice(&[0, 1, 0, 0]);
        CdrWriter { buf }
    }
    fn align(&mut self, n: usize) {
        let pad = (n - (self.buf.len() - 4) % n) % n;
        self.buf.resize(self.buf.len() + pad, 0);
    }
    pub fn u8(&mut self, x: u8) {
        self.buf.push(x);
    }
    pub fn i8(&mut self, x: i8) {
        self.buf.push(x as u8);
    }
    write_num!(u16, u16);
    write_num!(i16, i16);
    write_num!(u32, u32);
    write_num!(i32, i32);
    write_num!(u64, u64);
    write_num!(i64, i64);
    write_num!(f32, f32);
    write_num!(f64, f64);

    pub fn string(&mut self, s: &str) {
        self.u32(s.len() as u32 + 1);
        self.buf.extend_from_slice(s.as_bytes());
        self.buf.push(0);
    }
    /// `float64[N]`: no length prefix.
    pub fn f64_array(&mut self, xs: &[f64]) {
        xs.iter().for_each(|&x| self.f64(x));
    }
    /// `float64[]`: a u32 length, then the values.
    pub fn f64_seq(&mut self, xs: &[f64]) {
        self.u32(xs.len() as u32);
        self.f64_array(xs);
    }
    pub fn string_seq(&mut self, xs: &[String]) {
        self.u32(xs.len() as u32);
        xs.iter().for_each(|s| self.string(s));
    }
    pub fn finish(self) -> Vec<u8> {
        self.buf
    }
}

/// A message cassette can encode, with its ROS 2 type name.
pub trait RosMessage {
    /// `pkg/msg/Type`, also the key of its definition in [`super::schemas`].
    const TYPE: &'static str;
    fn encode(&self, w: &mut CdrWriter);
    fn to_cdr(&self) -> Vec<u8> {
        let mut w = CdrWriter::new();
        self.encode(&mut w);
        w.finish()
    }
}

/// builtin_interfaces/Time.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Time {
    pub sec: i32,
    pub nanosec: u32,
}

impl Time {
    pub fn from_ns(ns: u64) -> Self {
        Time { sec: (ns / 1_000_000_000) as i32, nanosec: (ns % 1_000_000_000) as u32 }
    }
    pub fn seconds(self) -> f64 {
        self.sec as f64 + self.nanosec as f64 * 1e-9
    }
}

/// std_msgs/Header.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Header {
    pub stamp: Time,
    pub frame_id: String,
}

impl Header {
    pub fn new(stamp_ns: u64, frame_id: &str) -> Self {
        Header { stamp: Time::from_ns(stamp_ns), frame_id: frame_id.into() }
    }
    fn encode(&self, w: &mut CdrWriter) {
        w.i32(self.stamp.sec);
        w.u32(self.stamp.nanosec);
        w.string(&self.frame_id);
    }
}

/// sensor_msgs/msg/Imu. Quaternion is (x, y, z, w), as in ROS.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Imu {
    pub header: Header,
    pub orientation: [f64; 4],
    pub orientation_covariance: [f64; 9],
    pub angular_velocity: [f64; 3],
    pub angular_velocity_covariance: [f64; 9],
    pub linear_acceleration: [f64; 3],
    pub linear_acceleration_covariance: [f64; 9],
}

impl RosMessage for Imu {
    const TYPE: &'static str = "sensor_msgs/msg/Imu";
    fn encode(&self, w: &mut CdrWriter) {
        self.header.encode(w);
        w.f64_array(&self.orientation);
        w.f64_array(&self.orientation_covariance);
        w.f64_array(&self.angular_velocity);
        w.f64_array(&self.angular_velocity_covariance);
        w.f64_array(&self.linear_acceleration);
        w.f64_array(&self.linear_acceleration_covariance);
    }
}

/// sensor_msgs/msg/JointState.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct JointState {
    pub header: Header,
    pub name: Vec<String>,
    pub position: Vec<f64>,
    pub velocity: Vec<f64>,
    pub effort: Vec<f64>,
}

impl RosMessage for JointState {
    const TYPE: &'static str = "sensor_msgs/msg/JointState";
    fn encode(&self, w: &mut CdrWriter) {
        self.header.encode(w);
        w.string_seq(&self.name);
        w.f64_seq(&self.position);
        w.f64_seq(&self.velocity);
        w.f64_seq(&self.effort);
    }
}

/// nav_msgs/msg/Odometry: pose in `header.frame_id`, twist in `child_frame_id`.
#[derive(Debug, Clone, PartialEq)]
pub struct Odometry {
    pub header: Header,
    pub child_frame_id: String,
    pub position: [f64; 3],
    /// (x, y, z, w).
    pub orientation: [f64; 4],
    pub pose_covariance: [f64; 36],
    pub linear: [f64; 3],
    pub angular: [f64; 3],
    pub twist_covariance: [f64; 36],
}

impl Default for Odometry {
    fn default() -> Self {
        Odometry {
            header: Header::default(),
            child_frame_id: String::new(),
            position: [0.0; 3],
            orientation: [0.0, 0.0, 0.0, 1.0],
            pose_covariance: [0.0; 36],
            linear: [0.0; 3],
            angular: [0.0; 3],
            twist_covariance: [0.0; 36],
        }
    }
}

impl RosMessage for Odometry {
    const TYPE: &'static str = "nav_msgs/msg/Odometry";
    fn encode(&self, w: &mut CdrWriter) {
        self.header.encode(w);
        w.string(&self.child_frame_id);
        w.f64_array(&self.position);
        w.f64_array(&self.orientation);
        w.f64_array(&self.pose_covariance);
        w.f64_array(&self.linear);
        w.f64_array(&self.angular);
        w.f64_array(&self.twist_covariance);
    }
}

/// cassette_msgs/msg/Command (schemas/msg/Command.msg).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Command {
    pub header: Header,
    pub speed: f64,
    pub turn_rate: f64,
}

impl RosMessage for Command {
    const TYPE: &'static str = "cassette_msgs/msg/Command";
    fn encode(&self, w: &mut CdrWriter) {
        self.header.encode(w);
        w.f64(self.speed);
        w.f64(self.turn_rate);
    }
}

/// cassette_msgs/msg/Action (schemas/msg/Action.msg): the policy's 10 PD targets.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Action {
    pub header: Header,
    pub pd_targets: Vec<f64>,
}

impl RosMessage for Action {
    const TYPE: &'static str = "cassette_msgs/msg/Action";
    fn encode(&self, w: &mut CdrWriter) {
        self.header.encode(w);
        w.f64_seq(&self.pd_targets);
    }
}
