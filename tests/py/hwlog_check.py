"""Reads cassette hardware-style logs with the Python peers and reports what it found, as one JSON
object on stdout (the Rust test asserts on it). Usage: hwlog_check.py LOG_DIR DATASET_DIR

Per file: profile, metadata, per-topic (type, schema/message encoding, count) from mcap +
mcap-ros2-support (every message decoded), chunk compressions, joint names, header.stamp steps,
and the same counts through rosbags' AnyReader. Across files: IMU gyro minus the dataset's truth
(qvel[3:6] at the control rows, matched by stamp), per-episode bias removed; joint positions in
units of the encoder step."""
import json
import math
import sys
from pathlib import Path

import numpy as np
import pyarrow.dataset as ds
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader

EPOCH_NS = 1_700_000_000 * 1_000_000_000


def read_mcap(path):
    factory = DecoderFactory()
    out = {"topics": {}, "metadata": {}, "compressions": set(), "joint_names": None, "stamps": {}, "gyro": {}, "positions": []}
    with open(path, "rb") as f:
        reader = make_reader(f)
        header = reader.get_header()
        out["profile"] = header.profile
        summary = reader.get_summary()
        out["has_statistics"] = summary.statistics is not None
        for ci in summary.chunk_indexes:
            out["compressions"].add(ci.compression)
        for rec in reader.iter_metadata():
            out["metadata"][rec.name] = dict(rec.metadata)
        decoders = {}
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            t = out["topics"].setdefault(channel.topic, {"type": schema.name, "schema_encoding": schema.encoding, "message_encoding": channel.message_encoding, "count": 0, "late_ns": []})
            if channel.id not in decoders:
                decoders[channel.id] = factory.decoder_for(channel.message_encoding, schema)
            msg = decoders[channel.id](message.data)
            t["count"] += 1
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            t["late_ns"].append(message.log_time - stamp)
            out["stamps"].setdefault(channel.topic, []).append(stamp)
            if channel.topic == "/joint_states":
                out["joint_names"] = list(msg.name)
                out["positions"].append(list(msg.position))
                t["frame"] = msg.header.frame_id
            elif channel.topic == "/imu":
                out["gyro"][stamp] = [msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z]
                t["frame"] = msg.header.frame_id
                q = msg.orientation
                t["max_quat_norm_error"] = max(t.get("max_quat_norm_error", 0.0), abs(math.sqrt(q.x**2 + q.y**2 + q.z**2 + q.w**2) - 1.0))
                t.setdefault("accel_z", []).append(msg.linear_acceleration.z)
            elif channel.topic == "/state_estimate":
                t["frame"] = msg.header.frame_id
                t["child_frame"] = msg.child_frame_id
            elif channel.topic == "/action":
                t["width"] = len(msg.pd_targets)
    return out


def rosbags_counts(path):
    counts = {}
    with AnyReader([Path(path)]) as reader:
        for conn, _t, raw in reader.messages():
            reader.deserialize(raw, conn.msgtype)
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
        types = {c.topic: c.msgtype for c in reader.connections}
    return counts, types


def main(log_dir, dataset_dir):
    files = sorted(Path(log_dir).glob("episode-*.mcap"))
    table = ds.dataset(Path(dataset_dir) / "data", format="parquet").to_table(columns=["episode_id", "time", "qvel"])
    eps = table["episode_id"].to_numpy()
    times = table["time"].to_numpy()
    qvel = table["qvel"].combine_chunks().flatten().to_numpy().reshape(len(table), -1)
    report = {"files": [], "gyro_residual_std": None, "gyro_pairs": 0}
    residuals = []
    for path in files:
        r = read_mcap(path)
        episode = int(r["metadata"]["cassette"]["episode"])
        steps = {k: (np.diff(sorted(v)).min().item(), np.diff(sorted(v)).max().item()) for k, v in r["stamps"].items() if len(v) > 1}
        rows = np.nonzero(eps == episode)[0]
        res = []
        for i in rows:
            stamp = EPOCH_NS + int(round(times[i] * 1e9))
            if stamp in r["gyro"]:
                res.append(np.array(r["gyro"][stamp]) - qvel[i, 3:6])
        if res:
            res = np.array(res)
            residuals.append(res - res.mean(axis=0))  # the episode's bias
        pos = np.array(r["positions"])
        rb_counts, rb_types = rosbags_counts(path)
        topics = {}
        for k, t in r["topics"].items():
            late = np.array(t.pop("late_ns"))
            t["late_ns_min"], t["late_ns_max"] = int(late.min()), int(late.max())
            if "accel_z" in t:
                t["accel_z_mean"] = float(np.mean(t.pop("accel_z")))
            topics[k] = t
        report["files"].append({
            "name": path.name,
            "episode": episode,
            "dataset_rows": int(len(rows)),
            "profile": r["profile"],
            "has_statistics": r["has_statistics"],
            "compressions": sorted(r["compressions"]),
            "metadata": r["metadata"],
            "topics": topics,
            "joint_names": r["joint_names"],
            "stamp_steps_ns": steps,
            "positions": pos[:200].tolist(),
            "rosbags_counts": rb_counts,
            "rosbags_types": rb_types,
        })
    if residuals:
        allr = np.concatenate(residuals)
        report["gyro_residual_std"] = float(np.sqrt((allr**2).mean()))
        report["gyro_pairs"] = int(allr.shape[0])
    json.dump(report, sys.stdout)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
