"""scene names → fsurf renders, the same field in NumPy, and reference depths for the rays fsurf used.

Every scene the benchmarks render is defined once here: its equation, box,
camera, the field as a NumPy function (for the baselines and the dense
reference march) and, where there is one, its exact ray answer. References
come from `tests/helpers/exact.py` (closed forms, the torus quartic, a dense float64
march), imported from the source tree rather than copied, so the benchmarks
and the accuracy tests judge fsurf by the same answers. Scenes built on
`fourier()` exist only when fsurf has it: `fourier_missing()` says why not.
"""

from __future__ import annotations

import atexit
import functools
import importlib.util
import math
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

import fsurf

TESTS = Path(__file__).resolve().parent.parent / "tests"
DENSE_STEP = 1e-4  # the dense reference march's step, as a fraction of the scene size
TORUS_R, TORUS_r = 1.0, 0.35


@functools.cache
def exact():
    """tests/helpers/exact.py as a module, or None outside a source checkout (an installed wheel has no tests/)."""
    path = TESTS / "helpers" / "exact.py"
    loaded = sys.modules.get("helpers.exact")
    if loaded is not None and Path(getattr(loaded, "__file__", "")).resolve() == path:
        return loaded
    if not path.exists():
        return None
    spec = importlib.util.spec_from_file_location("bench_exact", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def exact_missing() -> str | None:
    """None when the reference answers can be imported, else the line a skipped table prints."""
    return None if exact() is not None else "skipped: needs tests/helpers/exact.py (run from a source checkout)"


@dataclass(frozen=True)
class Spec:
    """One benchmark scene: what fsurf is told, and the same surface in NumPy.

    `field(x, y, z)` is lhs − rhs of the equation on NumPy arrays; `exact`,
    when given, maps (exact module, origins, directions, t0, t1) to the exact
    first-hit depth in [t0, t1]; without it the reference is a dense march
    of `field`.
    """

    name: str
    equation: str
    bounds: tuple[float, float] | None
    field: Callable
    exact: Callable | None = None
    camera: dict = field(default_factory=lambda: {"eye": (12.0, 9.0, 15.0), "fov": 40})

    @property
    def size(self) -> float:
        """The scene's length scale, as fsurf defines it: the box diagonal, else the eye's distance."""
        if self.bounds is not None:
            return math.sqrt(3) * (self.bounds[1] - self.bounds[0])
        return math.dist(self.camera["eye"], self.camera.get("look_at", (0, 0, 0)))

    def render(self, pixels: int, **options) -> fsurf.Render:
        """fsurf's render of the scene at pixels × pixels; options go to `fsurf.render`."""
        return fsurf.render(
            self.equation, width=pixels, height=pixels, bounds=self.bounds, **{**self.camera, **options}
        )


def _torus_field(x, y, z):
    a = TORUS_R**2 - TORUS_r**2
    return (x * x + y * y + z * z + a) ** 2 - 4 * TORUS_R**2 * (x * x + y * y)


SPHERE = Spec(
    "sphere",
    "x^2 + y^2 + z^2 = 1",
    (-2.0, 2.0),
    lambda x, y, z: x * x + y * y + z * z - 1.0,
    exact=lambda ex, o, d, t0, t1: ex.sphere_depth(o, d, (0, 0, 0), 1.0, t0, t1),
    camera={"eye": (4.0, 3.0, 5.0), "fov": 35},
)
TORUS = Spec(
    "torus",
    f"(x^2 + y^2 + z^2 + {TORUS_R**2 - TORUS_r**2:g})^2 = {4 * TORUS_R**2:g} (x^2 + y^2)",
    (-2.0, 2.0),
    _torus_field,
    exact=lambda ex, o, d, t0, t1: ex.torus_depth(o, d, TORUS_R, TORUS_r, t0, t1),
    camera={"eye": (4.0, 3.0, 5.0), "fov": 35, "up": (0, 0, 1)},
)
EGGCRATE = Spec(
    "eggcrate",
    "sin(x) sin(y) sin(z) = -0.1",
    (-5.0, 5.0),
    lambda x, y, z: np.sin(x) * np.sin(y) * np.sin(z) + 0.1,
)
EGGCRATE_UNBOUNDED = Spec("eggcrate unbounded", EGGCRATE.equation, None, EGGCRATE.field)
LATTICE = Spec(
    "gyroid lattice in a sphere",
    "max(sqrt(x^2+y^2+z^2)*30 - 25, abs(sin(30x) cos(30y) + sin(30y) cos(30z) + sin(30z) cos(30x)) - 0.2) = 0",
    (-1.0, 1.0),
    lambda x, y, z: np.maximum(
        np.sqrt(x * x + y * y + z * z) * 30 - 25,
        np.abs(np.sin(30 * x) * np.cos(30 * y) + np.sin(30 * y) * np.cos(30 * z) + np.sin(30 * z) * np.cos(30 * x))
        - 0.2,
    ),
    camera={"eye": (0.0, 0.0, 3.2), "fov": 36},
)  # issue 16's hard scene (bench.hard_scenes has it and the others, with a compiled reference)


@dataclass(frozen=True)
class Reference:
    """The rays fsurf casts for a scene at a size, where each meets the box, and the reference depth."""

    origins: np.ndarray
    directions: np.ndarray
    t0: np.ndarray
    t1: np.ndarray
    in_box: np.ndarray
    depth: np.ndarray
    seconds: float


_references: dict[tuple[str, str, int], Reference] = {}


def reference(spec: Spec, pixels: int) -> Reference:
    """Reference depths for the rays of `spec` at pixels²: exact where known, else a dense float64 march.

    The rays are the ones fsurf itself casts (taken from a render), so every
    comparison is ray for ray. Computed once per scene and size.
    """
    key = (spec.name, spec.equation, pixels)
    if key in _references:
        return _references[key]
    ex = exact()
    r = spec.render(pixels)
    o, d = r.origins, r.directions
    start = time.perf_counter()
    if spec.bounds is None:
        raise ValueError("references need a bounded scene")
    lo, hi = (spec.bounds[0],) * 3, (spec.bounds[1],) * 3
    t0, t1, in_box = ex.clip_to_box(o, d, lo, hi)
    t0, t1 = np.where(in_box, t0, 0.0), np.where(in_box, t1, 0.0)
    if spec.exact is not None:
        depth = spec.exact(ex, o, d, t0, t1)
    else:
        depth = np.full(in_box.shape, np.inf)
        depth[in_box] = ex.dense_reference_depth(
            spec.field, o[in_box], d[in_box], t0[in_box], t1[in_box], DENSE_STEP * spec.size
        )
    depth = np.where(in_box, depth, np.inf)
    result = Reference(o, d, t0, t1, in_box, depth, time.perf_counter() - start)
    _references[key] = result
    return result


# --- fourier() scenes, when fsurf has fourier() -------------------------------------


def fourier_missing() -> str | None:
    """None when fsurf's fourier() can sample data and parse, else the reason ("needs fourier()")."""
    return _fourier_state()[0]


@functools.cache
def _fourier_state() -> tuple[str | None, Path | None]:
    if importlib.util.find_spec("fsurf.fourier") is None:
        return "needs fourier()", None
    folder = Path(tempfile.mkdtemp(prefix="fsurf-bench-"))
    atexit.register(shutil.rmtree, folder, True)
    try:
        path = fourier_data(
            "x^2 + y^2 + z^2 - 1", lambda x, y, z: x * x + y * y + z * z - 1, 8, (-1.5, 1.5), folder / "probe.npz"
        )
        fsurf.render(f'fourier("{path}") = 0', width=2, height=2, bounds=(-1.5, 1.5))
    except Exception as err:  # any failure at all means the feature is not usable yet
        return f"needs fourier() ({type(err).__name__}: {str(err).strip().splitlines()[0][:80]})", None
    return None, folder


def fourier_folder() -> Path:
    """A scratch folder for the sampled data files of this run."""
    return _fourier_state()[1]


def fourier_data(expression: str, field_fn, grid: int, bounds: tuple[float, float], path: Path) -> Path:
    """Sample a field on the periodic grid³ over the cube `bounds` into `path`, as `fsurf sample --periodic` does.

    Periodic data (grid samples per period, the far face left out) is what the
    paper transformed with `fftn`. Written through fsurf.fourier's own grid
    and writer when it has them (the NumPy `field_fn` on its grid), else by
    the `fsurf sample` command with the text `expression`.
    """
    if path.exists():
        return path
    from fsurf.fourier import files

    if hasattr(files, "grid_axes") and hasattr(files, "save"):
        box = (tuple(bounds),) * 3
        axes = files.grid_axes(box, (grid,) * 3, True)
        files.save(path, field_fn(*np.meshgrid(*axes, indexing="ij")), box, True)
        return path
    command = [sys.executable, "-m", "fsurf", "sample", expression, "--grid", str(grid), "--periodic"]
    command += [f"--bounds={bounds[0]:g}:{bounds[1]:g}", "-o", str(path)]
    done = subprocess.run(command, capture_output=True, text=True, timeout=600)
    if done.returncode != 0:
        raise RuntimeError(done.stderr.strip() or done.stdout.strip() or "fsurf sample failed")
    return path


def fourier_spec(name: str, expression: str, field_fn, grid: int, bounds, terms: int | None, camera: dict) -> Spec:
    """A scene whose surface is fourier() of `expression` sampled on grid³ over `bounds` (lowest `terms`)."""
    path = fourier_data(expression, field_fn, grid, bounds, fourier_folder() / f"{name.split()[0]}-{grid}.npz")
    options = "" if terms is None else f", terms={terms}, select=lowest"
    return Spec(name, f'fourier("{path}"{options}) = 0', tuple(bounds), field_fn, camera=camera)


def schwarz_p() -> Spec:
    """Schwarz's P surface cos x + cos y + cos z = 0 as fourier() of 16³ periodic samples.

    The field is band-limited (one frequency per axis), so the 27 lowest terms
    of its series are the field itself: the reference is a dense march of the
    exact cosines.
    """
    return fourier_spec(
        "schwarz P (fourier)",
        "cos(x) + cos(y) + cos(z)",
        lambda x, y, z: np.cos(x) + np.cos(y) + np.cos(z),
        16,
        (-math.pi, math.pi),
        terms=27,
        camera={"eye": (7.5, 5.6, 9.4), "fov": 40},
    )
