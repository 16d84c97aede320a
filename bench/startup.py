"""new processes → issue 19's start-up figures, side by side: a cached render, a new equation, imports, shading,
a machine's first render.

    python -m bench.startup [--quick] [--repeats N]

Whole processes, as a user runs them (the `fsurf` command beside this
interpreter), each figure the median of `repeats` runs (5 unless told):

- a new process to a cached 256² PNG of the eggcrate (kernel and marchers in
  the cache), beside POV-Ray's whole process for the same lit PNG when
  `povray` is installed, the two run in turns so the machine's load hits
  both alike;
- the same with a new equation each time (a constant never seen before: the
  kernel is generated and compiled, the marchers come from the cache);
- both again with `fsurf serve` running (fsurf.ui.serve): the new process is
  then a client that hands its command to the warm server;
- the imports of that cached render (`python -X importtime`), by package;
- shading at 512² (the compiled pass alone, in this process);
- a machine's first render: a new process with empty caches (fsurf's and
  numba's) until the eggcrate's 512² PNG is written.

The machine is shared: the load average is reported before and after.
"""

from __future__ import annotations

import argparse
import collections
import os
import re
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench.report import Column, Table, markdown, text

EGGCRATE = "sin(x) sin(y) sin(z) = -0.1"
GOALS = {"cached": 0.8, "new": 1.5, "shade_ms": 15.0, "first": 5.0}
CACHED_PIXELS, SHADE_PIXELS, FIRST_PIXELS = 256, 512, 512
PACKAGES = ("sympy", "mpmath", "numba", "llvmlite", "numpy", "lark", "OpenImageIO", "fsurf")


def fsurf_command() -> list[str]:
    """The `fsurf` console script beside this interpreter (what a user types), else `python -m fsurf`."""
    script = Path(sys.executable).with_name("fsurf")
    return [str(script)] if script.exists() else [sys.executable, "-m", "fsurf"]


def render_command(equation: str, pixels: int, out: Path) -> list[str]:
    return [*fsurf_command(), "render", equation, "--bounds", "-5:5", "--size", f"{pixels}x{pixels}", "-o", str(out)]


CPU: list[float] = []  # each run's CPU seconds (user + system), in the order `wall` ran them


def user_env(extra: dict | None = None) -> dict:
    """The environment a user's process has: this one's, but writing bytecode (an installed package has its .pyc;
    with PYTHONDONTWRITEBYTECODE set, as on some build machines, every process compiles fsurf's sources again),
    and never handing its command to a `fsurf serve` (unless `extra` says FSURF_SERVER)."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    return {**env, "FSURF_SERVER": "0", **(extra or {})}


class Server:
    """A `fsurf serve` of this benchmark's own (keyed by a variable no other process has), its log in a file."""

    def __init__(self, folder: Path):
        self.env = {"FSURF_SERVER": "1", "FSURF_BENCH_SERVER": f"{os.getpid()}-{time.time_ns()}"}
        self.log = Path(folder) / "serve.log"
        with open(self.log, "w") as log:
            command = [*fsurf_command(), "serve", "--idle", "30"]
            self.proc = subprocess.Popen(command, stdout=log, stderr=log, env=user_env(self.env))
        deadline = time.monotonic() + 600
        while "ready on" not in self.log.read_text():
            if self.proc.poll() is not None or time.monotonic() > deadline:
                self.stop()
                raise RuntimeError(f"fsurf serve did not start:\n{self.log.read_text()}")
            time.sleep(0.05)

    def served(self) -> int:
        return len(re.findall(r"^fsurf serve: \w+ in .* → 0 in", self.log.read_text(), re.MULTILINE))

    def stop(self) -> None:
        self.proc.terminate()
        try:
            self.proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            self.proc.kill()


def wall(command: list[str], env: dict | None = None) -> float:
    """The wall seconds of one whole process; its CPU seconds go to CPU (a loaded machine stretches wall time,
    CPU time much less, so the two together say how much of a figure is the load)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    subprocess.run(command, capture_output=True, check=True, timeout=1800, env=user_env(env))
    seconds = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    CPU.append(after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime)
    return seconds


def cpu_of(runs: int) -> str:
    """The median CPU seconds of the last `runs` processes `wall` ran."""
    return f"CPU {statistics.median(CPU[-runs:]):.2f} s"


def imports(command: list[str]) -> dict[str, float]:
    """Seconds of import (self time) by top-level package for one run of `command` under -X importtime."""
    env = user_env({"PYTHONPROFILEIMPORTTIME": "1"})
    done = subprocess.run(command, capture_output=True, text=True, check=True, timeout=600, env=env)
    by = collections.Counter()
    for line in done.stderr.splitlines():
        match = re.match(r"import time:\s+(\d+) \|\s+\d+ \|(\s*)(\S+)", line)
        if match:
            by[match[3].split(".")[0]] += int(match[1]) / 1e6
    return dict(by)


def shading_ms(repeats: int) -> tuple[float, float]:
    """(median ms of the compiled shading pass at 512², median of the renders' own shade_s in ms)."""
    import numpy as np

    import fsurf
    from fsurf import shade

    r = fsurf.render(EGGCRATE, width=SHADE_PIXELS, height=SHADE_PIXELS)
    t = np.where(r.hit, r.depth, np.inf)
    grad, basis = np.nan_to_num(r.normal), (r.camera or r.scene.camera).basis()
    times = []
    for _ in range(max(5, 4 * repeats)):
        start = time.perf_counter()
        shade.shade(t, grad, r.directions, basis)
        times.append(time.perf_counter() - start)
    stage = [fsurf.render(EGGCRATE, width=SHADE_PIXELS, height=SHADE_PIXELS).stats["shade_s"] for _ in range(repeats)]
    return 1e3 * statistics.median(times), 1e3 * statistics.median(stage)


def run(quick: bool = False, previous=None, log=print, repeats: int | None = None) -> list[Table]:
    from bench.baselines.povray import MAX_GRADIENT, povray_missing, povray_png_seconds

    repeats = repeats or (2 if quick else 5)
    rows, notes = [], []
    load_before = os.getloadavg()

    def add(what, value, goal=None, other=None, detail="", unit="s"):
        met = None if goal is None or value is None else ("yes" if value <= goal else "no")
        rows.append(dict(what=what, value=value, unit=unit, goal=goal, met=met, other=other, detail=detail))

    with tempfile.TemporaryDirectory(prefix="fsurf-startup-") as folder:
        out = Path(folder) / "f.png"
        cached = render_command(EGGCRATE, CACHED_PIXELS, out)
        wall(cached)  # fill the caches
        pov_missing = povray_missing()
        fsurf_s, pov_s, cpu = [], [], []
        for _ in range(repeats):  # in turns, so the load hits both alike
            fsurf_s.append(wall(cached))
            cpu.append(CPU[-1])
            if pov_missing is None:
                pov_s.append(povray_png_seconds(EGGCRATE, CACHED_PIXELS, CACHED_PIXELS, MAX_GRADIENT, 1))
        pov = statistics.median(pov_s) if pov_s else None
        add(
            f"new process to a cached {CACHED_PIXELS}² PNG (eggcrate)",
            statistics.median(fsurf_s),
            GOALS["cached"],
            pov,
            f"runs {', '.join(f'{s:.2f}' for s in fsurf_s)}, CPU {statistics.median(cpu):.2f} s"
            + (f"; POV-Ray {', '.join(f'{s:.2f}' for s in pov_s)}" if pov_s else f"; POV-Ray: {pov_missing}"),
        )
        log("  startup: cached render done")

        stamp = time.time_ns() % 10**9
        fresh = [
            wall(render_command(f"sin(x) sin(y) sin(z) = -0.1{stamp:09d}{k}", CACHED_PIXELS, out))
            for k in range(repeats)
        ]
        add(
            f"new process, new equation, {CACHED_PIXELS}² PNG",
            statistics.median(fresh),
            GOALS["new"],
            None,
            "a constant never seen before: the kernel is generated and compiled; runs "
            + ", ".join(f"{s:.2f}" for s in fresh)
            + f", {cpu_of(len(fresh))}",
        )
        log("  startup: new equations done")

        server = Server(folder)
        try:
            wall(cached, server.env)  # the server's first command loads this kernel
            served = [wall(cached, server.env) for _ in range(repeats)]
            served_cpu = cpu_of(repeats)
            stamp = time.time_ns() % 10**9
            served_new = [
                wall(render_command(f"sin(x) sin(y) sin(z) = -0.2{stamp:09d}{k}", CACHED_PIXELS, out), server.env)
                for k in range(repeats)
            ]
            sent = server.served()
        finally:
            server.stop()
        if sent != 2 * repeats + 1:
            raise RuntimeError(f"fsurf serve ran {sent} of {2 * repeats + 1} commands:\n{server.log.read_text()}")
        add(
            f"the same cached {CACHED_PIXELS}² PNG with `fsurf serve` running",
            statistics.median(served),
            GOALS["cached"],
            pov,
            f"the new process is a client (no numba, NumPy or sympy); runs {', '.join(f'{s:.2f}' for s in served)},"
            f" client {served_cpu}",
        )
        add(
            f"a new equation, {CACHED_PIXELS}² PNG, with `fsurf serve` running",
            statistics.median(served_new),
            GOALS["new"],
            None,
            f"runs {', '.join(f'{s:.2f}' for s in served_new)}, client {cpu_of(repeats)}",
        )
        log("  startup: fsurf serve done")

        seen = [imports(cached) for _ in range(repeats)]
        total = statistics.median(sum(s.values()) for s in seen)
        by = {p: statistics.median(s.get(p, 0.0) for s in seen) for p in PACKAGES}
        rest = total - sum(by.values())
        add(
            "imports of a cached render (python -X importtime, self times summed)",
            total,
            None,
            None,
            ", ".join(f"{p} {v:.3f}" for p, v in by.items())
            + f", everything else {rest:.3f}; sympy "
            + ("imported" if any(s.get("sympy") for s in seen) else "not imported (fsurf.kernels.plan)"),
        )
        log("  startup: imports done")

    kernel_ms, stage_ms = shading_ms(repeats)
    add(
        f"shading at {SHADE_PIXELS}² (the compiled pass)",
        kernel_ms,
        GOALS["shade_ms"],
        None,
        f"the render's whole shading stage (normals, colours, depth and hit arrays): {stage_ms:.1f} ms",
        unit="ms",
    )
    log("  startup: shading done")

    firsts = []
    for _ in range(0 if quick else repeats):  # minutes each on a loaded machine: full runs only
        with tempfile.TemporaryDirectory(prefix="fsurf-first-") as empty:
            env = {"FSURF_CACHE_DIR": empty, "NUMBA_CACHE_DIR": empty}
            firsts.append(wall(render_command(EGGCRATE, FIRST_PIXELS, Path(empty) / "first.png"), env))
    add(
        f"a machine's first render: empty caches to the {FIRST_PIXELS}² eggcrate PNG",
        statistics.median(firsts) if firsts else None,
        GOALS["first"],
        None,
        "compiles the certified marcher, the equation's point and pruned interval kernels and the shader; runs "
        + ", ".join(f"{s:.1f}" for s in firsts)
        + f", {cpu_of(len(firsts))}"
        if firsts
        else "full runs only (it compiles for minutes on a loaded machine)",
    )
    load_after = os.getloadavg()
    notes.append(
        f"Medians of {repeats} whole processes (first render: {len(firsts)}), on {os.cpu_count()} cores; "
        f"load average (1, 5, 15 min) {', '.join(f'{v:.1f}' for v in load_before)} before, "
        f"{', '.join(f'{v:.1f}' for v in load_after)} after: timings on a loaded machine stretch by about "
        "the load over the cores, so compare the two columns of one row, not rows of runs made at other loads. "
        "Processes run as a user's do, writing and reading bytecode (PYTHONDONTWRITEBYTECODE unset)."
    )
    columns = [
        Column("what", "what"),
        Column("value", "fsurf", ".3g"),
        Column("unit", "unit"),
        Column("goal", "goal", ".3g"),
        Column("met", "met"),
        Column("other", "POV-Ray", ".3g"),
        Column("detail", ""),
    ]
    return [Table("Start-up: a render from a new process", columns, rows, notes)]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.startup", description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="two runs each, no first render (default: off)")
    parser.add_argument("--repeats", type=int, metavar="N", help="runs per figure (default: 5, quick 2)")
    parser.add_argument("--markdown", action="store_true", help="print the table as Markdown (default: off)")
    args = parser.parse_args(argv)
    (table,) = run(quick=args.quick, repeats=args.repeats, log=lambda m: print(m, file=sys.stderr))
    print(markdown(table) if args.markdown else text(table))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
