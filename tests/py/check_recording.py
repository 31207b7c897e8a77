#!/usr/bin/env python3
"""Checks a teleop MCAP recording with readers that share no code with the server.

    python check_recording.py FILE.mcap EXPECTED_TICKS

Decodes every message on /teleop/tick with `mcap` + `mcap-ros2-support` (the same stack
Foxglove-compatible tooling uses), so a recording that passes is readable outside this project,
and every message on /teleop/event as JSON against its JSON Schema's required fields. The CRTK
view (the bridge's ten standard messages, e.g. /teleop/master/measured_cp as
geometry_msgs/msg/PoseStamped) is decoded too, and each message must carry exactly the values of
the tick logged at its time. So is the scene for Foxglove's 3D panel (/teleop/scene as
foxglove.SceneUpdate, /teleop/tf as foxglove.FrameTransforms, JSON): each scene's arms must end
at the tools of the tick logged at its time, their links as long as the WAM's, its arrows at the
tools with the forces' lengths. Log times must be on the wall clock: the 'clock' metadata's
origin plus each message's session-time stamp.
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
SCENE_TOPIC = "/teleop/scene"
TF_TOPIC = "/teleop/tf"
# The WAM's links 1 and 4 (m), and the arrows' scale (m/N): what the scene must draw.
LINKS = (0.558, 0.32)
METRES_PER_NEWTON = 0.01
# 2000-01-01 and 2100-01-01 (ns since the Unix epoch): a wall-clock origin lies between.
WALL_CLOCK = (946_684_800 * 10**9, 4_102_444_800 * 10**9)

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
        meta = {}
        for record in reader.iter_metadata():
            meta[record.name] = record.metadata
        try:
            origin = int(meta["clock"]["origin_unix_ns"])
        except (KeyError, ValueError):
            fail(f"no 'clock' metadata with an integer 'origin_unix_ns': {meta.get('clock')!r}")
        if not WALL_CLOCK[0] <= origin <= WALL_CLOCK[1]:
            fail(f"the clock's origin {origin} ns is not a wall-clock time of this century")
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
            if message.log_time != origin + stamp:
                fail(f"tick {count}: log_time {message.log_time} ns is not the origin {origin} ns "
                     f"plus the stamp {stamp} ns")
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
            if tick is None or origin + stamp != message.log_time:
                fail(f"{channel.topic}: a message at {message.log_time} ns (stamp {stamp} ns) with no tick logged then")
            said, wanted = view_values(side, name, m)
            if said != wanted(tick):
                fail(f"{channel.topic} at {stamp} ns says {said}, the tick {wanted(tick)}")
            views[channel.topic] = views.get(channel.topic, 0) + 1

        scenes = check_scene(reader, by_time)
        for schema, channel, message in reader.iter_messages(topics=[EVENT_TOPIC]):
            if schema is None or schema.encoding != "jsonschema" or channel.message_encoding != "json":
                fail(f"event {len(events)}: not a jsonschema/json channel")
            required = json.loads(schema.data)["required"]
            event = json.loads(message.data)
            if sorted(event) != sorted(required):
                fail(f"event {len(events)}: fields {sorted(event)}, schema requires {sorted(required)}")
            events.append([event["what"], event["tick"]])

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
        "origin_unix_ns": origin,
        "scene": scenes,
    }


def close(a, b, tol=1e-12):
    return abs(a - b) <= tol


def check_scene(reader, by_time):
    """Checks the scene and its frames against the ticks; returns the count of each."""
    counts = {SCENE_TOPIC: 0, TF_TOPIC: 0}
    for schema, channel, message in reader.iter_messages(topics=[SCENE_TOPIC, TF_TOPIC]):
        wanted = "foxglove.SceneUpdate" if channel.topic == SCENE_TOPIC else "foxglove.FrameTransforms"
        if schema is None or schema.name != wanted or schema.encoding != "jsonschema" \
                or channel.message_encoding != "json":
            fail(f"{channel.topic}: schema {schema and schema.name!r}, expected {wanted!r} as jsonschema/json")
        required = json.loads(schema.data)["required"]
        m = json.loads(message.data)
        if sorted(required) != sorted(m):
            fail(f"{channel.topic}: fields {sorted(m)}, the schema requires {sorted(required)}")
        counts[channel.topic] += 1
        sec, nsec = divmod(message.log_time, 10**9)
        if channel.topic == TF_TOPIC:
            frames = sorted((t["parent_frame_id"], t["child_frame_id"]) for t in m["transforms"])
            if frames != [("world", "master_base"), ("world", "slave_base")]:
                fail(f"{TF_TOPIC}: frames {frames}")
            continue
        tick = by_time.get(message.log_time)
        if tick is None:
            fail(f"{SCENE_TOPIC}: a scene at {message.log_time} ns with no tick logged then")
        entities = {e["id"]: e for e in m["entities"]}
        if sorted(entities) != ["environment", "master", "slave"]:
            fail(f"{SCENE_TOPIC}: entities {sorted(entities)}")
        for side, key, force, frame in (("master", "x_m", "t1", "master_base"), ("slave", "x_s", "f_e", "slave_base")):
            e = entities[side]
            if e["frame_id"] != frame or e["timestamp"] != {"sec": sec, "nsec": nsec}:
                fail(f"{SCENE_TOPIC}: {side} in {e['frame_id']!r} at {e['timestamp']}, expected {frame!r} at its log time")
            p = [(q["x"], q["y"]) for q in e["lines"][0]["points"]]
            x = tick[key]
            if len(p) != 3 or p[0] != (0.0, 0.0) or not (close(p[2][0], x[0]) and close(p[2][1], x[1])):
                fail(f"{SCENE_TOPIC}: the {side} arm {p} does not reach from the base to the tool {x}")
            links = (math.dist(p[0], p[1]), math.dist(p[1], p[2]))
            if not all(close(a, b, 1e-9) for a, b in zip(links, LINKS)):
                fail(f"{SCENE_TOPIC}: the {side} arm's links are {links} m long, the WAM's {LINKS}")
            f = tick[force]
            arrows = e["arrows"]
            if math.hypot(*f) * METRES_PER_NEWTON > 1e-4:
                if len(arrows) != 1:
                    fail(f"{SCENE_TOPIC}: {side}: {len(arrows)} arrows for the force {f}")
                a = arrows[0]
                at = a["pose"]["position"]
                length = a["shaft_length"] + a["head_length"]
                if not (close(at["x"], x[0]) and close(at["y"], x[1]) and close(length, math.hypot(*f) * METRES_PER_NEWTON)):
                    fail(f"{SCENE_TOPIC}: {side}'s arrow at {at}, {length} m, for the force {f} at {x}")
        xi = entities["master"]["spheres"][0]["pose"]["position"]
        if (xi["x"], xi["y"]) != tuple(tick["xi"]):
            fail(f"{SCENE_TOPIC}: the target at {xi}, the tick's xi {tick['xi']}")
    return counts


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
