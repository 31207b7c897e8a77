#!/usr/bin/env python3
"""Listens to one teleop session's ROS 2 topics with Eclipse Cyclone DDS — a DDS implementation
that shares no code with the server's (RustDDS) — and reports what it heard.

    python ros2_listen.py DOMAIN NAMESPACE SECONDS

NAMESPACE is the session's, e.g. /teleop/session_0123456789abcdef. The message types are
declared here from their ROS 2 .msg definitions (std_msgs/Header, geometry_msgs/PoseStamped,
TwistStamped, WrenchStamped, sensor_msgs/JointState, teleop_msgs/Coordination). Prints one JSON
object: per topic, the samples heard, the first and last stamps, the arrival rate (wall clock),
and the last sample's values.
"""

import json
import sys
import time
from dataclasses import dataclass

import cyclonedds.idl.types as types
from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic


@dataclass
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: types.int32
    nanosec: types.uint32


@dataclass
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time
    frame_id: str


@dataclass
class Vector3(IdlStruct, typename="geometry_msgs::msg::dds_::Vector3_"):
    x: types.float64
    y: types.float64
    z: types.float64


@dataclass
class Point(IdlStruct, typename="geometry_msgs::msg::dds_::Point_"):
    x: types.float64
    y: types.float64
    z: types.float64


@dataclass
class Quaternion(IdlStruct, typename="geometry_msgs::msg::dds_::Quaternion_"):
    x: types.float64
    y: types.float64
    z: types.float64
    w: types.float64


@dataclass
class Pose(IdlStruct, typename="geometry_msgs::msg::dds_::Pose_"):
    position: Point
    orientation: Quaternion


@dataclass
class PoseStamped(IdlStruct, typename="geometry_msgs::msg::dds_::PoseStamped_"):
    header: Header
    pose: Pose


@dataclass
class Twist(IdlStruct, typename="geometry_msgs::msg::dds_::Twist_"):
    linear: Vector3
    angular: Vector3


@dataclass
class TwistStamped(IdlStruct, typename="geometry_msgs::msg::dds_::TwistStamped_"):
    header: Header
    twist: Twist


@dataclass
class Wrench(IdlStruct, typename="geometry_msgs::msg::dds_::Wrench_"):
    force: Vector3
    torque: Vector3


@dataclass
class WrenchStamped(IdlStruct, typename="geometry_msgs::msg::dds_::WrenchStamped_"):
    header: Header
    wrench: Wrench


@dataclass
class JointState(IdlStruct, typename="sensor_msgs::msg::dds_::JointState_"):
    header: Header
    name: types.sequence[str]
    position: types.sequence[types.float64]
    velocity: types.sequence[types.float64]
    effort: types.sequence[types.float64]


@dataclass
class Coordination(IdlStruct, typename="teleop_msgs::msg::dds_::Coordination_"):
    header: Header
    e11: Vector3
    e12: Vector3
    f_hat: types.array[types.float64, 4]
    passivity: types.float64
    assist: bool
    watchdog: bool
    safe_state: bool
    servo_stamp_ns: types.uint64


def values(topic, s):
    if topic.endswith("measured_cp"):
        return [s.pose.position.x, s.pose.position.y, s.pose.position.z, s.pose.orientation.w]
    if topic.endswith("measured_cv"):
        return [s.twist.linear.x, s.twist.linear.y]
    if topic.endswith("_cf"):
        return [s.wrench.force.x, s.wrench.force.y]
    if topic.endswith("measured_js"):
        return {"name": list(s.name), "position": list(s.position), "velocity": list(s.velocity),
                "effort": list(s.effort)}
    return {"e11": [s.e11.x, s.e11.y], "e12": [s.e12.x, s.e12.y], "f_hat": list(s.f_hat),
            "passivity": s.passivity, "assist": s.assist, "safe_state": s.safe_state}


def main(argv):
    if len(argv) != 4:
        print(f"usage: {argv[0]} DOMAIN NAMESPACE SECONDS", file=sys.stderr)
        return 2
    domain, ns, seconds = int(argv[1]), argv[2].rstrip("/"), float(argv[3])
    topics = {f"{ns}/{side}/{name}": ty for side in ("master", "slave")
              for name, ty in (("measured_cp", PoseStamped), ("measured_cv", TwistStamped),
                               ("measured_cf", WrenchStamped), ("measured_js", JointState))}
    topics[f"{ns}/master/servo_cf"] = WrenchStamped
    topics[f"{ns}/coordination"] = Coordination
    dp = DomainParticipant(domain)
    qos = Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(100000))
    readers = {name: DataReader(dp, Topic(dp, "rt" + name, ty), qos=qos) for name, ty in topics.items()}
    heard = {name: {"count": 0, "first_stamp": None, "last_stamp": None, "first_wall": None,
                    "last_wall": None, "last": None} for name in topics}
    end = time.time() + seconds
    while time.time() < end:
        for name, rd in readers.items():
            for s in rd.take(N=10000):
                h = heard[name]
                now = time.time()
                stamp = s.header.stamp.sec + s.header.stamp.nanosec * 1e-9
                h["count"] += 1
                if h["first_stamp"] is None:
                    h["first_stamp"], h["first_wall"] = stamp, now
                h["last_stamp"], h["last_wall"], h["last"] = stamp, now, values(name, s)
        time.sleep(0.02)
    for h in heard.values():
        span = (h["last_wall"] or 0) - (h["first_wall"] or 0)
        h["arrival_hz"] = (h["count"] - 1) / span if h["count"] > 1 and span > 0 else 0.0
    print(json.dumps(heard))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
