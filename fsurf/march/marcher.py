"""A scene's equation and method → the marcher its rays get: the one place that chooses.

- `certified`: interval-proven segment splitting (fsurf.march.certified),
  with its interval kernel.
- `robust`, when F is a polynomial of low degree (and `set polynomial` is
  on): the exact per-ray solver (fsurf.march.roots); rays it cannot trust go
  to the robust marcher.
- `robust`, `monotone`, `newton` otherwise (fsurf.march.robust); robust
  first narrows each pixel's ray to what interval bounds allow
  (fsurf.march.skip) where that pays off.

Everything is compiled (or loaded from the cache) when the Marcher is made,
so a caller can time that apart from the march itself.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from fsurf.kernels.interval import compile_interval
from fsurf.kernels.polynomial import PolynomialSurface, plan
from fsurf.march import certified, robust, roots, skip
from fsurf.march.rays import Hits


@dataclass(frozen=True)
class Marcher:
    """What marches a scene's rays: the method, its compiled kernels, and the scene for skipping's blocks."""

    scene: object  # fsurf.scene.Scene
    surface: object  # the point kernel
    params: np.ndarray
    reason: str  # what stats["solver"] says: "polynomial (degree 4)", or why the scene is marched
    interval: object | None = None  # the certified marcher's interval kernel
    polynomial: PolynomialSurface | None = None
    skipper: object | None = None  # the empty-space pre-pass's interval kernel (F alone)

    def march(
        self, origins: np.ndarray, directions: np.ndarray, progress: Callable[[float], None] | None = None, window=None
    ) -> Hits:
        """March rays shaped (H, W, 3) — the pixel centres of `window` (None: the whole image) — or (N, 3)."""
        scene = self.scene
        bounds, settings = scene.bounds, scene.march_settings()
        if self.interval is not None:
            # the tile pre-pass over the whole image's blocks, so a window's pixels are the whole image's;
            # supersampled rays (N, 3) come in an order that depends on the window: they march whole
            if origins.ndim == 3:
                span = skip.grid_span(self.interval, self.params, origins, directions, scene, window)
            else:
                n = origins.shape[0]
                span = (np.full(n, -np.inf), np.full(n, np.inf), np.zeros(n))
            return certified.march(
                self.surface, self.interval, self.params, origins, directions, bounds, settings, progress, span
            )
        if self.polynomial is not None:
            return roots.march(
                self.polynomial, self.surface, self.params, origins, directions, bounds, settings, progress
            )
        span = None  # empty-space skipping, for the grid of pixel centres (supersampled pixels march whole)
        if self.skipper is not None and origins.ndim == 3:
            span = skip.grid_span(self.skipper, self.params, origins, directions, scene, window)
        hits = robust.march(
            self.surface, self.params, origins, directions, bounds, settings, scene.method, progress,
            None if span is None else span[:2],
        )  # fmt: skip
        if span is not None:
            hits.interval_evals = span[2]
        return hits


def choose(scene, expr, kernel) -> Marcher:
    """The marcher for `scene` whose F (fourier boxes resolved) is `expr`, compiled into `kernel`."""
    names, text = scene.equation.parameters, scene.equation.text
    params = kernel.parameter_array(scene.env.parameters)
    if scene.method == "certified":
        interval = compile_interval(expr, names, text)
        certified.load()
        return Marcher(scene, kernel.surface, params, "certified marching", interval=interval)
    solver = plan(expr, names, text, method=scene.method, enabled=scene.switch("polynomial"))
    robust.load()  # compiled once per machine, then loaded from numba's cache (and the polynomial's fallback)
    if solver.surface is not None:
        roots.load()  # a polynomial F is solved along each ray, not marched
        return Marcher(scene, kernel.surface, params, solver.reason, polynomial=solver.surface)
    skipper = skip.interval_kernel(scene, expr, names) if scene.method == "robust" else None
    return Marcher(scene, kernel.surface, params, solver.reason, skipper=skipper)
