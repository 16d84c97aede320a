"""hits (depth, gradient, ray directions) → shaded RGBA, linear, premultiplied alpha.

Two colours for the two sides of the surface, as SURFER does: `front` where
the ray arrives from the side where F > 0 (∇F·d < 0), `back` where it comes
from F < 0, so a user sees at once which side is which. The light is a
headlight (from the eye, so nothing the camera sees is ever unlit) plus a key
light above and to the left of the camera, with a soft specular highlight.
Colours are given in sRGB (what people type) and shaded in linear light.
Pixels with no hit get the background: alpha 0 unless a background colour was
set, which makes the image opaque.
"""

from __future__ import annotations

import numpy as np

from fsurf.image import srgb_decode as srgb_to_linear

AMBIENT = 0.10
HEADLIGHT = 0.55
KEY_LIGHT = 0.45
KEY_DIRECTION = (-0.45, 0.75, 0.5)  # camera space: left, up, towards the viewer
SPECULAR = 0.25
SHININESS = 48.0

FRONT = (0.95, 0.70, 0.25)  # sRGB: warm gold
BACK = (0.30, 0.55, 0.95)  # sRGB: cool blue


def unit_normals(grad: np.ndarray) -> np.ndarray:
    """∇F / |∇F|; NaN where there is no hit or the gradient vanishes.

    The gradient is first divided by its largest component, so |∇F| of 1e200
    (huge coefficients) neither overflows nor underflows on the way.
    """
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        scaled = grad / np.abs(grad).max(axis=-1, keepdims=True)
        n = scaled / np.linalg.norm(scaled, axis=-1, keepdims=True)
    n[~np.isfinite(n).all(axis=-1)] = np.nan
    return n


def shade(
    hit: np.ndarray,
    normal: np.ndarray,
    directions: np.ndarray,
    basis,
    front=FRONT,
    back=BACK,
    background=None,
) -> np.ndarray:
    """RGBA (H, W, 4) float32 for the hit mask, unit normals and ray directions.

    `basis` is the camera's (eye, right, up, forward), which places the key light.
    """
    _, right, up, forward = basis
    key = KEY_DIRECTION[0] * right + KEY_DIRECTION[1] * up - KEY_DIRECTION[2] * forward
    key = key / np.linalg.norm(key)
    rgba = np.zeros(hit.shape + (4,), dtype=np.float32)
    if background is not None:
        rgba[..., :3] = srgb_to_linear(background)
        rgba[..., 3] = 1.0
    if not hit.any():
        return rgba
    n = np.nan_to_num(normal[hit])
    d = directions[hit]
    facing = np.einsum("ij,ij->i", n, d)
    outside = facing <= 0.0  # the ray arrives from F > 0
    n = np.where(outside[:, None], n, -n)  # the normal that faces the viewer
    view = -d
    diffuse = HEADLIGHT * np.clip(np.einsum("ij,ij->i", n, view), 0, 1)
    diffuse += KEY_LIGHT * np.clip(n @ key, 0, 1)
    half = (key + view) / np.linalg.norm(key + view, axis=-1, keepdims=True)
    spec = SPECULAR * np.clip(np.einsum("ij,ij->i", n, half), 0, 1) ** SHININESS
    base = np.where(outside[:, None], srgb_to_linear(front), srgb_to_linear(back))
    colour = base * (AMBIENT + diffuse)[:, None] + spec[:, None]
    rgba[hit, :3] = np.clip(colour, 0, 1)
    rgba[hit, 3] = 1.0
    return rgba
