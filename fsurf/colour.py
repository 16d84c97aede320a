"""sRGB ↔ linear light: the transfer function at every boundary where people give or see colour.

Colours are typed in sRGB, shading happens in linear light, 8- and 16-bit
files and terminals show sRGB again.
"""

from __future__ import annotations

import numpy as np


def _floats(x) -> np.ndarray:
    a = np.asarray(x)
    return a if np.issubdtype(a.dtype, np.floating) else a.astype(np.float64)


def srgb_encode(linear) -> np.ndarray:
    """Linear values → sRGB-encoded values (IEC 61966-2-1 piecewise curve).

    Works elementwise on any array; float32 stays float32. Values are not
    clipped: below the 0.0031308 knee (negatives included) the curve is
    12.92·x, above it 1.055·x^(1/2.4) − 0.055.
    """
    x = _floats(linear)
    high = 1.055 * np.power(np.maximum(x, 0.0031308), 1 / 2.4) - 0.055
    return np.where(x <= 0.0031308, 12.92 * x, high).astype(x.dtype, copy=False)


def srgb_decode(srgb) -> np.ndarray:
    """sRGB-encoded values → linear values; the inverse of `srgb_encode`."""
    s = _floats(srgb)
    high = np.power((np.maximum(s, 0.04045) + 0.055) / 1.055, 2.4)
    return np.where(s <= 0.04045, s / 12.92, high).astype(s.dtype, copy=False)


def quantised(values, dtype) -> np.ndarray:
    """Values in [0, 1] → the integer codes of `dtype` (uint8, uint16) that files store: ⌊v·max + ½⌋.

    In the values' own precision (float32 stays float32), so every writer of
    those codes (fsurf.image, fsurf.shade.display_bytes' table) takes the same steps.
    """
    return np.floor(values * np.iinfo(dtype).max + 0.5).astype(dtype)
