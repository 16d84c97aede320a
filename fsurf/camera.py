"""camera settings → one ray per pixel: origins and unit directions, (H, W, 3) each.

Two cameras share one convention: a pinhole at the eye, image row 0 at the
top, ray (i, j) through the centre of pixel (i + 0.5, j + 0.5), and `fov` the
vertical field of view, with the exact pinhole relation
d = (H/2) / tan(fov/2) between the image plane and the eye.

- `Pinhole(eye, look_at, up, fov)`: the usual look-at camera. An `up` parallel
  to the view direction (looking straight up or down) is replaced by the
  world axis least aligned with it, so the basis never degenerates.
- `Orbit(theta, phi, distance, look_at, fov)`: the paper's camera. It starts
  at look_at + (0, 0, distance) looking down −z with +y up, and is turned by
  R = R_y(θ)·R_x(φ) (degrees) about `look_at`. With the paper's R_x a positive
  φ moves the eye below the look-at point (it looks up at the scene).
"""

from __future__ import annotations

import dataclasses
import functools
import math
import threading
from dataclasses import dataclass

import numpy as np

from fsurf.errors import FsurfError
from fsurf.jitcache import Entry


@dataclass(frozen=True)
class Pinhole:
    eye: tuple[float, float, float] = (12.0, 9.0, 15.0)
    look_at: tuple[float, float, float] = (0.0, 0.0, 0.0)
    up: tuple[float, float, float] = (0.0, 1.0, 0.0)
    fov: float = 40.0

    def basis(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(eye, right, up, forward): an orthonormal, right-handed frame."""
        eye = np.asarray(self.eye, dtype=np.float64)
        forward = np.asarray(self.look_at, dtype=np.float64) - eye
        length = np.linalg.norm(forward)
        if not length > 0:
            raise FsurfError("the camera's eye and look-at point are the same, so it looks nowhere")
        forward /= length
        up = np.asarray(self.up, dtype=np.float64)
        right = np.cross(forward, up)
        if np.linalg.norm(right) < 1e-9 * max(np.linalg.norm(up), 1e-300):
            # looking along `up`: use the world axis least aligned with the view
            up = np.eye(3)[int(np.argmin(np.abs(forward)))]
            right = np.cross(forward, up)
        right /= np.linalg.norm(right)
        return eye, right, np.cross(right, forward), forward

    def describe(self) -> str:
        e, a, u = (", ".join(f"{v:g}" for v in vec) for vec in (self.eye, self.look_at, self.up))
        return f"eye {e}; look_at {a}; up {u}; fov {self.fov:g}"


@dataclass(frozen=True)
class Orbit:
    theta: float = 30.0
    phi: float = -20.0
    distance: float = 20.0
    look_at: tuple[float, float, float] = (0.0, 0.0, 0.0)
    fov: float = 40.0

    def rotation(self) -> np.ndarray:
        """R = R_y(θ)·R_x(φ), the paper's §1 matrices."""
        th, ph = math.radians(self.theta), math.radians(self.phi)
        ry = np.array([[math.cos(th), 0, math.sin(th)], [0, 1, 0], [-math.sin(th), 0, math.cos(th)]])
        rx = np.array([[1, 0, 0], [0, math.cos(ph), -math.sin(ph)], [0, math.sin(ph), math.cos(ph)]])
        return ry @ rx

    def basis(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        if not self.distance > 0:
            raise FsurfError(f"the orbit distance must be positive, got {self.distance:g}")
        r = self.rotation()
        eye = np.asarray(self.look_at, dtype=np.float64) + r @ np.array([0.0, 0.0, self.distance])
        return eye, r[:, 0].copy(), r[:, 1].copy(), -r[:, 2]

    def describe(self) -> str:
        a = ", ".join(f"{v:g}" for v in self.look_at)
        return (
            f"orbit theta={self.theta:g}, phi={self.phi:g}, distance={self.distance:g}; look_at {a}; fov {self.fov:g}"
        )


Camera = Pinhole | Orbit

# The default camera, for a box of half-side 5 centred on the origin; other boxes scale it (`box_frame`).
DEFAULT_OFFSET = (12.0, 9.0, 15.0)  # the eye, from the box's centre
DEFAULT_HALF_SIDE = 5.0
FIT_FILL = 0.9  # a fitted camera leaves this share of the image's height and width to the surface


def box_frame(bounds) -> tuple[tuple[float, float, float], float]:
    """(centre, scale) of a box: the default camera stands at centre + DEFAULT_OFFSET × scale.

    scale is half the box's largest side over DEFAULT_HALF_SIDE, so the
    default bounds -5:5 give the camera at (12, 9, 15); unbounded scenes
    (None) keep that camera.
    """
    if bounds is None:
        return (0.0, 0.0, 0.0), 1.0
    centre = tuple(0.5 * (lo + hi) for lo, hi in bounds)
    return centre, max(0.5 * (hi - lo) for lo, hi in bounds) / DEFAULT_HALF_SIDE


def default_eye(bounds) -> tuple[float, float, float]:
    centre, scale = box_frame(bounds)
    return tuple(c + o * scale for c, o in zip(centre, DEFAULT_OFFSET, strict=True))


def default_distance(bounds) -> float:
    """The default eye's distance from the box's centre: an orbit camera's default distance."""
    return math.hypot(*DEFAULT_OFFSET) * box_frame(bounds)[1]


def follow_box(camera: Camera, bounds, auto) -> Camera:
    """The camera with the parts named in `auto` (eye, look_at, distance) placed for the box `bounds`."""
    changes = {}
    if "look_at" in auto:
        changes["look_at"] = box_frame(bounds)[0]
    if "eye" in auto and isinstance(camera, Pinhole):
        changes["eye"] = default_eye(bounds)
    if "distance" in auto and isinstance(camera, Orbit):
        changes["distance"] = default_distance(bounds)
    return dataclasses.replace(camera, **changes)


def orbit_through(eye, look_at, fov: float) -> Orbit:
    """The orbit camera whose eye is `eye`: θ, φ and the distance that R_y(θ)·R_x(φ)·(0, 0, d) reaches it by.

    That rotation takes (0, 0, d) to d·(sin θ cos φ, −sin φ, cos θ cos φ).
    """
    offset = np.asarray(eye, dtype=np.float64) - np.asarray(look_at, dtype=np.float64)
    distance = float(np.linalg.norm(offset))
    if not distance > 0:
        return Orbit(look_at=tuple(look_at), fov=fov)
    u = offset / distance
    phi = -math.degrees(math.asin(max(-1.0, min(1.0, u[1]))))
    theta = math.degrees(math.atan2(u[0], u[2])) if math.hypot(u[0], u[2]) > 1e-12 else 0.0
    return Orbit(theta=theta, phi=phi, distance=distance, look_at=tuple(look_at), fov=fov)


def fit(camera: Camera, points: np.ndarray, width: int, height: int, fill: float = FIT_FILL) -> Camera:
    """The camera moved along its own view direction, and its look-at point moved, so that `points` (N, 3)
    fill `fill` of the image: the least distance at which every point lies inside the frame.

    The view direction, up and fov are kept. A point at (r, u, f) from the
    look-at point (along right, up and forward) is inside the frame of an eye
    at distance D when |r| ≤ (D + f)·tan(α_h) and |u| ≤ (D + f)·tan(α_v), so D
    is the largest of |r|/tan α_h − f and |u|/tan α_v − f. The look-at point is
    first moved to the middle of the points' extent across the view.
    """
    _, right, up, forward = camera.basis()
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    tan_v = fill * math.tan(math.radians(camera.fov) / 2)
    tan_h = tan_v * width / height

    def placed(centre):
        """The least distance from `centre` that frames every point, and the points across the view there."""
        rel = points - centre
        r, u, f = rel @ right, rel @ up, rel @ forward
        distance = max(float(np.max(np.abs(r) / tan_h - f)), float(np.max(np.abs(u) / tan_v - f)))
        distance = max(distance, float(np.max(-f)) + 1e-9 * (1.0 + float(np.abs(rel).max())))  # all in front
        return distance, r / (distance + f), u / (distance + f)

    centre = 0.5 * (points.min(axis=0) + points.max(axis=0))
    for _ in range(2):  # move the look-at point to the middle of what the image shows, twice (perspective)
        distance, x, y = placed(centre)
        centre = centre + distance * (0.5 * (x.max() + x.min()) * right + 0.5 * (y.max() + y.min()) * up)
    distance = placed(centre)[0]
    look_at = tuple(float(v) for v in centre)
    if isinstance(camera, Orbit):
        return Orbit(camera.theta, camera.phi, distance, look_at, camera.fov)
    return Pinhole(tuple(float(v) for v in centre - distance * forward), look_at, camera.up, camera.fov)


FOV_RANGE = (0.0, 180.0)  # degrees, both ends excluded


def fov_problem(degrees: float, name: str = "the field of view", got: str | None = None) -> str | None:
    """Why a vertical field of view cannot render, or None; the sentence calls it `name` and says it `got` that."""
    lo, hi = FOV_RANGE
    if not lo < degrees < hi:
        return f"{name} must be between {lo:g} and {hi:g} degrees, got {got or f'{degrees:g}'}"
    return None


def rays(camera: Camera, width: int, height: int, jitter: tuple[float, float] = (0.5, 0.5), window=None):
    """Origins and unit directions, (height, width, 3) each, for every pixel.

    `jitter` is where in each pixel the ray passes: (0.5, 0.5) is the centre;
    supersampling passes other sub-pixel positions. `window` (x0, y0, x1, y1)
    gives only those columns x0:x1 and rows y0:y1 of the image, ray for ray the
    same as the whole image's, so tiles assemble into the untiled render.
    """
    problem = fov_problem(camera.fov)
    if problem:
        raise FsurfError(problem)
    eye, right, up, forward = camera.basis()
    focal = (height / 2) / math.tan(math.radians(camera.fov) / 2)
    x0, y0, x1, y1 = window or (0, 0, width, height)
    u = np.arange(x0, x1, dtype=np.float64) + jitter[1] - width / 2
    v = height / 2 - (np.arange(y0, y1, dtype=np.float64) + jitter[0])
    # each ray u·right + v·up + focal·forward, normalised: in one compiled pass (`_fill_rays`), a band of rows
    # per thread (the march's threads: numba's number) for images of BANDED_RAYS rays or more
    ahead = focal * forward
    d = np.empty((len(v), len(u), 3))
    origins = np.empty_like(d)
    vector = functools.partial(np.ascontiguousarray, dtype=np.float64)
    fill, basis = ENTRY.load(), (vector(eye), vector(right), vector(up), vector(ahead), u)
    threads = 1
    if d.shape[0] * d.shape[1] >= BANDED_RAYS:
        import numba

        threads = min(numba.get_num_threads(), d.shape[0])
    rows = np.linspace(0, d.shape[0], threads + 1).astype(int)
    bands = [(*basis, v[a:b], origins[a:b], d[a:b]) for a, b in zip(rows[:-1], rows[1:], strict=True)]
    helpers = [threading.Thread(target=fill, args=band, name="fsurf-rays") for band in bands[1:]]
    for helper in helpers:
        helper.start()
    fill(*bands[0])
    for helper in helpers:
        helper.join()
    return origins, d


BANDED_RAYS = 65536  # images of this many rays or more get their rays on several threads (each start costs ~50 µs)


def _fill_rays(eye, right, up, ahead, u, v, origins, directions):
    """The rays through (u[j], v[i]) in one compiled pass: NumPy's `u[None, :, None] * right + v[:, None, None] *
    up + ahead`, divided by its norm along the last axis, operation for operation (so bit for bit), with none of
    its (H, W) temporaries: at 500² 2.1 ms where NumPy took 4.9 (with a render's pages kept, fsurf.memory), in
    a render's serial part. (nogil: `rays` hands each thread a band of rows.)"""
    for i in range(v.shape[0]):
        for j in range(u.shape[0]):
            x = (u[j] * right[0] + v[i] * up[0]) + ahead[0]
            y = (u[j] * right[1] + v[i] * up[1]) + ahead[1]
            z = (u[j] * right[2] + v[i] * up[2]) + ahead[2]
            length = math.sqrt((x * x + y * y) + z * z)
            directions[i, j, 0], directions[i, j, 1], directions[i, j, 2] = x / length, y / length, z / length
            origins[i, j, 0], origins[i, j, 1], origins[i, j, 2] = eye[0], eye[1], eye[2]


def _signature():
    from numba import types

    vector, grid = types.float64[::1], types.float64[:, :, ::1]
    return types.void(vector, vector, vector, vector, vector, vector, grid, grid)


ENTRY = Entry("camera rays", _fill_rays, _signature, estimate_s=0.5, parallel=False)
