"""A scene's equation and method → the marcher its rays get: the one place that chooses.

- `certified` (the default): never misses a first root. Interval bounds
  shared across the rays of frustum cells (fsurf.march.frustum) and per-ray
  proofs (fsurf.march.proven), with the pruned interval kernels
  (fsurf.kernels.pruned); the rays of cells where F is proven monotone are
  sampled in packets by F's packet kernel where that is compiled already
  (`packets.ready`; the same hits to rounding).
- `certified` or `robust`, when F is a polynomial of low degree (and `set
  polynomial` is on): first the exact per-ray solver (fsurf.march.roots);
  rays it cannot trust go to the scene's marcher (certified: the never-miss
  path, ray by ray; robust: the robust marcher).
- `robust`, `monotone`, `newton` otherwise (fsurf.march.robust); robust
  first narrows each pixel's ray to what interval bounds allow
  (fsurf.march.skip) where that pays off, and steps packets of rays with
  the packet kernel (fsurf.march.packets) where that is compiled already
  (`packets.ready`; the same hits to rounding), else one ray at a time.

A Marcher names the compiled entry points it needs (`entries`); the caller
loads them (fsurf.jitcache.prepare), which compiles them once per machine
and says so, and can time that apart from the march itself.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from fsurf.march.rays import Hits


@dataclass(frozen=True)
class Marcher:
    """What marches a scene's rays: the method, its compiled kernels, and the scene for skipping's blocks."""

    scene: object  # fsurf.scene.Scene
    surface: object  # the point kernel
    params: np.ndarray
    reason: str  # what stats["solver"] says: "polynomial (degree 4)", or why the scene is marched
    interval: object | None = None  # the certified marcher's pruned interval kernels (fsurf.kernels.pruned)
    polynomial: object | None = None  # fsurf.kernels.polynomial.PolynomialSurface
    skipper: object | None = None  # the empty-space pre-pass's interval kernel (F alone)
    entries: tuple = ()  # the compiled entry points (fsurf.jitcache.Entry) its rays need
    note: str = ""  # what was left out and why, for the stats
    packet: object | None = None  # F's packet kernel (fsurf.kernels.packet): robust's rays, certified's monotone cells

    def march(
        self, origins: np.ndarray, directions: np.ndarray, progress: Callable[[float], None] | None = None, window=None
    ) -> Hits:
        """March rays shaped (H, W, 3) — the pixel centres of `window` (None: the whole image) — or (N, 3)."""
        scene = self.scene
        bounds, settings = scene.bounds, scene.march_settings()
        if self.interval is not None and self.polynomial is None:
            return self.certified(origins, directions, progress, window)
        if self.polynomial is not None:
            from fsurf.march import roots

            fallback = None if self.interval is None else (lambda o, d: self.certified(o, d))
            return roots.march(
                self.polynomial, self.surface, self.params, origins, directions, bounds, settings, progress, fallback
            )
        span = None  # empty-space skipping, for the grid of pixel centres (supersampled pixels march whole)
        if self.skipper is not None and origins.ndim == 3:
            from fsurf.march import skip

            span = skip.grid_span(self.skipper, self.params, origins, directions, scene, window)
        if self.packet is not None:
            from fsurf.march import packets

            hits = packets.march(
                self.surface, self.packet, self.params, origins, directions, bounds, settings, progress,
                None if span is None else span[:2],
            )  # fmt: skip
        else:
            from fsurf.march import robust

            hits = robust.march(
                self.surface, self.params, origins, directions, bounds, settings, scene.method, progress,
                None if span is None else span[:2],
            )  # fmt: skip
        if span is not None:
            hits.interval_evals = span[2]
        return hits

    def certified(self, origins, directions, progress=None, window=None) -> Hits:
        """The never-miss march (fsurf.march.frustum): pixel centres in tiles of the whole image, so a
        window's pixels are the whole image's; other rays (N, 3) each alone, so theirs are too."""
        from fsurf.march import frustum

        share = self.scene.switch("skip_empty")  # `set skip_empty=0`: no shared cells, every ray alone
        if origins.ndim == 3:
            return frustum.grid_march(
                self.surface, self.interval, self.params, origins, directions, self.scene, window, progress, share,
                self.packet,
            )  # fmt: skip
        bounds, settings = self.scene.bounds, self.scene.march_settings()
        return frustum.march(
            self.surface, self.interval, self.params, origins, directions, bounds, settings, progress, share,
            self.packet,
        )  # fmt: skip


class _Fallback:
    """The certified marcher's pruned kernels for the rays a polynomial read from a table leaves: loaded (and the
    certified marcher with them) only when a ray falls back, 0.2 s of CPU a first image saves otherwise."""

    def __init__(self, expr, names, text):
        self._args, self._kernels = (expr, names, text), None

    def __getattr__(self, name):
        if name.startswith("_"):
            raise AttributeError(name)
        if self._kernels is None:
            from fsurf.jitcache import prepare
            from fsurf.kernels.pruned import compile_pruned
            from fsurf.march import frustum

            self._kernels = compile_pruned(*self._args)
            prepare([frustum.ENTRY])  # says so when it must be compiled first
        return getattr(self._kernels, name)


def choose(scene, expr, kernel) -> Marcher:
    """The marcher for `scene` whose F (fourier boxes resolved) is `expr`, compiled into `kernel`.

    Only the modules the scene needs are imported, and the Marcher names only
    the compiled entry points they need.
    """
    names, text = scene.equation.parameters, scene.equation.text
    params = kernel.parameter_array(scene.env.parameters)
    from fsurf.kernels.polynomial import plan
    from fsurf.march import robust

    solver = plan(expr, names, text, method=scene.method, enabled=scene.switch("polynomial"))
    if scene.method == "certified":
        from fsurf.kernels.pruned import compile_pruned

        if solver.surface is not None:
            from fsurf.march import roots

            # a polynomial F is solved along each ray; the never-miss path takes the rays it cannot trust
            if solver.surface.chain:  # read from a table (no render plan): most images need no fallback at all
                pruned, entries = _Fallback(expr, names, text), (roots.ENTRY,)
            else:
                from fsurf.march import frustum

                pruned, entries = compile_pruned(expr, names, text), (roots.ENTRY, frustum.ENTRY)
            return Marcher(
                scene, kernel.surface, params, solver.reason, interval=pruned, polynomial=solver.surface,
                entries=entries,
            )  # fmt: skip
        from fsurf.march import frustum, packets

        pruned = compile_pruned(expr, names, text)
        # monotone cells in packets where F's packet kernel and that marcher are compiled: the same hits, to rounding
        packet = packets.ready(expr, names, text, kernel, frustum.PACKET_ENTRY)
        if packet is None:
            return Marcher(scene, kernel.surface, params, solver.reason, interval=pruned, entries=(frustum.ENTRY,))
        return Marcher(
            scene, kernel.surface, params, solver.reason, interval=pruned, entries=(frustum.PACKET_ENTRY,),
            packet=packet.kernel,
        )  # fmt: skip
    if solver.surface is not None:
        from fsurf.march import roots

        entries = (roots.ENTRY, robust.ENTRY)  # a polynomial F is solved along each ray; robust takes what it cannot
        return Marcher(scene, kernel.surface, params, solver.reason, polynomial=solver.surface, entries=entries)
    skipper, note = None, ""
    if scene.method == "robust":
        from fsurf.march import skip

        skipper = skip.interval_kernel(scene, expr, names)  # None where skipping is off, does not pay or is cold
        if skipper is None and scene.switch("skip_empty") and skip.pays_off(expr, scene.width * scene.height):
            note = "empty-space skipping left out: not compiled for this machine yet ('fsurf warmup' compiles it)"
    marching, packet = robust.ENTRIES[scene.method], None
    if scene.method == "robust":
        from fsurf.march import packets

        packet = packets.ready(
            expr, names, text, kernel
        )  # None until both are compiled; then the same hits, to rounding
        if packet is not None:
            marching = packets.ENTRY
    entries = (marching,) if skipper is None else (marching, skip.ENTRY)
    return Marcher(
        scene, kernel.surface, params, solver.reason, skipper=skipper, entries=entries, note=note,
        packet=None if packet is None else packet.kernel,
    )  # fmt: skip
