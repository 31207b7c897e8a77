"""Independent rigid-body dynamics of planar revolute chains with Pinocchio.

Reads a JSON request on stdin:
  {"links": [{"length", "mass", "com", "inertia"}, ...], "gravity": [gx, gy],
   "states": [{"q": [...], "v": [...]}, ...]}
and prints {"results": [{"M": [[...]], "nle": [...]}, ...]} where M is the joint-space
inertia (CRBA, symmetrised) and nle = C(q, v) v + g(q) (RNEA with zero acceleration).
"""
import json
import sys

import numpy as np
import pinocchio as pin
from pin_common import joint_space, state


def planar_chain(links, gravity):
    model = pin.Model()
    parent = 0
    placement = pin.SE3.Identity()
    for i, link in enumerate(links):
        joint = model.addJoint(parent, pin.JointModelRZ(), placement, f"joint{i}")
        inertia = pin.Inertia(
            link["mass"],
            np.array([link["com"], 0.0, 0.0]),
            np.diag([0.0, 0.0, link["inertia"]]),
        )
        model.appendBodyToJoint(joint, inertia, pin.SE3.Identity())
        parent = joint
        placement = pin.SE3(np.eye(3), np.array([link["length"], 0.0, 0.0]))
    model.gravity.linear = np.array([gravity[0], gravity[1], 0.0])
    return model


def main():
    req = json.load(sys.stdin)
    model = planar_chain(req["links"], req.get("gravity", [0.0, 0.0]))
    data = model.createData()
    out = []
    for st in req["states"]:
        q, v = state(st)
        m, nle = joint_space(model, data, q, v)
        out.append({"M": m.tolist(), "nle": nle.tolist()})
    json.dump({"pinocchio": pin.__version__, "results": out}, sys.stdout)


if __name__ == "__main__":
    main()
