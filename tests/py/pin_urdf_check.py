"""Independent kinematics and dynamics of a URDF arm with Pinocchio.

Reads a JSON request on stdin:
  {"urdf": "<robot ...>", "tool": "link name", "states": [{"q": [...], "v": [...]}, ...]}
and prints {"results": [{"M", "nle", "x", "J"}, ...]}: the joint-space inertia (CRBA,
symmetrised), C(q, v) v + g(q) (RNEA at zero acceleration, Pinocchio's default gravity
(0, 0, -9.81)), the tool frame's position and the first three rows (linear velocity) of its
Jacobian in the base's axes.

With "dh": [{"alpha", "a", "d", "mass", "com", "inertia"}, ...] (standard DH, bodies in the DH
link frames, as a manufacturer's table gives them), it also builds that chain directly — each
body placed at its DH frame, no URDF — and reports the largest difference of M and the bias
between the two models as "dh_worst".
"""
import json
import sys

import numpy as np
import pinocchio as pin
from pin_common import joint_space, state


def main():
    req = json.load(sys.stdin)
    model = pin.buildModelFromXML(req["urdf"])
    data = model.createData()
    frame = model.getFrameId(req["tool"])
    out = []
    for st in req["states"]:
        q, v = state(st)
        m, nle = joint_space(model, data, q, v)
        pin.forwardKinematics(model, data, q)
        pin.updateFramePlacements(model, data)
        x = data.oMf[frame].translation
        jac = pin.computeFrameJacobian(model, data, q, frame, pin.LOCAL_WORLD_ALIGNED)[:3]
        out.append({"M": m.tolist(), "nle": nle.tolist(), "x": x.tolist(), "J": jac.tolist()})
    reply = {"pinocchio": pin.__version__, "nq": model.nq, "results": out}
    if "dh" in req:
        reply["dh_worst"] = dh_difference(model, req["dh"], req["states"])
    json.dump(reply, sys.stdout)


def dh_model(table):
    model = pin.Model()
    parent, placement = 0, pin.SE3.Identity()
    for i, row in enumerate(table):
        joint = model.addJoint(parent, pin.JointModelRZ(), placement, f"dh{i}")
        frame = pin.SE3(pin.utils.rotate("x", row["alpha"]), np.array([row["a"], 0.0, row["d"]]))
        body = pin.Inertia(row["mass"], np.array(row["com"]), np.array(row["inertia"]))
        model.appendBodyToJoint(joint, body, frame)
        parent, placement = joint, frame
    return model


def dh_difference(urdf_model, table, states):
    other = dh_model(table)
    a, b = urdf_model.createData(), other.createData()
    worst = 0.0
    for st in states:
        q, v = state(st)
        (ma, na), (mb, nb) = joint_space(urdf_model, a, q, v), joint_space(other, b, q, v)
        worst = max(worst, float(np.abs(ma - mb).max()), float(np.abs(na - nb).max()))
    return worst


if __name__ == "__main__":
    main()
