"""a replayed ray (fsurf.march.replay) → a picture of the root finding: F along the ray, samples, bracket, root.

`:ray X Y` in the REPL draws it in the terminal like any image. Across is the
distance t along the ray over the segment the marcher walked; up is F,
clipped to a range that shows the samples (poles would flatten everything
else). The curve is F at evenly spaced points, white where it is defined;
each sample the marcher took is a dot coloured by what asked for it; the
bracket it refined is a green band and the root a red line. `describe`
says the same in words, with the scale.
"""

from __future__ import annotations

import math

import numpy as np

from fsurf.colour import srgb_decode

# sRGB colours of the picture's parts
BACKGROUND = (0.11, 0.11, 0.13)
AXIS = (0.38, 0.38, 0.42)
CURVE = (0.92, 0.92, 0.92)
BRACKET = (0.15, 0.45, 0.2)
ROOT = (0.95, 0.25, 0.2)
KINDS = {"step": (1.0, 0.8, 0.2), "edge": (0.9, 0.35, 0.9), "dip": (0.3, 0.85, 0.95), "refine": (0.35, 0.9, 0.4)}
MARGIN = 8  # pixels around the plot
DOT = 2  # a sample is a square of 2·DOT + 1 pixels
BRACKET_MIN = 9  # pixels: a bracket narrower than this is drawn this wide


def plot(trace, ts: np.ndarray, fs: np.ndarray, width: int = 640, height: int = 240) -> np.ndarray:
    """(height, width, 4) float32 linear RGBA, opaque: the trace over F at (ts, fs)."""
    image = np.empty((height, width, 3))
    image[:] = BACKGROUND
    lo_t, hi_t = trace.t0, trace.t1
    span = (hi_t - lo_t) or 1.0
    top = scale(fs, trace)

    def column(t):
        return MARGIN + (np.asarray(t, dtype=np.float64) - lo_t) / span * (width - 1 - 2 * MARGIN)

    def row(f):
        clipped = np.clip(np.asarray(f, dtype=np.float64), -top, top)
        return MARGIN + (1.0 - (clipped + top) / (2 * top)) * (height - 1 - 2 * MARGIN)

    if trace.brackets:
        a, b = trace.brackets[-1]
        left, right = sorted(int(round(v)) for v in column([a, b]))
        middle, half = (left + right) // 2, max((right - left) // 2, BRACKET_MIN // 2)  # narrow ones stay visible
        image[MARGIN : height - MARGIN, max(0, middle - half) : min(width, middle + half + 1)] = BRACKET
    image[int(round(row(0.0))), MARGIN : width - MARGIN] = AXIS
    _polyline(image, column(ts), row(fs), np.isfinite(fs), CURVE)
    if trace.hit is not None:
        x = int(round(column(trace.hit[0])))
        image[MARGIN : height - MARGIN, max(0, x - 1) : x + 2] = ROOT
    for sample in trace.samples:
        if math.isfinite(sample.f):
            x, y = int(round(column(sample.t))), int(round(row(sample.f)))
            image[max(0, y - DOT) : y + DOT + 1, max(0, x - DOT) : x + DOT + 1] = KINDS.get(sample.kind, CURVE)
    rgba = np.ones((height, width, 4), dtype=np.float32)
    rgba[..., :3] = srgb_decode(image)
    return rgba


def scale(fs: np.ndarray, trace) -> float:
    """Half the height of the plot in units of F: enough for the samples and most of the curve."""
    values = np.abs(np.concatenate([np.asarray(fs, dtype=np.float64), [s.f for s in trace.samples]]))
    values = values[np.isfinite(values)]
    if not values.size:
        return 1.0
    top = 1.1 * float(np.percentile(values, 90))
    return top if top > 0 else float(values.max()) or 1.0


def _polyline(image: np.ndarray, xs: np.ndarray, ys: np.ndarray, defined: np.ndarray, colour) -> None:
    """Join consecutive defined points by the vertical run of pixels each column needs."""
    height, width = image.shape[:2]
    for k in range(1, len(xs)):
        if not (defined[k] and defined[k - 1]):
            continue
        x0, x1 = sorted((int(round(xs[k - 1])), int(round(xs[k]))))
        y0, y1 = sorted((int(round(ys[k - 1])), int(round(ys[k]))))
        image[max(0, y0) : min(height, y1 + 1), max(0, x0) : min(width, x1 + 1)] = colour


def describe(trace, x: int, y: int, replayed_for: str | None, top: float) -> list[str]:
    """The trace in words: the segment, the samples by kind, the bracket, the hit, the colours and the scale."""
    lines = [
        f"pixel ({x}, {y}): {trace.method} marching" + (f" (the render used {replayed_for})" if replayed_for else "")
    ]
    if not trace.t0 <= trace.t1:
        return lines + ["  the ray misses the box: nothing to march"]
    lines.append(f"  t from {trace.t0:.6g} to {trace.t1:.6g} along the ray (the part of the box it marches)")
    counts = {kind: sum(s.kind == kind for s in trace.samples) for kind in KINDS}
    names = {"step": "steps", "edge": "at F's domain edges", "dip": "inside dips of |F|", "refine": "refining"}
    parts = ", ".join(f"{n} {names[kind]}" for kind, n in counts.items() if n)
    lines.append(f"  {trace.evals} evaluations: {parts or 'none'}")
    if trace.brackets:
        a, b = trace.brackets[-1]
        lines.append(f"  bracket: F changes sign between t = {a:.9g} and {b:.9g}")
    if trace.hit is not None:
        lines.append(f"  hit at t = {trace.hit[0]:.12g}")
    else:
        lines.append("  no hit")
    lines.append(
        f"  the picture: F from {-top:.3g} (bottom) to {top:.3g} (top) in white; samples: yellow steps, "
        "magenta domain edges, cyan dips, green refinement; green band the bracket, red line the root"
    )
    return lines
