"""Reads a take's /tf channel with the official Python `mcap` reader: mcap_tf.py FILE MAX.

Prints one JSON line: the /tf and /pose/solved message counts, the /tf channel's message encoding, schema name
and schema encoding, and up to MAX /tf payloads (parsed JSON) for a schema check (tests/it/web.rs feeds them to
@foxglove/schemas + ajv).
"""

import json
import sys

from mcap.reader import make_reader

path, limit = sys.argv[1], int(sys.argv[2])
out = {"tf": 0, "poses": 0, "samples": []}
with open(path, "rb") as f:
    reader = make_reader(f)
    for schema, channel, message in reader.iter_messages():
        if channel.topic == "/pose/solved":
            out["poses"] += 1
        elif channel.topic == "/tf":
            out["tf"] += 1
            out["encoding"] = channel.message_encoding
            out["schema"] = schema.name if schema else None
            out["schema_encoding"] = schema.encoding if schema else None
            if len(out["samples"]) < limit:
                out["samples"].append(json.loads(message.data))
print(json.dumps(out))
