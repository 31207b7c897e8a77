#!/usr/bin/env python3
"""The Cyclone DDS reader of the ROS 2 latency benchmark (benches/ros2_latency.rs): blocks in a
WaitSet on a session's `coordination` topic and stamps every sample on arrival with this host's
CLOCK_MONOTONIC, the clock the server stamps its servo ticks with.

    python ros2_latency.py DOMAIN NAMESPACE SECONDS

Prints one JSON list of [passivity bits, servo_stamp_ns, arrival ns] per sample.
"""

import json
import struct
import sys
import time

from cyclonedds.core import Policy, Qos, ReadCondition, SampleState, ViewState, InstanceState, WaitSet
from cyclonedds.domain import DomainParticipant
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration

from ros2_listen import Coordination


def main(argv):
    if len(argv) != 4:
        print(f"usage: {argv[0]} DOMAIN NAMESPACE SECONDS", file=sys.stderr)
        return 2
    domain, ns, seconds = int(argv[1]), argv[2].rstrip("/"), float(argv[3])
    dp = DomainParticipant(domain)
    rd = DataReader(dp, Topic(dp, "rt" + ns + "/coordination", Coordination),
                    qos=Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(64)))
    ws = WaitSet(dp)
    ws.attach(ReadCondition(rd, SampleState.Any | ViewState.Any | InstanceState.Any))
    out = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        ws.wait(duration(milliseconds=100))
        for s in rd.take(N=64):
            at = time.clock_gettime_ns(time.CLOCK_MONOTONIC)
            if not hasattr(s, "passivity"):
                continue  # the writer went away (an invalid sample carries no data)
            out.append([struct.unpack("<Q", struct.pack("<d", s.passivity))[0], s.servo_stamp_ns, at])
    json.dump(out, sys.stdout)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
