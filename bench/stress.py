"""The stress cases → what each costs (time, evaluations per ray) and, for thin features, what each misses.

`fsurf bench --stress` (or `--parts stress`): the ugly equations of the
stress suite (tests/stress/) rendered by every method and step setting, with
the share of exact hit pixels each misses on the thin-feature cases (rays
within 1e-4 of the scene size of a silhouette are not counted), then the hard
scenes of bench.hard_scenes (gyroid lattices in a sphere and in a box, a CSG
difference, Barth's sextic, the Vielesing nonic: abs/max/min with high
frequencies, high degrees) with the first hits each method misses against a
dense reference march.
"""

from __future__ import annotations

import math
import time

import numpy as np

import fsurf
from bench.report import Column, Table
from bench.scenes import exact, exact_missing

SINGULAR = [
    "sqrt(1 - x^2 - y^2) = z",
    "log(x^2 + y^2 + z^2) = 0",
    "1/x + 1/y + 1/z = 3",
    "tan(x) = y",
    "x^2 + y^2 = z^-2",
    "(x^2 + y^2 + z^2 - 1)^2 = 0",
    "exp(50x) = 1",
    "x^200 = 1",
]
METHODS = ("robust", "certified", "monotone")
STEPS = (1 / 50, 1 / 10)  # max_step as a fraction of the scene size


def thin_cases(ex):
    """case → (equation, box, eye, exact depth, signed distance); `ex` (bench.scenes.exact) is read only
    when the last two are called."""
    radius = math.sqrt(1.001)
    R, r = 1.0, 0.02
    return {
        "shell abs(|p|²-1) = 0.001": (
            "abs(x^2 + y^2 + z^2 - 1) = 0.001",
            (-1.5, 1.5),
            (2.5, 1.5, 3.0),
            lambda o, d, t0, t1: ex.sphere_depth(o, d, (0, 0, 0), radius, t0, t1),
            lambda p: ex.sphere_sdf(p, (0, 0, 0), radius),
        ),
        "thin torus r = 0.02": (
            f"(x^2 + y^2 + z^2 + {R * R - r * r!r})^2 = 4 (x^2 + y^2)",
            (-1.2, 1.2),
            (1.5, 1.0, 2.5),
            lambda o, d, t0, t1: ex.torus_depth(o, d, R, r, t0, t1),
            lambda p: ex.torus_sdf(p, R, r),
        ),
        "double root (|p|²-1)² = 0": (
            "(x^2 + y^2 + z^2 - 1)^2 = 0",
            (-1.5, 1.5),
            (2.5, 1.5, 3.0),
            lambda o, d, t0, t1: ex.sphere_depth(o, d, (0, 0, 0), 1.0, t0, t1),
            lambda p: ex.sphere_sdf(p, (0, 0, 0), 1.0),
        ),
    }


def _render(equation, pixels, bounds, eye, method, step=None):
    settings = {} if step is None else {"max_step": step * math.sqrt(3) * (bounds[1] - bounds[0])}
    fsurf.render(equation, width=8, height=8, bounds=bounds, eye=eye, method=method, settings=settings)  # warm up
    start = time.perf_counter()
    r = fsurf.render(equation, width=pixels, height=pixels, bounds=bounds, eye=eye, method=method, settings=settings)
    return r, time.perf_counter() - start


def _evals(r) -> float:
    """Evaluations per ray: point and (for certified) interval ones together."""
    return r.stats["evals_per_ray_mean"] + r.stats.get("interval_evals_per_ray_mean", 0.0)


def hard(quick: bool, pixels: int, log=print) -> Table:
    """The hard scenes' missed first hits per method (robust, certified) against a dense reference march;
    with `quick`, two of them."""
    from bench import hard_scenes

    chosen = hard_scenes.quick_scenes() if quick else hard_scenes.SCENES
    return hard_scenes.misses(chosen, pixels, 1, METHODS[:2], log)


def run(quick: bool = False, previous=None, log=print, pixels: int | None = None) -> list[Table]:
    """The three tables at 160² (64² with `quick`, or `pixels`: the smoke test's tiny size)."""
    pixels = pixels or (64 if quick else 160)
    cost = Table(
        "Stress cases: what each costs",
        [
            Column("equation", "equation"),
            Column("method", "method"),
            Column("frame_s", "s/frame", ".4f"),
            Column("evals", "evals/ray", ".1f"),
            Column("hits", "hits", ".1%"),
        ],
    )
    for equation in SINGULAR[:3] if quick else SINGULAR:
        for method in METHODS[:2]:
            r, seconds = _render(equation, pixels, (-2.0, 2.0), (4, 3, 5), method)
            cost.rows.append(
                dict(
                    equation=equation,
                    method=method,
                    frame_s=seconds,
                    evals=_evals(r),
                    hits=r.stats["hit_fraction"],
                )
            )
    thin = Table(
        "Thin features: missed pixels against the exact answer",
        [
            Column("case", "case"),
            Column("method", "method"),
            Column("max_step", "max_step / S", ".3g"),
            Column("frame_s", "s/frame", ".4f"),
            Column("evals", "evals/ray", ".1f"),
            Column("missed", "missed", ".2%"),
        ],
    )
    ex = exact()
    if ex is None:
        thin.skipped = exact_missing()
        return [cost, thin, hard(quick, pixels, log)]
    for case, (equation, box, eye, depth_of, sdf) in thin_cases(ex).items():
        for method in METHODS:
            for step in STEPS if method != "certified" else (None,):
                r, seconds = _render(equation, pixels, box, eye, method, step)
                o, d = r.origins, r.directions
                t0, t1, inside = ex.clip_to_box(o, d, (box[0],) * 3, (box[1],) * 3)
                depth = np.where(inside, depth_of(o, d, np.where(inside, t0, 0), np.where(inside, t1, 0)), np.inf)
                missed = np.isfinite(depth) & ~r.hit
                if missed.any():
                    eps = 1e-4 * r.scene.size()
                    missed[missed] = ~ex.near_silhouette(sdf, o[missed], d[missed], t0[missed], t1[missed], eps)
                thin.rows.append(
                    dict(
                        case=case,
                        method=method,
                        max_step=step,
                        frame_s=seconds,
                        evals=_evals(r),
                        missed=missed.sum() / max(np.isfinite(depth).sum(), 1),
                    )
                )
    note = "certified counts point and interval evaluations together; it has no step limits"
    cost.notes.append(note)
    thin.notes.append(note)
    return [cost, thin, hard(quick, pixels, log)]
