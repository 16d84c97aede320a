"""Nothing → every compiled entry point in numba's cache: fsurf's one-time compile, ahead of time.

The first render on a machine compiles the marchers it needs for that
machine (seconds each, once; fsurf.jitcache). `warm` compiles all of them
and renders a few tiny scenes, whose kernels compile the helpers generated
kernels call (inclusion functions, the Fourier evaluator), so that a later
first render, in this process or any other on the machine (local worker
processes share the cache folder), only loads them. `warm_cluster` runs
`warm` on every worker of a Dask cluster, whose machines have caches of
their own.
"""

from __future__ import annotations

import importlib
import time
from collections.abc import Callable
from dataclasses import dataclass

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


def warm(report: Callable[[Warmed], None] | None = None) -> list[Warmed]:
    """Compile (or load) every entry point, then render the warm-up scenes; returns what each entry took."""
    from fsurf import jitcache
    from fsurf.app.mesh import mesh
    from fsurf.render import render
    from fsurf.scene import scene_from_text

    out = []
    announce, jitcache.announce = jitcache.announce, None  # the caller reports each entry itself
    try:
        for entry in entries():
            cold = not entry.cached()
            start = time.perf_counter()
            entry.load()
            out.append(Warmed(entry.name, time.perf_counter() - start, cold))
            if report is not None:
                report(out[-1])
        for text in SCENES:
            render(scene_from_text(text, source="<warmup>"))
        mesh("x^2 + y^2 + z^2 = 1", bounds=(-1.5, 1.5), resolution=8, refine=True)  # the mesher's serial stages too
    finally:
        jitcache.announce = announce
    return out


def warm_cluster(address: str) -> dict[str, list[Warmed]]:
    """`warm` on every worker of the Dask cluster at `address`: {worker address: what its entries took}."""
    from fsurf.app.batch import _client

    client = _client(address)
    try:
        return client.run(warm)
    finally:
        client.close()
