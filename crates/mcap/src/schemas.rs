//! The ROS 2 message definitions cassette writes, in one place. [`ros2msg`] gives the schema text
//! MCAP's "ros2msg" encoding expects: the type's own `.msg`, then every dependency (depth first,
//! in order of first use, as rosbag2 and rosbags write them) after a line of `=` and `MSG: pkg/Type`.
//! cassette's own messages live in `schemas/msg/`.
#[cfg(test)]
use super::msgdef::MsgSchema;
use super::msgdef::{dependencies, short_key};

/// (name, definition) of every message cassette needs, standard ones as in ROS 2 Humble.
const DEFS: &[(&str, &str)] = &[
    ("builtin_interfaces/msg/Time", "int32 sec\nuint32 nanosec\n"),
    ("std_msgs/msg/Header", "builtin_interfaces/Time stamp\nstring frame_id\n"),
    ("geometry_msgs/msg/Quaternion", "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n"),
    ("geometry_msgs/msg/Vector3", "float64 x\nfloat64 y\nfloat64 z\n"),
    ("geometry_msgs/msg/Point", "float64 x\nfloat64 y\nfloat64 z\n"),
    ("geometry_msgs/msg/Pose", "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n"),
    ("geometry_msgs/msg/PoseWithCovariance", "geometry_msgs/Pose pose\nfloat64[36] covariance\n"),
    ("geometry_msgs/msg/Twist", "geometry_msgs/Vector3 linear\ngeometry_msgs/Vector3 angular\n"),
    ("geometry_msgs/msg/TwistWithCovariance", "geometry_msgs/Twist twist\nfloat64[36] covariance\n"),
    (
        "sensor_msgs/msg/Imu",
        "std_msgs/Header header\ngeometry_msgs/Quaternion orientation\nfloat64[9] orientation_covariance\n\
         geometry_msgs/Vector3 angular_velocity\nfloat64[9] angular_velocity_covariance\n\
         geometry_msgs/Vector3 linear_acceleration\nfloat64[9] linear_acceleration_covariance\n",
    ),
    (
        "sensor_msgs/msg/JointState",
        "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n",
    ),
    (
        "nav_msgs/msg/Odometry",
        "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/PoseWithCovariance pose\n\
         geometry_msgs/TwistWithCovariance twist\n",
    ),
    ("cassette_msgs/msg/Command", include_str!("../../../schemas/msg/Command.msg")),
    ("cassette_msgs/msg/Action", include_str!("../../../schemas/msg/Action.msg")),
];

const SEPARATOR: &str = "================================================================================";

/// The types [`ros2msg`] knows.
pub fn known_types() -> impl Iterator<Item = &'static str> {
    DEFS.iter().map(|(n, _)| *n)
}

fn definition(name: &str) -> Option<&'static str> {
    let key = short_key(name);
    DEFS.iter().find(|(n, _)| short_key(n) == key).map(|(_, d)| *d)
}

/// The full "ros2msg" schema text of `name` (`pkg/msg/Type`), or None if cassette does not
/// define it.
pub fn ros2msg(name: &str) -> Option<String> {
    let own = definition(name)?;
    let mut text = own.to_string();
    let mut seen = vec![short_key(name)];
    append_deps(name, own, &mut seen, &mut text);
    Some(text)
}

fn append_deps(name: &str, def: &str, seen: &mut Vec<String>, text: &mut String) {
    let Ok(deps) = dependencies(name, def) else { return };
    for dep in deps {
        if seen.contains(&dep) {
            continue;
        }
        seen.push(dep.clone());
        let Some(dep_def) = definition(&dep) else { continue };
        text.push_str(SEPARATOR);
        text.push_str("\nMSG: ");
        text.push_str(&dep);
        text.push('\n');
        text.push_str(dep_def);
        append_deps(&dep, dep_def, seen, text);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_schema_text_parses_with_all_dependencies_inline() {
        for name in known_types() {
            let text = ros2msg(name).unwrap();
            let s = MsgSchema::parse(name, &text).unwrap_or_else(|e| panic!("{name}: {e}"));
            // Every dependency comes from the text itself, not from the parser's fallbacks.
            for m in s.names().skip(1) {
                assert!(text.contains(&format!("MSG: {}\n", short_key(m))), "{name} lacks {m}");
            }
        }
        let odom = ros2msg("nav_msgs/msg/Odometry").unwrap();
        let order: Vec<&str> = odom.lines().filter_map(|l| l.strip_prefix("MSG: ")).collect();
        assert_eq!(
            order,
            [
                "std_msgs/Header",
                "builtin_interfaces/Time",
                "geometry_msgs/PoseWithCovariance",
                "geometry_msgs/Pose",
                "geometry_msgs/Point",
                "geometry_msgs/Quaternion",
                "geometry_msgs/TwistWithCovariance",
                "geometry_msgs/Twist",
                "geometry_msgs/Vector3"
            ]
        );
        assert!(ros2msg("sensor_msgs/msg/Image").is_none());
    }
}
