"""sweeps of the settings that trade speed for accuracy → time, evaluations and error per point.

Scenes with a known answer: a sphere (closed form), a torus (its quartic),
Schwarz's P surface as fourier() of samples whose series is exact (when fsurf
has fourier()), the bounded eggcrate and (in full runs) issue 16's gyroid
lattice in a sphere against a dense float64 march. Each
is rendered under a sweep of max_step, min_step, tol, method and aa; every
point records time per frame, evaluations per ray, depth error (median, 99th
percentile, maximum, as a fraction of the scene size) and the share of pixels
whose hit/miss differs from the reference. Where the reference is a closed
form, the edge (coverage) error of the antialiased alpha is measured too,
against 8×8 exact samples per pixel.

Each point claims a bound it must meet (the smoke test checks it): `robust`
and `certified` refine every root to `tol`, so their median depth error stays below tol;
`monotone` stops within one step past the root, so below max_step; `newton`
may converge to any root on the ray and claims nothing.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from bench import scenes
from bench.measure import errors, frames
from bench.report import Column, Table
from fsurf.scene import MAX_STEP, TOL

SIZE, QUICK_SIZE = 128, 64
REPEATS, QUICK_REPEATS = 5, 1
COVERAGE_SAMPLES = 8  # exact samples per pixel side for the edge-error reference
FLOOR = 1e-12  # below this fraction of the scene size an error is rounding, whatever the claim


@dataclass(frozen=True)
class Point:
    """One setting of the sweep; step and tolerance values are fractions of the scene size."""

    method: str
    label: str
    relative: dict = field(default_factory=dict)  # tol, min_step, max_step as fractions of the size
    aa: int = 1

    def options(self, size: float) -> dict:
        settings = {k: v * size for k, v in self.relative.items()}
        return {"method": self.method, "aa": self.aa, "settings": settings or None}

    def claim(self) -> float | None:
        """The median depth error (fraction of the scene size) this point promises, None for none."""
        if self.method in ("robust", "certified"):
            return self.relative.get("tol", TOL)
        if self.method == "monotone":
            return self.relative.get("max_step", MAX_STEP)
        return None


def sweep(quick: bool) -> list[Point]:
    """The settings each scene is rendered under: defaults first, then one knob at a time."""
    if quick:
        return [
            Point("robust", "default"),
            Point("robust", "tol 1e-3", {"tol": 1e-3}),
            Point("robust", "max_step 1/10", {"max_step": 1 / 10}),
            Point("robust", "default, aa 2", aa=2),
            Point("monotone", "default"),
            Point("monotone", "max_step 1/200", {"max_step": 1 / 200}),
        ]
    points = [Point("robust", "default"), Point("certified", "default")]
    points += [Point("robust", f"tol {t:g}", {"tol": t}) for t in (1e-2, 1e-4, 1e-6, 1e-12)]
    points += [Point("robust", f"max_step 1/{round(1 / s)}", {"max_step": s}) for s in (1 / 5, 1 / 10, 1 / 20, 1 / 200)]
    points += [Point("robust", f"min_step {s:g}", {"min_step": s}) for s in (1e-3, 1e-4)]
    points += [Point("robust", "max_step 1/10, tol 1e-4", {"max_step": 1 / 10, "tol": 1e-4})]
    points += [Point("robust", f"default, aa {a}", aa=a) for a in (2, 3, 4)]
    points += [Point("monotone", "default")]
    points += [
        Point("monotone", f"max_step 1/{round(1 / s)}", {"max_step": s}) for s in (1 / 10, 1 / 20, 1 / 200, 1 / 1000)
    ]
    points += [Point("monotone", f"min_step {s:g}", {"min_step": s}) for s in (1e-3, 1e-4)]
    points += [Point("newton", "default")] + [Point("newton", f"tol {t:g}", {"tol": t}) for t in (1e-3, 1e-6)]
    return points


def pareto_scenes(hard: bool = False) -> tuple[list[scenes.Spec], list[str]]:
    """The scenes with references, and notes on any left out; `hard` adds the gyroid lattice in a sphere
    (issue 16: thin walls at 30 periods, where robust's largest step misses first hits)."""
    specs, notes = [scenes.SPHERE, scenes.TORUS], []
    missing = scenes.fourier_missing()
    if missing is None:
        specs.append(scenes.schwarz_p())
    else:
        notes.append(f"Schwarz P as fourier(): {missing}")
    specs.append(scenes.EGGCRATE)
    if hard:
        specs.append(scenes.LATTICE)
    return specs, notes


def coverage(spec: scenes.Spec, pixels: int) -> np.ndarray | None:
    """The exact share of each pixel the surface covers, from 8×8 exact rays per pixel (closed forms only)."""
    if spec.exact is None:
        return None
    ex = scenes.exact()
    n = COVERAGE_SAMPLES
    cam = spec.camera
    o, d = ex.pinhole_rays(
        cam["eye"], cam.get("look_at", (0, 0, 0)), cam.get("up", (0, 1, 0)), cam["fov"], n * pixels, n * pixels
    )
    t0, t1, inside = ex.clip_to_box(o, d, (spec.bounds[0],) * 3, (spec.bounds[1],) * 3)
    depth = spec.exact(ex, o, d, np.where(inside, t0, 0.0), np.where(inside, t1, 0.0))
    hit = inside & np.isfinite(depth)
    return hit.reshape(pixels, n, pixels, n).mean(axis=(1, 3))


def _renderer(spec: scenes.Spec, pixels: int, options: dict):
    return lambda: spec.render(pixels, **options)


def lattice_point(point: Point) -> bool:
    """Whether the lattice is swept at this point: not newton (thousands of evaluations a ray there, a minute
    a frame at 128²) and not supersampled (aa buys edges, not the missed walls this scene is for)."""
    return point.method != "newton" and point.aa == 1


def mark_front(rows: list[dict]) -> None:
    """Set row["front"] to "*" where no other row is at least as good in time, p99 error and hit/miss."""
    keys = ("frame_s", "err_p99", "mismatch")
    for row in rows:
        mine = [row[k] for k in keys]
        beaten = any(
            all(o[k] <= v for k, v in zip(keys, mine, strict=True)) and [o[k] for k in keys] != mine
            for o in rows
            if o is not row
        )
        row["front"] = "" if beaten else "*"


def run(quick: bool = False, previous=None, log=print) -> list[Table]:
    missing = scenes.exact_missing()
    specs, notes = pareto_scenes(hard=not quick)
    pixels = QUICK_SIZE if quick else SIZE
    repeats = QUICK_REPEATS if quick else REPEATS
    columns = [
        Column("scene", "scene"),
        Column("method", "method"),
        Column("point", "setting"),
        Column("frame_s", "s/frame", ".4f"),
        Column("evals", "evals/ray", ".1f"),
        Column("err_median", "err median", ".1e"),
        Column("err_p99", "err p99", ".1e"),
        Column("err_max", "err max", ".1e"),
        Column("mismatch", "hit/miss differs", ".2%"),
        Column("coverage_err", "edge err", ".4f"),
        Column("claim", "claims median <", ".0e"),
        Column("within", "ok"),
        Column("front", "front"),
    ]
    table = Table(f"Time against error ({pixels}x{pixels})", columns, notes=notes)
    if missing:
        table.skipped = missing
        return [table]
    for spec in specs:
        ref = scenes.reference(spec, pixels)
        cov = coverage(spec, pixels)
        size = spec.size
        points = [p for p in sweep(quick) if spec is not scenes.LATTICE or lattice_point(p)]
        timed = frames({i: _renderer(spec, pixels, p.options(size)) for i, p in enumerate(points)}, repeats)
        for i, point in enumerate(points):
            m = timed[i]
            r = m["render"]
            err = errors(r.depth, ref.depth, size)
            claim = point.claim()
            row = {
                "scene": spec.name,
                "method": point.method,
                "point": point.label,
                "aa": point.aa,
                **{k: point.relative.get(k) for k in ("tol", "min_step", "max_step")},
                "frame_s": m["frame_s"],
                "march_s": m["march_s"],
                "evals": m["evals"],
                **err,
                "coverage_err": None if cov is None else float(np.abs(r.rgba[..., 3] - cov).mean()),
                "claim": claim,
                "within": "-" if claim is None else ("yes" if err["err_median"] <= max(claim, FLOOR) else "NO"),
            }
            table.rows.append(row)
        mark_front([row for row in table.rows if row["scene"] == spec.name])
        log(f"  pareto: {spec.name} done ({len(points)} points; reference {ref.seconds:.1f} s)")
    if scenes.LATTICE in specs:
        table.notes.append(
            "The gyroid lattice in a sphere is swept without newton and aa; its dense reference (step 1e-4 S) itself "
            "steps over a few walls thinner than its step, so an err max near 3e-2 on it is the reference's, for "
            "every method that finds those walls (bench.hard_scenes checks F's sign around such hits)."
        )
    table.notes += [
        "Errors are fractions of the scene size (the box diagonal), over pixels both hit; 'hit/miss differs' is over "
        "all pixels, silhouettes included. Settings are fractions of the scene size; the defaults are tol 1e-9, "
        "min_step 1e-5, max_step 1/50. 'edge err': mean |alpha - exact coverage| per pixel (8x8 exact samples). "
        "Depth comes from the centre ray, so aa buys edges, not depth. 'front' marks the points no other point "
        "of the scene beats on time, p99 error and hit/miss together (times are noisy: a near tie can flip it).",
    ]
    return [table]
