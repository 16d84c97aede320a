"""A render too big to hold → tiles run through fsurf.app.batch → one image file, written band by band.

`fsurf render ... --size 16384x16384 --tiles 1024 -o big.png` cuts the image
into tiles, renders each as a `batch.Task` (locally or on a Dask cluster) and
writes the file with OpenImageIO's scanline output as each band of tiles
(one tile high, the image wide) completes, in order. A finished tile waits in
memory only until its band is complete, so memory holds about a band and
the tiles in flight, never the image. The file appears whole or not at all.

A tile is `render_scene(scene, window=...)`, whose pixels equal the untiled
render's (it marches its own apron where adaptive anti-aliasing looks at a
pixel's neighbours), so the assembled image is the untiled image exactly.
"""

from __future__ import annotations

import contextlib
import itertools
import os
import time

import numpy as np

from fsurf import image
from fsurf.app import batch
from fsurf.errors import FsurfError
from fsurf.scene import scene_from_text

MIN_TILE = 16
AUTO_TILES = (1024, 512, 256, 128, 64, 32, MIN_TILE)  # tried in turn when a frame does not fit at once
BAND_BYTES_PER_PIXEL = {"openexr": 48}  # a finished band's file pixels (EXR: 11 float32 channels)
DISPLAY_BAND_BYTES_PER_PIXEL = 8  # PNG, JPEG, TIFF: 4 channels of up to 16 bits
ENCODED_BYTES_PER_PIXEL = 8  # PNG and JPEG are encoded in memory whole (at most the raw pixels)


def tiled_bytes(width: int, height: int, tile: int, aa: int, fmt: str, workers: int) -> int:
    """About the peak memory of a tiled render: two bands waiting, the tiles in flight, an encoded file."""
    from fsurf.render import frame_bytes

    band = 2 * tile * width * BAND_BYTES_PER_PIXEL.get(fmt, DISPLAY_BAND_BYTES_PER_PIXEL)
    flight = workers * frame_bytes((tile + 4) ** 2, aa, fmt == "openexr")  # each tile marches an apron
    encoded = 0 if fmt in ("openexr", "tiff") else width * height * ENCODED_BYTES_PER_PIXEL
    return band + flight + encoded


def auto_tile(width: int, height: int, aa: int, fmt: str, workers: int | None = None) -> int | None:
    """The largest tile edge whose tiled render fits the memory a frame may take; None when none does."""
    from fsurf.render import frame_budget

    budget = frame_budget()
    n = workers or os.cpu_count() or 1
    for tile in AUTO_TILES:
        if budget is None or tiled_bytes(width, height, tile, aa, fmt, n) <= budget:
            return tile
    return None


def check_tiled(width: int, height: int, tile: int, aa: int, fmt: str, workers: int | None = None) -> None:
    """Refuse, before rendering, a tiled render whose bands would not fit; say what would."""
    from fsurf import memory
    from fsurf.render import frame_budget

    budget = frame_budget()
    n = workers or os.cpu_count() or 1
    need = tiled_bytes(width, height, tile, aa, fmt, n)
    if budget is None or need <= budget:
        return
    better = auto_tile(width, height, aa, fmt, workers)
    hint = f"tiles of {better} would (--tiles {better})" if better else "a smaller image would"
    raise FsurfError(
        f"a {width}x{height} image in tiles of {tile} needs about {memory.gib(need)} and "
        f"{memory.gib(memory.free_memory())} is free: {hint}"
    )


def windows(width: int, height: int, tile: int) -> list[tuple[int, int, int, int]]:
    """The tiles (x0, y0, x1, y1) covering the image, row by row; the last row and column may be smaller."""
    return [
        (x0, y0, min(x0 + tile, width), min(y0 + tile, height))
        for y0 in range(0, height, tile)
        for x0 in range(0, width, tile)
    ]


def render_tiled(
    text: str,
    output,
    *,
    tile: int,
    source: str = "<scene>",
    workers: int | None = None,
    scheduler: str | None = None,
    progress=None,
) -> dict:
    """Render the scene a script describes to `output` in tiles of `tile` pixels; returns the combined stats.

    The format follows the extension, as for `Render.save` (EXR adds Z, N, P).
    """
    if tile < MIN_TILE:
        raise FsurfError(f"--tiles takes a tile edge of at least {MIN_TILE} pixels, got {tile}")
    output = os.fspath(output)
    fmt = image.format_of(output)
    scene = scene_from_text(text, source=source)
    scene.check()
    width, height = scene.width, scene.height
    check_tiled(width, height, tile, scene.aa, fmt, 1 if scheduler else workers)
    tasks = [batch.Task(text, source, window=w, aovs=fmt == "openexr") for w in windows(width, height, tile)]
    start = time.perf_counter()
    results = batch.run(tasks, workers=workers, scheduler=scheduler, progress=progress)
    with contextlib.closing(results):
        first = next(results)
        with image.row_writer(output, width, height, first[1].metadata) as rows:
            stats = _assemble(itertools.chain([first], results), rows, fmt, width, tile)
    stats["total_s"] = time.perf_counter() - start
    return stats


def _assemble(results, rows: image.RowWriter, fmt: str, width: int, tile: int) -> dict:
    """Place each tile's pixels into its band; write every band that is complete, in order."""
    bands: dict[int, np.ndarray] = {}
    missing: dict[int, int] = {}  # band → tiles it still waits for
    tiles_per_band = -(-width // tile)
    next_band = 0
    all_stats = []
    for task, result in results:
        x0, y0, x1, y1 = task.window
        pixels, channels = image.file_pixels(
            fmt, result.rgba, result.depth, result.normal, result.position, result.evals, result.proof
        )
        band = y0 // tile
        if band not in bands:
            bands[band] = np.empty((y1 - y0, width, pixels.shape[2]), pixels.dtype)
            missing[band] = tiles_per_band
        bands[band][:, x0:x1] = pixels
        missing[band] -= 1
        all_stats.append(result.stats)
        while missing.get(next_band) == 0:
            rows.write_rows(next_band * tile, bands.pop(next_band), channels)
            del missing[next_band]
            next_band += 1
    return combined_stats(all_stats)


def combined_stats(stats: list[dict]) -> dict:
    """The tiles' stats as one render's: per-pixel means weighted by pixels, march and shade times summed.

    `total_s` is left for the caller to set to the wall-clock time.
    """
    pixels = np.array([s["pixels"] for s in stats], dtype=float)
    weights = pixels / pixels.sum()

    def mean(key):
        return float(np.dot(weights, [s.get(key, 0.0) for s in stats]))

    out = dict(stats[0])
    out.update(
        rays=int(sum(s["rays"] for s in stats)),
        pixels=int(pixels.sum()),
        hit_fraction=mean("hit_fraction"),
        evals_per_ray_mean=mean("evals_per_ray_mean"),
        evals_per_box_ray_mean=mean("evals_per_box_ray_mean"),
        evals_per_ray_max=max(s["evals_per_ray_max"] for s in stats),
        kernel_cached=all(s["kernel_cached"] for s in stats),
        tiles=len(stats),
    )
    for key in (
        "supersampled_fraction",
        "interval_evals_per_ray_mean",
        "polynomial_fallback_fraction",
        "exhausted_fraction",
    ):
        if any(key in s for s in stats):
            out[key] = mean(key)
    for key in ("march_s", "shade_s"):  # work, summed over the tiles (and the workers)
        out[key] = float(sum(s[key] for s in stats))
    for key in ("parse_s", "compile_s", "kernel_compile_s", "marcher_load_s"):  # once per worker
        out[key] = float(max(s[key] for s in stats))
    return out
