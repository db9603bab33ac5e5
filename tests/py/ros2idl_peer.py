"""ROS 2 logs whose schemas are IDL ("ros2idl"), from writers cassette did not write, and what the
peer reader mcap-ros2idl-support decodes from them.

  write OUT.mcap         rosbags' rosbag2 MCAP writer: sensor_msgs/msg/Imu and JointState, and a
                         custom type with sequences, bounded strings, typedefs, an (unused) enum
                         and a constants module, each with its IDL as rosidl_adapter generates it
  reencode IN.mcap OUT.mcap   a cassette hardware-style log (ros2msg), the same payloads with each
                         schema restated in rosidl_adapter's IDL form
  dump FILE...           every message as a JSON line {"topic", "log_time", "msg"}, decoded by
                         mcap-ros2idl-support
"""
import json
import math
import re
import sys
from pathlib import Path

from mcap.reader import make_reader

SEP = "=" * 80 + "\n"

# rosidl_adapter's output (msg.idl.em), comments and annotations kept as it writes them.
IDL = {
    "builtin_interfaces/msg/Time": """// generated from rosidl_adapter/resource/msg.idl.em
// with input from builtin_interfaces/msg/Time.msg
// generated code does not contain a copyright notice


module builtin_interfaces {
  module msg {
    @verbatim (language="comment", text=
      "This message communicates ROS Time defined here:" "\\n"
      "https://design.ros2.org/articles/clock_and_time.html")
    struct Time {
      @verbatim (language="comment", text=
        "The seconds component, valid over all int32 values.")
      int32 sec;

      @verbatim (language="comment", text=
        "The nanoseconds component, valid in the range [0, 10e9).")
      uint32 nanosec;
    };
  };
};
""",
    "std_msgs/msg/Header": """// generated from rosidl_adapter/resource/msg.idl.em
// with input from std_msgs/msg/Header.msg
// generated code does not contain a copyright notice

#include "builtin_interfaces/msg/Time.idl"

module std_msgs {
  module msg {
    @verbatim (language="comment", text=
      "Standard metadata for higher-level stamped data types." "\\n"
      "This is generally used to communicate timestamped data" "\\n"
      "in a particular coordinate frame.")
    struct Header {
      @verbatim (language="comment", text=
        "Two-integer timestamp that is expressed as seconds and nanoseconds.")
      builtin_interfaces::msg::Time stamp;

      @verbatim (language="comment", text=
        "Transform frame with which this data is associated.")
      string frame_id;
    };
  };
};
""",
    "geometry_msgs/msg/Quaternion": """// generated from rosidl_adapter/resource/msg.idl.em
// with input from geometry_msgs/msg/Quaternion.msg
// generated code does not contain a copyright notice


module geometry_msgs {
  module msg {
    @verbatim (language="comment", text=
      "This represents an orientation in free space in quaternion form.")
    struct Quaternion {
      @default (value=0.0)
      double x;

      @default (value=0.0)
      double y;

      @default (value=0.0)
      double z;

      @default (value=1.0)
      double w;
    };
  };
};
""",
    "geometry_msgs/msg/Vector3": """// generated from rosidl_adapter/resource/msg.idl.em
// with input from geometry_msgs/msg/Vector3.msg
// generated code does not contain a copyright notice


module geometry_msgs {
  module msg {
    @verbatim (language="comment", text=
      "This represents a vector in free space.")
    struct Vector3 {
      double x;

      double y;

      double z;
    };
  };
};
""",
    "sensor_msgs/msg/Imu": """// generated from rosidl_adapter/resource/msg.idl.em
// with input from sensor_msgs/msg/Imu.msg
// generated code does not contain a copyright notice

#include "geometry_msgs/msg/Quaternion.idl"
#include "geometry_msgs/msg/Vector3.idl"
#include "std_msgs/msg/Header.idl"

module sensor_msgs {
  module msg {
    typedef double double__9[9];
    @verbatim (language="comment", text=
      "This is a message to hold data from an IMU (Inertial Measurement Unit)" "\\n"
      "" "\\n"
      "Accelerations should be in m/s^2 (not in g's), and rotational velocity should be in rad/sec")
    struct Imu {
      std_msgs::msg::Header header;

      geometry_msgs::msg::Quaternion orientation;

      @verbatim (language="comment", text=
        "Row major about x, y, z axes")
      double__9 orientation_covariance;

      geometry_msgs::msg::Vector3 angular_velocity;

      @verbatim (language="comment", text=
        "Row major about x, y, z axes")
      double__9 angular_velocity_covariance;

      geometry_msgs::msg::Vector3 linear_acceleration;

      @verbatim (language="comment", text=
        "Row major x, y z")
      double__9 linear_acceleration_covariance;
    };
  };
};
""",
    "sensor_msgs/msg/JointState": """// generated from rosidl_adapter/resource/msg.idl.em
// with input from sensor_msgs/msg/JointState.msg
// generated code does not contain a copyright notice

#include "std_msgs/msg/Header.idl"

module sensor_msgs {
  module msg {
    @verbatim (language="comment", text=
      "This is a message that holds data to describe the state of a set of torque controlled joints.")
    struct JointState {
      std_msgs::msg::Header header;

      sequence<string> name;

      sequence<double> position;

      sequence<double> velocity;

      sequence<double> effort;
    };
  };
};
""",
    "cassette_test/msg/Kinds": """// an .idl written by hand, as a package may ship one
#include "std_msgs/msg/Header.idl"

module cassette_test {
  module msg {
    module Kinds_Constants {
      const uint8 MODE_WALK = 1;
      const int16 FLOOR = -3;
    };
    enum Mode { IDLE, WALK, RUN };
    typedef float float__3[3];
    typedef sequence<double, 4> Gains;
    struct Point {
      double x;
      double y;
    };
    struct Kinds {
      std_msgs::msg::Header header;
      boolean ok;
      octet raw;
      int8 i8;
      uint16 u16;
      long i32;
      unsigned long long u64;
      float__3 xyz;
      Gains gains;
      string<12> label;
      sequence<Point, 3> points;
      Point origin;
      Point corner;
    };
  };
};
""",
}

DEPS = {
    "sensor_msgs/msg/Imu": ["std_msgs/msg/Header", "builtin_interfaces/msg/Time", "geometry_msgs/msg/Quaternion",
                            "geometry_msgs/msg/Vector3"],
    "sensor_msgs/msg/JointState": ["std_msgs/msg/Header", "builtin_interfaces/msg/Time"],
    "cassette_test/msg/Kinds": ["builtin_interfaces/msg/Time", "std_msgs/msg/Header"],
}


def schema(name, deps):
    """The root first, then its dependencies (rosbag2 allows any order; this one puts Time first)."""
    return "".join(f"{SEP}IDL: {n}\n{IDL[n]}" for n in [name] + deps)


def write(out):
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore, get_types_from_idl

    store = get_typestore(Stores.ROS2_HUMBLE)
    # rosbags' IDL reader takes no preprocessor lines; the bag keeps them.
    store.register(get_types_from_idl(re.sub(r"(?m)^#include.*\n", "", IDL["cassette_test/msg/Kinds"])))
    t = store.types
    Time, Header = t["builtin_interfaces/msg/Time"], t["std_msgs/msg/Header"]
    V3, Q = t["geometry_msgs/msg/Vector3"], t["geometry_msgs/msg/Quaternion"]
    Imu, JS = t["sensor_msgs/msg/Imu"], t["sensor_msgs/msg/JointState"]
    Kinds, Point = t["cassette_test/msg/Kinds"], t["cassette_test/msg/Point"]
    import numpy as np

    bag = Path(out).with_suffix("")
    with Writer(bag, version=8, storage_plugin=StoragePlugin.MCAP) as w:
        conns = {}
        for topic, name in [("/imu", "sensor_msgs/msg/Imu"), ("/joint_states", "sensor_msgs/msg/JointState"),
                            ("/kinds", "cassette_test/msg/Kinds")]:
            conns[topic] = w.add_connection(topic, name, msgdef=schema(name, DEPS[name]),
                                            rihs01="RIHS01_" + "0" * 64, typestore=store)
        for i in range(20):
            ns = 1_700_000_000_000_000_000 + i * 10_000_000
            h = Header(stamp=Time(sec=ns // 10**9, nanosec=ns % 10**9), frame_id="pelvis")
            cov = np.array([0.1 * (k + 1) for k in range(9)], dtype=np.float64)
            imu = Imu(header=h, orientation=Q(x=0.0, y=0.0, z=math.sin(i / 40), w=math.cos(i / 40)),
                      orientation_covariance=cov, angular_velocity=V3(x=0.01 * i, y=-0.02 * i, z=0.5),
                      angular_velocity_covariance=cov, linear_acceleration=V3(x=0.1, y=0.2, z=9.81),
                      linear_acceleration_covariance=cov)
            js = JS(header=h, name=[f"joint{k}" for k in range(14)],
                    position=np.array([0.01 * i + k for k in range(14)], dtype=np.float64),
                    velocity=np.array([-0.5 * k for k in range(14)], dtype=np.float64),
                    effort=np.array([], dtype=np.float64))
            kinds = Kinds(header=h, ok=i % 2 == 0, raw=i, i8=-i, u16=60000 + i, i32=-70000 * i, u64=2**60 + i,
                          xyz=np.array([1.5, -2.5, i], dtype=np.float32),
                          gains=np.array([0.25 * k for k in range(i % 5)], dtype=np.float64),
                          label=f"label-{i}", points=[Point(x=k, y=-k) for k in range(i % 4)],
                          origin=Point(x=0.0, y=0.5), corner=Point(x=i, y=i * 2.0))
            for topic, msg in [("/imu", imu), ("/joint_states", js), ("/kinds", kinds)]:
                w.write(conns[topic], ns, store.serialize_cdr(msg, msg.__msgtype__))
    # rosbags writes a bag folder; the test wants the .mcap itself.
    (mcap_file,) = bag.glob("*.mcap")
    mcap_file.rename(out)
    for f in bag.iterdir():
        f.unlink()
    bag.rmdir()


MSG_TO_IDL = {"bool": "boolean", "byte": "octet", "char": "uint8", "float32": "float", "float64": "double",
              "int8": "int8", "uint8": "uint8", "int16": "int16", "uint16": "uint16", "int32": "int32",
              "uint32": "uint32", "int64": "int64", "uint64": "uint64", "string": "string", "wstring": "wstring"}


def msg_to_idl(name, text):
    """A .msg definition in rosidl_adapter's IDL form: fixed arrays as typedefs, T[] as sequence<T>,
    T[<=N] as sequence<T, N>, other types by their scoped names."""
    pkg, _, ty = name.split("/")
    typedefs, members = [], []
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        typ, field = line.split()[:2]
        if "=" in field or "=" in line.split(typ, 1)[1].split(field, 1)[0]:
            continue  # a constant
        m = re.fullmatch(r"([\w/]+)(?:<=(\d+))?(?:\[(<=)?(\d*)\])?", typ)
        base, sbound, bounded, size = m.groups()
        if base in MSG_TO_IDL:
            idl = MSG_TO_IDL[base] + (f"<{sbound}>" if sbound else "")
        else:
            parts = base.split("/")
            if len(parts) == 1:
                parts = ["std_msgs", "Header"] if base == "Header" else [pkg, base]
            idl = "::".join([parts[0], "msg", parts[-1]])
        if size and not bounded:
            alias = f"{idl.replace('::', '__')}__{size}"
            if f"{alias}[" not in "".join(typedefs):
                typedefs.append(f"    typedef {idl} {alias}[{size}];\n")
            idl = alias
        elif bounded:
            idl = f"sequence<{idl}, {size}>"
        elif m.group(3) is None and typ.endswith("[]"):
            idl = f"sequence<{idl}>"
        members.append(f"      {idl} {field};\n\n")
    return (f"// generated from rosidl_adapter/resource/msg.idl.em\n// with input from {pkg}/msg/{ty}.msg\n"
            f"// generated code does not contain a copyright notice\n\n\nmodule {pkg} {{\n  module msg {{\n"
            + "".join(typedefs) + f"    struct {ty} {{\n" + "".join(members).rstrip("\n") + "\n    };\n  };\n};\n")


def sections(name, text):
    """(name, text) of each definition in a ros2msg schema, the root first."""
    out, cur, lines, header = [], name, [], False
    for line in text.splitlines():
        if line.strip() and set(line.strip()) == {"="}:
            out.append((cur, "\n".join(lines)))
            header, lines = True, []
            continue
        if header and line.startswith("MSG:"):
            cur, header = line[4:].strip(), False
            if cur.count("/") == 1:
                cur = cur.replace("/", "/msg/")
            continue
        lines.append(line)
    out.append((cur, "\n".join(lines)))
    return out


def reencode(src, out):
    from mcap.writer import Writer

    with open(src, "rb") as f, open(out, "wb") as g:
        reader = make_reader(f)
        w = Writer(g)
        w.start(profile="ros2", library="ros2idl_peer")
        schemas, channels = {}, {}
        for s, ch, m in reader.iter_messages():
            if ch.id not in channels:
                text = s.data.decode()
                idl = "".join(f"{SEP}IDL: {n}\n{msg_to_idl(n, t)}" for n, t in sections(s.name, text))
                sid = schemas.setdefault(s.id, w.register_schema(s.name, "ros2idl", idl.encode()))
                channels[ch.id] = w.register_channel(ch.topic, ch.message_encoding, sid, ch.metadata)
            w.add_message(channels[ch.id], m.log_time, m.data, m.publish_time, m.sequence)
        w.finish()


def plain(v):
    if isinstance(v, dict):
        if set(v) == {"sec", "nsec"}:
            # mcap-ros2idl-support calls builtin_interfaces' nanosec `nsec`; the IDL says nanosec.
            return {"sec": v["sec"], "nanosec": v["nsec"]}
        return {k: plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [plain(x) for x in v]
    if isinstance(v, (bytes, bytearray)):
        return list(v)
    if isinstance(v, float) and not math.isfinite(v):
        return str(v)
    if hasattr(v, "tolist"):
        return plain(v.tolist())
    return v


def dump(files):
    from mcap_ros2idl_support import Ros2DecodeFactory

    for path in files:
        with open(path, "rb") as f:
            for s, ch, m, msg in make_reader(f, decoder_factories=[Ros2DecodeFactory()]).iter_decoded_messages():
                print(json.dumps({"topic": ch.topic, "log_time": m.log_time, "msg": plain(msg)}))


if __name__ == "__main__":
    cmd, args = sys.argv[1], sys.argv[2:]
    {"write": lambda: write(args[0]), "reencode": lambda: reencode(args[0], args[1]), "dump": lambda: dump(args)}[cmd]()
