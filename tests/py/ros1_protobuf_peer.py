"""MCAP logs cassette did not write, from the Python peers (mcap-ros1-support, mcap-protobuf-support,
protobuf), and what those peers decode from them.

  ros1 OUT.mcap          sensor_msgs/Imu + JointState as ROS 1 (standard ROS 1 definitions)
  protobuf OUT.mcap      a proto3 IMU (google.protobuf.Timestamp stamp) + a message with every kind
  reencode IN.mcap OUT.mcap   a cassette hardware-style ROS 2 log, same topics and values, as ROS 1
  reencode-other IN.mcap OUT.mcap   the same values as another ROS 1 stack would log them: other
                         topics, the command as geometry_msgs/TwistStamped, the action as a fixed array
  dump FILE...           every message as a JSON line {"topic", "log_time", "msg"}
"""
import json
import math
import sys

from mcap.reader import make_reader

SEP = "=" * 80 + "\n"

# ROS 1 (Noetic) definitions, comments trimmed but kept where they test comment handling.
ROS1 = {
    "std_msgs/Header": "# Standard metadata for higher-level stamped data types.\n"
    "# sequence ID: consecutively increasing ID\nuint32 seq\n"
    "#Two-integer timestamp that is expressed as:\n# * stamp.sec: seconds (stamp_secs) since epoch\ntime stamp\n"
    "#Frame this data is associated with\nstring frame_id\n",
    "geometry_msgs/Quaternion": "# This represents an orientation in free space in quaternion form.\n\nfloat64 x\nfloat64 y\nfloat64 z\nfloat64 w\n",
    "geometry_msgs/Vector3": "float64 x\nfloat64 y\nfloat64 z\n",
    "geometry_msgs/Point": "float64 x\nfloat64 y\nfloat64 z\n",
    "geometry_msgs/Pose": "Point position\nQuaternion orientation\n",
    "geometry_msgs/PoseWithCovariance": "Pose pose\n\n# Row-major representation of the 6x6 covariance matrix\nfloat64[36] covariance\n",
    "geometry_msgs/Twist": "Vector3  linear\nVector3  angular\n",
    "geometry_msgs/TwistWithCovariance": "Twist twist\nfloat64[36] covariance\n",
    "sensor_msgs/Imu": "Header header\n\ngeometry_msgs/Quaternion orientation\nfloat64[9] orientation_covariance # Row major about x, y, z axes\n\n"
    "geometry_msgs/Vector3 angular_velocity\nfloat64[9] angular_velocity_covariance # Row major about x, y, z axes\n\n"
    "geometry_msgs/Vector3 linear_acceleration\nfloat64[9] linear_acceleration_covariance # Row major x, y z \n",
    "sensor_msgs/JointState": "Header header\n\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n",
    "geometry_msgs/TwistStamped": "Header header\nTwist twist\n",
    "cassie_msgs/MotorTargets": "Header header\nfloat64[10] position  # rad, left leg first\n",
    "nav_msgs/Odometry": "Header header\nstring child_frame_id\ngeometry_msgs/PoseWithCovariance pose\ngeometry_msgs/TwistWithCovariance twist\n",
}
BUILTIN = {"bool", "int8", "uint8", "int16", "uint16", "int32", "uint32", "int64", "uint64", "float32",
           "float64", "string", "time", "duration", "byte", "char"}


def deps(name, text):
    pkg = name.split("/")[0]
    out = []
    for line in text.splitlines():
        line = line.split("#")[0].strip()
        if not line or "=" in line:
            continue
        ty = line.split()[0].split("[")[0]
        if ty in BUILTIN:
            continue
        out.append("std_msgs/Header" if ty == "Header" else ty if "/" in ty else f"{pkg}/{ty}")
    return out


def full_text(name, defs):
    """The gendeps --cat layout: the type's text, then each dependency once, depth first."""
    text, seen = defs[name], [name]

    def walk(n):
        nonlocal text
        for d in deps(n, defs[n]):
            if d not in seen:
                seen.append(d)
                text += SEP + "MSG: " + d + "\n" + defs[d]
                walk(d)

    walk(name)
    return text


def ros1_class(name, defs):
    from mcap_ros1._vendor.genpy import dynamic

    return dynamic.generate_dynamic(name, full_text(name, defs))[name]


def write_ros1(out):
    from mcap_ros1._vendor.genpy import Time
    from mcap_ros1.writer import Writer

    Imu, JointState = ros1_class("sensor_msgs/Imu", ROS1), ros1_class("sensor_msgs/JointState", ROS1)
    with open(out, "wb") as f:
        w = Writer(f)
        for k in range(20):
            t = 1_700_000_000 + k * 0.005
            ns = int(round(t * 1e9))
            imu = Imu()
            imu.header.seq = k
            imu.header.stamp = Time(ns // 10**9, ns % 10**9)
            imu.header.frame_id = "pelvis"
            imu.orientation.x, imu.orientation.w = 0.01 * k, math.sqrt(1 - (0.01 * k) ** 2)
            imu.orientation_covariance = [0.1 * i for i in range(9)]
            imu.angular_velocity.z = -0.5 * k
            imu.linear_acceleration.z = 9.81 + k / 7
            imu.linear_acceleration_covariance = [-1.0] + [0.0] * 8
            w.write_message("/imu", imu, log_time=ns)
            js = JointState()
            js.header.seq = 1000 + k
            js.header.stamp = Time(ns // 10**9, ns % 10**9)
            js.name = ["left-hip-roll", "left-knee", "ünïcode"][: 1 + k % 3]
            js.position = [k * 0.1 + i for i in range(len(js.name))]
            js.velocity = [] if k % 2 else [-0.25] * len(js.name)
            js.effort = [1e300, -0.0, 3.5][: len(js.name)]
            w.write_message("/joint_states", js, log_time=ns + 1)
        w.finish()


def proto_classes():
    """A proto3 IMU and a message of every field kind, built with descriptor_pb2 (no protoc)."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory, timestamp_pb2

    F = descriptor_pb2.FieldDescriptorProto
    fd = descriptor_pb2.FileDescriptorProto(name="cassette_test/imu.proto", package="cassette_test", syntax="proto3",
                                            dependency=["google/protobuf/timestamp.proto"])

    def msg(name, fields, parent=fd):
        m = parent.message_type.add(name=name) if parent is fd else parent.nested_type.add(name=name)
        for i, (n, ty, tn, rep) in enumerate(fields, 1):
            m.field.add(name=n, number=i, type=ty, type_name=tn,
                        label=F.LABEL_REPEATED if rep else F.LABEL_OPTIONAL)
        return m

    msg("Vector3", [("x", F.TYPE_DOUBLE, None, 0), ("y", F.TYPE_DOUBLE, None, 0), ("z", F.TYPE_DOUBLE, None, 0)])
    msg("Quaternion", [(n, F.TYPE_DOUBLE, None, 0) for n in "xyzw"])
    msg("Imu", [("timestamp", F.TYPE_MESSAGE, ".google.protobuf.Timestamp", 0), ("frame_id", F.TYPE_STRING, None, 0),
                ("orientation", F.TYPE_MESSAGE, ".cassette_test.Quaternion", 0),
                ("angular_velocity", F.TYPE_MESSAGE, ".cassette_test.Vector3", 0),
                ("linear_acceleration", F.TYPE_MESSAGE, ".cassette_test.Vector3", 0),
                ("orientation_covariance", F.TYPE_DOUBLE, None, 1)])
    e = fd.enum_type.add(name="Mode")
    for i, n in enumerate(["IDLE", "WALK", "RUN"]):
        e.value.add(name=n, number=i)
    kinds = msg("Kinds", [("f32", F.TYPE_FLOAT, None, 0), ("i32", F.TYPE_SINT32, None, 0), ("u64", F.TYPE_FIXED64, None, 0),
                          ("i64", F.TYPE_SFIXED64, None, 0), ("flag", F.TYPE_BOOL, None, 0), ("blob", F.TYPE_BYTES, None, 0),
                          ("mode", F.TYPE_ENUM, ".cassette_test.Mode", 0), ("modes", F.TYPE_ENUM, ".cassette_test.Mode", 1),
                          ("points", F.TYPE_MESSAGE, ".cassette_test.Vector3", 1), ("names", F.TYPE_STRING, None, 1),
                          ("gains", F.TYPE_MESSAGE, ".cassette_test.Kinds.GainsEntry", 1),
                          ("stamp", F.TYPE_MESSAGE, ".google.protobuf.Timestamp", 0)])
    entry = msg("GainsEntry", [("key", F.TYPE_STRING, None, 0), ("value", F.TYPE_DOUBLE, None, 0)], parent=kinds)
    entry.options.map_entry = True
    pool = descriptor_pool.DescriptorPool()
    pool.AddSerializedFile(timestamp_pb2.DESCRIPTOR.serialized_pb)
    pool.AddSerializedFile(fd.SerializeToString())
    get = lambda n: message_factory.GetMessageClass(pool.FindMessageTypeByName(n))  # noqa: E731
    return get("cassette_test.Imu"), get("cassette_test.Kinds")


def write_protobuf(out):
    from mcap_protobuf.writer import Writer

    Imu, Kinds = proto_classes()
    with open(out, "wb") as f:
        w = Writer(f)
        for k in range(20):
            ns = 1_700_000_000_000_000_000 + k * 5_000_000
            imu = Imu(frame_id="pelvis" if k % 2 else "")  # "" is a proto3 default: not on the wire
            imu.timestamp.seconds, imu.timestamp.nanos = ns // 10**9, ns % 10**9
            imu.orientation.x, imu.orientation.w = 0.01 * k, math.sqrt(1 - (0.01 * k) ** 2)
            imu.angular_velocity.z = -0.5 * k
            if k % 3:
                imu.linear_acceleration.z = 9.81 + k / 7
            imu.orientation_covariance.extend([0.1 * i for i in range(k % 4)])
            w.write_message("/imu", imu, log_time=ns, publish_time=ns)
            kinds = Kinds(f32=0.1 * k, i32=-k, u64=2**63 + k, i64=-(2**40) - k, flag=bool(k % 2), blob=bytes([k, 255, 0]),
                          mode=k % 3, modes=[2, 0, 1][: k % 4], names=["a", "ü"][: k % 3])
            for i in range(k % 3):
                kinds.points.add(x=i, y=-i, z=k)
            for i in range(k % 3):
                kinds.gains[f"g{2 - i}"] = k * 0.5 + i
            kinds.stamp.seconds = -k
            w.write_message("/kinds", kinds, log_time=ns + 1, publish_time=ns + 1)
        w.finish()


OTHER = {"/imu": "/imu/data", "/joint_states": "/joint_states", "/state_estimate": "/odom",
         "/command": "/cmd_vel", "/action": "/motor_targets"}


def reencode(src, out, other=False):
    """Same topics, stamps and values as ROS 1 messages. cassette_msgs types keep their ROS 2
    text (its `std_msgs/Header` is ROS 1's there); the standard ones use the ROS 1 definitions."""
    from mcap_ros1._vendor.genpy import Time
    from mcap_ros1.writer import Writer
    from mcap_ros2.decoder import DecoderFactory

    defs = dict(ROS1)
    classes, seqs = {}, {}

    def copy(dst, src_msg, topic):
        for slot, ty in zip(dst.__slots__, dst._slot_types):
            if slot == "seq":
                setattr(dst, slot, seqs[topic])
            elif ty == "time":
                v = getattr(src_msg, slot)
                setattr(dst, slot, Time(v.sec, v.nanosec))
            elif hasattr(getattr(dst, slot), "__slots__"):
                copy(getattr(dst, slot), getattr(src_msg, slot), topic)
            else:
                setattr(dst, slot, list(getattr(src_msg, slot)) if ty.endswith("]") else getattr(src_msg, slot))

    with open(src, "rb") as f, open(out, "wb") as o:
        w = Writer(o)
        for schema, channel, message, ros2 in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            name = schema.name.replace("/msg/", "/")
            topic = OTHER[channel.topic] if other else channel.topic
            if other and name == "cassette_msgs/Command":
                name, ros2 = "geometry_msgs/TwistStamped", reshaped(ros2, speed=ros2.speed, turn_rate=ros2.turn_rate)
            elif other and name == "cassette_msgs/Action":
                name, ros2 = "cassie_msgs/MotorTargets", reshaped(ros2, position=ros2.pd_targets)
            if name not in classes:
                if name not in defs:
                    defs[name] = schema.data.decode().split("=" * 40)[0]
                classes[name] = ros1_class(name, defs)
            seqs[channel.topic] = seqs.get(channel.topic, -1) + 1
            msg = classes[name]()
            copy(msg, ros2, channel.topic)
            w.write_message(topic, msg, log_time=message.log_time, publish_time=message.publish_time)
        w.finish()


class reshaped:
    """A ROS 2 message's header with other fields, shaped like the ROS 1 type it becomes."""

    def __init__(self, src, speed=None, turn_rate=None, position=None):
        self.header = src.header
        if position is not None:
            self.position = list(position)
        else:
            vec = lambda x=0.0, z=0.0: type("V", (), {"x": x, "y": 0.0, "z": z})  # noqa: E731
            self.twist = type("T", (), {"linear": vec(x=speed), "angular": vec(z=turn_rate)})


def plain(v):
    from google.protobuf.message import Message

    if isinstance(v, (bytes, bytearray)):
        return list(v)
    if isinstance(v, Message):
        out = {}
        for f in v.DESCRIPTOR.fields:
            x = getattr(v, f.name)
            if f.message_type is not None and f.message_type.GetOptions().map_entry:
                out[f.name] = [{"key": k, "value": plain(x[k])} for k in sorted(x)]
            elif f.is_repeated:
                out[f.name] = [plain(i) for i in x]
            else:
                out[f.name] = plain(x)
        return out
    if hasattr(v, "__iter__") and not isinstance(v, (str, dict)):
        return [plain(x) for x in v]
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if hasattr(v, "__slots__"):
        return {k: plain(getattr(v, k)) for k in v.__slots__}
    return v


def dump(path):
    from mcap_protobuf.decoder import DecoderFactory as Protobuf
    from mcap_ros1.decoder import DecoderFactory as Ros1

    with open(path, "rb") as f:
        for _, channel, message, msg in make_reader(f, decoder_factories=[Ros1(), Protobuf()]).iter_decoded_messages():
            print(json.dumps({"topic": channel.topic, "log_time": message.log_time, "msg": plain(msg)}))


if __name__ == "__main__":
    cmd, args = sys.argv[1], sys.argv[2:]
    cmds = {"ros1": write_ros1, "protobuf": write_protobuf, "reencode": reencode,
            "reencode-other": lambda a, b: reencode(a, b, other=True), "dump": lambda *a: [dump(p) for p in a]}
    cmds[cmd](*args)
