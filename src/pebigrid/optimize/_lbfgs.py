"""The L-BFGS search direction shared by the 2D and 3D centroidal optimisers."""

from __future__ import annotations

import numpy as np


def lbfgs_direction(g, dinv, mem):
    """``-H g`` by the two-loop recursion over the pairs ``mem = [(s, y, 1 / s.y), ...]``
    (oldest first), with the initial inverse Hessian ``gamma · diag(dinv)``, ``gamma =
    s.y / (y . dinv y)`` of the newest pair (1 without pairs)."""
    q = g.copy()
    alphas = []
    for s, y, rho in reversed(mem):
        a = rho * float(np.sum(s * q))
        q -= a * y
        alphas.append(a)
    if mem:
        s, y, _ = mem[-1]
        gamma = float(np.sum(s * y)) / float(np.sum(y * y * dinv))
    else:
        gamma = 1.0
    r = gamma * dinv * q
    for (s, y, rho), a in zip(mem, reversed(alphas)):
        b = rho * float(np.sum(y * r))
        r += (a - b) * s
    return -r
