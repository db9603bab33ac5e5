"""Dumps every message of the MCAP files given as JSON lines, decoded by the Python peers (mcap +
mcap-ros2-support): {"file", "topic", "log_time", "msg"} or {..., "error"}."""
import json
import math
import sys

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory


def plain(v):
    if isinstance(v, (bytes, bytearray)):
        return list(v)
    if isinstance(v, (list, tuple)):
        return [plain(x) for x in v]
    if isinstance(v, float):
        return None if not math.isfinite(v) else v
    if hasattr(v, "__slots__"):
        return {k: plain(getattr(v, k)) for k in v.__slots__}
    return v


def main(path):
    factory = DecoderFactory()
    decoders = {}
    out = sys.stdout
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            row = {"file": path, "topic": channel.topic, "log_time": message.log_time}
            try:
                if channel.id not in decoders:
                    decoders[channel.id] = factory.decoder_for(channel.message_encoding, schema)
                dec = decoders[channel.id]
                if dec is None:
                    raise ValueError("no decoder for " + channel.message_encoding)
                row["msg"] = plain(dec(message.data))
            except Exception as e:  # noqa: BLE001 - reported per message
                row["error"] = repr(e)[:200]
            out.write(json.dumps(row) + "\n")


if __name__ == "__main__":
    for p in sys.argv[1:]:
        main(p)
