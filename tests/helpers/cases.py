"""Scenes the suites share, each with its exact answer: thin features and the double root.

Like helpers.exact, nothing here imports fsurf: a case is its equation, box,
eye, exact depth and signed distance; `wrong_hits` compares a render's hit
mask with the exact one away from silhouettes.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from helpers.exact import clip_to_box, near_silhouette, sphere_depth, sphere_sdf, torus_depth, torus_sdf


@dataclass(frozen=True)
class Case:
    equation: str
    box: tuple[float, float]
    eye: tuple[float, float, float]
    depth: Callable  # (o, d, t0, t1) → the exact first hit in [t0, t1], inf for none
    sdf: Callable  # points → signed distance

    def exact(self, o, d):
        """The exact depth of each ray inside the box, and the rays' [t0, t1] (0, 0 outside)."""
        lo, hi = (self.box[0],) * 3, (self.box[1],) * 3
        t0, t1, inside = clip_to_box(o, d, lo, hi)
        t0, t1 = np.where(inside, t0, 0.0), np.where(inside, t1, 0.0)
        return np.where(inside, self.depth(o, d, t0, t1), np.inf), t0, t1


def _torus(R: float, r: float, box, eye) -> Case:
    return Case(
        f"(x^2 + y^2 + z^2 + {R * R - r * r!r})^2 = 4 (x^2 + y^2)",
        box,
        eye,
        lambda o, d, t0, t1: torus_depth(o, d, R, r, t0, t1),
        lambda p: torus_sdf(p, R, r),
    )


_SHELL = math.sqrt(1.001)  # abs(|p|² − 1) = 0.001: the shell's outer face
THIN = {
    # a shell 0.0005 thick: its outer face is the sphere of radius √1.001
    "thin shell": Case(
        "abs(x^2 + y^2 + z^2 - 1) = 0.001",
        (-1.5, 1.5),
        (2.5, 1.5, 3.0),
        lambda o, d, t0, t1: sphere_depth(o, d, (0, 0, 0), _SHELL, t0, t1),
        lambda p: sphere_sdf(p, (0, 0, 0), _SHELL),
    ),
    # F ≥ 0 everywhere: no sign change, only a touch
    "double root": Case(
        "(x^2 + y^2 + z^2 - 1)^2 = 0",
        (-1.5, 1.5),
        (2.5, 1.5, 3.0),
        lambda o, d, t0, t1: sphere_depth(o, d, (0, 0, 0), 1.0, t0, t1),
        lambda p: sphere_sdf(p, (0, 0, 0), 1.0),
    ),
    "thin torus 0.02": _torus(1.0, 0.02, (-1.2, 1.2), (1.5, 1.0, 2.5)),  # the README's miss table
    "thin torus 0.01": _torus(1.0, 0.01, (-1.2, 1.2), (1.5, 1.0, 2.5)),
}


def wrong_hits(hit, exact, sdf, o, d, t0, t1, eps) -> tuple[int, int]:
    """(missed, extra): exact hits reported as misses, and hits where the exact answer has none,
    leaving out rays that pass within `eps` of a silhouette (either answer is right there)."""
    counts = []
    for wrong in (np.isfinite(exact) & ~hit, hit & ~np.isfinite(exact)):
        if wrong.any():
            wrong[wrong] = ~near_silhouette(sdf, o[wrong], d[wrong], t0[wrong], t1[wrong], eps)
        counts.append(int(wrong.sum()))
    return counts[0], counts[1]
