"""What the Pinocchio cross-checks share: a state from the request, and the joint-space terms."""
import numpy as np
import pinocchio as pin


def state(st):
    """(q, v) of a request's state."""
    return np.array(st["q"], dtype=float), np.array(st["v"], dtype=float)


def joint_space(model, data, q, v):
    """M(q) (CRBA, whose upper triangle is the result, symmetrised) and C(q, v) v + g(q)."""
    m = pin.crba(model, data, q)
    return np.triu(m) + np.triu(m, 1).T, pin.nonLinearEffects(model, data, q, v)
