#!/usr/bin/env python3
"""Checks a grasp MCAP recording with readers that share no code with the server.

    python check_grasp.py FILE.mcap

Decodes every message on /teleop/grasp (teleop_msgs/msg/GraspTick, ros2msg + CDR) with `mcap` +
`mcap-ros2-support`, checks tick indices run 0, 1, ... without a gap and every number is finite,
and prints a one-line JSON report; exits non-zero with the reason on the first failure.
"""

import json
import math
import struct
import sys

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

TOPIC = "/teleop/grasp"
SCHEMA_NAME = "teleop_msgs/msg/GraspTick"
FLOATS = ["q", "qd", "q_d", "qd_d", "e1", "tau", "x_ee", "x_d", "points", "beta", "beta_norm", "y_a",
          "depth", "contact_force"]


def bits(x):
    return struct.unpack("<Q", struct.pack("<d", x))[0]


def main(argv):
    if len(argv) != 2:
        print(f"usage: {argv[0]} FILE.mcap", file=sys.stderr)
        return 2
    count = 0
    last = None
    stopped_at = None
    max_depth = [-math.inf] * 3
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
                if t.stopped and stopped_at is None:
                    stopped_at = t.tick
                max_depth = [max(a, b) for a, b in zip(max_depth, t.depth)]
                last = t
                count += 1
            meta = {r.name: r.metadata for r in reader.iter_metadata()}
    except Exception as e:  # the file is not a readable grasp recording
        print(f"check_grasp: {argv[1]}: {type(e).__name__}: {e}", file=sys.stderr)
        return 1
    if count == 0:
        print(f"check_grasp: {argv[1]}: no ticks on {TOPIC}", file=sys.stderr)
        return 1
    summary = json.loads(meta["summary"]["json"]) if "summary" in meta else None
    print(json.dumps({
        "count": count,
        "stopped_at": stopped_at,
        "last_beta_norm": last.beta_norm,
        # Exact bits (a JSON float may be read back one ulp off).
        "last_beta_norm_bits": bits(last.beta_norm),
        "last_q_bits": [bits(v) for v in last.q],
        "max_depth": max_depth,
        "summary_ticks": summary and summary.get("ticks"),
        "has_scenario": "scenario" in meta,
    }))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
