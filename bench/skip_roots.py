"""skip_empty off and on → the pixels whose depths differ, each judged by a dense march: which is the first root.

`python -m bench.skip_roots [--size N] [--methods robust,certified]`: the 64³
Fourier octahedron of bench.skipping (periodic samples of |x|+|y|+|z|−1
over −1.5:1.5, every term, a spline), rendered with `skip_empty` 0 and 1 by
each method. Where the two depths differ by more than 1e-6 of the scene size
(or one hits and the other does not), the ray is marched densely (step
DENSE_STEP of the scene size, the series evaluated by fsurf.fourier's own
evaluator, the first sign change bisected 60 times) and all three depths are
printed. bench/SKIPPING.md has the answer for the 1.8e-2 difference.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

DENSE_STEP = 1e-4
DIFFER = 1e-6  # depths further apart than this share of the scene size differ
SHOWN = 40  # at most this many differing pixels are marched densely and printed


def octahedron():
    """bench.skipping's 64³ octahedron series, and its fourier term (for the dense march)."""
    from bench import scenes
    from bench.baselines import paper
    from fsurf.fourier.series import series

    camera = {"eye": (2.4, 1.8, 3.0), "fov": 40}
    expression = "abs(x) + abs(y) + abs(z) - 1"
    spec = scenes.fourier_spec("octahedron 64³ series", expression, paper.octahedron, 64, (-1.5, 1.5), None, camera)
    return spec, series(spec.equation.split('"')[1])


def dense_depth(term, o, d, t0: float, t1: float, step: float) -> float:
    """The first root of the term along o + t d in [t0, t1]: fixed steps, the first sign change bisected."""
    ts = np.append(np.arange(t0, t1, step), t1)
    f = term.evaluate(o + ts[:, None] * d)[0]
    change = np.nonzero(np.signbit(f[:-1]) != np.signbit(f[1:]))[0]
    if not change.size:
        return np.inf
    a, b, fa = ts[change[0]], ts[change[0] + 1], f[change[0]]
    for _ in range(60):
        m = 0.5 * (a + b)
        fm = term.evaluate(o + m * d)[0][0]
        a, b, fa = (m, b, fm) if np.signbit(fm) == np.signbit(fa) else (a, m, fa)
    return 0.5 * (a + b)


def compare(method: str, pixels: int, log=print) -> list[tuple]:
    """(row, column, depth off, depth on, dense depth) for each pixel whose depth differs (up to SHOWN)."""
    from bench.scenes import exact

    spec, term = octahedron()
    off, on = (spec.render(pixels, method=method, settings={"skip_empty": v}) for v in (0, 1))
    size = spec.size
    with np.errstate(invalid="ignore"):
        diff = np.where(off.hit & on.hit, np.abs(off.depth - on.depth), 0.0) / size
    differ = (diff > DIFFER) | (off.hit != on.hit)
    log(
        f"{method}: {int(off.hit.sum())} and {int(on.hit.sum())} hits (skip_empty 0, 1); largest depth difference "
        f"{diff.max():.2e} S; {int(differ.sum())} pixels differ by more than {DIFFER:g} S or in hit"
    )
    t0, t1, inside = exact().clip_to_box(off.origins, off.directions, (-1.5,) * 3, (1.5,) * 3)
    found = []
    for i, j in np.argwhere(differ)[:SHOWN]:
        ref = np.inf
        if inside[i, j]:
            ref = dense_depth(term, off.origins[i, j], off.directions[i, j], t0[i, j], t1[i, j], DENSE_STEP * size)
        found.append((int(i), int(j), float(off.depth[i, j]), float(on.depth[i, j]), float(ref)))
        log(f"  pixel ({i}, {j}): skip_empty 0: {off.depth[i, j]:.6f}, 1: {on.depth[i, j]:.6f}, dense: {ref:.6f}")
    return found


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.skip_roots", description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=256)
    parser.add_argument("--methods", default="robust,certified")
    args = parser.parse_args(argv)
    for method in (m.strip() for m in args.methods.split(",") if m.strip()):
        compare(method, args.size)
    return 0


if __name__ == "__main__":
    sys.exit(main())
