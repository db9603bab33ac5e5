"""Writes a ROS 2 MCAP bag with rosbags (no ROS install): N JointState and N Imu messages whose
values follow a formula the Rust test recomputes. Usage: rosbags_write.py OUT_DIR N"""
import sys

import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore


def main(out, n):
    ts = get_typestore(Stores.ROS2_HUMBLE)
    Header = ts.types["std_msgs/msg/Header"]
    Time = ts.types["builtin_interfaces/msg/Time"]
    JointState = ts.types["sensor_msgs/msg/JointState"]
    Imu = ts.types["sensor_msgs/msg/Imu"]
    Quaternion = ts.types["geometry_msgs/msg/Quaternion"]
    Vector3 = ts.types["geometry_msgs/msg/Vector3"]
    with Writer(out, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        js = w.add_connection("/joint_states", JointState.__msgtype__, typestore=ts)
        imu = w.add_connection("/imu", Imu.__msgtype__, typestore=ts)
        for i in range(n):
            t = 1_000_000_000 + i * 2_000_000
            header = Header(stamp=Time(sec=t // 10**9, nanosec=t % 10**9), frame_id="pelvis")
            msg = JointState(
                header=header,
                name=[f"j{k}" for k in range(3)],
                position=np.array([i + 0.25 * k for k in range(3)], dtype=np.float64),
                velocity=np.array([-i * 0.5, 0.0, 1.0], dtype=np.float64),
                effort=np.array([], dtype=np.float64),
            )
            w.write(js, t, ts.serialize_cdr(msg, JointState.__msgtype__))
            msg = Imu(
                header=header,
                orientation=Quaternion(x=0.0, y=0.0, z=np.sin(i * 0.01), w=np.cos(i * 0.01)),
                orientation_covariance=np.arange(9, dtype=np.float64),
                angular_velocity=Vector3(x=0.1 * i, y=0.0, z=-1.0),
                angular_velocity_covariance=np.zeros(9),
                linear_acceleration=Vector3(x=0.0, y=0.0, z=9.81),
                linear_acceleration_covariance=np.zeros(9),
            )
            w.write(imu, t + 1000, ts.serialize_cdr(msg, Imu.__msgtype__))


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]))
