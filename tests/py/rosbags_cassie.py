"""Writes a Cassie hardware-style ROS 2 bag (MCAP storage) with rosbags, no ROS install: /imu and
/joint_states at 2 kHz, /command and /action (cassette_msgs, registered from schemas/msg) at
2000/60 Hz, for SECONDS seconds of made-up smooth motion around the standing pose. No
/state_estimate, so the converter estimates the pelvis velocity. The actions follow a formula
the Rust test recomputes: action[i] at step k = 0.01 * i + 0.001 * k.
Usage: rosbags_cassie.py OUT_DIR SECONDS MSG_DIR"""
import math
import sys
from pathlib import Path

import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

NAMES = ["left_hip_roll", "left_hip_yaw", "left_hip_pitch", "left_knee", "left_foot",
         "right_hip_roll", "right_hip_yaw", "right_hip_pitch", "right_knee", "right_foot",
         "left_shin", "left_tarsus", "right_shin", "right_tarsus"]
# Standing pose of these joints (qpos 7,8,9,14,20, 21,22,23,28,34, 15,16,29,30).
BASE = [0.0045, 0.0, 0.4973, -1.1997, -1.5968, -0.0045, 0.0, 0.4973, -1.1997, -1.5968,
        0.0, 1.4267, 0.0, 1.4267]


def main(out, seconds, msg_dir):
    ts = get_typestore(Stores.ROS2_HUMBLE)
    add = {}
    for name in ["Command", "Action"]:
        text = Path(msg_dir, f"{name}.msg").read_text()
        add.update(get_types_from_msg(text, f"cassette_msgs/msg/{name}"))
    ts.register(add)
    T = ts.types
    Header, Time = T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"]
    Imu, JointState = T["sensor_msgs/msg/Imu"], T["sensor_msgs/msg/JointState"]
    Quaternion, Vector3 = T["geometry_msgs/msg/Quaternion"], T["geometry_msgs/msg/Vector3"]
    Command, Action = T["cassette_msgs/msg/Command"], T["cassette_msgs/msg/Action"]
    epoch = 1_700_000_000 * 10**9
    with Writer(out, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        c_imu = w.add_connection("/imu", Imu.__msgtype__, typestore=ts)
        c_js = w.add_connection("/joint_states", JointState.__msgtype__, typestore=ts)
        c_cmd = w.add_connection("/command", Command.__msgtype__, typestore=ts)
        c_act = w.add_connection("/action", Action.__msgtype__, typestore=ts)
        steps = int(seconds * 2000)
        for k in range(steps + 1):
            t = epoch + k * 500_000
            header = Header(stamp=Time(sec=t // 10**9, nanosec=t % 10**9), frame_id="pelvis")
            s, c = math.sin(2 * math.pi * 1.2 * k / 2000), math.cos(2 * math.pi * 1.2 * k / 2000)
            imu = Imu(
                header=header,
                orientation=Quaternion(x=0.0, y=math.sin(0.005 * s), z=0.0, w=math.cos(0.005 * s)),
                orientation_covariance=np.zeros(9),
                angular_velocity=Vector3(x=0.01 * c, y=0.0, z=0.0),
                angular_velocity_covariance=np.zeros(9),
                linear_acceleration=Vector3(x=0.0, y=0.0, z=9.81),
                linear_acceleration_covariance=np.zeros(9),
            )
            w.write(c_imu, t, ts.serialize_cdr(imu, Imu.__msgtype__))
            js = JointState(
                header=header,
                name=NAMES,
                position=np.array([b + 0.02 * s for b in BASE], dtype=np.float64),
                velocity=np.full(14, 0.02 * 2 * math.pi * 1.2 * c),
                effort=np.zeros(14),
            )
            w.write(c_js, t, ts.serialize_cdr(js, JointState.__msgtype__))
            if k % 60 == 0 and k < steps:
                step = k // 60
                cmd = Command(header=header, speed=0.5, turn_rate=0.0)
                w.write(c_cmd, t, ts.serialize_cdr(cmd, Command.__msgtype__))
                act = Action(header=header, pd_targets=np.array([0.01 * i + 0.001 * step for i in range(10)], dtype=np.float64))
                w.write(c_act, t, ts.serialize_cdr(act, Action.__msgtype__))


if __name__ == "__main__":
    main(sys.argv[1], float(sys.argv[2]), sys.argv[3])
