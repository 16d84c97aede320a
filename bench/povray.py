"""scenes → POV-Ray's isosurface and fsurf on the same rays: times, missed first hits, depth errors, in one table.

`python -m bench.povray [--quick] [--hard [--size N] [--scenes a,b]]`. Each scene (the bounded eggcrate at 256²
and 512², a gyroid lattice in a sphere, a torus) is rendered by POV-Ray
(bench.baselines.povray) at its default accuracy and max_gradient, again at
the max_gradient it reports having found, again after following its advice
until it stops warning of holes, and at the largest |∇F| sampled on a grid
(what an informed user would give), then by fsurf's robust and certified
methods; every depth image is compared with one reference on the same rays
(a dense float64 march, or the closed form where tests/exact.py has one).
Then the whole-process time of POV-Ray writing a lit 256² eggcrate PNG
(issue 19's comparison), beside POV-Ray's fixed cost and `fsurf render`'s.
Then (`hard`, alone with `--hard`) bench.hard_scenes' scenes: POV-Ray at its
defaults and at the max_gradient it reports, beside fsurf robust and
certified, against that module's dense reference march.
"""

from __future__ import annotations

import argparse
import math
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bench import scenes
from bench.baselines.povray import (
    ACCURACY,
    MAX_GRADIENT,
    TIMEOUT_S,
    PovRender,
    depth_resolution,
    povray_missing,
    povray_png_seconds,
    povray_render,
    run_povray,
    scene_rays,
)
from bench.measure import interleaved
from bench.report import Column, Table, markdown
from bench.scenes import Spec, exact_missing
from fsurf.render import render_scene
from fsurf.scene import Scene, scene_from_text

# --- comparing depths --------------------------------------------------------------


def compare(depth: np.ndarray, reference: np.ndarray, size: float, tol: float) -> dict:
    """How a depth image meets a reference: first hits missed, hits too early, and the error on the rest.

    missed: share of the reference's hits where `depth` has none or one more
    than `tol` farther (a later sheet); early: share of all pixels where
    `depth` hits and the reference has nothing, or hits more than `tol`
    nearer; err_*: |depth − reference| / size over the pixels that agree
    within `tol`.
    """
    hit, ref_hit = np.isfinite(depth), np.isfinite(reference)
    with np.errstate(invalid="ignore"):
        diff = depth - reference
        missed = ref_hit & (~hit | (diff > tol))
        early = hit & (~ref_hit | (diff < -tol))
        agree = hit & ref_hit & (np.abs(diff) <= tol)
    err = np.abs(diff[agree]) / size
    if err.size == 0:
        err = np.array([math.nan])
    return {
        "missed": float(missed.sum() / max(ref_hit.sum(), 1)),
        "missed_n": int(missed.sum()),
        "early": float(early.mean()),
        "err_median": float(np.median(err)),
        "err_p99": float(np.percentile(err, 99)),
        "err_max": float(err.max()),
    }


# --- the benchmark ---------------------------------------------------------------

GYROID = scenes.LATTICE
CASES = [(scenes.EGGCRATE, 256), (scenes.EGGCRATE, 512), (GYROID, 256), (scenes.TORUS, 256)]
QUICK_CASES = [(scenes.EGGCRATE, 64), (GYROID, 64), (scenes.TORUS, 64)]
METHODS = ("robust", "certified")
REPEATS, QUICK_REPEATS = 3, 1
SETTLE_ROUNDS = 12  # reruns at the reported max_gradient, as a user would, before giving up
GRADIENT_GRID = 129  # grid points a side for the sampled max |∇F|
TOL = 1e-3  # a hit more than this share of the scene size behind the reference missed the first one
LATENCY_PIXELS = 256


def spec_text(spec: scenes.Spec) -> str:
    """A Spec as fsurf scene text: its equation, box and camera (the rays scenes.reference uses)."""
    lines = [spec.equation, f"bounds {spec.bounds[0]!r}:{spec.bounds[1]!r}"]
    for name in ("eye", "look_at", "up"):
        if name in spec.camera:
            lines.append(f"{name} " + ", ".join(repr(float(v)) for v in spec.camera[name]))
    lines.append(f"fov {spec.camera.get('fov', 40)!r}")
    return "\n".join(lines)


def settle(text: str, pixels: int, first: PovRender, repeats: int) -> list[tuple[float, PovRender]]:
    """Follow POV-Ray's advice as a user would: rerun at the reported max_gradient while it warns of holes.

    Returns (max_gradient given, the render at it) per value tried, the
    first being `first` at the default; it stops at a value where none of
    the `repeats` runs warns of holes, or after SETTLE_ROUNDS.
    """
    steps = [(MAX_GRADIENT, first)]
    while steps[-1][1].advice == "holes" and len(steps) <= SETTLE_ROUNDS:
        given = steps[-1][1].max_gradient
        steps.append((given, povray_render(text, pixels, pixels, max_gradient=given, repeats=repeats)))
    return steps


def sampled_gradient(spec: scenes.Spec, grid: int = GRADIENT_GRID) -> float:
    """The largest |∇F| over a grid³ of the box by central differences: what an informed user would give."""
    axis = np.linspace(spec.bounds[0], spec.bounds[1], grid)
    h = axis[1] - axis[0]
    with np.errstate(all="ignore"):
        values = spec.field(*np.meshgrid(axis, axis, axis, indexing="ij"))
        gradient = np.sqrt(sum(g * g for g in np.gradient(values, h)))
    return float(np.nanmax(gradient))


def _reported(done: PovRender) -> str:
    if done.max_gradient is None:
        return "-"
    said = sum(r is not None for r in done.reports)
    runs = "" if said == len(done.reports) else f", {said} of {len(done.reports)} runs"
    return f"{done.max_gradient:.4g} ({done.advice}{runs})"


def _row(spec, pixels, renderer, depth, ref, **values) -> dict:
    errors = compare(depth, ref, spec.size, TOL * spec.size)
    return {"scene": spec.name, "size": f"{pixels}²", "renderer": renderer, **values, **errors}


def _pov_rows(spec, pixels, ref, repeats) -> tuple[list[dict], list[str]]:
    text = spec_text(spec)
    default = povray_render(text, pixels, pixels, repeats=repeats)
    runs = [("POV-Ray default", MAX_GRADIENT, default)]
    notes = []
    if default.max_gradient is not None:
        runs.append(("POV-Ray at reported", default.max_gradient, None))
        steps = settle(text, pixels, default, repeats)
        if len(steps) > 1:
            runs[-1] = ("POV-Ray at reported", *steps[1])
        if len(steps) > 2:
            runs.append(("POV-Ray settled", *steps[-1]))
        notes.append(
            f"{spec.name} {pixels}²: given → largest reported: "
            + ", ".join(f"{g:.4g} → {_reported(done)}" for g, done in steps)
            + (" (still warning of holes)" if steps[-1][1].advice == "holes" else "")
        )
    runs.append(("POV-Ray at sampled max |∇F|", sampled_gradient(spec), None))
    rows = []
    for name, gradient, done in runs:
        done = done or povray_render(text, pixels, pixels, max_gradient=gradient, repeats=repeats)
        rows.append(
            _row(
                spec,
                pixels,
                name,
                done.depth,
                ref.depth,
                max_gradient=gradient,
                wall_s=done.seconds,
                own_s=done.trace_seconds,
                reported=_reported(done),
            )
        )
        if done.varied:
            notes.append(f"{spec.name} {pixels}² {name}: {done.varied} pixels' depths differed between its runs")
    return rows, notes


def _fsurf_rows(spec, pixels, ref, repeats) -> list[dict]:
    scene = scene_from_text(spec_text(spec)).set("size", (pixels, pixels))
    calls = {m: (lambda m=m: render_scene(scene.set("method", m))) for m in METHODS}
    marches = {m: [] for m in METHODS}

    def timed(m):
        def once():
            r = calls[m]()
            marches[m].append(r.stats["march_s"])
            return r

        return once

    for call in calls.values():
        call()  # compile or load the kernels, untimed
    times, last = interleaved({m: timed(m) for m in METHODS}, repeats)
    rows = []
    for m in METHODS:
        r = last[m]
        if not (np.array_equal(r.origins, ref.origins) and np.array_equal(r.directions, ref.directions)):
            raise RuntimeError(f"fsurf's {m} rays differ from the reference's for {spec.name}")
        rows.append(
            _row(spec, pixels, f"fsurf {m}", r.depth, ref.depth, wall_s=times[m], own_s=statistics.median(marches[m]))
        )
    return rows


# --- the hard scenes (bench.hard_scenes) --------------------------------------------

HARD_SIZE, QUICK_HARD_SIZE = 128, 32
HARD_SETTLE_S = 120.0  # no more reruns at the reported max_gradient once one POV-Ray render takes this long


@dataclass(frozen=True)
class _HardRef:
    origins: np.ndarray
    directions: np.ndarray
    depth: np.ndarray


def hard_spec(scene) -> Spec:
    """A bench.hard_scenes scene as a Spec (its field is numba's, used only by the reference march there)."""
    return Spec(scene.name, scene.equation, scene.bounds, scene.field, camera=dict(scene.camera))


def _hard_reference(scene, pixels: int) -> _HardRef:
    """bench.hard_scenes' dense reference march on the rays fsurf (and the POV-Ray camera) cast."""
    from bench import hard_scenes

    o, d = scene_rays(spec_text(hard_spec(scene)), pixels, pixels)
    depth, _ = hard_scenes.reference(scene, o, d)
    return _HardRef(o, d, depth)


def _hard_pov_rows(spec, pixels, ref, repeats) -> tuple[list[dict], list[str]]:
    """POV-Ray at its defaults, then rerun at each max_gradient it reports while it warns of holes."""
    text = spec_text(spec)
    done = povray_render(text, pixels, pixels, repeats=repeats)
    runs, given = [("POV-Ray default", MAX_GRADIENT, done)], MAX_GRADIENT
    notes = []
    while done.advice == "holes" and len(runs) <= SETTLE_ROUNDS and done.seconds < HARD_SETTLE_S:
        given = done.max_gradient
        done = povray_render(text, pixels, pixels, max_gradient=given, repeats=repeats)
        runs.append(("POV-Ray at reported" if len(runs) == 1 else "POV-Ray settled", given, done))
    if len(runs) > 2:  # the reruns between the first at the reported value and the last: a note, not rows
        notes.append(
            f"{spec.name} {pixels}²: given → largest reported: "
            + ", ".join(f"{g:.4g} → {_reported(r)}" for _, g, r in runs)
            + (" (still warning of holes)" if runs[-1][2].advice == "holes" else "")
        )
        runs = [runs[0], runs[1], runs[-1]]
    sampled = sampled_gradient_of(text)
    if runs[-1][2].seconds < HARD_SETTLE_S:
        runs.append(("POV-Ray at sampled max |∇F|", sampled, None))
    else:
        notes.append(f"{spec.name} {pixels}²: not rerun at the sampled max |∇F| {sampled:.4g} (too slow)")
    rows = []
    for name, g, r in runs:
        r = r or povray_render(text, pixels, pixels, max_gradient=g, repeats=repeats)
        values = dict(max_gradient=g, wall_s=r.seconds, own_s=r.trace_seconds, reported=_reported(r))
        rows.append(_row(spec, pixels, name, r.depth, ref.depth, **values))
    return rows, notes


def sampled_gradient_of(text: str, grid: int = GRADIENT_GRID) -> float:
    """`sampled_gradient` for scene text: F sampled on a grid³ of its box by fsurf's own kernel."""
    from fsurf.app.sampling import sample

    data, box = sample(text, grid)
    steps = [(hi - lo) / (grid - 1) for lo, hi in box]
    with np.errstate(all="ignore"):
        gradient = np.sqrt(sum(g * g for g in np.gradient(data, *steps)))
    return float(np.nanmax(gradient))


def hard(pixels: int = HARD_SIZE, repeats: int = 1, chosen=None, log=print) -> Table:
    """POV-Ray's isosurface on bench.hard_scenes' scenes, beside fsurf robust and certified, on the same rays,
    all judged against hard_scenes' dense reference march; skipped where `povray` is not on the PATH."""
    from bench import hard_scenes

    columns = [
        Column("scene", "scene"),
        Column("renderer", "renderer"),
        Column("max_gradient", "max_gradient", ".4g"),
        Column("wall_s", "wall s", ".3f"),
        Column("own_s", "trace/march s", ".3f"),
        Column("reported", "reports"),
        Column("missed_n", "missed first hits", "d"),
        Column("missed", "missed share", ".3%"),
        Column("early", "early hits", ".3%"),
        Column("err_median", "err median / S", ".2e"),
        Column("err_p99", "err p99 / S", ".2e"),
        Column("err_max", "err max / S", ".2e"),
    ]
    table = Table(f"POV-Ray's isosurface on the hard scenes ({pixels}x{pixels})", columns)
    table.skipped = povray_missing() or exact_missing()
    if table.skipped:
        return table
    for scene in chosen or hard_scenes.SCENES:
        spec = hard_spec(scene)
        log(f"{spec.name} {pixels}²: reference", flush=True)
        ref = _hard_reference(scene, pixels)
        log(f"{spec.name} {pixels}²: POV-Ray", flush=True)
        rows, notes = _hard_pov_rows(spec, pixels, ref, repeats)
        table.rows += rows
        table.notes += notes
        log(f"{spec.name} {pixels}²: fsurf", flush=True)
        table.rows += _fsurf_rows(spec, pixels, ref, max(repeats, 3))
    for row in table.rows:
        row["size"] = f"{pixels}²"
    table.notes.append(
        f"POV-Ray {_povray_version()}, accuracy {ACCURACY} (its default), +WT{os.cpu_count()}, F translated by "
        "bench.baselines.povray (abs, max, min, sqrt, sin, cos and the nonic's powers as POV-Ray functions); "
        f"medians of {repeats} POV-Ray processes and {max(repeats, 3)} fsurf renders. 'default': max_gradient "
        f"{MAX_GRADIENT}; 'at reported': the max_gradient its first run said it found; 'settled': rerun at each "
        f"reported value while it warns of holes (at most {SETTLE_ROUNDS} times, none once a render takes "
        f"{HARD_SETTLE_S:g} s); 'sampled max |∇F|': the largest gradient on a {GRADIENT_GRID}³ grid of the box "
        "(central differences of fsurf's samples), what an informed user would give. Judged against "
        "bench.hard_scenes' dense reference march on the same rays "
        f"(step {hard_scenes.DENSE_STEP:g} S); missed: the renderer has no hit or one more than {TOL:g} S beyond "
        f"the reference's (POV-Ray's hits lie up to accuracy = {ACCURACY} beyond the surface, so a tighter "
        f"tolerance would count them all); err: over the pixels within {TOL:g} S. S = the box diagonal. Load "
        "average at the end: " + ", ".join(f"{v:.2f}" for v in os.getloadavg()) + "."
    )
    return table


def latency(repeats: int) -> list[str]:
    """Whole-process seconds: POV-Ray writing a lit 256² eggcrate PNG, an empty POV-Ray scene, `fsurf render`."""
    text = spec_text(scenes.EGGCRATE)
    n = LATENCY_PIXELS
    lines = [
        f"POV-Ray whole process, lit 8-bit PNG of the eggcrate at {n}² (max_gradient {MAX_GRADIENT}, one "
        f"shadowless light, +Q9, no antialiasing): {povray_png_seconds(text, n, n, MAX_GRADIENT, repeats):.3f} s "
        f"(median of {repeats})"
    ]
    with tempfile.TemporaryDirectory(prefix="fsurf-povray-") as folder:
        empty = "#version 3.7;\nglobal_settings { assumed_gamma 1.0 }\nsphere { <0, 0, 10>, 1 pigment { rgb 1 } }\n"
        seconds = [run_povray(empty, 1, 1, Path(folder), depth=False).seconds for _ in range(repeats)]
        lines.append(f"POV-Ray whole process for a 1×1 sphere (its fixed cost): {statistics.median(seconds):.3f} s")
        command = [sys.executable, "-m", "fsurf", "render", scenes.EGGCRATE.equation, "--bounds", "-5:5"]
        command += ["--eye", "12,9,15", "--fov", "40", "--size", f"{n}x{n}", "-o", str(Path(folder) / "fsurf.png")]
        subprocess.run(command, capture_output=True, check=True, timeout=TIMEOUT_S)  # fill the caches
        seconds = []
        for _ in range(repeats):
            start = time.perf_counter()
            subprocess.run(command, capture_output=True, check=True, timeout=TIMEOUT_S)
            seconds.append(time.perf_counter() - start)
        lines.append(f"`fsurf render` whole process, same PNG, warm caches: {statistics.median(seconds):.3f} s")
    lines.append("load average (1, 5, 15 min) at the end: " + ", ".join(f"{v:.2f}" for v in os.getloadavg()))
    return lines


def measure(cases, repeats: int, log=print) -> Table:
    columns = [
        Column("scene", "scene"),
        Column("size", "size"),
        Column("renderer", "renderer"),
        Column("max_gradient", "max_gradient", ".4g"),
        Column("wall_s", "wall s", ".3f"),
        Column("own_s", "trace/march s", ".3f"),
        Column("reported", "reports"),
        Column("missed", "missed first hits", ".3%"),
        Column("early", "early hits", ".3%"),
        Column("err_median", "err median / S", ".2e"),
        Column("err_p99", "err p99 / S", ".2e"),
        Column("err_max", "err max / S", ".2e"),
    ]
    table = Table("POV-Ray's isosurface against fsurf on the same rays", columns)
    if exact_missing():
        table.skipped = exact_missing()
        return table
    pov_missing = povray_missing()
    for spec, pixels in cases:
        log(f"{spec.name} {pixels}²: reference", flush=True)
        ref = scenes.reference(spec, pixels)
        if pov_missing is None:
            o, d = scene_rays(spec_text(spec), pixels, pixels)
            if not (np.array_equal(o, ref.origins) and np.array_equal(d, ref.directions)):
                raise RuntimeError(f"the POV-Ray camera was built for other rays than the reference's ({spec.name})")
            log(f"{spec.name} {pixels}²: POV-Ray", flush=True)
            rows, notes = _pov_rows(spec, pixels, ref, repeats)
            table.rows += rows
            table.notes += notes
        log(f"{spec.name} {pixels}²: fsurf", flush=True)
        table.rows += _fsurf_rows(spec, pixels, ref, repeats)
    if pov_missing:
        table.notes.append(f"POV-Ray rows {pov_missing}")
    else:
        table.notes.append(
            f"POV-Ray {_povray_version()}, accuracy {ACCURACY} (its default, an absolute distance), "
            f"+WT{os.cpu_count()}; "
            f"medians of {repeats}; wall s: the povray process (start-up, parse, 16-bit PNG) or fsurf's whole "
            "render call in this process (kernel from memory); trace/march s: POV-Ray's own Trace Time, fsurf's "
            "march_s. 'reports': the largest max_gradient POV-Ray said it found in those runs "
            "and whether it warned of holes or advised a lower value for speed (- when it said nothing); 'settled': "
            "rerun at each reported value while it warns of holes; 'sampled max |∇F|': the largest gradient on a "
            f"{GRADIENT_GRID}³ grid of the box."
        )
    table.notes.append(
        f"Against {'the exact torus and ' if any(s is scenes.TORUS for s, _ in cases) else ''}a dense float64 "
        f"reference march on fsurf's rays (step {scenes.DENSE_STEP:g} S); missed: share of the reference's hits "
        f"where the renderer has none or one more than {TOL:g} S farther; early: share of pixels hit more than "
        f"{TOL:g} S nearer than the reference, or where it has none; err: over the pixels within {TOL:g} S. "
        f"S = the box diagonal. Depth read back from POV-Ray resolves about "
        + ", ".join(f"{depth_resolution(_scene_of(s))[1] / s.size:.1e} S ({s.name})" for s, _ in _unique(cases))
        + "."
    )
    return table


def _scene_of(spec) -> Scene:
    return scene_from_text(spec_text(spec))


def _unique(cases):
    return list({spec.name: (spec, pixels) for spec, pixels in cases}.values())


def _povray_version() -> str:
    done = subprocess.run(["povray", "--version"], capture_output=True, text=True, timeout=60)
    match = re.search(r"POV-Ray (\S+)", done.stdout + done.stderr)
    return match.group(1) if match else "(version unknown)"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.povray", description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="64² images, one repeat (a smoke test)")
    parser.add_argument("--hard", action="store_true", help="only the hard scenes (bench.hard_scenes)")
    parser.add_argument("--size", type=int, default=None, help=f"the hard scenes' size (default {HARD_SIZE})")
    parser.add_argument("--scenes", default="", help="comma-separated words of hard scene names (default: all)")
    args = parser.parse_args(argv)
    log = lambda *a, **k: print(*a, file=sys.stderr, **k)  # noqa: E731
    cases, repeats = (QUICK_CASES, QUICK_REPEATS) if args.quick else (CASES, REPEATS)
    if not args.hard:
        print(markdown(measure(cases, repeats, log=log)))
        if povray_missing() is None:
            print("\n".join(latency(repeats)))
    from bench import hard_scenes

    words = [w.strip().lower() for w in args.scenes.split(",") if w.strip()]
    chosen = [s for s in hard_scenes.SCENES if not words or any(w in s.name.lower() for w in words)]
    pixels = args.size or (QUICK_HARD_SIZE if args.quick else HARD_SIZE)
    print(markdown(hard(pixels, 1, chosen, log=log)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
