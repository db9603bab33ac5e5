"""Python peer of `cassette convert` for the convert bench: decode a hardware-style ROS 2 MCAP log
with the `mcap` + `mcap-ros2-support` decoders, resample the sensor streams onto the /action
stamps (numpy linear interpolation, as cassette's default), and write the per-step table with
pyarrow (zstd Parquet). It does less than cassette (no leg kinematics, no force estimate, no
reward relabelling), so the ratio it gives is conservative for cassette.

Usage: convert_mcap.py LOG OUT.parquet   -> prints one JSON line {messages, bytes, seconds}
"""
import json
import os
import sys
import time

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory


def main(log, out):
    t0 = time.perf_counter()
    imu_t, imu = [], []
    js_t, js = [], []
    st_t, st = [], []
    act_t, act = [], []
    cmd_t, cmd = [], []
    n = 0
    with open(log, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _schema, channel, _message, m in reader.iter_decoded_messages():
            n += 1
            topic = channel.topic
            stamp = m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 if hasattr(m, "header") else 0.0
            if topic == "/imu":
                o, w, a = m.orientation, m.angular_velocity, m.linear_acceleration
                imu_t.append(stamp)
                imu.append((o.x, o.y, o.z, o.w, w.x, w.y, w.z, a.x, a.y, a.z))
            elif topic == "/joint_states":
                js_t.append(stamp)
                js.append(list(m.position) + list(m.velocity))
            elif topic == "/state_estimate":
                p, q, v = m.pose.pose.position, m.pose.pose.orientation, m.twist.twist.linear
                st_t.append(stamp)
                st.append((p.x, p.y, p.z, q.x, q.y, q.z, q.w, v.x, v.y, v.z))
            elif topic == "/action":
                act_t.append(stamp)
                act.append(list(m.pd_targets))
            elif topic == "/command":
                cmd_t.append(stamp)
                cmd.append((m.speed, m.turn_rate))
    grid = np.asarray(act_t)
    cols = {"time": grid, "action": pa.array(list(map(list, act)), type=pa.list_(pa.float32()))}

    def resample(name, ts, rows):
        ts = np.asarray(ts)
        rows = np.asarray(rows, dtype=np.float64)
        order = np.argsort(ts, kind="stable")
        ts, rows = ts[order], rows[order]
        vals = np.stack([np.interp(grid, ts, rows[:, k]) for k in range(rows.shape[1])], axis=1)
        cols[name] = pa.array(list(vals.astype(np.float32)), type=pa.list_(pa.float32()))

    resample("imu", imu_t, imu)
    resample("joints", js_t, js)
    if st:
        resample("state", st_t, st)
    if cmd:
        idx = np.clip(np.searchsorted(np.asarray(cmd_t), grid, side="right") - 1, 0, len(cmd) - 1)
        cols["command"] = pa.array(list(np.asarray(cmd, dtype=np.float32)[idx]), type=pa.list_(pa.float32()))
    pq.write_table(pa.table(cols), out, compression="zstd")
    secs = time.perf_counter() - t0
    print(json.dumps({"messages": n, "bytes": os.path.getsize(log), "seconds": secs}))


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
