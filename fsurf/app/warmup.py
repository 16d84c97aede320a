"""Nothing → every compiled entry point in numba's cache: fsurf's one-time compile, ahead of time.

The first render on a machine compiles the marchers it needs for that
machine (seconds each, once; fsurf.jitcache). `warm` compiles all of them
and renders a few tiny scenes, whose kernels compile the helpers generated
kernels call (inclusion functions, the Fourier evaluator), so that a later
first render, in this process or any other on the machine (local worker
processes share the cache folder), only loads them. `warm_cluster` runs
`warm` on every worker of a Dask cluster, whose machines have caches of
their own. With `jobs` above one, the cold entries compile in that many
processes at once (numba compiles on one core a process), longest first.
"""

from __future__ import annotations

import importlib
import json
import os
import re
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass

# the modules that define entry points (each registers its ENTRY in fsurf.jitcache.ENTRIES when imported)
ENTRY_MODULES = (
    "fsurf.march.robust",
    "fsurf.march.packets",
    "fsurf.march.skip",
    "fsurf.march.frustum",
    "fsurf.march.roots",
    "fsurf.march.cells",
    "fsurf.mesh.join",
    "fsurf.mesh.distance",
    "fsurf.shade",
    "fsurf.camera",
    "fsurf.app.sampling",
)
# tiny scenes whose kernels call the helpers most equations use: trigonometry, powers, roots, a polynomial
SCENES = (
    "sin(x) sin(y) sin(z) = -0.1; size 16x16",
    "sqrt(x^2 + y^2) + exp(-z^2) + log(1 + x^2) + abs(y) + atan2(y, x) + min(x, z) - max(y, z) = 1; size 16x16",
    "(x^2 + y^2 + z^2 + 1 - 0.3^2)^2 = 4(x^2 + y^2); bounds -2:2; size 16x16",
    "sin(x) sin(y) sin(z) = -0.1; method certified; size 16x16",
)


@dataclass(frozen=True)
class Warmed:
    """One entry point: how long it took to load or compile here, and whether it had to be compiled."""

    name: str
    seconds: float
    compiled: bool


def entries():
    """Every entry point fsurf has (their modules imported); not others' made in this process (a benchmark's)."""
    from fsurf import jitcache

    for module in ENTRY_MODULES:
        importlib.import_module(module)
    return [entry for entry in jitcache.ENTRIES.values() if entry.function.__module__.startswith("fsurf.")]


def warm(report: Callable[[Warmed], None] | None = None, jobs: int = 1) -> list[Warmed]:
    """Compile (or load) every entry point, then render the warm-up scenes; returns what each entry took.

    With `jobs` > 1 the entries not in the cache are compiled in `jobs` new
    processes at once, then the scenes are rendered split among as many (a
    scene's marcher is compiled by then); this process loads what they made.
    """
    from fsurf import jitcache

    every = entries()
    cold = [entry for entry in every if not entry.cached()]
    if jobs > 1 and cold:
        out = _in_processes([[entry.name] for entry in cold], jobs, report, "entries")
        _in_processes([[text] for text in (MESH, *SCENES)], jobs, None, "scenes")  # the mesh's is the longest
        for entry in every:  # from the cache now; the ones that were there already are reported as loaded
            warmed = _load(entry)
            if entry not in cold:
                out.append(warmed)
                if report is not None:
                    report(warmed)
        return out
    out = []
    announce, jitcache.announce = jitcache.announce, None  # the caller reports each entry itself
    try:
        for entry in every:
            out.append(_load(entry))
            if report is not None:
                report(out[-1])
        for text in (*SCENES, MESH):
            _render(text)
    finally:
        jitcache.announce = announce
    return out


MESH = "mesh"  # the warm-up's mesh of a sphere: the mesher's serial stages too


def _load(entry) -> Warmed:
    cold = not entry.cached()
    start = time.perf_counter()
    entry.load()
    return Warmed(entry.name, time.perf_counter() - start, cold)


def _render(text: str) -> None:
    from fsurf.app.mesh import mesh
    from fsurf.render import render
    from fsurf.scene import scene_from_text

    if text == MESH:
        mesh("x^2 + y^2 + z^2 = 1", bounds=(-1.5, 1.5), resolution=8, refine=True)
    else:
        render(scene_from_text(text, source="<warmup>"))


def _in_processes(tasks: list[list[str]], jobs: int, report, kind: str) -> list[Warmed]:
    """Run `tasks` (entry names or scene texts) in `jobs` child processes, longest entries first."""
    from fsurf import jitcache

    if kind == "entries":
        shares = split(tasks, [jitcache.ENTRIES[names[0]].expected_s() for names in tasks], jobs)
    else:
        shares = [tasks[i::jobs] for i in range(jobs)]
    children = [
        subprocess.Popen(
            [sys.executable, "-c", "from fsurf.app.warmup import _child; _child()", kind, json.dumps(share)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for share in shares
        if share
    ]
    out = []
    try:
        for child in children:
            stdout, stderr = child.communicate()
            if child.returncode != 0:
                raise RuntimeError(f"a warm-up process failed: {_why(stderr) or f'exit status {child.returncode}'}")
            for line in stdout.splitlines():
                out.append(Warmed(**json.loads(line)))
                if report is not None:
                    report(out[-1])
    finally:
        for child in children:  # after a failure (or Ctrl-C), none is left compiling
            if child.poll() is None:
                child.kill()
                child.wait()
    return out


def _why(stderr: str) -> str:
    """The exception a child's traceback ends with, its message's every line (a parse error's caret too)."""
    lines = stderr.rstrip().splitlines()
    starts = [i for i, line in enumerate(lines) if re.match(r"[A-Za-z_][\w.]*(Error|Exception|Interrupt)\b", line)]
    return "\n".join(lines[starts[-1] :] if starts else lines[-1:])


def split(tasks: list, seconds: list[float], jobs: int) -> list[list]:
    """`tasks` in `jobs` shares of about equal time: longest first, each to the share with the least so far."""
    shares: list[list] = [[] for _ in range(jobs)]
    loads = [0.0] * jobs
    for task, cost in sorted(zip(tasks, seconds, strict=True), key=lambda pair: -pair[1]):
        least = loads.index(min(loads))
        shares[least].append(task)
        loads[least] += cost
    return shares


def _child() -> None:
    """A warm-up process: `kind` (entries or scenes) and a JSON list of tasks in argv; one JSON line an entry."""
    from fsurf import jitcache

    kind, tasks = sys.argv[1], json.loads(sys.argv[2])
    jitcache.announce = None
    for [task] in tasks:
        if kind == "entries":
            entries()
            print(json.dumps(asdict(_load(jitcache.ENTRIES[task]))), flush=True)
        else:
            _render(task)


def default_jobs() -> int:
    """One warm-up process per core this process may use."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def warm_cluster(address: str) -> dict[str, list[Warmed]]:
    """`warm` on every worker of the Dask cluster at `address`: {worker address: what its entries took}."""
    from fsurf.app.batch import _client

    client = _client(address)
    try:
        return client.run(warm)
    finally:
        client.close()
