"""rays + a NumPy field → depth, normals and a shaded image, by the paper's own algorithm.

A faithful NumPy implementation of the renderer Favorite and Boerwinkle
describe, the baseline fsurf's speed is measured against. Nothing here
imports fsurf.

- Vectorised over rays (§4): every ray advances together, one increment at a
  time, as NumPy arrays.
- Monotone Newton (§3): forward steps |f / f'| clamped to [min_step,
  max_step]; a ray stops at the first sample whose sign differs from the sign
  at its origin; no refinement of the root.
- Derivatives by the definition, (f(p + Δd) − f(p)) / Δ with a hard-coded Δ
  (§2), along the ray: two evaluations per step. Normals for shading the same
  way along x, y and z.
- Domain bounding by culling (§5): every increment the rays that have left
  the box, or gone past the maximum render distance, are culled.
- A Fourier field is the series summed term by term (§4): numpy `fftn` of the
  sampled data, the lowest terms, and for each evaluation a points × terms
  complex128 array of e^{i k·x}, summed against the coefficients.

Where the paper is silent the choice favours the baseline: a bounded ray
starts where it enters the box rather than at the eye (so the eye's sign is
the sign at the box, as fsurf's `monotone` method does), finished and culled
rays leave the arrays, and the points × terms product is done in chunks of
points so that memory stays bounded (the paper ran out of it).
"""

from __future__ import annotations

import numpy as np

DELTA = 1e-5  # the hard-coded Δ of the finite differences, in world units
CHUNK_ELEMENTS = 1 << 22  # points × terms per chunk of the Fourier sum (64 MB of complex128)


def render(field, origins, directions, bounds, min_step, max_step, max_distance, max_steps=10_000):
    """March every ray by monotone Newton; returns (depth, normal, rgb, evaluations per ray).

    `field(x, y, z)` takes and returns 1-d arrays; `bounds` is (lo, hi) for a
    cube or None. depth is inf where nothing was hit, normal and rgb NaN/0
    there; shapes follow `origins`.
    """
    shape = origins.shape[:-1]
    o = np.asarray(origins, dtype=np.float64).reshape(-1, 3)
    d = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
    n = o.shape[0]
    depth = np.full(n, np.inf)
    evals = np.zeros(n, dtype=np.int64)

    # -- domain bounding: each ray starts where it enters the box; rays that miss it are culled now
    if bounds is None:
        lo = hi = None
        active = np.arange(n)
        t = np.zeros(n)
    else:
        lo, hi = float(bounds[0]), float(bounds[1])
        t_in, t_out = _slab(o, d, lo, hi)
        active = np.flatnonzero(t_in <= t_out)
        t = t_in[active]
    oa, da = o[active], d[active]
    p = oa + t[:, None] * da
    f = field(p[:, 0], p[:, 1], p[:, 2])
    evals[active] += 1
    positive = f > 0.0  # the sign at the origin of the march

    # -- march: all live rays take one monotone Newton step per increment
    for _ in range(max_steps):
        if active.size == 0:
            break
        q = p + DELTA * da
        slope = (field(q[:, 0], q[:, 1], q[:, 2]) - f) / DELTA
        with np.errstate(divide="ignore", invalid="ignore"):
            step = np.abs(f / slope)
        step = np.clip(np.where(np.isfinite(step), step, max_step), min_step, max_step)
        t = t + step
        p = oa + t[:, None] * da
        evals[active] += 1

        # -- cull the rays that left the box or the render distance
        keep = t <= max_distance
        if lo is not None:
            keep &= ((p >= lo) & (p <= hi)).all(axis=1)
        active, t, p, oa, da, positive = active[keep], t[keep], p[keep], oa[keep], da[keep], positive[keep]

        f = field(p[:, 0], p[:, 1], p[:, 2])
        evals[active] += 1
        hit = np.isfinite(f) & ((f > 0.0) != positive)
        depth[active[hit]] = t[hit]
        live = ~hit
        active, t, p, oa, da, positive, f = (a[live] for a in (active, t, p, oa, da, positive, f))

    # -- shade: finite-difference normals, a headlight
    normal = np.full((n, 3), np.nan)
    rgb = np.zeros((n, 3))
    hits = np.flatnonzero(np.isfinite(depth))
    if hits.size:
        ph = o[hits] + depth[hits, None] * d[hits]
        f0 = field(ph[:, 0], ph[:, 1], ph[:, 2])
        grad = np.empty((hits.size, 3))
        for axis in range(3):
            q = ph.copy()
            q[:, axis] += DELTA
            grad[:, axis] = (field(q[:, 0], q[:, 1], q[:, 2]) - f0) / DELTA
        evals[hits] += 4
        with np.errstate(invalid="ignore", divide="ignore"):
            normal[hits] = grad / np.linalg.norm(grad, axis=1, keepdims=True)
        light = np.abs(np.einsum("ij,ij->i", normal[hits], d[hits]))
        rgb[hits] = np.nan_to_num(light)[:, None] * np.array([0.95, 0.70, 0.25])
    return depth.reshape(shape), normal.reshape(*shape, 3), rgb.reshape(*shape, 3), evals.reshape(shape)


def _slab(o, d, lo, hi):
    """Where each ray enters and leaves the cube [lo, hi]³ (t_in > t_out when it misses)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        a = (lo - o) / d
        b = (hi - o) / d
    near = np.where(np.isnan(a), -np.inf, np.minimum(a, b))
    far = np.where(np.isnan(b), np.inf, np.maximum(a, b))
    return np.maximum(near.max(axis=1), 0.0), far.min(axis=1)


def sample(field, grid: int, lo: float, hi: float) -> np.ndarray:
    """The field on the periodic grid lo + i (hi − lo) / grid, i = 0 … grid − 1, per axis."""
    x = lo + (hi - lo) * np.arange(grid) / grid
    return field(*np.meshgrid(x, x, x, indexing="ij"))


class FourierSeries:
    """The continuous inverse transform of sampled data, summed as the paper sums it.

    `fftn` of the samples; the terms kept are the lowest frequencies,
    −K … K on each axis (terms_per_axis = 2K + 1, so 5 gives the paper's 125
    terms); f(x) = Re Σ_k F_k / N³ · e^{i 2π k·(x − lo) / L}, evaluated by
    broadcasting points × terms.
    """

    def __init__(self, samples: np.ndarray, lo: float, hi: float, terms_per_axis: int = 5):
        spectrum = np.fft.fftn(samples) / samples.size
        n = samples.shape[0]
        k = np.fft.fftfreq(n, 1.0 / n)
        half = terms_per_axis // 2
        keep = np.flatnonzero(np.abs(k) <= half)
        u, v, w = np.meshgrid(keep, keep, keep, indexing="ij")
        self.coefficients = spectrum[u, v, w].ravel()
        self.wave = 2 * np.pi / (hi - lo) * np.stack([k[u].ravel(), k[v].ravel(), k[w].ravel()], axis=1)
        self.lo = lo

    @property
    def terms(self) -> int:
        return self.coefficients.size

    def __call__(self, x, y, z):
        p = np.stack([x, y, z], axis=1) - self.lo
        out = np.empty(p.shape[0])
        chunk = max(1, CHUNK_ELEMENTS // self.terms)
        for start in range(0, p.shape[0], chunk):
            phase = p[start : start + chunk] @ self.wave.T  # points × terms
            out[start : start + chunk] = (np.exp(1j * phase) @ self.coefficients).real
        return out


def octahedron(x, y, z):
    """The paper's Fourier test data: the octahedron's distance-like field |x| + |y| + |z| − 1."""
    return np.abs(x) + np.abs(y) + np.abs(z) - 1.0
