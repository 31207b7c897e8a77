#!/usr/bin/env python3
"""Checks a 3-D teleoperation MCAP recording with readers that share no code with the server.

    python check_teleop3.py FILE.mcap

Decodes every message on /teleop/teleop3 (teleop_msgs/msg/Teleop3Tick, ros2msg + CDR) with
`mcap` + `mcap-ros2-support`, checks tick indices run 0, 1, ... without a gap and every number
is finite, recomputes the coordination error |x_s - x_m| from the recorded positions (not from
the recorded e12) and prints a one-line JSON report; exits non-zero with the reason on the
first failure.
"""

import json
import math
import struct
import sys

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

TOPIC = "/teleop/teleop3"
SCHEMA_NAME = "teleop_msgs/msg/Teleop3Tick"
FLOATS = ["q_m", "qd_m", "q_s", "qd_s", "x_m", "xd_m", "x_s", "xd_s", "f_h", "f_e", "t1", "t2",
          "tau_m", "tau_s", "e11", "e12", "xi", "passivity", "depth"]


def bits(x):
    return struct.unpack("<Q", struct.pack("<d", x))[0]


def main(argv):
    if len(argv) != 3:
        print(f"usage: {argv[0]} FILE.mcap TAIL_FROM_TICK", file=sys.stderr)
        return 2
    tail_from = int(argv[2])
    count = 0
    last = None
    worst_e12 = 0.0
    tail_e12 = 0.0
    try:
        with open(argv[1], "rb") as f:
            reader = make_reader(f, decoder_factories=[DecoderFactory()])
            for schema, channel, message, t in reader.iter_decoded_messages(topics=[TOPIC]):
                if schema.name != SCHEMA_NAME or channel.message_encoding != "cdr":
                    raise ValueError(f"message {count}: schema {schema.name!r} / {channel.message_encoding!r}")
                if t.tick != count:
                    raise ValueError(f"message {count}: tick index {t.tick}")
                for name in FLOATS:
                    v = getattr(t, name)
                    vals = [v] if isinstance(v, float) else list(v)
                    if not all(math.isfinite(x) for x in vals):
                        raise ValueError(f"tick {count}: {name} = {vals} is not finite")
                e12 = math.dist(t.x_s, t.x_m)
                worst_e12 = max(worst_e12, e12)
                if t.tick >= tail_from:
                    tail_e12 = max(tail_e12, e12)
                last = t
                count += 1
            meta = {r.name: r.metadata for r in reader.iter_metadata()}
    except Exception as e:  # the file is not a readable 3-D recording
        print(f"check_teleop3: {argv[1]}: {type(e).__name__}: {e}", file=sys.stderr)
        return 1
    if count == 0:
        print(f"check_teleop3: {argv[1]}: no ticks on {TOPIC}", file=sys.stderr)
        return 1
    summary = json.loads(meta["summary"]["json"]) if "summary" in meta else None
    print(json.dumps({
        "count": count,
        "max_e12": worst_e12,
        "tail_max_e12": tail_e12,
        "last_q_s_bits": [bits(v) for v in last.q_s],
        "summary_ticks": summary and summary.get("ticks"),
        "summary_tail_max_coordination": summary and summary.get("tail_max_coordination"),
        "has_scenario": "scenario" in meta,
    }))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
