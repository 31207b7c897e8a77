#!/usr/bin/env python3
"""Calls a teleop session's ROS 2 services with Eclipse Cyclone DDS (sharing no code with the
server's RustDDS), as rmw_cyclonedds_cpp lays them out: requests on `rq/<service>Request`,
replies on `rr/<service>Reply`, each payload led by the request header (the client's GUID half
and a sequence number) that the reply echoes.

    python ros2_call.py DOMAIN NAMESPACE CALL...

NAMESPACE is the session's (e.g. /teleop/session_0123456789abcdef). Each CALL is either
`set_assist=true|false` (std_srvs/SetBool) or `reconfigure=KEY=VALUE[;KEY=VALUE...]`
(teleop_msgs/Reconfigure). The calls are made in order, each after the last one's reply. Prints
one JSON list: per call, the reply's fields and the seconds it took.
"""

import json
import os
import sys
import time
from dataclasses import dataclass

import cyclonedds.idl.types as types
from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic


@dataclass
class SetBoolRequest(IdlStruct, typename="std_srvs::srv::dds_::SetBool_Request_"):
    guid: types.uint64
    seq: types.int64
    data: bool


@dataclass
class SetBoolReply(IdlStruct, typename="std_srvs::srv::dds_::SetBool_Response_"):
    guid: types.uint64
    seq: types.int64
    success: bool
    message: str


@dataclass
class ReconfigureRequest(IdlStruct, typename="teleop_msgs::srv::dds_::Reconfigure_Request_"):
    guid: types.uint64
    seq: types.int64
    set: types.sequence[str]


@dataclass
class ReconfigureReply(IdlStruct, typename="teleop_msgs::srv::dds_::Reconfigure_Response_"):
    guid: types.uint64
    seq: types.int64
    success: bool
    tick: types.uint64
    message: str


SERVICES = {"set_assist": (SetBoolRequest, SetBoolReply), "reconfigure": (ReconfigureRequest, ReconfigureReply)}


def main(argv):
    if len(argv) < 4:
        print(f"usage: {argv[0]} DOMAIN NAMESPACE CALL...", file=sys.stderr)
        return 2
    domain, ns, calls = int(argv[1]), argv[2].rstrip("/"), argv[3:]
    dp = DomainParticipant(domain)
    qos = Qos(Policy.Reliability.Reliable(max_blocking_time=100_000_000), Policy.History.KeepLast(10))
    ends = {}
    for name, (req_t, rep_t) in SERVICES.items():
        w = DataWriter(dp, Topic(dp, f"rq{ns}/{name}Request", req_t), qos=qos)
        r = DataReader(dp, Topic(dp, f"rr{ns}/{name}Reply", rep_t), qos=qos)
        ends[name] = (w, r)
    guid = int.from_bytes(os.urandom(8), "little")
    # Discovery: both ends of every service matched before the first call.
    give_up = time.monotonic() + 30.0
    while not all(w.get_matched_subscriptions() and r.get_matched_publications() for w, r in ends.values()):
        if time.monotonic() > give_up:
            print("the services were not discovered within 30 s", file=sys.stderr)
            return 1
        time.sleep(0.05)
    replies = []
    for seq, call in enumerate(calls, start=1):
        name, arg = call.split("=", 1)
        w, r = ends[name]
        if name == "set_assist":
            req = SetBoolRequest(guid=guid, seq=seq, data=arg == "true")
        else:
            req = ReconfigureRequest(guid=guid, seq=seq, set=arg.split(";"))
        start = time.monotonic()
        w.write(req)
        reply = None
        while reply is None and time.monotonic() - start < 5.0:
            for s in r.take(N=16):
                if s.guid == guid and s.seq == seq:
                    reply = s
            time.sleep(0.001)
        if reply is None:
            print(f"no reply to {call} within 5 s", file=sys.stderr)
            return 1
        out = {"call": call, "success": reply.success, "message": reply.message,
               "seconds": time.monotonic() - start}
        if name == "reconfigure":
            out["tick"] = reply.tick
        replies.append(out)
    json.dump(replies, sys.stdout)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
