"""Render plans: what rendering an equation needs from F, kept beside its kernels, so a cached render needs no sympy.

A plan is written the first time an equation renders (fsurf.render, with
sympy): the cache names of its kernels (point kernel, pruned interval
kernels, the polynomial solver's), the facts they were made with (parameter
order, operation count, degree, choices) and the marcher's compiled entry
points. It is named by the equation's meaning (fsurf.lang.meaning: its tree
and the definitions it can see), the method and switches, fsurf's version
and the sources of everything that generates code or chooses a marcher, so
a change to any of them makes a new plan. Read back, each kernel it names
must be in the cache and hash to its name (fsurf.kernels.cache.load_recorded);
a damaged or stale plan is rebuilt, never trusted.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from fsurf.atomic import atomic_write
from fsurf.errors import FsurfError
from fsurf.jitcache import cache_file
from fsurf.jitcache import sources_digest as compiled_sources_digest
from fsurf.kernels import cache
from fsurf.kernels.signatures import runtime_array
from fsurf.version import __version__

FORMAT = 1
# what generates kernels or chooses a marcher (the compiled modules are in jitcache.sources_digest)
PLAN_SOURCES = (
    "kernels/surface.py", "kernels/interval.py", "kernels/pruned.py", "kernels/polynomial.py", "kernels/packet.py",
    "kernels/monomials.py", "kernels/cache.py", "kernels/plan.py", "kernels/signatures.py", "fourier/spec.py",
    "symbols.py", "march/marcher.py", "march/skip.py", "march/packets.py", "render.py",
)  # fmt: skip


@functools.cache
def sources_digest() -> str:
    """A hash of fsurf's version and of every source that generates kernels or chooses marchers (once a process)."""
    here = Path(__file__).resolve().parent.parent
    digest = hashlib.sha256(f"{__version__} {FORMAT} {compiled_sources_digest()}".encode())
    for name in PLAN_SOURCES:
        digest.update((here / name).read_bytes())
    return digest.hexdigest()[:20]


def plan_key(meaning: str, method: str, switches: dict) -> str:
    """A plan's name: the equation's meaning, the method and the switches that choose its marcher, the sources."""
    return json.dumps([sources_digest(), meaning, method, sorted(switches.items())])


def _path(key: str) -> Path:
    return cache_file("plans", key, ".json")


def read(key: str) -> dict | None:
    """The plan of that name, or None (none, damaged, another format)."""
    try:
        plan = json.loads(_path(key).read_text(encoding="utf-8"))
    except (OSError, ValueError, UnicodeDecodeError):
        return None
    return plan if isinstance(plan, dict) and plan.get("format") == FORMAT else None


def write(key: str, plan: dict) -> None:
    """Keep a plan, whole or not at all (a read-only cache folder costs the next process its sympy)."""
    path = _path(key)
    with contextlib.suppress(OSError, FsurfError):
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write(path, json.dumps({"format": FORMAT, **plan}), sync=False)


@dataclass(frozen=True)
class PlannedKernel:
    """A point kernel loaded by its plan: what fsurf.kernels.surface.Kernel holds, F itself built only when read.

    Plans are written for kernels with fourier() terms too (their specs are
    kept, and prepared again from their files, which the plan's name holds),
    not for those with a table of monomials.
    """

    surface: object  # numba dispatcher with SURFACE_SIGNATURE
    parameters: tuple[str, ...]
    path: Path
    compile_s: float
    cached: bool
    operations: int
    described: str  # F as sympy writes it: the image's fsurf:surface
    expr_of: Callable = field(repr=False, compare=False)  # builds F (sympy): `:code`, `:ray` and the like ask
    source_of: Callable = field(repr=False, compare=False)  # generates the kernel's source (sympy), header and all
    fourier: tuple = ()
    gradient_bound: float | None = None
    tables: tuple = ()

    @property
    def expr(self):
        return self.expr_of()

    @property
    def source(self) -> str:
        """The source as this equation generates it (the cache's file may carry another equation's header)."""
        return self.source_of()

    def parameter_array(self, values: dict[str, float]) -> np.ndarray:
        return runtime_array(self.parameters, values, [term.block for term in self.fourier])


def kernel_facts(kernel) -> dict | None:
    """What a plan keeps of a point kernel (fsurf.kernels.surface.Kernel); None for one a plan cannot hold.

    Of fourier() terms, their specs in `p`'s order and how F's gradient bound
    follows from theirs (fsurf.fourier.spec.gradient_terms).
    """
    if kernel.tables:
        return None
    facts = {
        "digest": cache.digest(kernel.source),
        "parameters": list(kernel.parameters),
        "operations": int(kernel.operations),
        "described": str(kernel.expr),
    }
    if kernel.fourier:
        from fsurf.fourier import options
        from fsurf.fourier.spec import gradient_terms

        specs = [term.spec for term in kernel.fourier]
        facts["fourier"] = [options.facts(spec) for spec in specs]
        facts["gradient"] = gradient_terms(kernel.expr, specs)
    return facts


def load_kernel(facts: dict, expr_of: Callable, source_of: Callable) -> PlannedKernel | None:
    """The point kernel a plan names, from the cache; None where it is not there as named."""
    start = time.perf_counter()
    module = cache.load_recorded("k", facts["digest"])
    if module is None:
        return None
    terms, bound = (), None
    if facts.get("fourier"):
        from fsurf.fourier import options
        from fsurf.fourier.series import prepare

        terms = tuple(prepare(options.from_facts(spec)) for spec in facts["fourier"])
        if facts["gradient"] is not None:
            bound = float(sum(float(c) * terms[int(i)].gradient_bound for i, c in facts["gradient"]))
    return PlannedKernel(
        surface=module.surface,
        parameters=tuple(facts["parameters"]),
        path=Path(module.__file__),
        compile_s=time.perf_counter() - start,
        cached=sum(module.surface.stats.cache_hits.values()) > 0,
        operations=int(facts["operations"]),
        described=str(facts["described"]),
        expr_of=expr_of,
        source_of=source_of,
        fourier=terms,
        gradient_bound=bound,
    )


def pruned_facts(pruned) -> dict:
    return {"digest": cache.digest(pruned.source), "choices": int(pruned.choices)}


def load_pruned(facts: dict):
    """The certified marcher's pruned interval kernels a plan names (fsurf.kernels.pruned.PrunedKernels), or None."""
    from fsurf.kernels.pruned import PrunedKernels

    module = cache.load_recorded("pruned", facts["digest"])
    if module is None or module.CHOICES != int(facts["choices"]):
        return None
    return PrunedKernels(module.value, module.slope, int(facts["choices"]), Path(module.__file__).read_text("utf-8"))


def load_packet(facts: dict):
    """The packet kernel a plan names (its dispatcher), where its machine code is in numba's cache; else None:
    a planned render never compiles one (the REPL does, in the background: fsurf.march.packets)."""
    from fsurf.kernels.signatures import packet_signature

    module = cache.load_recorded("packet", facts["digest"])
    if module is None or not cache.from_disk(module.surface_packet, packet_signature):
        return None
    return module.surface_packet


def polynomial_facts(solver) -> dict:
    return {
        "digest": cache.digest(solver.source),
        "degree": int(solver.degree),
        "monomials": int(solver.monomials),
        "operations": int(solver.operations),
    }


def load_polynomial(facts: dict):
    """The polynomial solver's kernel a plan names (fsurf.kernels.polynomial.PolynomialSurface), or None."""
    from fsurf.kernels.polynomial import PolynomialSurface

    module = cache.load_recorded("poly", facts["digest"])
    if module is None:
        return None
    source = Path(module.__file__).read_text(encoding="utf-8")
    return PolynomialSurface(
        int(facts["degree"]), int(facts["monomials"]), module.along_ray, source, int(facts["operations"])
    )
