"""each work-skipping optimisation, off and on → time, evaluations per ray and what it changed in the image.

Issue 9's table. fsurf skips work a scene does not need: polynomial surfaces
are solved along the ray instead of marched (`polynomial`), rays start past
space an interval bound proves empty (`skip_empty`), and `aa N` supersamples
only pixels whose neighbours differ (`adaptive_aa`). Each is a scene switch
(`set polynomial=0`), so the same build renders every scene both ways, in
turns in this process. The scenes: the paper's three, the torus, Barth's
sextic and a 64³ Fourier surface. A switch that does not apply to a scene
(the polynomial solver on a sine) shows the same work both ways; its row is
printed anyway, so the table shows that nothing was lost there either.
"""

from __future__ import annotations

import math

import numpy as np

from bench import scenes
from bench.baselines import paper
from bench.measure import interleaved
from bench.report import Column, Table

PIXELS, QUICK_PIXELS = 256, 48
REPEATS, QUICK_REPEATS = 5, 1
AA = 3  # the supersampling the adaptive rows compare against
SWITCHES = ("polynomial", "skip_empty", "adaptive_aa")
PHI = (1 + math.sqrt(5)) / 2


def _barth(x, y, z):
    r2 = x * x + y * y + z * z
    p2 = PHI * PHI
    return 4 * (p2 * x * x - y * y) * (p2 * y * y - z * z) * (p2 * z * z - x * x) - (1 + 2 * PHI) * (r2 - 1) ** 2


BARTH = scenes.Spec(
    "barth sextic",
    f"4 ({PHI * PHI!r} x^2 - y^2) ({PHI * PHI!r} y^2 - z^2) ({PHI * PHI!r} z^2 - x^2)"
    f" - {1 + 2 * PHI!r} (x^2 + y^2 + z^2 - 1)^2 = 0",
    (-1.8, 1.8),
    _barth,
    camera={"eye": (4.5, 3.5, 5.5), "fov": 38},
)


def _scenes(quick: bool) -> list[scenes.Spec]:
    found = [scenes.EGGCRATE, scenes.EGGCRATE_UNBOUNDED, scenes.TORUS, BARTH]
    if scenes.fourier_missing() is None:
        octa = dict(expression="abs(x) + abs(y) + abs(z) - 1", field_fn=paper.octahedron, bounds=(-1.5, 1.5))
        camera = {"eye": (2.4, 1.8, 3.0), "fov": 40}
        found.insert(0, scenes.fourier_spec("octahedron 125 terms", grid=32, terms=125, camera=camera, **octa))
        grid = 16 if quick else 64
        found.append(scenes.fourier_spec(f"octahedron {grid}³ series", grid=grid, terms=None, camera=camera, **octa))
    return found


def _compare(spec: scenes.Spec, switch: str, pixels: int, repeats: int) -> dict:
    """One scene rendered with one switch off and on, in turns: medians and differences."""
    aa = AA if switch == "adaptive_aa" else 1
    fns = {
        state: (lambda v=value: spec.render(pixels, aa=aa, settings={switch: v}))
        for state, value in (("off", 0), ("on", 1))
    }
    times, last = interleaved(fns, repeats, warmup=1)
    off, on = last["off"], last["on"]
    both = off.hit & on.hit
    depth_diff = float(np.max(np.abs(off.depth[both] - on.depth[both]))) / spec.size if both.any() else 0.0
    return {
        "scene": spec.name,
        "switch": switch,
        "off_s": times["off"],
        "on_s": times["on"],
        "speedup": times["off"] / times["on"],
        "off_evals": off.stats["evals_per_ray_mean"],
        "on_evals": on.stats["evals_per_ray_mean"],
        "same_hits": float((off.hit == on.hit).mean()),
        "depth_diff": depth_diff,
        "colour_diff": float(np.max(np.abs(off.rgba - on.rgba))),
        "what": _what(switch, on.stats),
    }


def _what(switch: str, stats: dict) -> str:
    """What the switch did in the 'on' render, from its stats."""
    if switch == "polynomial":
        return str(stats.get("solver", "-"))
    if switch == "adaptive_aa":
        share = stats.get("supersampled_fraction")
        return "-" if share is None else f"{share:.1%} of pixels supersampled"
    if not stats.get("skip_empty"):
        return "not run (small image without fourier(), or not marched)"
    return f"ran: {stats.get('interval_evals_per_ray_mean', 0.0):.2f} interval evals/ray"


def run(quick: bool = False, previous=None, log=print) -> list[Table]:
    pixels = QUICK_PIXELS if quick else PIXELS
    repeats = QUICK_REPEATS if quick else REPEATS
    rows = []
    for spec in _scenes(quick):
        spec.render(8)  # compile or load the kernels before anything is timed
        for switch in SWITCHES:
            rows.append(_compare(spec, switch, pixels, repeats))
        log(f"  skipping: {spec.name} done")
    columns = [
        Column("scene", "scene"),
        Column("switch", "switch"),
        Column("off_s", "off s", ".4f"),
        Column("on_s", "on s", ".4f"),
        Column("speedup", "off/on", ".2f"),
        Column("off_evals", "evals/ray off", ".2f"),
        Column("on_evals", "evals/ray on", ".2f"),
        Column("same_hits", "same hits", ".3%"),
        Column("depth_diff", "max depth diff / size", ".1e"),
        Column("colour_diff", "max colour diff", ".3f"),
        Column("what", "what it did"),
    ]
    notes = [
        f"{pixels}x{pixels}, seconds per whole render call (parse, cached kernel, march, shade): medians of "
        f"{repeats} frames timed in turns after a warm-up. Each row turns one switch off and on with the others "
        f"at their defaults; adaptive_aa rows render with aa {AA} (off: every pixel supersampled). evals/ray "
        "counts surface evaluations over all passes (the polynomial solver counts its polynomial evaluations, "
        "skip_empty its surface evaluations; interval evaluations are in its 'what' column). Depth differences "
        "are over pixels both renders hit, in units of the scene size.",
    ]
    return [Table("Skipping work a scene does not need: each switch off and on", columns, rows, notes)]
