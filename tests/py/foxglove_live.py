#!/usr/bin/env python3
"""A Foxglove WebSocket client that shares no code with the server (the `websockets` package):

    python foxglove_live.py ws://HOST:PORT SECONDS

Connects with the subprotocol foxglove.websocket.v1, reads the server's info and the advertised
channels of a session, sends two requests that are not the protocol's (each must be answered
with an error status, the connection kept), subscribes to the session's scene, frames and tick,
and for SECONDS decodes every message: each foxglove.SceneUpdate must draw the tick sent with
the same timestamp (the arms reaching the tools x_m, x_s, links as long as the WAM's, the arrows
at the tools with 1 cm per newton, the target at xi). Then waits for the session's channels to be
withdrawn once it ends. A connection that does not offer the subprotocol must be refused.
Prints a one-line JSON report; exits non-zero with the reason on the first failure.
"""

import json
import math
import struct
import sys
import time

from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect

SUBPROTOCOL = "foxglove.websocket.v1"
LINKS = (0.558, 0.32)
METRES_PER_NEWTON = 0.01


class CheckFailed(Exception):
    pass


def fail(why):
    raise CheckFailed(why)


def close(a, b, tol=1e-9):
    return abs(a - b) <= tol


def check_scene(scene, tick):
    """The largest distance (m) between what the scene draws and what the tick says."""
    entities = {e["id"]: e for e in scene["entities"]}
    if sorted(entities) != ["environment", "master", "slave"]:
        fail(f"entities {sorted(entities)}")
    worst = 0.0
    for side, x_key, f_key in (("master", "x_m", "t1"), ("slave", "x_s", "f_e")):
        e = entities[side]
        p = [(q["x"], q["y"]) for q in e["lines"][0]["points"]]
        x = tick[x_key]
        if len(p) != 3 or p[0] != (0.0, 0.0):
            fail(f"the {side} arm {p} does not start at its base")
        links = (math.dist(p[0], p[1]), math.dist(p[1], p[2]))
        if not all(close(a, b) for a, b in zip(links, LINKS)):
            fail(f"the {side} arm's links are {links} m, the WAM's {LINKS}")
        worst = max(worst, math.dist(p[2], x))
        f = tick[f_key]
        if math.hypot(*f) * METRES_PER_NEWTON > 1e-4:
            a = e["arrows"][0]
            at = a["pose"]["position"]
            worst = max(worst, math.dist((at["x"], at["y"]), x),
                        abs(a["shaft_length"] + a["head_length"] - math.hypot(*f) * METRES_PER_NEWTON))
    xi = entities["master"]["spheres"][0]["pose"]["position"]
    return max(worst, math.dist((xi["x"], xi["y"]), tick["xi"]))


def run(url, seconds):
    try:
        with connect(url, open_timeout=5):
            fail("a connection without the subprotocol was accepted")
    except InvalidStatus as e:
        refused = e.response.status_code
    report = {"refused_without_subprotocol": refused}
    with connect(url, subprotocols=[SUBPROTOCOL], open_timeout=5, max_size=2**22) as ws:
        if ws.subprotocol != SUBPROTOCOL:
            fail(f"the server chose the subprotocol {ws.subprotocol!r}")
        info = json.loads(ws.recv(timeout=5))
        if info.get("op") != "serverInfo":
            fail(f"the first message is {info.get('op')!r}, not serverInfo")
        report["server"] = info["name"]
        channels = {}
        deadline = time.monotonic() + 10
        while len(channels) < 3:
            if time.monotonic() > deadline:
                fail(f"no session's channels advertised in 10 s: {channels}")
            m = ws.recv(timeout=10)
            if isinstance(m, str):
                m = json.loads(m)
                if m["op"] == "advertise":
                    for c in m["channels"]:
                        if c["encoding"] != "json" or c.get("schemaEncoding") != "jsonschema":
                            fail(f"channel {c['topic']}: {c['encoding']}/{c.get('schemaEncoding')}")
                        json.loads(c["schema"])
                        channels[c["id"]] = c
        by_kind = {c["topic"].rsplit("/", 1)[1]: c for c in channels.values()}
        if sorted(by_kind) != ["scene", "tf", "tick"] or by_kind["scene"]["schemaName"] != "foxglove.SceneUpdate" \
                or by_kind["tf"]["schemaName"] != "foxglove.FrameTransforms":
            fail(f"channels {[(c['topic'], c['schemaName']) for c in channels.values()]}")
        report["topics"] = sorted(c["topic"] for c in channels.values())
        # Bytes that are not a request, then a subscription to a channel nobody advertised.
        ws.send("this is not JSON")
        ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 7, "channelId": 999}]}))
        subs = {1: "scene", 2: "tf", 3: "tick"}
        ws.send(json.dumps({"op": "subscribe", "subscriptions": [
            {"id": sid, "channelId": by_kind[kind]["id"]} for sid, kind in subs.items()]}))
        statuses, scenes, ticks, tfs = [], {}, {}, 0
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            m = ws.recv(timeout=5)
            if isinstance(m, str):
                m = json.loads(m)
                if m["op"] == "status":
                    statuses.append(m)
                continue
            op, sid, stamp = struct.unpack_from("<BIQ", m)
            if op != 1 or sid not in subs:
                fail(f"binary message opcode {op}, subscription {sid}")
            payload = json.loads(m[13:])
            if subs[sid] == "scene":
                scenes[stamp] = payload
            elif subs[sid] == "tick":
                ticks[stamp] = payload
                ts = payload["timestamp"]
                if ts["sec"] * 10**9 + ts["nsec"] != stamp:
                    fail(f"the tick's timestamp {ts} is not its message's {stamp}")
            else:
                tfs += 1
        if [s["level"] for s in statuses] != [2, 2]:
            fail(f"statuses {statuses}: expected two errors")
        # A frame's scene comes before its tick: the last scene's tick may come after the end.
        matched, unmatched, worst = 0, 0, 0.0
        last_tick = max(ticks, default=0)
        for stamp, scene in scenes.items():
            if stamp in ticks:
                matched += 1
                worst = max(worst, check_scene(scene, ticks[stamp]))
            elif stamp < last_tick:
                unmatched += 1
        report |= {"scenes": len(scenes), "ticks": len(ticks), "tfs": tfs, "matched": matched, "unmatched": unmatched,
                   "worst_m": worst, "statuses": [s["message"] for s in statuses],
                   "e12_max": max((t["e12_norm"] for t in ticks.values()), default=None)}
        # Once the session ends, its channels are withdrawn.
        ids = sorted(channels)
        deadline = time.monotonic() + 15
        report["unadvertised"] = False
        while time.monotonic() < deadline and not report["unadvertised"]:
            m = ws.recv(timeout=15)
            if isinstance(m, str):
                m = json.loads(m)
                if m["op"] == "unadvertise" and sorted(m["channelIds"]) == ids:
                    report["unadvertised"] = True
    return report


def main(argv):
    if len(argv) != 3:
        print(f"usage: {argv[0]} ws://HOST:PORT SECONDS", file=sys.stderr)
        return 2
    try:
        report = run(argv[1], float(argv[2]))
    except CheckFailed as e:
        print(f"foxglove_live: {e}", file=sys.stderr)
        return 1
    print(json.dumps(report))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
