"""Shared helpers of the stress suite: ugly equations and bad input, checked as a user would."""

import numpy as np


def distance_to_surface(r) -> np.ndarray:
    """|F| / |∇F| at every hit: a first-order distance from the hit point to the surface."""
    pts = r.position[r.hit]
    p = r.kernel.parameter_array(r.scene.env.parameters)
    out = np.empty(len(pts))
    for i, (x, y, z) in enumerate(pts):
        f, fx, fy, fz = r.kernel.surface(x, y, z, p)
        out[i] = abs(f) / max(np.sqrt(fx * fx + fy * fy + fz * fz), 1e-300)
    return out
