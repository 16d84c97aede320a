"""equation text or Scene → Render: the one entry point that runs the pipeline.

parse → Scene → kernel (compiled or cached) → camera rays → march → shade.
Everything that renders goes through `render` or `render_scene`: the
Python API, scripts, animations, tiles and batches (fsurf.app), the CLI
and the REPL (fsurf.ui), the gallery and the benchmarks. Above it, fsurf.app
runs many renders; below it, each stage knows nothing of the others.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from fsurf import camera as cameras
from fsurf.errors import FsurfError
from fsurf.jitcache import prepare
from fsurf.version import __version__

if TYPE_CHECKING:
    from fsurf.kernels.surface import Kernel
    from fsurf.lang.statements import Env
    from fsurf.scene import Scene

# The stages (the parser and sympy, numba's kernels, the marchers, the shader) are imported by the
# functions that use them, so that `import fsurf` costs NumPy alone and each render loads only what it needs.
_UNSET = object()  # a keyword argument that was not given (None means something: unbounded, no background)


@dataclass
class Render:
    """What a render produced; arrays are (H, W, ...) with row 0 at the top.

    depth: distance from the eye along the unit ray to the first hit, inf for
    none; position and normal (∇F/|∇F|): NaN where nothing was hit; rgba:
    float32 linear colour with premultiplied alpha, alpha 0 where nothing was
    hit (with `view evals`, the evaluations per pixel as a heat map); origins
    and directions: the rays used; evals: point evaluations per pixel; stats:
    evaluations per ray, timings and what the kernel cache did. `position` is
    computed when first read: only EXR files and callers use it, and it is
    (H, W, 3) doubles. Shown in a notebook, a Render is its image.
    """

    depth: np.ndarray
    normal: np.ndarray
    rgba: np.ndarray
    origins: np.ndarray
    directions: np.ndarray
    stats: dict
    scene: Scene
    kernel: Kernel
    evals: np.ndarray | None = None  # (H, W) point evaluations per pixel, over all its samples
    # (H, W) uint8, the certified method only: 0 where the pixel's answer is proven (a proven first hit or a
    # proven miss), 1 where it was decided at tol (a tangential touch), 2 where a proof ran out of budget and
    # dense stepping answered (the least sure of its samples; fsurf.march.frustum)
    proof: np.ndarray | None = None
    camera: object | None = None  # the camera the rays came from: the scene's, or where `view fit` placed it

    @property
    def hit(self) -> np.ndarray:
        return np.isfinite(self.depth)

    @functools.cached_property
    def position(self) -> np.ndarray:
        """(H, W, 3) hit points, origin + depth · direction; NaN where nothing was hit."""
        hit = self.hit
        position = np.full(self.depth.shape + (3,), np.nan)
        position[hit] = self.origins[hit] + self.depth[hit][:, None] * self.directions[hit]
        return position

    def metadata(self) -> dict[str, str]:
        s = self.scene
        settings = {"size": f"{s.width}x{s.height}", "method": s.method, "aa": s.aa, "bounds": s.bounds}
        settings.update(s.march_settings().__dict__)
        out = {
            "fsurf:equation": s.equation.text,
            "fsurf:surface": _described(self.kernel) + " = 0",
            "fsurf:camera": (self.camera or s.camera).describe(),
            "fsurf:settings": json.dumps(settings),
            "fsurf:version": __version__,
            "Software": f"fsurf {__version__}",
            "ImageDescription": s.equation.text,
        }
        if s.view == "evals":
            from fsurf.shade import heat_legend

            out["fsurf:view"] = f"evals: point evaluations per pixel: {heat_legend(self.stats['evals_per_ray_max'])}"
        return out

    def save(self, path) -> None:
        """Write the image; the format follows the extension (.exr adds Z, evals, N and P channels, and
        `unproven` for the certified method)."""
        from fsurf import image

        image.write(
            path,
            self.rgba,
            depth=self.depth,
            normal=self.normal,
            position=self.position,
            evals=self.evals,
            proof=self.proof,
            metadata=self.metadata(),
        )

    def _repr_png_(self) -> bytes:
        """The image as PNG bytes: what Jupyter shows for a Render that ends a cell."""
        from fsurf import image

        return image.encode(self.rgba, ".png")


def render(
    source: str | Scene | None = None,
    *,
    width: int | None = None,
    height: int | None = None,
    bounds=_UNSET,
    eye=None,
    look_at=None,
    up=None,
    fov: float | None = None,
    theta: float | None = None,
    phi: float | None = None,
    distance: float | None = None,
    method: str | None = None,
    aa: int | None = None,
    front=None,
    back=None,
    background=_UNSET,
    settings: dict | None = None,
    env: Env | None = None,
    progress: Callable[[float], None] | None = None,
) -> Render:
    """Render an equation (definitions may precede it, separated by newlines or ';').

    Keyword arguments override what the text's scene statements set, which
    override the defaults (512x512, bounds (-5, 5), eye (12, 9, 15) looking at
    the origin, fov 40, method certified). `bounds`: a pair for a cube, three
    pairs for a box, None for unbounded. `theta`/`phi`/`distance` select the
    paper's orbit camera.
    """
    from fsurf.scene import UNSET, Scene, override, scene_from_text

    start = time.perf_counter()
    scene = source if isinstance(source, Scene) else scene_from_text(source or "", env)
    scene = override(
        scene,
        width=width,
        height=height,
        bounds=UNSET if bounds is _UNSET else bounds,
        eye=eye,
        look_at=look_at,
        up=up,
        fov=fov,
        theta=theta,
        phi=phi,
        distance=distance,
        method=method,
        aa=aa,
        front=front,
        back=back,
        background=UNSET if background is _UNSET else background,
        settings=settings,
    )
    return render_scene(scene, progress=progress, parse_s=time.perf_counter() - start)


# --- will the frame fit? -----------------------------------------------------------

# Peak memory a pixel of one render takes: rays, hits, gradients, shading and the file's pixels.
# Measured (bench/inputs.py): 153 B a pixel marched and shaded, 200-222 B with the image written;
# 259 B with aa 3 (adaptive); EXR adds Z, N and P. The estimates round up.
FRAME_BYTES_PER_PIXEL = 240
SUPERSAMPLED_BYTES_PER_PIXEL = 340
EXR_BYTES_PER_PIXEL = 80  # on top: position (3 doubles) and the float channels
SAFE_SHARE = 0.6  # of the memory free: the rest is the system's, other programs' and numba's


def frame_bytes(pixels: int, aa: int = 1, exr: bool = False) -> int:
    """About the peak memory a render of `pixels` pixels takes, the image written included."""
    per_pixel = SUPERSAMPLED_BYTES_PER_PIXEL if aa > 1 else FRAME_BYTES_PER_PIXEL
    return int(pixels * (per_pixel + (EXR_BYTES_PER_PIXEL if exr else 0)))


def frame_budget() -> int | None:
    """Bytes a frame may take: SAFE_SHARE of the memory free, None where the system does not say."""
    from fsurf import memory

    free = memory.free_memory()
    return None if free is None else int(SAFE_SHARE * free)


def frame_fits(width: int, height: int, aa: int = 1, exr: bool = False) -> bool:
    budget = frame_budget()
    return budget is None or frame_bytes(width * height, aa, exr) <= budget


def check_frame(width: int, height: int, aa: int = 1, exr: bool = False) -> None:
    """Refuse, before allocating anything, a frame that would not fit in memory; say what would."""
    from fsurf import memory

    budget = frame_budget()
    need = frame_bytes(width * height, aa, exr)
    if budget is None or need <= budget:
        return
    scale = (budget / need) ** 0.5
    fits = f"{max(1, int(width * scale))}x{max(1, int(height * scale))}"
    raise FsurfError(
        f"a {width}x{height} frame needs about {memory.gib(need)} and {memory.gib(memory.free_memory())} is free: "
        f"at most about {fits} fits at once; render it in tiles (fsurf render --tiles 1024)"
    )


def render_scene(
    scene: Scene, progress: Callable[[float], None] | None = None, parse_s: float = 0.0, window=None
) -> Render:
    """March and shade a Scene; the kernel comes from memory or the disk cache when it can.

    `window` (x0, y0, x1, y1) renders only that part of the image (a tile): its
    pixels equal the same pixels of the whole render.
    """
    from fsurf.memory import keep_freed_pages
    from fsurf.shade import edge_pixels, heat, shade

    keep_freed_pages()  # the next render's arrays reuse this one's pages (once a process)
    scene.check()
    if window is not None:
        x0, y0, x1, y1 = (int(v) for v in window)
        if not (0 <= x0 < x1 <= scene.width and 0 <= y0 < y1 <= scene.height):
            raise FsurfError(f"the window {window} is not inside the {scene.width}x{scene.height} image")
        window = (x0, y0, x1, y1)
        check_frame(x1 - x0, y1 - y0, scene.aa)
    else:
        check_frame(scene.width, scene.height, scene.aa)
    t0 = time.perf_counter()
    prepared_before = _prepare_clock()
    given = scene
    # `view fit` placed the camera of the scene it returns
    scene, kernel, marcher, marcher_s, plan, choose_s = _compiled(scene)
    prepare_s = _prepare_clock() - prepared_before  # fourier() data: its own line, not compile time
    compile_s = time.perf_counter() - t0 - prepare_s

    basis = scene.camera.basis()
    w, h = scene.width, scene.height
    passes = _subpixel_offsets(scene.aa)
    centre_is_sample = (0.5, 0.5) in passes
    total_passes = len(passes) + (0 if centre_is_sample else 1)
    done = 0
    interval_evals, certified_hits, fallbacks, exhausted = [], [], [], []  # what some marchers report beside hits
    proofs, shared_evals, culled, cells = [], [], [], []  # the certified marcher's own figures

    def march_pass(origins, dirs, weight=1.0, window=None):
        """March a batch of rays: a whole pass, or the supersampled pixels' (`weight`: their share of a pass)."""
        nonlocal done
        report = None if progress is None else (lambda f: progress((done + weight * f) / total_passes))
        hits = marcher.march(origins, dirs, report, window)
        if hits.interval_evals is not None:
            interval_evals.append(hits.interval_evals)
        if hits.certified is not None:
            certified_hits.append(hits.certified[np.isfinite(hits.t)])
        if hits.fell_back is not None:
            fallbacks.append(hits.fell_back)
        if hits.exhausted is not None:
            exhausted.append(hits.exhausted)
        if hits.proof is not None:
            proofs.append(hits.proof)
        if hits.shared_evals is not None:
            shared_evals.append(hits.shared_evals)
            culled.append(hits.culled[(hits.evals > 0) | (hits.interval_evals > 0)])  # rays that entered the box
            cells.append(hits.cells)
        done += weight
        return hits.t, hits.grad, hits.evals, hits.proof

    t1 = time.perf_counter()
    adaptive = len(passes) > 1 and scene.switch("adaptive_aa")
    # adaptive AA chooses pixels by their neighbours' centre samples: a tile marches two pixels past
    # its edges, so it chooses as the whole image does and its pixels stay the whole image's
    marched, inner = _grown_window(window, w, h, 2 if adaptive else 0)
    origins, dirs = cameras.rays(scene.camera, w, h, (0.5, 0.5), marched)
    t, grad, evals, proof = march_pass(origins, dirs, window=marched)
    rays_marched = t.size
    march_s = time.perf_counter() - t1

    t2 = time.perf_counter()
    colours = dict(front=scene.front, back=scene.back, background=scene.background)
    rgba, normal = shade(t, grad, dirs, basis, **colours)  # compiled: one pass over the rays
    hit = np.isfinite(t)
    depth = np.where(hit, t, np.inf)
    selected = edge_pixels(hit, depth, normal, dirs, scene.size())[inner] if adaptive else None
    origins, dirs, hit, depth, normal, rgba, evals = (
        a[inner] for a in (origins, dirs, hit, depth, normal, rgba, evals)
    )
    if proof is not None:
        proof = np.ascontiguousarray(proof[inner])
    per_ray = evals.astype(np.int64)  # evaluations per pixel, over all its samples
    if len(passes) > 1:
        # supersample the selected pixels (all of them with adaptive_aa=0): march only their rays,
        # as one batch per sub-pixel position, and average their colours; the others keep the centre's
        selected = np.ones(hit.shape, dtype=bool) if selected is None else selected
        share = float(selected.mean())
        extra = [jitter for jitter in passes if jitter != (0.5, 0.5)] if selected.any() else []
        total_passes = 1 + share * len(extra)  # what march_pass reports progress against
        colour_sum = rgba[selected].astype(np.float64) if centre_is_sample else np.zeros((selected.sum(), 4))
        for jitter in extra:
            sub_origins, sub_dirs = _selected_rays(scene.camera, w, h, jitter, window, selected)
            t3 = time.perf_counter()
            sub_t, sub_grad, sub_evals, sub_proof = march_pass(sub_origins, sub_dirs, share)
            march_s += time.perf_counter() - t3
            t2 += time.perf_counter() - t3
            colour_sum += shade(sub_t, sub_grad, sub_dirs, basis, **colours)[0]
            per_ray[selected] += sub_evals
            if proof is not None:
                proof[selected] = np.maximum(proof[selected], sub_proof)  # as sure as its least sure sample
            rays_marched += sub_t.size
        rgba[selected] = colour_sum / len(passes)
    if scene.view == "evals":  # the marcher's work instead of the surface: black (none) to yellow (the most)
        rgba = heat(per_ray, per_ray.max(), background=scene.background)
    shade_s = time.perf_counter() - t2

    in_box = evals > 0
    stats = {
        "evals_per_ray_mean": float(per_ray.mean()),
        "evals_per_ray_max": int(per_ray.max()),
        "evals_per_box_ray_mean": float(per_ray[in_box].mean()) if in_box.any() else 0.0,
        "rays": int(rays_marched),
        "pixels": int(per_ray.size),
        "supersampled_fraction": share if len(passes) > 1 else 0.0,  # pixels given more than their centre ray
        "hit_fraction": float(hit.mean()),
        "parse_s": parse_s,
        "prepare_s": prepare_s,
        "compile_s": compile_s,
        "kernel_compile_s": kernel.compile_s if not kernel.cached else 0.0,
        "choose_s": choose_s,  # choosing the marcher: the equation's interval or polynomial kernels, new or cached
        "kernel_cached": kernel.cached,
        "marcher_load_s": marcher_s,  # the first render in a process loads (or, once per machine, compiles) it
        "march_s": march_s,
        "shade_s": shade_s,
        "total_s": parse_s + prepare_s + compile_s + march_s + shade_s,
        "method": scene.method,
        "aa": scene.aa,
        "plan": plan,  # the render plan: "used" (no sympy), "written", or why there is none (fsurf.kernels.plan)
    }
    stats["skip_empty"] = marcher.skipper is not None  # empty-space skipping ran (fsurf.march.skip)
    stats["packets"] = marcher.packet is not None  # rays sampled in packets by F's packet kernel (fsurf.kernels.packet)
    if marcher.note:
        stats["note"] = marcher.note
    stats["solver"] = marcher.reason  # "polynomial (degree 4)", or why the scene is marched
    if fallbacks:
        fell = sum(int(f.sum()) for f in fallbacks)
        stats["polynomial_fallback_rays"] = fell  # rays the polynomial could not be trusted on: marched
        stats["polynomial_fallback_fraction"] = fell / max(1, sum(f.size for f in fallbacks))
    if exhausted:  # rays whose max_steps ran out before their segment's end: misses not proven
        stats["exhausted_fraction"] = sum(int(e.sum()) for e in exhausted) / max(1, sum(e.size for e in exhausted))
    if interval_evals:
        stats["interval_evals_per_ray_mean"] = sum(float(e.sum()) for e in interval_evals) / per_ray.size
    if certified_hits:
        proven = np.concatenate([c.ravel() for c in certified_hits])
        stats["certified_fraction"] = float(proven.mean()) if proven.size else 1.0  # hits proven the first root
    if proof is not None:
        from fsurf.march.frustum import DECIDED, UNPROVEN

        # pixels a proof ran out of budget on (dense stepping answered them: never a silent miss), and those
        # decided at tol (touches)
        stats["unproven_fraction"] = float((proof == UNPROVEN).mean())
        stats["decided_fraction"] = float((proof == DECIDED).mean())
    if shared_evals:
        stats["shared_cells"] = marcher.scene.switch("skip_empty")
        # interval evaluations per ray above count the shared cells' too, each divided among the rays sharing it
        stats["shared_interval_evals_per_ray_mean"] = sum(float(e.sum()) for e in shared_evals) / per_ray.size
        parts = np.concatenate([c.ravel() for c in culled])
        stats["culled_fraction"] = float(parts.mean()) if parts.size else 0.0  # of a ray's searched length
        from fsurf.march.frustum import CELL_FIGURES

        by_level = sum(cells)
        stats["cells"] = dict(zip(CELL_FIGURES, (int(c) for c in by_level.sum(axis=0)), strict=True))
        # per level: cells of more than 64 rays, 17-64, 5-16, 2-4, 1
        stats["cells_by_level"] = [dict(zip(CELL_FIGURES, (int(c) for c in row), strict=True)) for row in by_level]
    if given.fit:
        stats["fitted_camera"] = scene.camera.describe()
    return Render(
        depth, normal, rgba, origins, dirs, stats, given, kernel, evals=per_ray, camera=scene.camera, proof=proof
    )


def _prepare_clock() -> float:
    """Seconds this process has spent preparing fourier() data (0 when it has none)."""
    series = sys.modules.get("fsurf.fourier.series")
    return series.prepare_seconds if series is not None else 0.0


def compiled(scene: Scene):
    """(scene, kernel, marcher, seconds loading the marcher): what rendering `scene` needs, loaded or compiled.

    The kernel comes from its render plan (no sympy), from memory, the disk
    cache or sympy and numba; the marcher's compiled entry points and the
    shader are compiled once per machine (and a first compile says so), then
    loaded from numba's cache. With `view fit` the returned scene's camera
    frames the surface.
    """
    return _compiled(scene)[:4]


def _compiled(scene: Scene):
    """`compiled`, and what became of the render plan (stats["plan"])."""
    from fsurf import shade

    key = _plan_key(scene)
    planned = None if key is None else _planned(scene, key)
    if planned is not None:
        kernel, marcher = planned
        start = time.perf_counter()
        prepare([*marcher.entries, shade.ENTRY])
        return scene, kernel, marcher, time.perf_counter() - start, "used", 0.0

    from fsurf.fourier.spec import resolve_boxes
    from fsurf.kernels.surface import compile_surface
    from fsurf.march.marcher import choose

    if scene.method == "certified" and not shade.ENTRY.cached():  # a machine's first render: the marcher compiles
        from fsurf.march import frustum

        frustum.ENTRY.compile_aside()  # in a process of its own while this one compiles the kernels and the shader
    given = scene
    equation = scene.equation
    expr = resolve_boxes(equation.expr, scene.bounds)  # fourier terms with no box span the scene's bounds
    kernel = compile_surface(expr, equation.parameters, equation.text)
    if scene.fit:
        scene = dataclasses.replace(scene, camera=fitted_camera(scene, expr, kernel), fit=False)
    start = time.perf_counter()
    marcher = choose(scene, expr, kernel)  # with the equation's own interval or polynomial kernels, new or cached
    choose_s = time.perf_counter() - start
    prepare([*marcher.entries, shade.ENTRY])
    seconds = time.perf_counter() - start - choose_s
    if key is not None:
        why = _write_plan(key, given, expr, kernel, marcher)
    elif given.fit:
        why = "none: view fit frames the surface from F"
    else:  # fourier() terms, or an equation parsed outside the meaning cache (fsurf.lang.meaning)
        why = "none: the equation has no meaning key"
    return scene, kernel, marcher, seconds, why, choose_s


# --- render plans: a cached equation renders without sympy ------------------------------------


def _described(kernel) -> str:
    """F as sympy writes it: a planned kernel keeps it, so writing the image needs no sympy."""
    described = getattr(kernel, "described", None)
    return described if described is not None else str(kernel.expr)


def _plan_key(scene: Scene) -> str | None:
    """The name of the scene's render plan (fsurf.kernels.plan): its equation's meaning (fsurf.lang.meaning),
    the method and the switches, and for fourier() terms the bounds (a term with no box of its own spans
    them); None where there is none (an equation not read through the meaning cache, `view fit`, which
    needs F)."""
    meaning = getattr(scene.equation, "meaning", None)
    if meaning is None or scene.fit:
        return None
    from fsurf.kernels.plan import plan_key
    from fsurf.lang.meaning import DATA_MEANING
    from fsurf.lang.words import SWITCH_KEYS

    if meaning.startswith(DATA_MEANING):
        meaning = f"{meaning} in {json.dumps(scene.bounds, default=float)}"
    return plan_key(meaning, scene.method, {name: scene.switch(name) for name in SWITCH_KEYS})


def _planned(scene: Scene, key: str):
    """(kernel, marcher) as the scene's render plan names them, or None where there is none or it does not hold.

    The plan holds what `choose` chose when it was written. Robust's choice
    also depends on what this machine has compiled (the empty-space pre-pass,
    the packet marcher): a plan is written only when neither ran, and read
    only while neither could. Certified's plan names F's packet kernel where
    packets pay, used when it and the marcher's packet form are compiled.
    """
    import importlib

    from fsurf.jitcache import ENTRIES
    from fsurf.kernels import plan as plans
    from fsurf.march.marcher import Marcher

    plan = plans.read(key)
    if plan is None:
        return None
    try:
        facts, chosen, robust = plan["kernel"], plan["marcher"], plan["robust"]
        if tuple(facts["parameters"]) != tuple(scene.equation.parameters):
            return None
        if robust is not None:
            from fsurf.march import skip

            if scene.switch("skip_empty") and skip.pays_off(None, scene.width * scene.height):
                return None  # the pre-pass would run now (a planned F has no fourier() terms)
            if robust["packets_may_pay"]:
                from fsurf.march import packets

                if packets.enabled() and packets.ENTRY.cached():
                    return None
        kernel = plans.load_kernel(facts, lambda: scene.equation.expr, lambda: kernel_source(scene))
        interval = None if chosen["interval"] is None else plans.load_pruned(chosen["interval"])
        polynomial = None if chosen["polynomial"] is None else plans.load_polynomial(chosen["polynomial"])
        if kernel is None or (interval is None) != (chosen["interval"] is None):
            return None
        if (polynomial is None) != (chosen["polynomial"] is None):
            return None
        entries = []
        for module, name in chosen["entries"]:
            if not str(module).startswith("fsurf."):
                return None  # entry points live in fsurf's own modules: a plan naming another is not fsurf's
            importlib.import_module(module)
            entries.append(ENTRIES[name])
        reason = str(chosen["reason"])
        packet = _planned_packet(chosen.get("packet"))
    except (KeyError, TypeError, ValueError, ImportError):
        return None  # a plan of another shape: rebuilt
    if packet is not None:
        from fsurf.march import frustum

        entries = [frustum.PACKET_ENTRY if entry is frustum.ENTRY else entry for entry in entries]
    params = kernel.parameter_array(scene.env.parameters)
    marcher = Marcher(
        scene, kernel.surface, params, reason, interval=interval, polynomial=polynomial, entries=tuple(entries),
        packet=packet,
    )  # fmt: skip
    return kernel, marcher


def _planned_packet(facts):
    """The packet kernel a certified plan names, where it and the certified marcher's packet form are compiled."""
    if facts is None:
        return None
    from fsurf.kernels import plan as plans
    from fsurf.march import frustum, packets

    if not packets.enabled() or not frustum.PACKET_ENTRY.cached():
        return None
    return plans.load_packet(facts)


def _write_plan(key: str, scene: Scene, expr, kernel, marcher) -> str:
    """Keep what `compiled` found as the scene's render plan; says "written", or why there is none."""
    from fsurf.kernels import plan as plans

    certified = marcher.interval is not None and marcher.polynomial is None
    if marcher.skipper is not None or (marcher.packet is not None and not certified) or marcher.note:
        return "none: this marcher depends on what the machine has compiled (the pre-pass, packets)"
    facts = plans.kernel_facts(kernel)
    if facts is None:
        return "none: the kernel reads a table of monomials"
    if kernel.fourier and marcher.interval is None:
        return "none: fourier() terms are planned for the certified marcher only"
    entries = marcher.entries
    if marcher.packet is not None:  # the plan names the marcher without packets; reading it asks for them again
        from fsurf.march import frustum

        entries = [frustum.ENTRY if entry is frustum.PACKET_ENTRY else entry for entry in entries]
    chosen = {
        "reason": marcher.reason,
        "entries": [[entry.function.__module__, entry.name] for entry in entries],
        "interval": None if marcher.interval is None else plans.pruned_facts(marcher.interval),
        "polynomial": None if marcher.polynomial is None else plans.polynomial_facts(marcher.polynomial),
    }
    if certified:
        from fsurf.march import packets

        chosen["packet"] = packets.plan_facts(expr, scene.equation.parameters, scene.equation.text, kernel)
    robust = None
    if scene.method == "robust" and marcher.polynomial is None:
        from fsurf.march import packets

        robust = {"packets_may_pay": bool(packets.may_pay(expr))}
    plans.write(key, {"kernel": facts, "marcher": chosen, "robust": robust})
    return "written"


def fitted_camera(scene: Scene, expr=None, kernel=None):
    """Where `view fit` puts the scene's camera: its own direction, up and fov, at the look-at point and
    distance that make the surface's part inside the bounds fill the image.

    The surface is found as the small cells of the box that interval bounds
    of F cannot prove empty (fsurf.march.cells); where F has no interval
    bounds, as the hits of a quick 96x96 render from the camera as it stands.
    """
    from fsurf.fourier.spec import resolve_boxes
    from fsurf.kernels.surface import compile_surface
    from fsurf.march import cells, skip

    if scene.bounds is None:
        raise FsurfError("view fit frames the surface inside the bounds: give bounds (e.g. bounds -5:5)")
    if kernel is None:
        expr = resolve_boxes(scene.equation.expr, scene.bounds)
        kernel = compile_surface(expr, scene.equation.parameters, scene.equation.text)
    params = kernel.parameter_array(scene.env.parameters)
    try:
        interval = skip.value_kernel(expr, scene.equation.parameters, scene.equation.text)
    except FsurfError:
        interval = None
    if interval is not None:
        prepare([cells.ENTRY])
        lo, hi = cells.surface_cells(interval, params, scene.bounds)
        points = cells.corners(lo, hi)
    else:
        quick = render_scene(dataclasses.replace(scene, width=96, height=96, aa=1, fit=False, view="shaded"))
        points = quick.position[quick.hit]
    if not len(points):
        raise FsurfError("view fit finds no surface inside the bounds")
    return cameras.fit(scene.camera, points, scene.width, scene.height)


def _grown_window(window, width: int, height: int, border: int):
    """The window grown by `border` pixels (within the image), and the slices that cut the window back out."""
    if window is None or border == 0:
        return window, (slice(None), slice(None))
    x0, y0, x1, y1 = window
    gx0, gy0 = max(0, x0 - border), max(0, y0 - border)
    gx1, gy1 = min(width, x1 + border), min(height, y1 + border)
    return (gx0, gy0, gx1, gy1), (slice(y0 - gy0, y1 - gy0), slice(x0 - gx0, x1 - gx0))


def _selected_rays(camera, width: int, height: int, jitter, window, selected: np.ndarray, band: int = 16):
    """(origins, directions), (N, 3) each: the rays through `jitter` of the `selected` pixels, in row order.

    Rays are made only for the columns that hold selected pixels in each band
    of rows, not for the whole window: a few edges need a few rays.
    """
    x0, y0 = (0, 0) if window is None else window[:2]
    origins, directions = [np.empty((0, 3))], [np.empty((0, 3))]
    for top in range(0, selected.shape[0], band):
        rows = selected[top : top + band]
        columns = np.flatnonzero(rows.any(axis=0))
        if columns.size:
            left, right = int(columns[0]), int(columns[-1]) + 1
            o, d = cameras.rays(camera, width, height, jitter, (x0 + left, y0 + top, x0 + right, y0 + top + len(rows)))
            origins.append(o[rows[:, left:right]])
            directions.append(d[rows[:, left:right]])
    return np.concatenate(origins), np.concatenate(directions)


def _subpixel_offsets(aa: int) -> list[tuple[float, float]]:
    """Stratified positions inside a pixel for aa×aa supersampling."""
    steps = [(k + 0.5) / aa for k in range(aa)]
    return [(a, b) for a in steps for b in steps]


def kernel_source(scene: Scene) -> str:
    """The generated kernel source for the scene's equation (what --show-code and :code print)."""
    from fsurf.kernels.surface import generate_source

    equation = scene.equation
    return generate_source(equation.expr, equation.parameters, equation.text)[0]


def kernels_compiled() -> int:
    """How many kernels this process compiled (not loaded from any cache): what the REPL reports.

    0 while the kernel generator is not imported: a render from its plan needs neither it nor sympy."""
    surface = sys.modules.get("fsurf.kernels.surface")
    return 0 if surface is None else surface.compile_count


def trace_ray(result: Render, x: int, y: int):
    """The march of pixel (x, y)'s centre ray in `result`, replayed with every sample (fsurf.march.replay).

    The ray, the kernel, the settings and the empty-space pre-pass's narrowing
    are the render's own. The robust, newton and monotone marchers are
    replayed as they ran; a polynomial or certified render's ray is replayed
    with the robust marcher (its `method` says which ran).
    """
    from fsurf.march import replay, skip

    scene = dataclasses.replace(result.scene, camera=result.camera or result.scene.camera, fit=False)
    if not (0 <= x < scene.width and 0 <= y < scene.height):
        raise FsurfError(f"pixel ({x}, {y}) is outside the {scene.width}x{scene.height} image")
    params = result.kernel.parameter_array(scene.env.parameters)
    origin, direction = result.origins[y, x], result.directions[y, x]
    span = None
    if result.stats.get("skip_empty") and scene.method == "robust":
        interval = skip.value_kernel(result.kernel.expr, scene.equation.parameters, scene.equation.text)
        o, d = origin[None, None], direction[None, None]
        starts, ends, _ = skip.grid_span(interval, params, o, d, scene, (x, y, x + 1, y + 1))
        span = (float(starts[0, 0]), float(ends[0, 0]))
    settings = scene.march_settings()
    return replay.replay(result.kernel.surface, params, origin, direction, scene.bounds, settings, scene.method, span)
