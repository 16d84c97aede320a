"""fsurf view: a local web page to type a script, orbit the camera and slide parameters.

One process serves it all with websockets' asyncio server: plain HTTP GETs
for the page and its static files (answered in `process_request`) and one
WebSocket per page for renders. The page (fsurf/ui/static: HTML, JS and CSS,
no build step, nothing fetched from elsewhere) sends the script, the orbit
camera and the parameter values as JSON; the server answers with the
parsed scene (its parameters, with slider ranges, and camera), errors
located in the script, and images: previews as raw 8-bit rows the page
puts straight into its canvas, full images as the PNG `fsurf render` writes.

Renders run on one worker thread (numba's parallel kernels already use
every core, and must not be entered by two threads at once): each page's
newest request replaces the ones still waiting, and a running full-size
render is cancelled, through `render_scene`'s progress callback, when a
newer request arrives. Previews (at most PREVIEW_SIDE pixels a side, aa 1,
a certified scene's marched with robust: PREVIEW_METHOD) are let finish, so
a drag streams frames at the speed renders take, each of the newest camera.
A finished render's bytes are made and sent on a thread of its own
(Finisher), so the worker starts the next render at once.
Kernels never recompile for a camera or parameter change: parameters are
runtime values, and the parsed scene is kept per script. After an
equation's first image its packet kernel compiles in the background
(PacketPath, as the REPL does), so its later robust previews step packets
of rays together (fsurf.march.packets), the same pixels to rounding.

Safe by default: it binds 127.0.0.1 only and every request needs the
random token of its address (403 otherwise, as Jupyter does); fourier()
files must lie inside the data root (the folder it started in, unless
--data-root names another) and be named without '..' or an absolute path
(allowed inside a --data-root); image size, aa and time per render are
capped; a malformed message gets an error reply and nothing else. User
text only ever reaches the parser (fsurf.lang), which never evaluates it.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import email.utils
import functools
import hmac
import json
import logging
import math
import os
import queue
import secrets
import struct
import subprocess
import sys
import tempfile
import threading
import time
import traceback
import urllib.parse
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

from fsurf.camera import Orbit, rays
from fsurf.errors import FsurfError
from fsurf.lang import words
from fsurf.lang.meaning import fourier_files, parse
from fsurf.scene import Scene

HOST = "127.0.0.1"  # loopback only: the page renders whatever script it is sent
PREVIEW_SIDE = 256  # a preview's longer side, in pixels
PNG_LEVEL = 0  # zlib level of the PNGs sent to the page (page_png)
# what a preview marches with instead of the scene's method. certified (never misses a first root) took a
# sixth more CPU than robust for the eggcrate's 256² preview (133 against 114 ms, loaded 2-core machine; the
# same pixels); robust can miss a surface thinner than its step, but a preview only shows while input moves,
# and the full image that follows at rest is marched with the scene's own method. Empty-space skipping is
# left off: it saved 4 ms there, and it would compile an interval kernel for each new equation.
PREVIEW_METHOD = {"certified": "robust"}
PREVIEW_SWITCHES = {"skip_empty": 0}
# a preview's depth tolerance, as a share of the scene's size (the scene's own, 1e-9 by default, where it is
# looser): a 256² pixel spans about 1e-2 of it, and refining each hit 5 orders of magnitude past that took a
# fifth of the eggcrate preview's march (7.4 against 9.6 evaluations a ray, 48 against 60 ms; its pixels
# within 1e-5 of the full tolerance's). A runtime setting: nothing recompiles.
PREVIEW_TOL = 1e-4
PARSED_SCRIPTS = 16  # scripts whose parsed scenes are kept, newest first
PICKABLE = 4  # renders per page whose depth is kept for double-click (8 bytes a pixel)
DEFAULT_SCRIPT = "# the egg crate: drag to orbit, wheel to zoom, slide a\na := -0.1\nsin(x) sin(y) sin(z) = a\n"
STATIC = {  # what the page may ask for, and nothing else
    "view.js": "text/javascript; charset=utf-8",
    "highlight.js": "text/javascript; charset=utf-8",
    "view.css": "text/css; charset=utf-8",
}
IMAGE_FORMATS = {"png": "image/png", "exr": "image/x-exr"}
MESH_TYPES = {  # what fsurf's meshes save as (issue 20), and how the page is told each is typed
    ".stl": "model/stl",
    ".ply": "application/octet-stream",
    ".obj": "model/obj",
    ".glb": "model/gltf-binary",
    ".off": "application/octet-stream",
}
CSP = (
    "default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self' blob: data:; "
    "connect-src 'self'; base-uri 'none'; form-action 'none'; frame-ancestors 'none'"
)
LOOPBACK_NAMES = ("127.0.0.1", "localhost", "[::1]")

log = logging.getLogger("fsurf.view")


@dataclass(frozen=True)
class Limits:
    """What one request may ask of the server; `fsurf view --max-...` raises them."""

    max_pixels: int = 2048 * 2048
    max_aa: int = 4
    max_seconds: float = 60.0  # per render, from its first chunk of rays (compiling kernels is not counted)
    max_message: int = 256 * 1024  # characters of one message from the page (the script is in it)
    max_mesh_resolution: int = 256


class BadMessage(Exception):
    """A message from the page that is not one the page sends: answered with an error, nothing else."""


class Stale(Exception):
    """Raised from the progress callback: a newer request made this render pointless."""


# --- what the page sends ------------------------------------------------------------


@dataclass(frozen=True)
class Request:
    """One validated message from the page."""

    kind: str  # render, save, pick
    id: int
    script: str = ""
    camera: dict | None = None  # theta, phi, distance, look_at, fov: the orbit camera; None: the script's camera
    params: dict = field(default_factory=dict)  # parameter name → value, overriding the script's
    quality: str = "full"  # preview or full (the page's); start: the start-up render, preview-sized
    format: str = "png"  # what a save writes: png, exr, or a mesh type (.stl ...)
    resolution: int | None = None  # a mesh's cells along the box's longest side
    u: float = 0.5  # a pick's place in the image, 0..1 from the left and from the top
    v: float = 0.5


def read_request(message, limits: Limits) -> Request:
    """A WebSocket message → Request; anything else raises BadMessage with one sentence for the page."""
    if isinstance(message, (bytes, bytearray, memoryview)):
        raise BadMessage("the page sends JSON text, not binary messages")
    if len(message) > limits.max_message:
        raise BadMessage(f"the message is {len(message)} characters, more than the {limits.max_message} allowed")
    try:
        data = json.loads(message)
    except (ValueError, RecursionError):
        raise BadMessage("the message is not JSON") from None
    if not isinstance(data, dict):
        raise BadMessage("the message must be a JSON object")
    kind = data.get("type")
    if kind not in ("render", "save", "pick"):
        raise BadMessage(f"unknown message type {_shown(kind)} (render, save or pick)")
    ident = data.get("id")
    if not isinstance(ident, int) or isinstance(ident, bool) or not 0 <= ident < 2**53:
        raise BadMessage("the message needs an 'id', a whole number")
    if kind == "pick":
        return Request("pick", ident, u=_fraction(data.get("u"), "u"), v=_fraction(data.get("v"), "v"))
    script = data.get("script")
    if not isinstance(script, str):
        raise BadMessage("the message needs a 'script', a string")
    camera = data.get("camera")
    if camera is not None:
        camera = _camera(camera)
    params = data.get("params", {})
    if not isinstance(params, dict) or not all(isinstance(k, str) for k in params):
        raise BadMessage("'params' must map parameter names to numbers")
    params = {name: _finite(value, f"parameter '{name[:40]}'") for name, value in params.items()}
    quality = data.get("quality", "full")
    if quality not in ("preview", "full"):
        raise BadMessage("'quality' is preview or full")
    fmt, resolution = "png", None
    if kind == "save":
        fmt = data.get("format")
        if fmt not in IMAGE_FORMATS and fmt not in MESH_TYPES:
            raise BadMessage(f"cannot save as {_shown(fmt)}: choose {', '.join([*IMAGE_FORMATS, *MESH_TYPES])}")
        resolution = data.get("resolution")
        if resolution is not None and (not isinstance(resolution, int) or isinstance(resolution, bool)):
            raise BadMessage("'resolution' must be a whole number")
    return Request(kind, ident, script, camera, params, quality, fmt, resolution)


def _camera(value) -> dict:
    if not isinstance(value, dict):
        raise BadMessage("'camera' must be an object: theta, phi, distance, look_at, fov")
    out = {key: _finite(value.get(key), key) for key in ("theta", "phi", "distance", "fov")}
    look_at = value.get("look_at")
    if not isinstance(look_at, list) or len(look_at) != 3:
        raise BadMessage("the camera's 'look_at' must be three numbers")
    out["look_at"] = tuple(_finite(v, "look_at") for v in look_at)
    return out


def _finite(value, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise BadMessage(f"{what} must be a finite number")
    return float(value)


def _fraction(value, what: str) -> float:
    value = _finite(value, what)
    if not 0.0 <= value <= 1.0:
        raise BadMessage(f"{what} must be between 0 and 1")
    return value


def _shown(value) -> str:
    return repr(value)[:40]


# --- scripts → scenes -----------------------------------------------------------


@dataclass(frozen=True)
class Parsed:
    """A script's scene, and what the page shows of it: the parameters' sliders and the camera."""

    scene: Scene
    info: dict


def vet_data_files(text: str, root: Path, allow_absolute: bool) -> None:
    """Refuse a fourier() file outside `root`, named with '..', or absolute (unless allowed), before any is read."""
    for name, line, column in fourier_files(text):
        problem = data_file_problem(name, root, allow_absolute)
        if problem:
            raise FsurfError(problem, text=text, line=line, column=column)


def data_file_problem(name: str, root: Path, allow_absolute: bool) -> str | None:
    """Why fsurf view will not read the fourier() file `name` (as written), or None."""
    expanded = os.path.expanduser(name)
    if os.path.isabs(expanded) and not allow_absolute:
        return (
            f"fsurf view reads data files only inside {root}: '{name}' is an absolute path "
            "(name it relative to that folder, or start fsurf view with --data-root FOLDER)"
        )
    if ".." in Path(name).parts:
        return f"fsurf view reads data files only inside {root}: '{name}' climbs out with '..'"
    real = Path(os.path.realpath(os.path.abspath(expanded)))
    if real != root and root not in real.parents:
        return f"fsurf view reads data files only inside {root}: '{name}' is at {real}"
    return None


def parse_script(text: str, root: Path, allow_absolute: bool) -> Parsed:
    """The scene a script describes, as `scene_from_text` builds it, with the page's view of it."""
    vet_data_files(text, root, allow_absolute)
    statements, env = parse(text)
    scene = Scene(env=env)
    for statement in statements:
        scene = scene.apply(statement)
    equation = scene.equation
    used = set(equation.parameters) if equation is not None else set()
    sliders = [
        {"name": name, "value": value, **slider_range(value, scene.env.ranges.get(name)), "used": name in used}
        for name, value in scene.env.parameters.items()
    ]
    info = {
        "parameters": sliders,
        "camera": orbit_of(scene.camera),
        "size": [scene.width, scene.height],
        "aa": scene.aa,
        "equation": None if equation is None else equation.text,
    }
    return Parsed(scene, info)


def slider_range(value: float, declared: tuple[float, float] | None) -> dict:
    """A parameter's slider: {lo, hi, declared}; the script's range (`a := 0.3 in 0:1`) where it gives one.

    Without one the slider spans value ± |value| (−1 to 1 around 0).
    """
    if declared is not None:
        lo, hi = (float(v) for v in declared)
        return {"lo": lo, "hi": hi, "declared": True}
    span = abs(value) if value != 0 else 1.0
    return {"lo": value - span, "hi": value + span, "declared": False}


def orbit_of(camera) -> dict:
    """A camera as the orbit camera the page drags: theta, phi, distance, look_at, fov, and whether it is exact.

    A pinhole with up along +y is the same camera as an orbit (R = R_y(θ)·R_x(φ)
    puts the eye at look_at + d·(sin θ cos φ, −sin φ, cos θ cos φ)); any other
    up differs by a roll, so the page keeps the script's camera until the
    first drag.
    """
    if isinstance(camera, Orbit):
        keys = ("theta", "phi", "distance", "fov")
        return {**{k: getattr(camera, k) for k in keys}, "look_at": list(camera.look_at), "exact": True}
    eye, look_at = camera.eye, camera.look_at
    offset = [e - a for e, a in zip(eye, look_at, strict=True)]
    distance = math.sqrt(sum(v * v for v in offset)) or 1.0
    phi = -math.degrees(math.asin(max(-1.0, min(1.0, offset[1] / distance))))
    theta = math.degrees(math.atan2(offset[0], offset[2]))
    up = camera.up
    up_length = math.sqrt(sum(v * v for v in up)) or 1.0
    exact = up[1] / up_length > 1 - 1e-12 and abs(phi) < 90 - 1e-9
    return {
        "theta": theta,
        "phi": phi,
        "distance": distance,
        "look_at": list(look_at),
        "fov": camera.fov,
        "exact": exact,
    }


def view_scene(base: Scene, request: Request, limits: Limits) -> Scene:
    """The scene a request asks for: the script's, with the page's camera and parameter values, in its quality."""
    scene = base
    env = scene.env
    for name, value in request.params.items():
        if name in env.parameters:  # a name the script no longer defines is an old slider: ignored
            env = env.with_parameter(name, value)
    scene = dataclasses.replace(scene, env=env)
    if request.camera is not None:
        c = request.camera
        orbit = Orbit(theta=c["theta"], phi=c["phi"], distance=c["distance"], look_at=c["look_at"], fov=c["fov"])
        scene = dataclasses.replace(scene, camera=orbit)
    if request.format not in MESH_TYPES:  # a mesh has no pixels
        check_limits(scene, limits)
    if request.kind == "render" and request.quality in ("preview", "start"):
        scale = min(1.0, PREVIEW_SIDE / max(scene.width, scene.height))
        width, height = (max(1, round(n * scale)) for n in (scene.width, scene.height))
        scene = dataclasses.replace(scene, width=width, height=height, aa=1)
        if request.quality == "preview":
            settings = {**scene.settings, "tol": max(scene.march_settings().tol, PREVIEW_TOL * scene.size())}
            method = scene.method
            if method in PREVIEW_METHOD:
                settings, method = {**settings, **PREVIEW_SWITCHES}, PREVIEW_METHOD[method]
            scene = dataclasses.replace(scene, method=method, settings=settings)
    return scene


def check_limits(scene: Scene, limits: Limits) -> None:
    pixels = scene.width * scene.height
    if pixels > limits.max_pixels:
        side = math.isqrt(limits.max_pixels)
        raise FsurfError(
            f"the image is {scene.width}x{scene.height}, more than the {limits.max_pixels} pixels "
            f"(about {side}x{side}) fsurf view renders; lower 'size' or start fsurf view with --max-pixels"
        )
    if scene.aa > limits.max_aa:
        raise FsurfError(f"aa {scene.aa} is more than fsurf view's {limits.max_aa}; lower it or use --max-aa")


# --- the images sent to the page ----------------------------------------------------------


def page_image(rgba, quality: str) -> tuple[str, bytes]:
    """A render as the page gets it: ("rgba", the raw bytes) for a preview, ("png", the PNG) for other images.

    A drag streams previews, and each costs its encoding here and its
    decoding in the browser; the full image the page saves and compares is
    the PNG `fsurf render` writes.
    """
    if quality == "preview":
        return "rgba", page_rgba(rgba)
    return "png", page_png(rgba)


def page_png(rgba) -> bytes:
    """A render as the PNG bytes the page shows: OpenImageIO's, as `fsurf render` writes them, stored.

    Stored (zlib level 0, rows unfiltered), as the bytes only cross the
    loopback: a 256² preview's PNG took 20 ms of CPU at level 0 with libpng's
    filters, against 24 at level 1 (loaded 2-core machine); unfiltered, the
    write itself is 1-3 ms and the float → sRGB bytes conversion (9-15 ms) is
    most of what is left; compiled (fsurf.shade.display_bytes), it is a few.
    """
    from fsurf import image
    from fsurf.shade import display_bytes

    return image.encode(rgba, ".png", png_level=PNG_LEVEL, quantised=display_bytes(rgba))


def page_rgba(rgba) -> bytes:
    """A preview as the page draws it: the PNG's 8-bit straight sRGB and alpha, rows top to bottom, no PNG.

    The page puts these bytes straight into its canvas (ImageData): no PNG to
    make here, and in the browser no blob handed to the browser process and
    decoded back, at every frame of a drag.
    """
    from fsurf.shade import display_bytes

    return display_bytes(rgba).tobytes()


# --- meshes --------------------------------------------------


def find_mesher() -> Callable:
    """fsurf's mesh function (scene → Mesh), imported when the first page connects (it brings trimesh)."""
    from fsurf.app.mesh import mesh

    return mesh


# --- previews in packets ----------------------------------------------------------


class PacketPath:
    """Makes a robust preview march in packets of rays (fsurf.march.packets) from an equation's second image on.

    `marcher.choose` steps packets only when the packet marcher is compiled
    for this machine and the equation's packet kernel is in memory or on disk
    (`packets.ready`: it never compiles behind a render's back). As the REPL
    does, each equation's packet kernel is compiled in a background thread
    after its first image (`packets.compile_for_next_image`), and where `fsurf
    warmup` has not compiled the packet marcher yet, it is compiled once, in a
    child process at low priority (half a minute of one core, once per machine;
    in-process it would hold numba's compiler lock, and much of the GIL, from
    the server). Until then previews march a ray at a time, as before; the
    pixels are the same to rounding. The eggcrate's 256² preview marched in
    62 ms instead of 89-106 (bench/RESULTS.md §10).
    """

    KEPT = 8  # scenes kept for when the packet marcher is ready

    def __init__(self, enabled: bool = True):
        from fsurf.march import packets

        self.enabled = enabled and packets.enabled()
        self._lock = threading.Lock()
        self._asked: set = set()  # equations (text, parameters, bounds) whose packet kernel was asked for
        self._waiting: OrderedDict[tuple, Scene] = OrderedDict()  # seen before the packet marcher was compiled
        self._started: list[tuple] = []  # (expr, parameters, text) of the kernels compiling or compiled
        self._child: subprocess.Popen | None = None
        self._thread: threading.Thread | None = None
        self._stopped = False

    def start(self) -> bool:
        """Compile the packet marcher in a child process if this machine lacks it; True if that started."""
        from fsurf import jitcache
        from fsurf.march import packets

        if not self.enabled or packets.ENTRY.cached():
            return False
        code = "import os; hasattr(os, 'nice') and os.nice(10); from fsurf.app.warmup import _child; _child()"
        command = [sys.executable, "-c", code, "entries", json.dumps([[packets.ENTRY.name]])]
        with self._lock:
            if self._stopped:
                return False
            self._child = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        if jitcache.announce is not None:
            jitcache.announce(
                f"fsurf view: compiling fsurf's {packets.ENTRY.name} for this machine in the background, once "
                f"(≈{packets.ENTRY.expected_s():.0f} s; previews march faster after it; 'fsurf warmup' does it ahead)"
            )
        self._thread = threading.Thread(target=self._wait_for_child, name="fsurf-view-packets", daemon=True)
        self._thread.start()
        return True

    def _wait_for_child(self) -> None:
        from fsurf.march import packets

        _, stderr = self._child.communicate()
        if self._child.returncode != 0:
            if not self._stopped:
                log.warning("the packet marcher did not compile; previews march a ray at a time:\n%s", stderr[-2000:])
            return
        if not packets.ENTRY.cached():  # never compiled here: that would hold numba's compiler lock from renders
            log.warning(
                "the packet marcher compiled in a child is not in this process's cache; previews march a ray at a time"
            )
            return
        packets.ENTRY.load()  # from the cache the child filled: so the next preview need not
        with self._lock:
            waiting = list(self._waiting.values())
            self._waiting.clear()
        for scene in waiting:
            self._compile_kernel(scene)

    def after_image(self, scene: Scene) -> None:
        """A `scene` image was sent: compile its packet kernel in the background for the next one, once."""
        from fsurf.march import packets

        if not self.enabled or scene.method != "robust" or scene.equation is None:
            return
        key = (scene.equation.text, tuple(scene.equation.parameters), scene.bounds)
        with self._lock:
            if key in self._asked or key in self._waiting:
                return
            if not packets.ENTRY.cached():
                self._waiting[key] = scene
                while len(self._waiting) > self.KEPT:
                    self._waiting.popitem(last=False)
                return
            self._asked.add(key)
        self._compile_kernel(scene)

    def _compile_kernel(self, scene: Scene) -> None:
        from fsurf.fourier.spec import resolve_boxes
        from fsurf.march import packets

        key = (scene.equation.text, tuple(scene.equation.parameters), scene.bounds)
        with self._lock:
            self._asked.add(key)
        try:
            started = packets.compile_for_next_image(scene)
        except FsurfError:  # a packet kernel that cannot be made leaves previews marching a ray at a time
            return
        if started:
            expr = resolve_boxes(scene.equation.expr, scene.bounds)
            with self._lock:
                self._started.append((expr, tuple(scene.equation.parameters), scene.equation.text))

    def wait(self, timeout: float = 600) -> None:
        """Until the packet marcher and the kernels asked for are compiled (tests, the benchmark)."""
        from fsurf.kernels import packet as packet_kernels

        if self._thread is not None:
            self._thread.join(timeout)
        with self._lock:
            started = list(self._started)
        for expr, parameters, text in started:
            packet_kernels.compile_in_background(expr, parameters, text).result(timeout)

    def stop(self) -> None:
        """The server stops: a child still compiling is ended (it would only fill the cache)."""
        with self._lock:
            self._stopped = True
            child = self._child
        if child is not None and child.poll() is None:
            child.kill()
        if self._thread is not None:
            self._thread.join(timeout=30)


# --- the worker -------------------------------------------------------------------


@dataclass(eq=False)
class Job:
    """A request waiting for the worker, the page it answers, and whether it went stale."""

    request: Request
    page: Page
    received: float = field(default_factory=time.perf_counter)
    cancelled: bool = False
    after_s: float | None = None  # seconds from the worker's previous job's end to taking this one (the benchmark)

    @property
    def slot(self) -> tuple:
        """Requests of one slot replace each other: a page's views, and its saves apart from them."""
        return (id(self.page), "save" if self.request.kind == "save" else "view")

    def supersedes(self, running: Job) -> bool:
        """Whether this request makes the running one pointless: a full render, or another script's."""
        if running.slot != self.slot or running.request.kind == "save":
            return False
        return running.request.quality == "full" or running.request.script != self.request.script


class Renderer:
    """One worker thread for every page: the newest request of each slot waits, older ones are dropped."""

    def __init__(self, run: Callable[[Job, Callable[[float], None]], None]):
        self._run = run
        self._lock = threading.Condition()
        self._waiting: OrderedDict[tuple, Job] = OrderedDict()
        self._running: Job | None = None
        self._stopped = False
        self._ended: float | None = None
        self.done = self.dropped = self.cancelled = 0  # counts, for tests and the benchmark
        self._thread = threading.Thread(target=self._work, name="fsurf-view-render", daemon=True)
        self._thread.start()

    def submit(self, job: Job) -> None:
        with self._lock:
            if self._waiting.pop(job.slot, None) is not None:
                self.dropped += 1
            self._waiting[job.slot] = job
            running = self._running
            if running is not None and not running.cancelled and job.supersedes(running):
                running.cancelled = True
                self.cancelled += 1
            self._lock.notify()

    def forget(self, page: Page) -> None:
        """A page went away: drop what it asked for and stop what runs for it."""
        with self._lock:
            for slot in [s for s, job in self._waiting.items() if job.page is page]:
                del self._waiting[slot]
            if self._running is not None and self._running.page is page:
                self._running.cancelled = True

    def stop(self) -> None:
        with self._lock:
            self._stopped = True
            if self._running is not None:
                self._running.cancelled = True
            self._lock.notify()
        self._thread.join(timeout=30)

    @staticmethod
    def _checker(job: Job) -> Callable[[float], None]:
        """The progress callback: raises Stale once the job is cancelled, FsurfError once it runs too long.

        The clock starts with the first chunk of rays marched, so compiling a
        new equation's kernels (once, seconds on a loaded machine) is not
        counted; it cannot be cut short anyway.
        """
        limit = job.page.view.limits.max_seconds
        started = []

        def check(fraction: float) -> None:
            if job.cancelled:
                raise Stale
            if fraction > 0 and not started:
                started.append(time.monotonic())
            if started and time.monotonic() - started[0] > limit:
                raise FsurfError(
                    f"the render took longer than fsurf view's {limit:g} s per image and was stopped "
                    "(a smaller size or aa is quicker; --max-seconds raises the limit)"
                )

        return check

    def _work(self) -> None:
        while True:
            with self._lock:
                while not self._waiting and not self._stopped:
                    self._lock.wait()
                if self._stopped:
                    return
                _, job = self._waiting.popitem(last=False)
                self._running = job
                if self._ended is not None:
                    job.after_s = time.perf_counter() - self._ended
            check = self._checker(job)
            try:
                self._run(job, check)
            except Exception:  # never let one request end the worker
                log.error("render failed:\n%s", traceback.format_exc())
                job.page.send_json(
                    {"type": "error", "id": job.request.id, "message": "internal error (see the server log)"}
                )
            finally:
                with self._lock:
                    self._running = None
                    self._ended = time.perf_counter()
                    self.done += 1


class Finisher:
    """One thread that turns finished renders into the page's images: their bytes (`page_image`) and the send.

    So the worker starts the next render as soon as one is marched and
    shaded: while dragging, the previous frame's bytes (a few ms of one core)
    and the page's drawing overlap the next frame's march instead of
    leaving the worker idle. At most one render waits here; the worker
    waits for room (a render is a few hundred KB of arrays).
    """

    def __init__(self):
        self._queue: queue.Queue = queue.Queue(maxsize=1)
        self._thread = threading.Thread(target=self._work, name="fsurf-view-png", daemon=True)
        self._thread.start()

    def put(self, task: Callable[[], None]) -> None:
        self._queue.put(task)

    def _work(self) -> None:
        while True:
            task = self._queue.get()
            if task is None:
                return
            try:
                task()
            except Exception:  # never let one image end the finisher
                log.error("sending an image failed:\n%s", traceback.format_exc())

    def flush(self, timeout: float = 600) -> None:
        """Until what was handed over before this call is sent (tests)."""
        done = threading.Event()
        self._queue.put(done.set)
        done.wait(timeout)

    def stop(self) -> None:
        self._queue.put(None)
        self._thread.join(timeout=30)


# --- one page -----------------------------------------------------------------


class Page:
    """One WebSocket: its last scene info sent, and the depth of its last renders (for double-click)."""

    def __init__(self, view: View, connection, loop: asyncio.AbstractEventLoop):
        self.view, self.connection, self.loop = view, connection, loop
        self.info_sent: str | None = None  # the script whose scene info the page has
        self.pickable: OrderedDict[int, tuple] = OrderedDict()  # image id → (eye, depth, directions)
        self.pick_lock = threading.Lock()
        self.outbox: asyncio.Queue = asyncio.Queue()

    def send_json(self, message: dict) -> None:
        self._send(json.dumps(message))

    def send_binary(self, header: dict, payload: bytes) -> None:
        """One binary message: a 4-byte big-endian header length, the JSON header, the payload."""
        head = json.dumps(header).encode()
        self._send(struct.pack(">I", len(head)) + head + payload)

    def _send(self, data) -> None:
        """Queue a message from any thread; `sender` sends them in order."""
        with contextlib.suppress(RuntimeError):  # the loop has closed: the page is gone
            self.loop.call_soon_threadsafe(self.outbox.put_nowait, data)

    async def sender(self) -> None:
        with contextlib.suppress(Exception):  # ends when the connection does
            while True:
                await self.connection.send(await self.outbox.get())

    def keep_for_picking(self, ident: int, result) -> None:
        """Keep a render's depth (and its camera, to remake one ray) for double-clicks on that image."""
        with self.pick_lock:
            self.pickable[ident] = (result.scene.camera, result.depth)
            while len(self.pickable) > PICKABLE:
                self.pickable.popitem(last=False)

    def pick(self, request: Request) -> dict:
        """The surface point under (u, v) of image `id`: where double-click re-centres."""
        with self.pick_lock:
            kept = self.pickable.get(request.id)
        if kept is None:
            return {"type": "picked", "id": request.id, "hit": False, "message": "that image is no longer kept"}
        camera, depth = kept
        h, w = depth.shape
        row, col = min(h - 1, int(request.v * h)), min(w - 1, int(request.u * w))
        t = float(depth[row, col])
        if not math.isfinite(t):
            return {"type": "picked", "id": request.id, "hit": False}
        origins, directions = rays(camera, w, h, window=(col, row, col + 1, row + 1))  # that pixel's centre ray
        point = [float(v) for v in origins[0, 0] + t * directions[0, 0]]
        return {"type": "picked", "id": request.id, "hit": True, "position": point, "depth": t}


# --- the server ---------------------------------------------------------------------


class View:
    """The fsurf view server: the page, its static files and the render socket, behind one token."""

    def __init__(
        self,
        script: str | None = None,
        *,
        name: str = "scene",
        data_root: str | os.PathLike | None = None,
        limits: Limits | None = None,
        token: str | None = None,
        port: int = 0,
        packets: bool = True,
    ):
        self.script = DEFAULT_SCRIPT if script is None else script
        self.name = name  # files the page saves are called NAME.png, NAME.fsurf ...
        self.allow_absolute = data_root is not None
        self.root = Path(os.path.realpath(data_root if data_root is not None else os.getcwd()))
        self.limits = limits or Limits()
        self.token = token or secrets.token_urlsafe(24)
        self.port = port
        self.mesher = find_mesher()
        self.renderer: Renderer | None = None
        self.finisher: Finisher | None = None
        self.packets = PacketPath(enabled=packets)  # previews in packets of rays, from an equation's second image
        self._parsed: OrderedDict[tuple, Parsed | FsurfError] = OrderedDict()
        self._parsed_lock = threading.Lock()
        self._static = {name: _static_file(name) for name in STATIC}
        self._index = _static_file("index.html").decode()
        self.pages: set[Page] = set()
        self.sockets: list = []

    def wait_for_packets(self, timeout: float = 600) -> None:
        """Until the images sent so far have asked for their packet kernels and those are compiled (tests)."""
        self.finisher.flush(timeout)
        self.packets.wait(timeout)

    @property
    def url(self) -> str:
        return f"http://{HOST}:{self.port}/?token={self.token}"

    # serving

    async def serve(self, ready: Callable[[View], None] | None = None, stop: asyncio.Future | None = None) -> None:
        """Serve until `stop` completes (or forever); `ready(view)` hears once the port is open."""
        from websockets.asyncio.server import serve

        self.finisher = Finisher()
        self.renderer = Renderer(self._run_job)
        quiet = logging.getLogger("fsurf.view.websockets")  # handshake noise (port scans, garbage) stays quiet
        quiet.setLevel(logging.CRITICAL)
        try:
            async with serve(
                self._socket,
                HOST,
                self.port,
                process_request=self._http,
                max_size=4 * self.limits.max_message,  # past our own cap (answered), the protocol's (closed)
                logger=quiet,
                compression=None,  # images are PNG already; deflate would only cost time
            ) as server:
                self.sockets = list(server.sockets)
                self.port = self.sockets[0].getsockname()[1]
                # the start-up render: preview-sized, with the scene's own method and the previews', so
                # what both need is compiled while the browser opens
                self.renderer.submit(Job(Request("render", 0, self.script, quality="start"), _Nobody(self)))
                self.packets.start()  # the packet marcher, where this machine lacks it: in a child process
                if ready is not None:
                    ready(self)
                await (stop if stop is not None else asyncio.get_running_loop().create_future())
        finally:
            self.renderer.stop()
            self.finisher.stop()
            self.packets.stop()

    def _http(self, connection, request):
        """Every HTTP request: the token first, then the page, a static file or the socket."""
        path, _, query = request.path.partition("?")
        token = urllib.parse.parse_qs(query).get("token", [""])[0]
        host = request.headers.get("Host", "")
        hostname = host.rsplit(":", 1)[0] if not host.startswith("[") else host.split("]")[0] + "]"
        if not hmac.compare_digest(token.encode(), self.token.encode()):
            return _response(
                403,
                "403: this address lacks fsurf view's token (or has another's); "
                "open the address fsurf view printed, with ?token=...\n",
            )
        if hostname not in LOOPBACK_NAMES:  # a DNS-rebinding page would name its own host
            return _response(403, "403: fsurf view answers only to 127.0.0.1 and localhost\n")
        if path == "/socket":
            origin = request.headers.get("Origin")
            if origin is not None and urllib.parse.urlsplit(origin).netloc != host:
                return _response(403, "403: the socket is only for fsurf view's own page\n")
            return None  # the WebSocket handshake goes on
        if path == "/":
            words_json = json.dumps(vocabulary()).replace("<", "\\u003c")
            body = self._index.replace("__TOKEN__", self.token).replace("__WORDS__", words_json)
            return _response(200, body.encode(), "text/html; charset=utf-8")
        if path.startswith("/static/") and path[len("/static/") :] in self._static:
            name = path[len("/static/") :]
            return _response(200, self._static[name], STATIC[name])
        return _response(404, "404: not part of fsurf view\n")

    async def _socket(self, connection) -> None:
        page = Page(self, connection, asyncio.get_running_loop())
        self.pages.add(page)
        sender = asyncio.create_task(page.sender())
        try:
            page.send_json(self.hello())
            async for message in connection:
                self.receive(page, message)
        except Exception as err:  # a broken connection ends this page only
            if not _closed(err):
                log.error("socket failed:\n%s", traceback.format_exc())
        finally:
            sender.cancel()
            self.pages.discard(page)
            self.renderer.forget(page)

    def hello(self) -> dict:
        return {
            "type": "hello",
            "script": self.script,
            "name": self.name,
            "preview_side": PREVIEW_SIDE,
            "limits": dataclasses.asdict(self.limits),
            "mesh_formats": list(MESH_TYPES),
            "image_formats": list(IMAGE_FORMATS),
        }

    def receive(self, page: Page, message) -> None:
        """One message from a page: validated, then queued for the worker (a pick is answered at once)."""
        try:
            request = read_request(message, self.limits)
        except BadMessage as err:
            page.send_json({"type": "error", "id": None, "message": f"bad message: {err}"})
            return
        if request.kind == "pick":
            page.send_json(page.pick(request))
            return
        self.renderer.submit(Job(request, page))

    # the worker's side

    def parsed(self, text: str) -> Parsed:
        """The script's Parsed, from the cache while neither it nor its data files changed."""
        key = (text, _file_stamps(text))
        with self._parsed_lock:
            hit = self._parsed.get(key)
            if hit is not None:
                self._parsed.move_to_end(key)
        if hit is None:
            try:
                hit = parse_script(text, self.root, self.allow_absolute)
            except FsurfError as err:
                hit = err.located(text)
            with self._parsed_lock:
                self._parsed[key] = hit
                while len(self._parsed) > PARSED_SCRIPTS:
                    self._parsed.popitem(last=False)
        if isinstance(hit, FsurfError):
            raise hit
        return hit

    def _run_job(self, job: Job, check: Callable[[float], None]) -> None:
        from fsurf.render import render_scene

        request, page = job.request, job.page
        began, cpu_began = time.perf_counter(), time.process_time()
        try:
            parsed = self.parsed(request.script)
            if page.info_sent != request.script:
                page.send_json({"type": "scene", "id": request.id, **parsed.info})
                page.info_sent = request.script
            scene = view_scene(parsed.scene, request, self.limits)
            if request.kind == "save" and request.format in MESH_TYPES:
                self._save_mesh(job, scene, check)
                return
            check(0.0)
            start = time.perf_counter()
            result = render_scene(scene, progress=check)
            render_s = time.perf_counter() - start
            if request.quality == "start":  # and as previews march it, so both are compiled before the page asks
                preview = view_scene(parsed.scene, dataclasses.replace(request, quality="preview"), self.limits)
                if preview.method != scene.method:
                    render_scene(preview, progress=check)
                self.packets.after_image(preview)
            if request.kind == "save":
                self._save_image(job, result)
                return
            if job.cancelled:  # during its last chunk
                raise Stale
            render_cpu_s = time.process_time() - cpu_began
            # the image's bytes and the send on the finisher's thread, while this one renders the next request
            self.finisher.put(functools.partial(self._send_image, job, scene, result, began, render_s, render_cpu_s))
        except Stale:
            page.send_json({"type": "cancelled", "id": request.id})
        except FsurfError as err:
            self._send_error(job, err)

    def _send_image(self, job: Job, scene: Scene, result, began: float, render_s: float, render_cpu_s: float) -> None:
        """A render as the page's image (on the finisher's thread): its bytes, the header of where its time went."""
        request, page = job.request, job.page
        try:
            if job.cancelled:  # while it waited for the finisher
                raise Stale
            encoding, encoding_cpu = time.perf_counter(), time.thread_time()
            encoding_name, payload = page_image(result.rgba, request.quality)
            encode_s, encode_cpu_s = time.perf_counter() - encoding, time.thread_time() - encoding_cpu
            page.keep_for_picking(request.id, result)
            stats = result.stats
            header = {  # times for the benchmark: where a frame's time went on the server
                "type": "image",
                "id": request.id,
                "quality": request.quality,
                "encoding": encoding_name,
                "width": scene.width,
                "height": scene.height,
                "wait_ms": round(1000 * (began - job.received), 1),  # queued behind another render
                "idle_ms": None if job.after_s is None else round(1000 * job.after_s, 1),  # the worker, before it
                "render_ms": round(1000 * render_s, 1),
                "march_ms": round(1000 * stats["march_s"], 1),
                "shade_ms": round(1000 * stats["shade_s"], 1),
                "encode_ms": round(1000 * encode_s, 1),
                "server_ms": round(1000 * (time.perf_counter() - job.received), 1),
                # the process's CPU (every thread) from taking the request to the render's end, and the bytes'; the
                # former includes what the finisher spent on the previous image meanwhile
                "cpu_ms": round(1000 * (render_cpu_s + encode_cpu_s), 1),
                "method": scene.method,  # a preview's may differ from the scene's (PREVIEW_METHOD)
                "solver": stats.get("solver", ""),
                "camera": orbit_of(scene.camera),
            }
            page.send_binary(header, payload)
            self.packets.after_image(scene)  # its next preview (or robust image) marches in packets
        except Stale:
            page.send_json({"type": "cancelled", "id": request.id})
        except FsurfError as err:
            self._send_error(job, err)
        except Exception:  # as the worker answers its own failures
            log.error("sending an image failed:\n%s", traceback.format_exc())
            page.send_json({"type": "error", "id": request.id, "message": "internal error (see the server log)"})

    @staticmethod
    def _send_error(job: Job, err: FsurfError) -> None:
        if err.text is None:
            err.located(job.request.script)
        message = {"type": "error", "id": job.request.id, "message": err.message, "text": str(err)}
        message.update(line=err.line, column=err.column)
        job.page.send_json(message)

    def _save_image(self, job: Job, result) -> None:
        fmt = job.request.format
        with tempfile.TemporaryDirectory(prefix="fsurf-view-") as folder:
            path = Path(folder) / f"{self.name}.{fmt}"
            result.save(path)  # as `fsurf render -o` writes it: metadata, and Z, N, P channels in an EXR
            data = path.read_bytes()
        header = {"type": "file", "id": job.request.id, "name": path.name, "mime": IMAGE_FORMATS[fmt]}
        job.page.send_binary(header, data)

    def _save_mesh(self, job: Job, scene: Scene, check) -> None:
        resolution = job.request.resolution
        if resolution is not None and not 2 <= resolution <= self.limits.max_mesh_resolution:
            limit = self.limits.max_mesh_resolution
            raise FsurfError(f"a mesh's resolution must be from 2 to {limit} in fsurf view, got {resolution}")
        options = {} if resolution is None else {"resolution": resolution}
        made = self.mesher(scene, progress=lambda done, total: check(done / max(total, 1)), **options)
        fmt = job.request.format
        with tempfile.TemporaryDirectory(prefix="fsurf-view-") as folder:
            path = Path(folder) / f"{self.name}{fmt}"
            made.save(path)
            data = path.read_bytes()
        job.page.send_binary({"type": "file", "id": job.request.id, "name": path.name, "mime": MESH_TYPES[fmt]}, data)


def vocabulary() -> dict:
    """The language's words, for the page's highlighter (fsurf/ui/static/highlight.js, as fsurf.ui.highlight)."""
    return {
        "functions": list(words.BUILTIN_FUNCTIONS),
        "fourier": words.FOURIER,
        "constants": list(words.CONSTANTS),
        "coordinates": list(words.COORDINATES),
        "keywords": list(words.KEYWORDS),
        "methods": list(words.METHODS),
        "settings": list(words.SETTINGS_KEYS),
        "orbit": list(words.ORBIT_KEYS),
        "animate": list(words.ANIMATE_WORDS),
        "sweeps": list(words.CAMERA_SWEEPS),
        "eases": list(words.EASES),
    }


@functools.lru_cache(maxsize=PARSED_SCRIPTS)
def _data_file_names(text: str) -> tuple[str, ...]:
    try:
        return tuple(name for name, _, _ in fourier_files(text))
    except FsurfError:
        return ()


def _file_stamps(text: str) -> tuple:
    """(path, modification time, size) of the data files a script names, so an edited file is read again."""
    stamps = []
    for name in _data_file_names(text):
        try:
            st = os.stat(os.path.expanduser(name))
            stamps.append((name, st.st_mtime_ns, st.st_size))
        except OSError:
            stamps.append((name, None, None))
    return tuple(stamps)


class _Nobody:
    """The page of the start-up render, which compiles the script's kernels while the browser opens."""

    def __init__(self, view: View):
        self.view = view
        self.info_sent = None

    def send_json(self, message: dict) -> None:
        pass

    def send_binary(self, header: dict, payload: bytes) -> None:
        pass

    def keep_for_picking(self, ident: int, result) -> None:
        pass


def _static_file(name: str) -> bytes:
    return (resources.files("fsurf.ui") / "static" / name).read_bytes()


def _response(status: int, body, content_type: str = "text/plain; charset=utf-8"):
    from http import HTTPStatus

    from websockets.datastructures import Headers
    from websockets.http11 import Response

    body = body.encode() if isinstance(body, str) else body
    headers = Headers(
        [
            ("Date", email.utils.formatdate(usegmt=True)),
            ("Connection", "close"),
            ("Content-Length", str(len(body))),
            ("Content-Type", content_type),
            ("Cache-Control", "no-store"),
            ("X-Content-Type-Options", "nosniff"),
            ("Referrer-Policy", "no-referrer"),
            ("Content-Security-Policy", CSP),
        ]
    )
    return Response(status, HTTPStatus(status).phrase, headers, body)


def _closed(err: Exception) -> bool:
    from websockets.exceptions import ConnectionClosed

    return isinstance(err, (ConnectionClosed, ConnectionError))


# --- running it -----------------------------------------------------------------------


@contextlib.contextmanager
def running(script: str | None = None, **options):
    """A View served from a background thread while the block runs (tests, the benchmark): yields the View."""
    view = View(script, **options)
    loop = asyncio.new_event_loop()
    started = threading.Event()
    failure: list[BaseException] = []
    stop = loop.create_future()

    def serve():
        asyncio.set_event_loop(loop)
        try:
            loop.run_until_complete(view.serve(ready=lambda _: started.set(), stop=stop))
        except BaseException as err:  # reported to the caller below
            failure.append(err)
            started.set()
        finally:
            loop.close()

    thread = threading.Thread(target=serve, name="fsurf-view-server", daemon=True)
    thread.start()
    started.wait()
    if failure:
        raise failure[0]
    try:
        yield view
    finally:
        loop.call_soon_threadsafe(lambda: stop.done() or stop.set_result(None))
        thread.join(timeout=30)


def run(
    script_path: str | None = None,
    *,
    port: int = 0,
    open_browser: bool = True,
    data_root: str | None = None,
    token: str | None = None,
    limits: Limits | None = None,
    out=None,
) -> int:
    """`fsurf view`: serve the page until Ctrl-C; prints its address and opens it where a desktop is there."""
    out = out or sys.stdout
    script, name = None, "scene"
    if script_path is not None:
        path = Path(script_path)
        try:
            script = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as err:
            reason = getattr(err, "strerror", None) or "not UTF-8 text"
            raise FsurfError(f"cannot read '{path}': {reason}") from None
        name = path.stem or "scene"
    if data_root is not None and not os.path.isdir(data_root):
        raise FsurfError(f"--data-root must be a folder, and '{data_root}' is not one")
    view = View(script, name=name, data_root=data_root, limits=limits, token=token, port=port)

    def ready(view: View) -> None:
        print(f"fsurf view: {view.url}", file=out, flush=True)
        print(f"(data files from {view.root}; Ctrl-C stops the server)", file=out, flush=True)
        if open_browser and _has_desktop():
            import webbrowser

            with contextlib.suppress(Exception):
                webbrowser.open(view.url)

    try:
        asyncio.run(view.serve(ready=ready))
    except OSError as err:
        raise FsurfError(f"cannot serve on {HOST}:{port}: {err.strerror or err}") from None
    except KeyboardInterrupt:  # how it is meant to stop
        print("fsurf view stopped", file=out)
    return 0


def _has_desktop() -> bool:
    """Whether opening a browser shows a window (not a text browser taking over this terminal)."""
    if sys.platform in ("darwin", "win32"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
