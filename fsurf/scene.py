"""statements → a Scene: the surface, its bounds, the camera and the settings.

A Scene is what a script or the REPL builds up one statement at a time and
what `render` consumes. It is immutable: `apply` returns a new Scene, so a
statement that fails leaves the old one intact. Step limits and tolerances
default to fractions of the scene's size (the box diagonal, or the eye's
distance from the look-at point when unbounded), so the same equation scaled
by 1e-4 or 1e4 renders the same; `set` overrides them in world units. The
camera follows the box the same way until a statement places it: the parts
of it no statement has set (`auto`: eye, look_at, an orbit's distance) move
with the bounds (fsurf.camera.follow_box), and `view fit` leaves its
look-at point and distance to the render, which frames the surface.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from fsurf.camera import Camera, Orbit, Pinhole, follow_box, fov_problem, orbit_through
from fsurf.errors import FsurfError
from fsurf.lang.statements import Animate, Definition, Env, Equation, Mesh, Save, Setting
from fsurf.lang.words import METHODS, ORBIT_KEYS, SWITCH_KEYS
from fsurf.march.rays import MarchSettings
from fsurf.shade import BACK, FRONT

Bounds = tuple[tuple[float, float], tuple[float, float], tuple[float, float]] | None

# Relative defaults: fractions of the scene size.
TOL = 1e-9
MIN_STEP = 1e-5
MAX_STEP = 1 / 50
MAX_STEPS = 10_000
REACH = 10.0  # an unbounded march goes this many scene sizes from the eye
MAX_PIXELS = 1 << 28  # about 16384², what fits comfortably in memory


# The camera's parts that follow the bounds until a statement sets them: the default camera stands at
# the box's centre + (12, 9, 15) × (half the box's largest side) / 5, looking at the centre (fsurf.camera).
AUTO_CAMERA = frozenset({"eye", "look_at", "distance"})


@dataclass(frozen=True)
class Scene:
    env: Env = field(default_factory=Env)
    equation: Equation | None = None
    width: int = 512
    height: int = 512
    bounds: Bounds = ((-5.0, 5.0),) * 3
    camera: Camera = field(default_factory=Pinhole)
    method: str = METHODS[0]  # certified
    aa: int = 1
    front: tuple[float, float, float] = FRONT
    back: tuple[float, float, float] = BACK
    background: tuple[float, float, float] | None = None
    settings: dict = field(default_factory=dict)  # world-unit overrides: tol, min_step, ...
    view: str = "shaded"  # what the image shows: the shaded surface, or evaluations per pixel ("evals")
    fit: bool = False  # `view fit`: the camera's look-at point and distance are chosen to frame the surface
    auto: frozenset = AUTO_CAMERA  # the camera's parts no statement has set: they follow the box

    def apply(self, statement) -> Scene:
        """The scene after one statement, applied in order as a script runs."""
        if isinstance(statement, Equation):
            return dataclasses.replace(self, equation=statement)
        if isinstance(statement, Setting):
            return self.set(statement.name, statement.value)
        if isinstance(statement, Definition):
            # expressions and functions were substituted by the parser; a parameter's
            # value is read at render time, so it takes effect from here on
            if statement.kind == "parameter":
                env = self.env.with_parameter(statement.name, statement.value, statement.range)
                return dataclasses.replace(self, env=env)
            return self
        if isinstance(statement, (Save, Animate, Mesh)):  # they render (or mesh) the scene; they do not change it
            return self
        raise TypeError(f"not a statement: {statement!r}")

    def set(self, name: str, value) -> Scene:
        """One scene setting by its statement name (`size`, `eye`, `orbit`, ...)."""
        cam = self.camera
        if name == "size":
            width, height = value
            return dataclasses.replace(self, width=int(width), height=int(height))
        if name == "bounds":
            bounds = None if value is None else tuple(tuple(map(float, b)) for b in value)
            return dataclasses.replace(self, bounds=bounds, camera=follow_box(cam, bounds, self.auto))
        if name in ("eye", "up"):
            if isinstance(cam, Pinhole):
                base, auto = cam, self.auto - ({"eye"} if name == "eye" else set())
            else:  # the orbit's eye, where it stands
                base, auto = Pinhole(eye=tuple(cam.basis()[0]), look_at=cam.look_at, fov=cam.fov), self.auto - {"eye"}
            changes = {name: tuple(map(float, value))}
            if "eye" not in auto and "look_at" in auto:  # a given eye looks at the origin unless told otherwise
                changes["look_at"], auto = Pinhole().look_at, auto - {"look_at"}
            camera = dataclasses.replace(base, **changes)
            return dataclasses.replace(self, camera=camera, auto=auto - {"distance"}, fit=self.fit and name == "up")
        if name in ("look_at", "lookat"):
            camera = dataclasses.replace(cam, look_at=tuple(map(float, value)))
            return dataclasses.replace(self, camera=camera, auto=self.auto - {"look_at"}, fit=False)
        if name == "fov":
            return dataclasses.replace(self, camera=dataclasses.replace(cam, fov=float(value)))
        if name == "orbit":
            auto = self.auto
            if not isinstance(cam, Orbit):  # the orbit starts from the eye's own direction and distance
                cam = orbit_through(cam.eye, cam.look_at, cam.fov)
                auto = (auto - {"eye"}) | ({"distance"} if "eye" in auto else set())
            if "distance" in value and "look_at" in auto:  # a given distance is from the origin, as an eye's
                cam, auto = dataclasses.replace(cam, look_at=Pinhole().look_at), auto - {"look_at"}
            if "distance" in value:
                auto = auto - {"distance"}
            camera = dataclasses.replace(cam, **{k: float(v) for k, v in value.items()})
            return dataclasses.replace(self, camera=camera, auto=auto, fit=self.fit and "distance" not in value)
        if name == "view":
            if value == "fit":
                return dataclasses.replace(self, fit=True)
            return dataclasses.replace(self, view=value)
        if name == "method":
            return dataclasses.replace(self, method=value)
        if name in ("front", "back", "background"):
            return dataclasses.replace(self, **{name: None if value is None else tuple(map(float, value))})
        if name == "aa":
            return dataclasses.replace(self, aa=int(value))
        if name == "set":
            return dataclasses.replace(self, settings={**self.settings, **value})
        raise FsurfError(f"unknown setting '{name}'")

    def check(self) -> None:
        """Refuse settings that cannot render, with one clear sentence each."""
        if self.equation is None:
            raise FsurfError("there is no equation to render yet")
        if self.width < 1 or self.height < 1 or self.width * self.height > MAX_PIXELS:
            raise FsurfError(f"image size {self.width}x{self.height} is out of range (1 to about 16384x16384)")
        if self.method not in METHODS:
            raise FsurfError(f"unknown method '{self.method}' (one of {', '.join(METHODS)})")
        if not 1 <= self.aa <= 8:
            raise FsurfError(f"aa must be a whole number from 1 to 8, got {self.aa}")
        if self.fit and self.bounds is None:
            raise FsurfError("view fit frames the surface inside the bounds: give bounds (e.g. bounds -5:5)")
        if self.bounds is not None:
            for axis, (lo, hi) in zip("xyz", self.bounds, strict=True):
                if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                    raise FsurfError(f"bounds need min < max, got {lo:g}:{hi:g} for {axis}")
                if not math.isfinite(hi - lo):
                    raise FsurfError(f"bounds {lo:g}:{hi:g} span more than a double holds (about 1.8e308)")
        problem = fov_problem(self.camera.fov)
        if problem:
            raise FsurfError(problem)
        self.camera.basis()  # raises for an eye at the look-at point

    def size(self) -> float:
        """The scene's length scale: the box diagonal, or the eye's distance to what it looks at."""
        if self.bounds is not None:
            return math.hypot(*(hi - lo for lo, hi in self.bounds))  # hypot: no overflow for boxes up to 1e308
        eye = self.camera.basis()[0]
        return max(math.dist(eye, self.camera.look_at), 1e-300)

    def march_settings(self) -> MarchSettings:
        s = self.size()
        o = self.settings
        return MarchSettings(
            min_step=float(o.get("min_step", MIN_STEP * s)),
            max_step=float(o.get("max_step", MAX_STEP * s)),
            tol=float(o.get("tol", TOL * s)),
            max_steps=int(o.get("max_steps", MAX_STEPS)),
            max_distance=float(o.get("max_distance", REACH * s)),
        )

    def switch(self, name: str) -> bool:
        """Whether a work-skipping optimisation (fsurf.lang.words.SWITCH_KEYS) is on; all are on by default."""
        if name not in SWITCH_KEYS:
            raise KeyError(name)
        return bool(self.settings.get(name, 1))

    def data_files(self) -> tuple[tuple[str, str], ...]:
        """The data files the equation reads (its fourier() terms): (the name as written, the absolute path), sorted."""
        if self.equation is None:
            return ()
        from fsurf.fourier.spec import Fourier

        if not self.equation.expr.has(Fourier):
            return ()
        return tuple(sorted({(term.spec.path, term.spec.file) for term in self.equation.expr.atoms(Fourier)}))

    def describe(self) -> str:
        """The scene as statements of the language (what `:show` prints)."""
        lines = []
        if self.equation is not None:
            lines.append(self.equation.text)
        lines.append(f"size {self.width}x{self.height}")
        if self.bounds is None:
            lines.append("bounds none")
        else:
            lines.append("bounds " + ", ".join(f"{lo:g}:{hi:g}" for lo, hi in self.bounds))
        lines.append(self.camera.describe())
        lines.append(f"method {self.method}")
        if self.aa > 1:
            lines.append(f"aa {self.aa}")
        if self.settings:
            lines.append("set " + ", ".join(f"{k}={v:g}" for k, v in self.settings.items()))
        if self.view != "shaded":
            lines.append(f"view {self.view}")
        if self.fit:
            lines.append("view fit")
        return "\n".join(lines)


UNSET = object()  # a keyword argument that was not given (None means something: unbounded, no background)


def scene_from_text(text: str, env: Env | None = None, source: str = "<input>") -> Scene:
    """The scene a text describes (its `save` and `animate` statements are ignored here).

    The text is read through the meaning cache (fsurf.lang.meaning): one parsed
    before comes back without sympy, its equation's F built only if asked for.
    """
    from fsurf.lang.meaning import parse

    statements, new_env = parse(text, env or Env(), source=source)
    scene = Scene(env=new_env)
    for statement in statements:
        scene = scene.apply(statement)
    return scene


def override(scene: Scene, *, bounds=UNSET, background=UNSET, settings=None, **values) -> Scene:
    """The scene with keyword-argument values set (None and unset mean: keep)."""
    if values.get("width") is not None or values.get("height") is not None:
        w = values.get("width") or values.get("height")
        h = values.get("height") or values.get("width")
        scene = scene.set("size", (w, h))
    if bounds is not UNSET:
        scene = scene.set("bounds", normalise_bounds(bounds))
    if background is not UNSET:
        scene = scene.set("background", background)
    placing = [name for name in ("eye", "up") if values.get(name) is not None]
    orbiting = [name for name in ORBIT_KEYS if values.get(name) is not None]
    if placing and orbiting:
        raise FsurfError(f"{placing[0]} and {orbiting[0]} both place the camera (an eye, or an orbit): give one")
    for name in ("eye", "up", "look_at", "fov", "method", "aa", "front", "back"):
        if values.get(name) is not None:
            scene = scene.set(name, values[name])
    orbit = {k: values[k] for k in ORBIT_KEYS if values.get(k) is not None}
    if orbit:
        scene = scene.set("orbit", orbit)
    if settings:
        scene = scene.set("set", dict(settings))
    return scene


def normalise_bounds(bounds):
    """A pair → a cube; three pairs → a box; None → unbounded."""
    if bounds is None:
        return None
    b = np.asarray(bounds, dtype=np.float64)
    if b.shape == (2,):
        return ((b[0], b[1]),) * 3
    if b.shape == (3, 2):
        return tuple((lo, hi) for lo, hi in b)
    raise FsurfError(f"bounds must be a pair (lo, hi) or three pairs, got {bounds!r}")
