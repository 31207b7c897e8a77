#!/usr/bin/env python3
"""Checks a teleop MCAP recording with readers that share no code with the server.

    python check_recording.py FILE.mcap EXPECTED_TICKS

Decodes every message on /teleop/tick with `mcap` + `mcap-ros2-support` (the same stack
Foxglove-compatible tooling uses), so a recording that passes is readable outside this project,
and every message on /teleop/event as JSON against its JSON Schema's required fields. The CRTK
view (the bridge's ten standard messages, e.g. /teleop/master/measured_cp as
geometry_msgs/msg/PoseStamped) is decoded too, and each message must carry exactly the values of
the tick logged at its time.
Prints a one-line JSON report; exits non-zero with the reason on the first failure.
"""

import json
import math
import sys

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

TOPIC = "/teleop/tick"
EVENT_TOPIC = "/teleop/event"
BOOL_FIELDS = ["assist", "held", "watchdog", "safe_state"]
SCHEMA_NAME = "teleop_msgs/msg/CoordinationTick"

# The CRTK view: topic → (schema, what the message must equal in the tick logged at its time).
VIEWS = {
    f"/teleop/{side}/{name}": (schema, side, name)
    for side in ("master", "slave")
    for name, schema in (("measured_cp", "geometry_msgs/msg/PoseStamped"),
                         ("measured_cv", "geometry_msgs/msg/TwistStamped"),
                         ("measured_cf", "geometry_msgs/msg/WrenchStamped"),
                         ("measured_js", "sensor_msgs/msg/JointState"))
}
VIEWS["/teleop/master/servo_cf"] = ("geometry_msgs/msg/WrenchStamped", "master", "servo_cf")
VIEWS["/teleop/coordination"] = ("teleop_msgs/msg/Coordination", None, "coordination")


def view_values(side, name, m):
    """What a view message says, and the tick fields it must equal."""
    s = "m" if side == "master" else "s"
    if name == "measured_cp":
        p = m.pose.position
        return [p.x, p.y, p.z, m.pose.orientation.w], lambda t: [*t[f"x_{s}"], 0.0, 1.0]
    if name == "measured_cv":
        v = m.twist.linear
        return [v.x, v.y, v.z], lambda t: [*t[f"xd_{s}"], 0.0]
    if name in ("measured_cf", "servo_cf"):
        f = m.wrench.force
        key = "t1" if name == "servo_cf" else ("f_h" if s == "m" else "f_e")
        return [f.x, f.y, f.z], lambda t: [*t[key], 0.0]
    if name == "measured_js":
        return [list(m.name), list(m.position), list(m.velocity), list(m.effort)], \
            lambda t: [["joint1", "joint2"], t[f"q_{s}"], t[f"qd_{s}"], t[f"tau_{s}"]]
    return [m.e11.x, m.e11.y, m.e12.x, m.e12.y, list(m.f_hat), m.passivity, m.assist, m.watchdog, m.safe_state], \
        lambda t: [*t["e11"], *t["e12"], t["f_hat"], t["passivity"], t["assist"], t["watchdog"], t["safe_state"]]

# Every float field of the message, scalar or fixed array.
FLOAT_FIELDS = [
    "q_m", "qd_m", "q_s", "qd_s", "x_m", "xd_m", "x_s", "xd_s", "f_h", "f_e",
    "t1", "t2", "tau_m", "tau_s", "e11", "e12", "xi", "xi_full", "f_hat", "passivity",
]


class CheckFailed(Exception):
    pass


def fail(why):
    raise CheckFailed(why)


def floats(value):
    if isinstance(value, float):
        return [value]
    return list(value)


def check(path, expected):
    count = 0
    first = last = None
    prev_stamp = None
    safe_ticks = 0
    events = []
    by_time = {}
    views = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, message, tick in reader.iter_decoded_messages(topics=[TOPIC]):
            if schema is None or schema.name != SCHEMA_NAME:
                fail(f"message {count}: schema is {schema and schema.name!r}, expected {SCHEMA_NAME!r}")
            if schema.encoding != "ros2msg" or channel.message_encoding != "cdr":
                fail(f"message {count}: encodings {schema.encoding!r}/{channel.message_encoding!r}, "
                     "expected 'ros2msg'/'cdr'")
            if tick.tick != count:
                fail(f"message {count}: tick index is {tick.tick}, expected {count}")
            stamp = tick.stamp.sec * 1_000_000_000 + tick.stamp.nanosec
            if prev_stamp is not None and stamp <= prev_stamp:
                fail(f"tick {count}: stamp {stamp} ns does not increase (previous {prev_stamp} ns)")
            if message.log_time != stamp:
                fail(f"tick {count}: log_time {message.log_time} ns differs from the stamp {stamp} ns")
            prev_stamp = stamp
            for name in FLOAT_FIELDS:
                vals = floats(getattr(tick, name))
                if not all(math.isfinite(v) for v in vals):
                    fail(f"tick {count}: {name} = {vals} is not finite")
            for name in BOOL_FIELDS:
                if not isinstance(getattr(tick, name), bool):
                    fail(f"tick {count}: {name} = {getattr(tick, name)!r} is not a bool")
            safe_ticks += tick.safe_state
            by_time[message.log_time] = {name: (list(getattr(tick, name)) if not isinstance(getattr(tick, name), float)
                                                else getattr(tick, name))
                                         for name in FLOAT_FIELDS} | {name: getattr(tick, name) for name in BOOL_FIELDS}
            if first is None:
                first = tick
            last = tick
            count += 1

        for schema, channel, message, m in reader.iter_decoded_messages(topics=list(VIEWS)):
            expected_schema, side, name = VIEWS[channel.topic]
            if schema.name != expected_schema or channel.message_encoding != "cdr":
                fail(f"{channel.topic}: schema {schema.name!r} ({channel.message_encoding}), expected {expected_schema!r}")
            stamp = m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
            tick = by_time.get(message.log_time)
            if tick is None or stamp != message.log_time:
                fail(f"{channel.topic}: a message at {message.log_time} ns (stamp {stamp} ns) with no tick logged then")
            said, wanted = view_values(side, name, m)
            if said != wanted(tick):
                fail(f"{channel.topic} at {stamp} ns says {said}, the tick {wanted(tick)}")
            views[channel.topic] = views.get(channel.topic, 0) + 1

        for schema, channel, message in reader.iter_messages(topics=[EVENT_TOPIC]):
            if schema is None or schema.encoding != "jsonschema" or channel.message_encoding != "json":
                fail(f"event {len(events)}: not a jsonschema/json channel")
            required = json.loads(schema.data)["required"]
            event = json.loads(message.data)
            if sorted(event) != sorted(required):
                fail(f"event {len(events)}: fields {sorted(event)}, schema requires {sorted(required)}")
            events.append([event["what"], event["tick"]])

        meta = {}
        for record in reader.iter_metadata():
            meta[record.name] = record.metadata

    if count != expected:
        fail(f"{count} ticks on {TOPIC}, expected {expected}")
    if "scenario" not in meta or not meta["scenario"].get("toml", "").strip():
        fail("no 'scenario' metadata with a non-empty 'toml' key")
    if "summary" not in meta or "json" not in meta["summary"]:
        fail("no 'summary' metadata with a 'json' key")
    try:
        summary = json.loads(meta["summary"]["json"])
    except ValueError as e:
        fail(f"the summary metadata is not JSON: {e}")
    if summary.get("ticks") != count:
        fail(f"the summary says {summary.get('ticks')} ticks, the recording has {count}")

    return {
        "count": count,
        "first_tick": first.tick if first else None,
        "last_tick": last.tick if last else None,
        "first_x_m": list(first.x_m) if first else None,
        "last_e12": list(last.e12) if last else None,
        "safe_state_ticks": safe_ticks,
        "events": events,
        "views": views,
    }


def main(argv):
    if len(argv) != 3:
        print(f"usage: {argv[0]} FILE.mcap EXPECTED_TICKS", file=sys.stderr)
        return 2
    try:
        expected = int(argv[2])
    except ValueError:
        print(f"EXPECTED_TICKS must be an integer, got {argv[2]!r}", file=sys.stderr)
        return 2
    try:
        report = check(argv[1], expected)
    except CheckFailed as e:
        print(f"check_recording: {argv[1]}: {e}", file=sys.stderr)
        return 1
    except Exception as e:  # a reader error: the file is not a readable MCAP recording
        print(f"check_recording: {argv[1]}: cannot read: {type(e).__name__}: {e}", file=sys.stderr)
        return 1
    print(json.dumps(report))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
