"""hits (depth, gradient, ray directions) → shaded RGBA, linear, premultiplied alpha.

Two colours for the two sides of the surface, as SURFER does: `front` where
the ray arrives from the side where F > 0 (∇F·d < 0), `back` where it comes
from F < 0, so a user sees at once which side is which. The light is a
headlight (from the eye, so nothing the camera sees is ever unlit) plus a key
light above and to the left of the camera, with a soft specular highlight.
Colours are given in sRGB (what people type) and shaded in linear light.
Pixels with no hit get the background: alpha 0 unless a background colour was
set, which makes the image opaque.

The colour of a hit depends only on its normal, its side and the ray, so a
pixel whose neighbours agree on those is uniform: `edge_pixels` finds the
others, the only pixels adaptive supersampling needs to sample again.

Shading is one compiled, parallel pass over the rays (`shade`): the normal
and the colour of each hit, the background of each miss, written straight
into the two output arrays, so it costs a few milliseconds at 512².
"""

from __future__ import annotations

import functools
import math

import numpy as np
from numba import prange, types

from fsurf.colour import quantised, srgb_encode
from fsurf.colour import srgb_decode as srgb_to_linear
from fsurf.jitcache import Entry, cached_jit

AMBIENT = 0.10
HEADLIGHT = 0.55
KEY_LIGHT = 0.45
KEY_DIRECTION = (-0.45, 0.75, 0.5)  # camera space: left, up, towards the viewer
SPECULAR = 0.25
SHININESS = 48  # a whole number: the power is a few multiplications

EDGE_NORMAL_ANGLE = 8.0  # degrees between neighbours' normals beyond which a pixel's colour may vary
EDGE_DEPTH_JUMP = 0.01  # a depth step beyond this share of the scene size (and beyond a steep slope) is an edge
EDGE_SLOPE = 6.0  # depth step per unit of sideways distance: steeper than a surface at 80° to the view

FRONT = (0.95, 0.70, 0.25)  # sRGB: warm gold
BACK = (0.30, 0.55, 0.95)  # sRGB: cool blue


def _shade_loop(t, grad, directions, key, front, back, background, normal, rgba):
    """Per ray: its unit normal (NaN for none) and its colour, or the background where nothing was hit."""
    for i in prange(t.shape[0]):
        if not t[i] - t[i] == 0.0:  # no hit: inf (or NaN)
            normal[i, 0], normal[i, 1], normal[i, 2] = math.nan, math.nan, math.nan
            for c in range(4):
                rgba[i, c] = background[c]
            continue
        # -- the unit normal ∇F/|∇F|: divided by the largest component first, so |∇F| of 1e200
        # neither overflows nor underflows; NaN where the gradient vanishes or is not finite
        gx, gy, gz = grad[i, 0], grad[i, 1], grad[i, 2]
        scale = 1.0 / max(abs(gx), abs(gy), abs(gz))
        nx, ny, nz = gx * scale, gy * scale, gz * scale
        scale = 1.0 / math.sqrt(nx * nx + ny * ny + nz * nz)
        nx, ny, nz = nx * scale, ny * scale, nz * scale
        if not (nx - nx == 0.0 and ny - ny == 0.0 and nz - nz == 0.0):
            normal[i, 0], normal[i, 1], normal[i, 2] = math.nan, math.nan, math.nan
            nx, ny, nz = 0.0, 0.0, 0.0  # shaded by the ambient light alone
        else:
            normal[i, 0], normal[i, 1], normal[i, 2] = nx, ny, nz
        # -- which side: the ray arrives from F > 0 when ∇F·d <= 0; turn the normal to the viewer
        dx, dy, dz = directions[i, 0], directions[i, 1], directions[i, 2]
        outside = nx * dx + ny * dy + nz * dz <= 0.0
        if not outside:
            nx, ny, nz = -nx, -ny, -nz
        # -- light: headlight, key light, and a highlight halfway between the key and the view
        head = min(max(-(nx * dx + ny * dy + nz * dz), 0.0), 1.0)
        lit = min(max(nx * key[0] + ny * key[1] + nz * key[2], 0.0), 1.0)
        diffuse = HEADLIGHT * head + KEY_LIGHT * lit
        hx, hy, hz = key[0] - dx, key[1] - dy, key[2] - dz
        towards = (nx * hx + ny * hy + nz * hz) / math.sqrt(hx * hx + hy * hy + hz * hz)
        spec = SPECULAR * min(max(towards, 0.0), 1.0) ** SHININESS
        base = front if outside else back
        for c in range(3):
            rgba[i, c] = min(max(base[c] * (AMBIENT + diffuse) + spec, 0.0), 1.0)
        rgba[i, 3] = 1.0


def _signature():
    f8_1d, f8_2d = types.float64[::1], types.float64[:, ::1]
    return types.void(f8_1d, f8_2d, f8_2d, f8_1d, f8_1d, f8_1d, f8_1d, f8_2d, types.float32[:, ::1])


ENTRY = Entry("shader", _shade_loop, _signature, estimate_s=2.0)


def shade(t: np.ndarray, grad: np.ndarray, directions: np.ndarray, basis, front=FRONT, back=BACK, background=None):
    """(rgba, normal) for rays' hits: t (...), ∇F there (..., 3) and the rays' unit directions (..., 3).

    rgba (..., 4) is float32 linear colour, premultiplied: the background
    (alpha 0 unless a background colour is set) where t is inf. normal
    (..., 3) holds the unit normals, NaN where nothing was hit or ∇F vanishes.
    `basis` is the camera's (eye, right, up, forward), which places the key
    light. One compiled pass over the rays; only the two outputs are allocated.
    """
    _, right, up, forward = basis
    key = KEY_DIRECTION[0] * right + KEY_DIRECTION[1] * up - KEY_DIRECTION[2] * forward
    key = key / np.linalg.norm(key)
    fill = np.zeros(4)
    if background is not None:
        fill[:3], fill[3] = srgb_to_linear(background), 1.0
    shape = t.shape
    n = t.size
    rgba, normal = np.empty((n, 4), dtype=np.float32), np.empty((n, 3))
    colours = (np.asarray(srgb_to_linear(c), dtype=np.float64) for c in (front, back))
    ENTRY.load()(
        _flat(t, n, 1).reshape(n), _flat(grad, n, 3), _flat(directions, n, 3), key, *colours, fill, normal, rgba
    )
    return rgba.reshape(*shape, 4), normal.reshape(*shape, 3)


_BUCKET_SHIFT = 15  # a float32 in [0, 1] finds its first candidate code in the table of its bits >> this


@functools.cache
def _code_table() -> tuple[np.ndarray, np.ndarray]:
    """The 8-bit sRGB code of a straight colour value v in [0, 1], as fsurf.image's NumPy passes make it, as a table.

    `thresholds[k]` is the least float32 v whose code is above k (found by
    bisection over float32 bit patterns, each step fsurf.image's own float32
    steps: srgb_encode, × 255, + 0.5, floor), so the code of v is the number
    of thresholds at or below it; `first[b]` is that number at the smallest
    float32 whose bits >> _BUCKET_SHIFT are b, from where a value steps up at
    most a code or two. Exact where the NumPy steps never step down as v
    grows: the thresholds are this machine's NumPy's, and on the project's
    machine every float32 in [0, 1] got NumPy's code (checked once, all
    1,065,353,217; tests/test_shade.py checks every threshold's neighbours
    and a million values wherever it runs).
    """
    codes = np.arange(1, 256)
    lo, hi = np.zeros(255, np.int64), np.full(255, np.float32(1).view(np.int32), np.int64)
    while np.any(hi - lo > 1):  # code(lo) < k <= code(hi), k = 1 … 255
        mid = (lo + hi) // 2
        above = png_codes(mid.astype(np.int32).view(np.float32)) >= codes
        lo, hi = np.where(above, lo, mid), np.where(above, mid, hi)
    thresholds = hi.astype(np.int32).view(np.float32)
    starts = (np.arange((int(np.float32(1).view(np.int32)) >> _BUCKET_SHIFT) + 1) << _BUCKET_SHIFT).astype(np.int32)
    first = np.searchsorted(thresholds, starts.view(np.float32), side="right").astype(np.int32)
    return thresholds, first


def png_codes(values: np.ndarray) -> np.ndarray:
    """Straight colour values (float32 in [0, 1]) → their 8-bit codes, in fsurf.image's float32 steps."""
    return quantised(srgb_encode(values), np.uint8)


@cached_jit(nogil=True, error_model="numpy")
def _display_loop(rgba, out, thresholds, first):
    """fsurf.image's PNG conversion, pixel by pixel: alpha as it computes it, each colour's code from the table."""
    zero, one, top, half = np.float32(0.0), np.float32(1.0), np.float32(255.0), np.float32(0.5)
    cell = np.empty(1, dtype=np.float32)
    bits = cell.view(np.int32)  # a value's bit pattern, through memory (numba casts no scalar's bits)
    last = thresholds.shape[0]
    for i in range(rgba.shape[0]):
        a = rgba[i, 3]
        a = zero if not a > zero else (one if a > one else a)  # NaN counts as 0
        for c in range(3):
            v = rgba[i, c] / a if a > zero else zero
            v = zero if not v > zero else (one if v > one else v)  # NaN, −0 and negatives count as +0
            cell[0] = v
            code = first[bits[0] >> _BUCKET_SHIFT]
            while code < last and thresholds[code] <= v:
                code += 1
            out[i, c] = np.uint8(code)
        out[i, 3] = np.uint8(math.floor(a * top + half))


def display_bytes(rgba: np.ndarray) -> np.ndarray:
    """(H, W, 4) linear premultiplied float32 → (H, W, 4) uint8 straight sRGB and alpha, compiled.

    What fsurf.image stores in a PNG, for fsurf view's page (`page_image`):
    its alpha steps, and each colour's code from a table of where
    fsurf.image's float32 NumPy steps (1/2.4 power and all) change code
    (`_code_table`), in one loop, serial (it runs beside a render's parallel
    march): 2-4 ms at 256², where the NumPy passes took 10-15 and a loop
    with the power 5-10 of a frame's CPU (tests/test_shade.py checks that
    the bytes are the same).
    """
    rgba = np.ascontiguousarray(rgba, dtype=np.float32)
    h, w = rgba.shape[:2]
    out = np.empty((h * w, 4), dtype=np.uint8)
    _display_loop(rgba.reshape(h * w, 4), out, *_code_table())
    return out.reshape(h, w, 4)


def _flat(a: np.ndarray, n: int, width: int) -> np.ndarray:
    """`a` as a C-contiguous (n, width) float64 array: a view where it already is one."""
    return np.ascontiguousarray(a, dtype=np.float64).reshape(n, width)


def edge_pixels(hit: np.ndarray, depth: np.ndarray, normal: np.ndarray, directions: np.ndarray, size: float):
    """(H, W) bool: the pixels whose colour may vary inside them, the ones supersampling must refine.

    Two neighbouring pixels differ when one hits and the other does not, when
    they see different sides, when their normals are more than
    EDGE_NORMAL_ANGLE apart, or when their depths jump (more than
    EDGE_DEPTH_JUMP of the scene `size` and more than a surface at 80° to the
    view would step). Both pixels of every differing pair are marked, and the
    mark is widened by one pixel, so an edge that passes between two pixel
    centres, or clips a corner, is caught from both sides.
    """
    n = np.nan_to_num(normal)  # a hit with no normal compares as differing from everything
    facing = np.einsum("...k,...k->...", n, directions) > 0.0
    marked = np.zeros(hit.shape, dtype=bool)
    cos_limit = np.cos(np.radians(EDGE_NORMAL_ANGLE))
    beside, below = (np.s_[:, :-1], np.s_[:, 1:]), (np.s_[:-1], np.s_[1:])  # each pixel and its neighbour
    for a, b in (beside, below):
        ha, hb = hit[a], hit[b]
        both = ha & hb
        with np.errstate(invalid="ignore"):
            step = np.abs(depth[a] - depth[b])
            sideways = np.where(both, depth[a], 0.0) * np.linalg.norm(directions[a] - directions[b], axis=-1)
            jump = (step > EDGE_DEPTH_JUMP * size) & (step > EDGE_SLOPE * sideways)
        bent = np.einsum("...k,...k->...", n[a], n[b]) < cos_limit
        differ = (ha != hb) | (both & ((facing[a] != facing[b]) | bent | jump))
        marked[a] |= differ
        marked[b] |= differ
    return _dilate(marked)


def _dilate(mask: np.ndarray) -> np.ndarray:
    """The mask widened by one pixel in all eight directions."""
    h, w = mask.shape
    padded = np.pad(mask, 1)
    out = np.zeros_like(mask)
    for dy in range(3):
        for dx in range(3):
            out |= padded[dy : dy + h, dx : dx + w]
    return out


# --- the evals view: work per pixel as a heat map --------------------------------------------

# sRGB stops from no work to the most (dark to bright, like matplotlib's inferno): a pixel's colour
# is interpolated between them in sRGB, so equal steps of work look like equal steps of colour
HEAT_STOPS = ((0.0, 0.0, 0.02), (0.34, 0.06, 0.43), (0.74, 0.22, 0.33), (0.98, 0.56, 0.04), (0.99, 1.0, 0.64))
HEAT_NAMES = ("black", "purple", "red", "orange", "yellow")


def heat_legend(top: float) -> str:
    """The heat map's scale in words: how many evaluations each of its colours stands for."""
    stops = np.linspace(0.0, 1.0, len(HEAT_STOPS))
    counts = [max(float(top), 2.0) ** f for f in stops]
    return ", ".join(f"{c:.0f} {name}" for c, name in zip(counts, HEAT_NAMES, strict=True)) + " (a log scale)"


def heat_srgb(fraction: np.ndarray) -> np.ndarray:
    """(..., 3) sRGB colours of the heat map at `fraction` (0 … 1) of its scale."""
    f = np.clip(np.asarray(fraction, dtype=np.float64), 0.0, 1.0)
    at = np.linspace(0.0, 1.0, len(HEAT_STOPS))
    stops = np.asarray(HEAT_STOPS)
    return np.stack([np.interp(f, at, stops[:, c]) for c in range(3)], axis=-1)


def heat_fraction(evals, top: float) -> np.ndarray:
    """Where on the heat map's scale (0 … 1) a pixel with `evals` evaluations lies: log(evals) / log(top)."""
    return np.log(np.maximum(np.asarray(evals, dtype=np.float64), 1.0)) / np.log(max(float(top), 2.0))


def heat(evals: np.ndarray, top: float, background=None) -> np.ndarray:
    """(..., 4) linear premultiplied RGBA: evaluations per pixel from 1 to `top` as the heat map, on a
    logarithmic scale (a few rays that take hundreds of steps would otherwise leave the rest one colour).

    A pixel whose ray was not marched (it missed the box, or skipping proved
    it empty) shows the background (transparent unless one is set).
    """
    evals = np.asarray(evals, dtype=np.float64)
    rgba = np.zeros(evals.shape + (4,), dtype=np.float32)
    if background is not None:
        rgba[..., :3], rgba[..., 3] = srgb_to_linear(background), 1.0
    worked = evals > 0
    rgba[worked, :3] = srgb_to_linear(heat_srgb(heat_fraction(evals[worked], top)))
    rgba[worked, 3] = 1.0
    return rgba
