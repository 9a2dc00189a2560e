"""Reads a take with the official `mcap` reader and decodes its ROS 2 channels (`ros2msg` schemas, `cdr`
messages) with `mcap-ros2-support`'s decoder (which parses the schema text the take carries): prints one JSON
report.

Usage: mcap_ros2_check.py TAKE.mcap

Per ROS 2 channel: topic, schema name, message count; for `sensor_msgs/msg/JointState`, the first message's joint
names and a few messages' log time, header stamp and positions; for `tf2_msgs/msg/TFMessage`, the first message's
(parent, child) frame pairs and a few messages' log time, stamp and transforms count.
"""

import json
import sys

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory


def stamp(h):
    return h.stamp.sec * 1_000_000_000 + h.stamp.nanosec


def main():
    out = {}
    with open(sys.argv[1], "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        ros = {cid: ch for cid, ch in summary.channels.items() if ch.message_encoding == "cdr"}
        topics = [ch.topic for ch in ros.values()]
        for schema, channel, message, m in reader.iter_decoded_messages(topics=topics):
            r = out.setdefault(channel.topic, {"schema": schema.name, "encoding": schema.encoding, "count": 0, "samples": []})
            r["count"] += 1
            if schema.name == "sensor_msgs/msg/JointState":
                if r["count"] == 1:
                    r["names"] = list(m.name)
                if len(r["samples"]) < 5 and r["count"] % 50 == 1:
                    r["samples"].append({"log_time": message.log_time, "stamp": stamp(m.header), "position": list(m.position)})
            elif schema.name == "tf2_msgs/msg/TFMessage":
                if r["count"] == 1:
                    r["frames"] = [[t.header.frame_id, t.child_frame_id] for t in m.transforms]
                if len(r["samples"]) < 5 and r["count"] % 50 == 1:
                    r["samples"].append({"log_time": message.log_time, "stamp": stamp(m.transforms[0].header), "transforms": len(m.transforms)})
    print(json.dumps(out))


if __name__ == "__main__":
    main()
