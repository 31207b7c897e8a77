#!/usr/bin/env python3
"""Plays a haptic device and an arm that speak only ROS 2, with Eclipse Cyclone DDS (sharing no
code with the server's RustDDS), for a teleop session whose master is `master.ros2` and whose
slave is `slave.ros2`.

    python ros2_peer.py DOMAIN DEVICE_NS ARM_NS SECONDS BAD SILENT_FOR

* The device is a handle held by a hand that moves it along a circle of 4 cm radius (0.25 Hz)
  after resting for two seconds: it publishes `measured_cp` and `measured_cv` at 1 kHz and
  counts the `servo_cf` forces it is sent, noting when the first and the last came and the
  longest time between two.
* The arm is the two-link WAM of (4.71) with the Christoffel Coriolis terms and viscous friction
  8 N·m·s, started at q = (−45°, 100°) and integrated (RK4, 1 ms) under the newest `servo_jf`
  torques; it publishes `measured_js` after every step. Told nothing for 30 ms it holds where
  it is on a joint PD of its own (as the local driver simulator does).
* Once the loop is closed (the torques it is sent start to change: the server runs its law on
  this arm's measurements), it waits a second, publishes BAD malformed `measured_js` messages
  (10 ms apart, each between two good ones), then five seconds later falls silent for
  SILENT_FOR seconds (holding by itself), then carries on until SECONDS after start.

Prints one JSON object: when the loop closed and when the silence began (seconds after start),
counts, when the first and the last `servo_cf` came and the longest gap between two, the peer's
own stalls (steps more than 20 ms apart), every device position published, and every torque
command received with its arrival time.
"""

import json
import math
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

from ros2_listen import Header, JointState, Point, Pose, PoseStamped, Quaternion, Time, Twist, \
    TwistStamped, Vector3, WrenchStamped

P1, P2, P3 = 0.6786, 0.1539, 0.0668
FD = 8.0
L1, L4 = 0.558, 0.32
H = 1e-3


def accel(q, qd, tau):
    s, c = math.sin(q[1]), math.cos(q[1])
    m11, m12, m22 = P1 + 2 * P2 * s, P3 + P2 * s, P3
    cc = P2 * c
    # C q̇ with C = p₂ cos q₄ [q̇₄, q̇₁+q̇₄; −q̇₁, 0]
    c1 = cc * (qd[1] * qd[0] + (qd[0] + qd[1]) * qd[1])
    c2 = -cc * qd[0] * qd[0]
    r1 = tau[0] - c1 - FD * qd[0]
    r2 = tau[1] - c2 - FD * qd[1]
    det = m11 * m22 - m12 * m12
    return [(m22 * r1 - m12 * r2) / det, (-m12 * r1 + m11 * r2) / det]


def rk4(q, qd, tau):
    def f(x):
        a = accel(x[:2], x[2:], tau)
        return [x[2], x[3], a[0], a[1]]
    x = q + qd
    k1 = f(x)
    k2 = f([x[i] + 0.5 * H * k1[i] for i in range(4)])
    k3 = f([x[i] + 0.5 * H * k2[i] for i in range(4)])
    k4 = f([x[i] + H * k3[i] for i in range(4)])
    x = [x[i] + H / 6 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]) for i in range(4)]
    return x[:2], x[2:]


def stamp(t):
    ns = int(t * 1e9)
    return Header(stamp=Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000), frame_id="world")


def main(argv):
    if len(argv) != 7:
        print(f"usage: {argv[0]} DOMAIN DEVICE_NS ARM_NS SECONDS BAD SILENT_FOR", file=sys.stderr)
        return 2
    domain, dev_ns, arm_ns = int(argv[1]), argv[2].rstrip("/"), argv[3].rstrip("/")
    seconds, bad, silent_for = float(argv[4]), int(argv[5]), float(argv[6])
    dp = DomainParticipant(domain)
    out_qos = Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(1))
    in_qos = Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(64))
    w = lambda name, ty: DataWriter(dp, Topic(dp, "rt" + name, ty), qos=out_qos)
    r = lambda name, ty: DataReader(dp, Topic(dp, "rt" + name, ty), qos=in_qos)
    js_w, cp_w, cv_w = w(arm_ns + "/measured_js", JointState), w(dev_ns + "/measured_cp", PoseStamped), \
        w(dev_ns + "/measured_cv", TwistStamped)
    jf_r, cf_r = r(arm_ns + "/servo_jf", JointState), r(dev_ns + "/servo_cf", WrenchStamped)

    q, qd = [math.radians(-45.0), math.radians(100.0)], [0.0, 0.0]
    x0 = [L1 * math.cos(q[0]) + L4 * math.cos(q[0] + q[1]), L1 * math.sin(q[0]) + L4 * math.sin(q[0] + q[1])]
    tau, last_cmd, hold = [0.0, 0.0], None, None
    first_tau, closed, bad_at, silent_at = None, None, None, None
    bad_sent, js_sent, cp_sent, forces = 0, 0, 0, 0
    force_first, force_last, force_gap = None, None, 0.0
    positions, commands = [], []
    start = time.monotonic()
    k, prev, gaps = 0, 0.0, []
    while True:
        t = time.monotonic() - start
        if t - prev > 0.02:
            gaps.append([prev, t - prev])
        prev = t
        if t >= seconds:
            break
        for s in jf_r.take(N=64):
            # (An invalid sample, carrying no data, says the server's writer went away.)
            if hasattr(s, "effort") and len(s.effort) == 2:
                tau, last_cmd = list(s.effort), t
                commands.append([t, list(s.effort), list(s.name)])
                first_tau = first_tau or tau
                if closed is None and max(abs(tau[i] - first_tau[i]) for i in range(2)) > 1e-9:
                    closed = t
                    bad_at, silent_at = t + 1.0, t + 6.0
        heard = sum(1 for s in cf_r.take(N=64) if hasattr(s, "wrench"))
        if heard:
            forces += heard
            if force_last is not None:
                force_gap = max(force_gap, t - force_last)
            force_first, force_last = force_first if force_first is not None else t, t
        silent = silent_at is not None and silent_at <= t < silent_at + silent_for
        # Told nothing for 30 ms, or cut off: the arm holds by itself.
        if silent or last_cmd is None or t - last_cmd > 0.03:
            hold = hold or list(q)
            u = [(hold[i] - q[i]) * 60.0 - qd[i] * 12.0 for i in range(2)]
        else:
            hold, u = None, tau
        q, qd = rk4(q, qd, u)
        if not silent:
            js_w.write(JointState(header=stamp(t), name=["shoulder", "elbow"], position=q, velocity=qd, effort=[]))
            js_sent += 1
            if bad_at is not None and bad_sent < bad and t >= bad_at + 0.01 * bad_sent:
                # Alternately a NaN position, and velocities of the wrong length.
                broken = ([float("nan"), q[1]], qd) if bad_sent % 2 == 0 else (q, [0.0])
                js_w.write(JointState(header=stamp(t), name=["shoulder", "elbow"], position=broken[0],
                                      velocity=broken[1], effort=[]))
                bad_sent += 1
                js_w.write(JointState(header=stamp(t), name=["shoulder", "elbow"], position=q, velocity=qd, effort=[]))
                js_sent += 1
        # The hand: at rest for two seconds, then a circle of 4 cm at 0.25 Hz. (The torques change
        # only once the server has both the moving device and the arm: that is how the loop is
        # seen to close.)
        om, rad = 2 * math.pi * 0.25, 0.04
        tc = max(t - 2.0, 0.0)
        x = [x0[0] + rad * (math.cos(om * tc) - 1.0), x0[1] + rad * math.sin(om * tc)]
        v = [-rad * om * math.sin(om * tc), rad * om * math.cos(om * tc)] if tc > 0.0 else [0.0, 0.0]
        cv_w.write(TwistStamped(header=stamp(t), twist=Twist(linear=Vector3(x=v[0], y=v[1], z=0.0),
                                                             angular=Vector3(x=0.0, y=0.0, z=0.0))))
        cp_w.write(PoseStamped(header=stamp(t), pose=Pose(position=Point(x=x[0], y=x[1], z=0.0),
                                                          orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0))))
        positions.append(x)
        cp_sent += 1
        k += 1
        delay = start + k * H - time.monotonic()
        if delay > 0:
            time.sleep(delay)
    json.dump({"closed": closed, "silent_at": silent_at, "silent_for": silent_for, "bad_sent": bad_sent,
               "js_sent": js_sent, "cp_sent": cp_sent, "forces": forces, "force_first": force_first,
               "force_last": force_last, "force_gap": force_gap, "steps": k, "gaps": gaps,
               "positions": positions, "commands": commands}, sys.stdout)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
