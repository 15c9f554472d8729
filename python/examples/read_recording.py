#!/usr/bin/env python3
"""Read a vsj recording (`vsj record FILE`, `vsj up --record FILE`) with the `mcap` package.

    python3 python/examples/read_recording.py run.mcap                # a summary, as JSON
    python3 python/examples/read_recording.py run.mcap --dump vsj/sensors   # + every message

The summary: whether the file is complete (has its summary and footer), each channel's
message count, its schema's field names and units, the `vsj` metadata, the attachments'
names, and why the reading stopped early (a recorder killed with SIGKILL leaves a file
that reads up to its last closed chunk). `--dump TOPIC` also prints each message of that
channel as one JSON line: {"topic": "vsj/sensors", "log_time": ns, "publish_time": ns,
"sequence": n, "sample": {...}} (repeat --dump for several channels).

The file is read linearly (mcap.stream_reader.StreamReader), so a file cut short reads
as far as it is whole. Needs `pip install mcap` (python/requirements.txt).
"""

import argparse
import json
import sys

from mcap.records import Attachment, Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

MAGIC = b"\x89MCAP0\r\n"


def fields_of(schema):
    """The top-level fields of a JSON Schema, with the unit each one's description names."""
    try:
        doc = json.loads(schema.data)
    except (ValueError, UnicodeDecodeError):
        return {}
    props = doc.get("properties", {}) if isinstance(doc, dict) else {}
    return {name: p.get("description", "") for name, p in props.items() if isinstance(p, dict)}


def read(path, dump=(), out=sys.stdout):
    with open(path, "rb") as f:
        data = f.read()
    summary = {
        "file": path,
        "bytes": len(data),
        "complete": len(data) >= 2 * len(MAGIC) and data.startswith(MAGIC) and data.endswith(MAGIC),
        "channels": {},
        "metadata": {},
        "attachments": [],
        "stopped": None,
    }
    schemas, channels = {}, {}
    reader = StreamReader(open(path, "rb"), skip_magic=False, validate_crcs=True)
    try:
        for record in reader.records:
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                channels[record.id] = record
                schema = schemas.get(record.schema_id)
                summary["channels"].setdefault(
                    record.topic,
                    {
                        "message_encoding": record.message_encoding,
                        "schema": schema.name if schema else None,
                        "fields": fields_of(schema) if schema else {},
                        "messages": 0,
                        "first_log_time": None,
                        "last_log_time": None,
                    },
                )
            elif isinstance(record, Message):
                channel = channels.get(record.channel_id)
                if channel is None:
                    raise ValueError(f"message on unknown channel {record.channel_id}")
                c = summary["channels"][channel.topic]
                c["messages"] += 1
                if c["first_log_time"] is None:
                    c["first_log_time"] = record.log_time
                c["last_log_time"] = record.log_time
                if channel.topic in dump:
                    line = {
                        "topic": channel.topic,
                        "log_time": record.log_time,
                        "publish_time": record.publish_time,
                        "sequence": record.sequence,
                        "sample": json.loads(record.data),
                    }
                    out.write(json.dumps(line) + "\n")
            elif isinstance(record, Metadata) and record.name == "vsj":
                summary["metadata"] = dict(record.metadata)
            elif isinstance(record, Attachment):
                summary["attachments"].append(record.name)
    except Exception as e:  # a file cut short: whatever follows its last whole chunk
        summary["stopped"] = f"{type(e).__name__}: {e}"
    return summary


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("file")
    p.add_argument(
        "--dump", metavar="TOPIC", action="append", default=[], help="also print every message of this channel"
    )
    args = p.parse_args()
    summary = read(args.file, dump=args.dump)
    # With --dump the messages come first, the summary is the last line.
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
