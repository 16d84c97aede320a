"""big inputs → what they cost: long polynomials, images too big to hold, fourier() data that large (issue 18).

- Parse: 10 … 10,000 distinct monomials and 10,000 pasted terms, each in
  new processes: the plain-polynomial scanner (fsurf.lang.plain), and the
  grammar alone beside it.
- Terms: a polynomial of n distinct monomials (n = 10 … 10,000, the lowest
  total degree that has n of them), each in a new process with a warm cache:
  parse, kernel generation (sympy → source), compile or load, and the first
  image, with a log-log fit of each against n. Beside them, the issue's two
  cases: 200 and 1,000 pasted terms of degree ≤ 12 (repeats summed), to a
  first 512² image.
- Image size: peak memory of `fsurf render` of a sphere (TIFF, streamed to
  the file) from 1024² up, untiled where the frame fits this machine and
  estimated where it would not, and with the machine's free memory pretended
  to be 1 GiB, so that larger frames tile on their own.
- fourier() data: peak memory and preparation time of a render of an
  N³ float64 distance field (N = 32 … 296; 207 MB at 296³), and of
  `terms=125, select=lowest` of the largest.

Every case runs in its own process; memory is that process's peak (VmHWM,
reset after imports) over its resident size before the work.
"""

from __future__ import annotations

import json
import math
import os
import random
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from bench.report import Column, Table

TERMS, QUICK_TERMS = (10, 100, 1000, 10_000), (10, 100)
TERMS_IMAGE = 128  # first-image size for the scaling table (10,000 monomials are marched, degree 38)
PASTED = ((200, 3.0), (1000, 10.0))  # (terms, the goal in seconds) for a first 512² image
IMAGES, QUICK_IMAGES = (1024, 2048, 4096, 8192, 16384), (256, 512)  # 16384², tiled: about 15 minutes here
PRETEND_FREE = 2**30
FOURIER, QUICK_FOURIER = (32, 64, 128, 200, 296), (16, 32)

CHILD = r"""
import json, os, sys, time
start = time.perf_counter()
job = json.loads(sys.stdin.read())


def status_mb(key):
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith(key + ":"):
                return int(line.split()[1]) / 1024
    return float("nan")


def reset_peak():
    with open("/proc/self/clear_refs", "w") as fh:
        fh.write("5")


out = {}
if job.get("pretend_free"):
    from fsurf import memory
    memory.free_memory = lambda: job["pretend_free"]
if job["kind"] == "terms":
    import fsurf
    from fsurf.kernels import surface
    from fsurf.lang.parse import parse
    from fsurf.render import render
    c, t = time.process_time(), time.perf_counter(); equation = parse(job["text"])[0][-1]
    out["parse_s"], out["parse_cpu_s"] = time.perf_counter() - t, time.process_time() - c
    t = time.perf_counter(); source = surface._generated(equation.expr, equation.parameters, equation.text)[0]
    out["generate_s"] = time.perf_counter() - t
    out["source_lines"] = source.count("\n")
    t = time.perf_counter(); kernel = surface.compile_surface(equation.expr, equation.parameters, equation.text)
    out["load_s"] = time.perf_counter() - t
    out["cached"] = kernel.cached
    c, t = time.process_time(), time.perf_counter()
    r = render(job["text"], width=job["px"], height=job["px"], bounds=job["bounds"])
    out["render_s"], out["render_cpu_s"] = time.perf_counter() - t, time.process_time() - c
    out["solver"] = r.stats["solver"]
    out["method"] = r.stats["method"]
    out["compile_s"] = r.stats["compile_s"]  # the marcher's kernels (the certified marcher's interval kernels) too
    out["march_s"] = r.stats["march_s"]
    out["interval_evals"] = r.stats.get("interval_evals_per_ray_mean", 0.0)
    out["unproven"] = r.stats.get("unproven_fraction", 0.0)
    out["process_s"] = time.perf_counter() - start
elif job["kind"] == "first":  # a new process to its first image, as `fsurf render` does it
    from fsurf.render import render
    c = time.process_time()
    r = render(job["text"], width=job["px"], height=job["px"], bounds=job["bounds"])
    out = {k: v for k, v in r.stats.items() if isinstance(v, (int, float, str))}
    out["cpu_s"] = time.process_time() - c  # every thread's: on an idle 2-core machine, wall is about half of it
    out["process_s"] = time.perf_counter() - start
elif job["kind"] == "image":
    import io, contextlib
    from fsurf.ui import cli
    with contextlib.redirect_stdout(io.StringIO()):  # imports and compiled code loaded before the peak is taken
        cli.main(job["argv"][:2] + ["--size", "16x16", "-o", job["argv"][-1]])
    before = status_mb("VmRSS"); reset_peak()
    err = io.StringIO()
    t = time.perf_counter()
    with contextlib.redirect_stderr(err):
        out["status"] = cli.main(job["argv"])
    out["seconds"] = time.perf_counter() - t
    out["message"] = err.getvalue().strip().splitlines()[-1] if err.getvalue().strip() else ""
    out["rss_mb"], out["peak_mb"] = before, status_mb("VmHWM")
elif job["kind"] == "fourier":
    import fsurf
    fsurf.render(job["warm"], width=16, height=16, bounds=(-1, 1))  # the same kernel code: loaded before the peak
    before = status_mb("VmRSS"); reset_peak()
    t = time.perf_counter()
    r = fsurf.render(job["text"], width=job["px"], height=job["px"], bounds=(-1, 1))
    out["seconds"] = time.perf_counter() - t
    out["prepare_s"], out["compile_s"] = r.stats["prepare_s"], r.stats["compile_s"]
    out["describe"] = r.kernel.fourier[0].describe() if r.kernel.fourier else ""
    out["rss_mb"], out["peak_mb"] = before, status_mb("VmHWM")
print(json.dumps(out))
"""


def child(job: dict, env: dict | None = None, timeout: float = 1800) -> dict:
    start = time.perf_counter()
    done = subprocess.run(
        [sys.executable, "-c", CHILD],
        input=json.dumps(job),  # not an argument: 10,000 monomials are longer than one may be
        capture_output=True,
        text=True,
        env={**os.environ, **(env or {})},
        timeout=timeout,
    )
    if done.returncode != 0:
        raise RuntimeError(done.stderr.strip().splitlines()[-1] if done.stderr.strip() else "child failed")
    return {**json.loads(done.stdout.strip().splitlines()[-1]), "wall_s": time.perf_counter() - start}


# ---- long polynomials ---------------------------------------------------------------------


def distinct_polynomial(n: int, seed: int = 1) -> tuple[str, int]:
    """n distinct monomials of the lowest total degree that has n of them, random coefficients; and that degree."""
    degree = 0
    while math.comb(degree + 3, 3) < n:
        degree += 1
    every = [(i, j, d - i - j) for d in range(degree + 1) for i in range(d + 1) for j in range(d - i + 1)]
    rng = random.Random(seed)
    chosen = rng.sample(every, n)
    parts = []
    for exponents in chosen:
        powers = [f"{v}^{e}" if e > 1 else v for v, e in zip("xyz", exponents, strict=True) if e]
        parts.append(("-" if rng.random() < 0.3 else "+") + " " + "*".join([str(rng.randint(1, 9)), *powers]))
    return " ".join(parts).lstrip("+ ") + " = 1", degree


def pasted_polynomial(terms: int, seed: int = 7) -> str:
    """The issue's case: `terms` random monomials of degree ≤ 12, repeats allowed (tests/lang/test_long_input.py)."""
    rng = random.Random(seed)
    out = []
    for _ in range(terms):
        d = rng.randint(0, 12)
        i = rng.randint(0, d)
        j = rng.randint(0, d - i)
        powers = [f"{v}^{e}" if e > 1 else v for v, e in zip("xyz", (i, j, d - i - j), strict=True) if e]
        out.append(("-" if rng.random() < 0.3 else "+") + " " + "*".join([str(rng.randint(1, 9)), *powers]))
    return " ".join(out).lstrip("+ ") + " = 1"


def slope(xs, ys) -> float:
    """The least-squares exponent of y against x on a log-log scale."""
    lx, ly = np.log(np.asarray(xs, float)), np.log(np.maximum(np.asarray(ys, float), 1e-6))
    return float(np.polyfit(lx, ly, 1)[0])


def terms_tables(quick: bool, log) -> list[Table]:
    sizes = QUICK_TERMS if quick else TERMS
    px = 32 if quick else TERMS_IMAGE
    rows = []
    with tempfile.TemporaryDirectory(prefix="fsurf-bench-inputs-") as cache:
        env = {"FSURF_CACHE_DIR": cache}
        cold = child({"kind": "terms", "text": distinct_polynomial(300, seed=99)[0], "px": 16, "bounds": [-1, 1]}, env)
        for n in sizes:
            text, degree = distinct_polynomial(n)
            r = child({"kind": "terms", "text": text, "px": px, "bounds": [-1, 1]}, env)
            rows.append({"n": n, "degree": degree, "chars": len(text), **r})
            log(f"  inputs: {n} monomials done")
        first = []
        for terms, goal in PASTED if not quick else ((200, 3.0),):
            text = pasted_polynomial(terms)
            size = 64 if quick else 512
            r = child({"kind": "first", "text": text, "px": size, "bounds": [-1.5, 1.5]}, env)
            first.append({"terms": terms, "goal": goal, "px": f"{size}²", **r})
            log(f"  inputs: {terms} pasted terms, first image done")
    keys = ("parse_s", "parse_cpu_s", "generate_s", "render_s", "render_cpu_s")
    fits = {key: slope([r["n"] for r in rows[1:]], [r[key] for r in rows[1:]]) for key in keys}
    scaling = Table(
        "Long polynomials: time against the number of monomials",
        [
            Column("n", "monomials", ","),
            Column("degree", "degree", "d"),
            Column("chars", "characters", ","),
            Column("parse_s", "parse s", ".3f"),
            Column("parse_cpu_s", "parse CPU s", ".3f"),
            Column("generate_s", "generate s", ".3f"),
            Column("source_lines", "kernel lines", "d"),
            Column("load_s", "compile/load s", ".3f"),
            Column("render_s", f"first {px}² image s", ".2f"),
            Column("render_cpu_s", "its CPU s", ".2f"),
            Column("compile_s", "of it: kernels s", ".2f"),
            Column("march_s", "of it: march s", ".2f"),
            Column("interval_evals", "interval evals / ray", ".1f"),
            Column("unproven", "unproven", ".3f"),
            Column("process_s", "process s", ".2f"),
            Column("solver", "solver"),
        ],
        rows,
        [
            f"Fitted exponents (log-log least squares over n = 100 … 10,000; 10 is start-up): parse "
            f"{fits['parse_s']:.2f} (CPU {fits['parse_cpu_s']:.2f}), generation {fits['generate_s']:.2f}, first image "
            f"{fits['render_s']:.2f} (CPU {fits['render_cpu_s']:.2f}). "
            "Each n in a new process with a warm cache (a long numeric polynomial's kernels, the point kernel, the "
            "polynomial solver's and the certified marcher's interval kernels, are the same for all of them: loaded, "
            "not compiled; 10 monomials is below the table's threshold and is generated code); "
            f"the cache was warmed by a 300-monomial polynomial first, which took {cold['load_s']:.1f} s to compile "
            f"the table kernels (once per machine) and {cold['process_s']:.1f} s in all. 'first image' includes "
            "parsing again and the marcher's or solver's load."
        ],
    )
    pasted = Table(
        "Pasted polynomials: a new process to its first image",
        [
            Column("terms", "terms (degree ≤ 12)", ","),
            Column("px", "image"),
            Column("parse_s", "parse s", ".3f"),
            Column("compile_s", "compile s", ".3f"),
            Column("march_s", "march s", ".2f"),
            Column("total_s", "render s", ".2f"),
            Column("cpu_s", "render CPU s", ".2f"),
            Column("process_s", "process s", ".2f"),
            Column("goal", "goal s", ".0f"),
            Column("solver", "solver"),
        ],
        first,
        [
            "The issue's goal is the first image; 'process s' adds interpreter start-up and imports. 'render CPU s' "
            "sums both cores' threads: on an idle 2-core machine the render's wall time would be about half of it."
        ],
    )
    return [scaling, pasted]


PARSE_CHILD = r"""
import json, sys, time
from unittest import mock
from fsurf.lang import parse as parsing
from fsurf.lang import plain
from fsurf.lang.statements import Env
text = sys.stdin.read()
c, t = time.process_time(), time.perf_counter(); parsing.parse(text)
out = {"parse_s": time.perf_counter() - t, "parse_cpu_s": time.process_time() - c}
out["scanner"] = plain.equation(text, Env()) is not None
with mock.patch.object(parsing, "_plain_equation", lambda text, env: None):  # the grammar alone, as before
    parsing.parse("sin(x) = 1")
    c = time.process_time(); parsing.parse(text); out["grammar_cpu_s"] = time.process_time() - c
print(json.dumps(out))
"""


def parse_table(quick: bool, log, runs: int = 3) -> Table:
    """Parse time of long polynomials, each in new processes (the median of `runs`): the scanner, and the grammar."""
    cases = [(f"{n:,} distinct", distinct_polynomial(n)[0]) for n in (QUICK_TERMS if quick else TERMS)]
    cases.append(("10,000 pasted (445 distinct)", pasted_polynomial(10_000)))
    rows = []
    for name, text in cases:
        done = []
        for _ in range(1 if quick else runs):
            run = subprocess.run([sys.executable, "-c", PARSE_CHILD], input=text, capture_output=True, text=True)
            if run.returncode != 0:
                raise RuntimeError(run.stderr.strip().splitlines()[-1] if run.stderr.strip() else "child failed")
            done.append(json.loads(run.stdout.strip().splitlines()[-1]))
        middle = {k: float(np.median([d[k] for d in done])) for k in ("parse_s", "parse_cpu_s", "grammar_cpu_s")}
        rows.append({"case": name, "chars": len(text), "scanner": "yes" if done[0]["scanner"] else "no", **middle})
        log(f"  inputs: parse {name} done")
    return Table(
        "Long polynomials: parse time",
        [
            Column("case", "monomials"),
            Column("chars", "characters", ","),
            Column("scanner", "read by the scanner"),
            Column("parse_s", "parse s", ".3f"),
            Column("parse_cpu_s", "parse CPU s", ".3f"),
            Column("grammar_cpu_s", "grammar alone CPU s", ".3f"),
        ],
        rows,
        [
            "`fsurf.lang.parse.parse` in a new process (the median of three), then in the same process the grammar "
            "alone (the scanner switched off, the parser already built): what every long polynomial cost before "
            "fsurf.lang.plain. The goal is under a second for 10,000 terms."
        ],
    )


# ---- image size --------------------------------------------------------------------------


def image_table(quick: bool, log) -> Table:
    from fsurf.memory import free_memory, gib
    from fsurf.render import frame_bytes, frame_fits

    rows = []
    with tempfile.TemporaryDirectory(prefix="fsurf-bench-images-") as folder:
        for px in QUICK_IMAGES if quick else IMAGES:
            out = str(Path(folder) / "sphere.tif")
            argv = ["render", "x^2 + y^2 + z^2 = 1", "--size", f"{px}x{px}", "--bounds", "-1.2:1.2", "-o", out]
            row = {"px": f"{px}²", "estimate_gb": frame_bytes(px * px) / 1e9}
            if frame_fits(px, px):
                r = child({"kind": "image", "argv": argv})
                row.update(untiled_mb=r["peak_mb"] - r["rss_mb"], untiled_s=r["seconds"])
            else:
                row["untiled_mb"] = None
                row["untiled_note"] = (
                    f"not run untiled: about {gib(frame_bytes(px * px))}, above 60% of the {gib(free_memory())} free, "
                    "so fsurf tiles it on its own here too"
                )
            r = child({"kind": "image", "argv": argv, "pretend_free": PRETEND_FREE})
            row.update(tiled_mb=r["peak_mb"] - r["rss_mb"], tiled_s=r["seconds"], tiled_note=r["message"] or "-")
            rows.append(row)
            log(f"  inputs: {px}² image done")
            Path(out).unlink(missing_ok=True)
    return Table(
        "Peak memory against image size, with and without automatic tiling",
        [
            Column("px", "image"),
            Column("estimate_gb", "estimate GB", ".2f"),
            Column("untiled_mb", "untiled peak MB", ".0f"),
            Column("untiled_s", "untiled s", ".1f"),
            Column("tiled_mb", "1 GiB free: peak MB", ".0f"),
            Column("tiled_s", "1 GiB free: s", ".1f"),
            Column("tiled_note", "what fsurf said"),
        ],
        rows,
        [
            "`fsurf render 'x^2 + y^2 + z^2 = 1' --size NxN --bounds -1.2:1.2 -o sphere.tif`, each in a new process. "
            "Untiled: the machine as it is; a frame above 60% of its free memory would tile on its own too. "
            "'1 GiB free': fsurf.memory.free_memory pretended 1 GiB, so every frame above 0.6 GiB tiles on its own, "
            "in the process. Peak: VmHWM less the resident size before the command, in a process that rendered "
            "16² first (imports and compiled code loaded)."
            + "".join(f" {r['px']}: {r['untiled_note']}." for r in rows if r.get("untiled_note"))
        ],
    )


# ---- fourier() data ------------------------------------------------------------------------


def fourier_table(quick: bool, log) -> Table:
    rows = []
    with tempfile.TemporaryDirectory(prefix="fsurf-bench-fourier-") as folder:
        sizes = QUICK_FOURIER if quick else FOURIER
        cases = [(n, "") for n in sizes] + ([(sizes[-1], ", terms=125, select=lowest")] if not quick else [])
        for n, options in cases:
            path = Path(folder) / f"field{n}.npy"
            if not path.exists():
                x = np.linspace(-1.0, 1.0, n)
                field = np.empty((n, n, n))
                for i in range(n):  # a plane at a time: the benchmark's own memory stays small
                    field[i] = np.sqrt(x[i] ** 2 + x[:, None] ** 2 + x[None, :] ** 2)
                np.save(path, field)
                del field
            text = f'fourier("{path}", box=-1:1{options}) = 0.6'
            warm = Path(folder) / "warm.npy"
            np.save(warm, np.ones((4, 4, 4)))
            warm_text = f'fourier("{warm}", box=-1:1{options}) = 0.6'
            r = child({"kind": "fourier", "text": text, "warm": warm_text, "px": 64 if quick else 128})
            rows.append(
                {
                    "n": f"{n}³{options.replace(', ', ' ')}",
                    "file_mb": path.stat().st_size / 1e6,
                    "peak_mb": r["peak_mb"] - r["rss_mb"],
                    "ratio": (r["peak_mb"] - r["rss_mb"]) * 2**20 / path.stat().st_size,
                    "prepare_s": r["prepare_s"],
                    "compile_s": r["compile_s"],
                    "seconds": r["seconds"],
                    "how": r["describe"].split(": ", 1)[-1],
                }
            )
            log(f"  inputs: fourier {n}³{options} done")
    return Table(
        "fourier() data: peak memory and time against the data's size",
        [
            Column("n", "data"),
            Column("file_mb", "file MB", ".1f"),
            Column("peak_mb", "peak MB", ".0f"),
            Column("ratio", "peak / file", ".1f"),
            Column("prepare_s", "prepare data s", ".2f"),
            Column("compile_s", "compile s", ".2f"),
            Column("seconds", "render s", ".1f"),
            Column("how", "series"),
        ],
        rows,
        [
            '`fourier("fieldN.npy", box=-1:1) = 0.6` (a float64 distance field) rendered at 128², each in a new '
            "process that rendered a 4³ file first (the same kernel code): peak is VmHWM less the resident size "
            "before the render, so it includes loading the file. "
            "Issue 18 measured 7.6 GB for the 296³ file, and 23.5 GB for terms=125 select=lowest, before."
        ],
    )


def run(quick: bool = False, previous=None, log=print) -> list[Table]:
    tables = [parse_table(quick, log), *terms_tables(quick, log)]
    tables.append(image_table(quick, log))
    tables.append(fourier_table(quick, log))
    return tables


if __name__ == "__main__":
    from bench import report

    chosen = {"parse": parse_table, "terms": terms_tables, "images": image_table, "fourier": fourier_table}
    parts = sys.argv[1:] or list(chosen)
    unknown = [p for p in parts if p not in chosen]
    if unknown:
        wanted = "-h" in parts or "--help" in parts
        print(f"usage: python -m bench.inputs [{' | '.join(chosen)}] ...  (default: all of them)", file=sys.stderr)
        if not wanted:
            print(f"unknown part {unknown[0]!r}", file=sys.stderr)
        sys.exit(0 if wanted else 2)
    for name in parts:
        made = chosen[name](False, print)
        for table in made if isinstance(made, list) else [made]:
            print(report.markdown(table))
