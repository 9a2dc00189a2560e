"""Subscribes with Eclipse Cyclone DDS (PyPI `cyclonedds`, an independent DDS implementation) to what `mocapd
--ros2` publishes, and checks it with a third-party URDF library (`yourdfpy`): prints one JSON report.

Usage: ros2_subscribe.py DOMAIN SECONDS PERFORMER[,PERFORMER...] [--namespace NS] [--stall] [--until N] [--go]
  (prints "ready" once its readers exist; reads for SECONDS; with --stall creates the readers and never reads;
  with --until N stops as soon as every performer has N joint_states and encoders, N/2 /tf messages, three
  diagnostics and its URDF, SECONDS
  then being only the timeout; with --go prints "loaded" once its imports are done and creates its readers
  when a line arrives on stdin, so a test can join late without timing Python's start-up)

Per performer: `<ns>/<performer>/joint_states` (sensor_msgs/JointState, best effort), `<ns>/<performer>/
robot_description` (std_msgs/String, reliable, transient local: received even when this joins late) and `/tf`
(tf2_msgs/TFMessage, reliable), `<ns>/<performer>/encoders` (sensor_msgs/JointState, best effort: the suit
channels' calibrated values; the report has the last message's names and the positions of the first few hundred
messages) and `<ns>/<performer>/diagnostics` (diagnostic_msgs/DiagnosticArray), told apart by topic and frame prefix. The report has each performer's message
counts and rates, the URDF's size and links as yourdfpy parsed them, and the forward-kinematics check: for
joint_states messages with a /tf message of the same stamp, yourdfpy's FK of the received joint positions (from the
URDF's root link, the hips, placed by /tf's world -> root -> hips) against the bone frames composed from /tf, the
largest distance in mm; and the world position of every bone (yourdfpy's) for a few of them (`samples`).

Cyclone DDS is told to use loopback only, no multicast, with 127.0.0.1 as its unicast discovery peer (the config
below, through CYCLONEDDS_URI), as CI's loopback has no multicast.
"""

import io
import json
import os
import sys
import time
from dataclasses import dataclass

CONFIG = """<CycloneDDS><Domain Id="any">
 <General><Interfaces><NetworkInterface name="lo" multicast="false"/></Interfaces>
 <AllowMulticast>false</AllowMulticast></General>
 <Discovery><ParticipantIndex>auto</ParticipantIndex><MaxAutoParticipantIndex>30</MaxAutoParticipantIndex>
 <Peers><Peer address="127.0.0.1"/></Peers></Discovery>
</Domain></CycloneDDS>"""
os.environ["CYCLONEDDS_URI"] = CONFIG

import numpy as np  # noqa: E402
import yourdfpy  # noqa: E402
from cyclonedds.core import Policy, Qos  # noqa: E402
from cyclonedds.domain import DomainParticipant  # noqa: E402
from cyclonedds.idl import IdlStruct  # noqa: E402
from cyclonedds.idl.types import float64, int32, sequence, uint8, uint32  # noqa: E402
from cyclonedds.sub import DataReader  # noqa: E402
from cyclonedds.topic import Topic  # noqa: E402


@dataclass
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: int32
    nanosec: uint32


@dataclass
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time
    frame_id: str


@dataclass
class String_(IdlStruct, typename="std_msgs::msg::dds_::String_"):
    data: str


@dataclass
class JointState(IdlStruct, typename="sensor_msgs::msg::dds_::JointState_"):
    header: Header
    name: sequence[str]
    position: sequence[float64]
    velocity: sequence[float64]
    effort: sequence[float64]


@dataclass
class Vector3(IdlStruct, typename="geometry_msgs::msg::dds_::Vector3_"):
    x: float64
    y: float64
    z: float64


@dataclass
class Quaternion(IdlStruct, typename="geometry_msgs::msg::dds_::Quaternion_"):
    x: float64
    y: float64
    z: float64
    w: float64


@dataclass
class Transform(IdlStruct, typename="geometry_msgs::msg::dds_::Transform_"):
    translation: Vector3
    rotation: Quaternion


@dataclass
class TransformStamped(IdlStruct, typename="geometry_msgs::msg::dds_::TransformStamped_"):
    header: Header
    child_frame_id: str
    transform: Transform


@dataclass
class TFMessage(IdlStruct, typename="tf2_msgs::msg::dds_::TFMessage_"):
    transforms: sequence[TransformStamped]


@dataclass
class KeyValue(IdlStruct, typename="diagnostic_msgs::msg::dds_::KeyValue_"):
    key: str
    value: str


@dataclass
class DiagnosticStatus(IdlStruct, typename="diagnostic_msgs::msg::dds_::DiagnosticStatus_"):
    level: uint8
    name: str
    message: str
    hardware_id: str
    values: sequence[KeyValue]


@dataclass
class DiagnosticArray(IdlStruct, typename="diagnostic_msgs::msg::dds_::DiagnosticArray_"):
    header: Header
    status: sequence[DiagnosticStatus]


def stamp_ns(h):
    return h.stamp.sec * 1_000_000_000 + h.stamp.nanosec


def matrix(t):
    """4x4 of a geometry_msgs/Transform."""
    q = t.rotation
    x, y, z, w = q.x, q.y, q.z, q.w
    r = np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])
    m = np.eye(4)
    m[:3, :3] = r
    m[:3, 3] = [t.translation.x, t.translation.y, t.translation.z]
    return m


def compose(tf):
    """World pose of every frame of one TFMessage (parents before children, as published)."""
    at = {"world": np.eye(4)}
    for t in tf.transforms:
        parent = at.get(t.header.frame_id)
        if parent is not None:
            at[t.child_frame_id] = parent @ matrix(t.transform)
    return at


def main():
    domain, seconds, performers = int(sys.argv[1]), float(sys.argv[2]), sys.argv[3].split(",")
    ns = "/mocap"
    if "--namespace" in sys.argv:
        ns = sys.argv[sys.argv.index("--namespace") + 1].rstrip("/")
    stall = "--stall" in sys.argv
    until = int(sys.argv[sys.argv.index("--until") + 1]) if "--until" in sys.argv else None
    if "--go" in sys.argv:
        print("loaded", flush=True)
        sys.stdin.readline()

    dp = DomainParticipant(domain)
    stream = Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(1000))
    reliable = Qos(Policy.Reliability.Reliable(1_000_000_000), Policy.History.KeepLast(1000))
    latched = Qos(
        Policy.Reliability.Reliable(1_000_000_000), Policy.Durability.TransientLocal, Policy.History.KeepLast(1)
    )
    tf_reader = DataReader(dp, Topic(dp, "rt/tf", TFMessage), qos=reliable)
    readers = {}
    for p in performers:
        readers[p] = (
            DataReader(dp, Topic(dp, f"rt{ns}/{p}/joint_states", JointState), qos=stream),
            DataReader(dp, Topic(dp, f"rt{ns}/{p}/robot_description", String_), qos=latched),
            DataReader(dp, Topic(dp, f"rt{ns}/{p}/diagnostics", DiagnosticArray), qos=stream),
            DataReader(dp, Topic(dp, f"rt{ns}/{p}/encoders", JointState), qos=stream),
        )
    print("ready", flush=True)
    if stall:
        time.sleep(seconds)
        print(json.dumps({"stalled": True}), flush=True)
        return

    got = {p: {"joints": [], "tf": {}, "tf_count": 0, "tf_times": [], "joint_times": [], "tf_stamps": [], "joint_stamps": [], "urdf": None, "diagnostics": [], "encoders": [], "encoder_count": 0} for p in performers}
    end = time.time() + seconds

    def enough():
        return until is not None and all(
            len(g["joint_times"]) >= until
            and g["encoder_count"] >= until
            and g["tf_count"] >= until // 2
            and len(g["diagnostics"]) >= 3
            and g["urdf"] is not None
            for g in got.values()
        )

    while time.time() < end and not enough():
        idle = True
        for t in tf_reader.take(200):
            idle = False
            if not isinstance(t, TFMessage):
                continue
            for p in performers:
                mine = [x for x in t.transforms if x.child_frame_id.startswith(p + "/")]
                if mine:
                    g = got[p]
                    g["tf_count"] += 1
                    g["tf_times"].append(time.time())
                    g["tf_stamps"].append(stamp_ns(mine[0].header))
                    if len(g["tf"]) < 2000:
                        g["tf"][stamp_ns(mine[0].header)] = t
        for p, (jr, dr, gr, er) in readers.items():
            for m in er.take(200):
                idle = False
                if not isinstance(m, JointState):
                    continue
                g = got[p]
                g["encoder_count"] += 1
                if len(g["encoders"]) < 300:
                    g["encoders"].append(m)
            for m in gr.take(10):
                if isinstance(m, DiagnosticArray):
                    got[p]["diagnostics"].append(
                        [{"name": x.name, "level": x.level, "values": {kv.key: kv.value for kv in x.values}} for x in m.status]
                    )
            for m in jr.take(200):
                idle = False
                if not isinstance(m, JointState):
                    continue  # an InvalidSample (a writer gone)
                g = got[p]
                g["joint_times"].append(time.time())
                g["joint_stamps"].append(stamp_ns(m.header))
                if len(g["joints"]) < 2000:
                    g["joints"].append(m)
            for d in dr.take(10):
                if isinstance(d, String_):
                    got[p]["urdf"] = d.data
        if idle:
            time.sleep(0.002)

    report = {}
    for p, g in got.items():
        r = {"joint_states": len(g["joint_times"]), "tf": g["tf_count"]}
        for k in ("joint", "tf"):
            ts = g[k + "_times"]
            r[k + "_rate_hz"] = (len(ts) - 1) / (ts[-1] - ts[0]) if len(ts) > 2 and ts[-1] > ts[0] else 0.0
            # The publisher's rate by its own stamps: what it sent, not when a loaded reader got to it.
            st = sorted(g[k + "_stamps"])
            r[k + "_stamp_rate_hz"] = (len(st) - 1) / ((st[-1] - st[0]) * 1e-9) if len(st) > 2 and st[-1] > st[0] else 0.0
        if g["joints"]:
            m = g["joints"][-1]
            r["joint_names"] = list(m.name)
            r["frame_names"] = sorted({x.child_frame_id for x in g["tf"][max(g["tf"])].transforms}) if g["tf"] else []
        r["encoders"] = g["encoder_count"]
        if g["encoders"]:
            r["encoder_names"] = list(g["encoders"][-1].name)
            r["encoder_positions"] = [list(m.position) for m in g["encoders"]]
            r["encoder_names_constant"] = all(list(m.name) == r["encoder_names"] for m in g["encoders"])
        r["description_bytes"] = len(g["urdf"] or "")
        r["diagnostics"] = g["diagnostics"][-1:]
        r["diagnostics_count"] = len(g["diagnostics"])
        if g["urdf"]:
            urdf = yourdfpy.URDF.load(io.StringIO(g["urdf"]), build_collision_scene_graph=False, load_meshes=False)
            r["urdf_links"] = len(urdf.link_map)
            r["urdf_actuated_joints"] = len(urdf.actuated_joint_names)
            r["urdf_base_link"] = urdf.base_link
            worst, checked, samples = 0.0, 0, []
            for m in g["joints"]:
                tf = g["tf"].get(stamp_ns(m.header))
                if tf is None or checked >= 60:
                    continue
                at = compose(tf)
                base = at.get(urdf.base_link)
                if base is None:
                    continue
                urdf.update_cfg(dict(zip(m.name, m.position)))
                positions = {}
                for link in urdf.link_map:
                    if link.endswith("_rz") or link.endswith("_ry"):
                        continue
                    fk = base @ urdf.get_transform(link)
                    positions[link] = fk[:3, 3].tolist()
                    if link in at:
                        worst = max(worst, float(np.linalg.norm(fk[:3, 3] - at[link][:3, 3])))
                checked += 1
                if len(samples) < 5 and checked % 10 == 1:
                    samples.append({"stamp_ns": stamp_ns(m.header), "positions": positions})
            r["fk_checked"] = checked
            r["fk_max_err_mm"] = worst * 1000.0
            r["samples"] = samples
        report[p] = r
    print(json.dumps(report), flush=True)


if __name__ == "__main__":
    main()
