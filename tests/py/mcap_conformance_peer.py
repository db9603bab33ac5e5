"""What the Python mcap reader finds in each MCAP file under a folder, read as a stream (the
summary is not trusted): one JSON object keyed by the file's path relative to the folder, with
per-channel message counts, log time range, attachments and metadata names."""
import json
import pathlib
import sys

from mcap.reader import NonSeekingReader

root = pathlib.Path(sys.argv[1])
out = {}
for path in sorted(root.rglob("*.mcap")):
    counts, times = {}, []
    with open(path, "rb") as f:
        reader = NonSeekingReader(f, validate_crcs=True)
        for _schema, channel, message in reader.iter_messages():
            counts[str(channel.id)] = counts.get(str(channel.id), 0) + 1
            times.append(message.log_time)
    with open(path, "rb") as f:
        attachments = [a.name for a in NonSeekingReader(f).iter_attachments()]
    with open(path, "rb") as f:
        metadata = [m.name for m in NonSeekingReader(f).iter_metadata()]
    out[str(path.relative_to(root))] = {
        "counts": counts,
        "start_ns": min(times, default=0),
        "end_ns": max(times, default=0),
        "attachments": attachments,
        "metadata": metadata,
    }
json.dump(out, sys.stdout)
