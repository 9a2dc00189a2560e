"""Reads an MCAP file with the official Python `mcap` package and prints what it saw as JSON.

Usage: mcap_check.py indexed|stream FILE

  indexed  make_reader + get_summary + iter_messages (needs the summary: a finished take)
  stream   StreamReader(...).records with CRC checks, stopping at EndOfFile (a killed take)

Per topic it prints the message count, total payload bytes, a CRC-32 of the payloads in
(log_time, sequence) order, the channel's encodings and metadata, and how many JSON payloads
parsed. The Rust test (tests/it/recording.rs) compares this with what it wrote.
"""

import json
import sys
import zlib
from importlib.metadata import version

from mcap.exceptions import EndOfFile
from mcap.reader import make_reader
from mcap.records import Channel, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader


def topic_report(channel, schema, messages):
    messages.sort(key=lambda m: (m[0], m[1]))
    crc = 0
    size = 0
    json_ok = 0
    for _, _, data in messages:
        crc = zlib.crc32(data, crc)
        size += len(data)
        if channel.message_encoding == "json":
            json.loads(data)
            json_ok += 1
    return {
        "count": len(messages),
        "bytes": size,
        "crc32": crc,
        "json_ok": json_ok,
        "message_encoding": channel.message_encoding,
        "schema_name": schema.name if schema else None,
        "schema_encoding": schema.encoding if schema else None,
        "metadata": dict(channel.metadata),
    }


def indexed(path):
    with open(path, "rb") as f:
        reader = make_reader(f)
        header = reader.get_header()
        summary = reader.get_summary()
        if summary is None or summary.statistics is None:
            raise SystemExit("no summary/statistics in " + path)
        per_topic = {}
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            entry = per_topic.setdefault(channel.topic, (channel, schema, []))
            entry[2].append((message.log_time, message.sequence, message.data))
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        stats = summary.statistics
        return {
            "reader": "python mcap " + version("mcap"),
            "mode": "indexed",
            "complete": True,
            "profile": header.profile,
            "library": header.library,
            "statistics": {
                "message_count": stats.message_count,
                "chunk_count": stats.chunk_count,
                "channel_count": stats.channel_count,
            },
            "chunk_compressions": sorted({c.compression for c in summary.chunk_indexes}),
            "channels": sorted(c.topic for c in summary.channels.values()),
            "metadata": metadata,
            "topics": {t: topic_report(c, s, m) for t, (c, s, m) in per_topic.items()},
        }


def stream(path):
    schemas, channels, per_channel, metadata = {}, {}, {}, {}
    profile = None
    complete = False
    with open(path, "rb") as f:
        try:
            for record in StreamReader(f, validate_crcs=True).records:
                if isinstance(record, Header):
                    profile = record.profile
                elif isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, Message):
                    per_channel.setdefault(record.channel_id, []).append(
                        (record.log_time, record.sequence, record.data)
                    )
                elif isinstance(record, Metadata):
                    metadata[record.name] = dict(record.metadata)
                elif isinstance(record, Footer):
                    complete = True
        except EndOfFile:
            pass
    topics = {}
    for cid, messages in per_channel.items():
        channel = channels[cid]
        topics[channel.topic] = topic_report(channel, schemas.get(channel.schema_id), messages)
    return {
        "reader": "python mcap " + version("mcap"),
        "mode": "stream",
        "complete": complete,
        "profile": profile,
        "statistics": None,
        "channels": sorted(c.topic for c in channels.values()),
        "metadata": metadata,
        "topics": topics,
    }


def main():
    if len(sys.argv) != 3 or sys.argv[1] not in ("indexed", "stream"):
        raise SystemExit(__doc__)
    mode, path = sys.argv[1], sys.argv[2]
    report = indexed(path) if mode == "indexed" else stream(path)
    print(json.dumps(report, sort_keys=True))


if __name__ == "__main__":
    main()
