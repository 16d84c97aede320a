"""An `animate` statement → numbered frames, an animated preview and a contact sheet.

The frame plan is text: frame k is the script up to the animate statement
with the frame's values appended as statements (`a := 0.25`, `orbit
theta=90`, `fov 35`), written with `repr` so that they parse back to the
same doubles. So a frame is exactly a single render of its text, and only
text travels to the workers (`fsurf.app.batch` runs them: here, in local worker
processes or on a Dask cluster). Parameters are runtime arguments of the
compiled kernel, so no frame recompiles it.

Frames are written by this process, atomically (`fsurf.image.write`), each
with a key in its metadata: a hash of the frame's text, the bytes of the
data files it reads and the fsurf version. A frame whose file already holds
its key is not rendered again, so an interrupted run resumes; Ctrl-C stops
dispatch and leaves every finished frame whole.

Interpolation (grammar/fsurf.lark documents it): t = k/(N-1) so the first
frame shows the start and the last the end, except that a sweep of theta or
phi over whole turns is a loop, t = k/N, so its last frame does not repeat
the first. An ease maps t to s(t) before START + (END - START)·s. When the
camera is an eye rather than an orbit, theta and phi count from the eye's own
direction, and the orbit keeps its distance (`eye_angles`).
"""

from __future__ import annotations

import hashlib
import math
import os
import re
import shutil
import subprocess
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from fsurf import image
from fsurf.atomic import atomic_path, check_folder
from fsurf.camera import orbit_through
from fsurf.colour import srgb_encode
from fsurf.errors import FsurfError
from fsurf.lang.meaning import parse
from fsurf.lang.statements import Animate, Env, Sweep
from fsurf.lang.words import MAX_FRAMES, ORBIT_KEYS
from fsurf.scene import scene_from_text
from fsurf.version import __version__

LOOPING = ("theta", "phi")  # angles: a sweep over whole turns is a loop
KEY_ATTRIBUTE = "fsurf:frame_key"
PREVIEW_MAX = 320  # the animated preview's longest side, in pixels
THUMB_MAX = 128  # a contact-sheet thumbnail's longest side
SHEET_MAX_FRAMES = 100  # longer animations show this many frames, evenly spaced
SHEET_GAP = 4  # transparent pixels around each thumbnail
FRAME_NUMBER = re.compile(r"%(0?\d*)d|\{n\}")
DEFAULT_PATTERN = "frame_%04d.png"


# ---- the plan -------------------------------------------------------------------------


def ease(kind: str, t: float) -> float:
    """s(t) on [0, 1] for an ease: 'linear', 'in', 'out' or 'in-out' (cosine); exact at 0 and 1."""
    if t <= 0.0 or t >= 1.0:
        return 0.0 if t <= 0.0 else 1.0
    if kind == "linear":
        return t
    if kind == "in-out":
        return (1.0 - math.cos(math.pi * t)) / 2.0
    if kind == "in":
        return 1.0 - math.cos(math.pi * t / 2.0)
    if kind == "out":
        return math.sin(math.pi * t / 2.0)
    raise ValueError(f"unknown ease {kind!r}")


def is_loop(sweep: Sweep) -> bool:
    """Whether a sweep turns an angle by whole turns (0 to 360), so its last frame must not repeat its first."""
    turns = (sweep.end - sweep.start) / 360.0
    return sweep.name in LOOPING and turns != 0 and turns == round(turns)


def sweep_values(sweep: Sweep, frames: int) -> list[float]:
    """The sweep's value at frames 0 … frames-1."""
    steps = frames if is_loop(sweep) else frames - 1
    out = []
    for k in range(frames):
        s = ease(sweep.ease, k / steps) if steps > 0 else 0.0
        out.append(sweep.end if s == 1.0 else sweep.start + (sweep.end - sweep.start) * s)
    return out


def frame_statements(values: dict[str, float]) -> str:
    """A frame's values as statements of the language, each float written to parse back exactly."""
    lines = [f"{name} := {value!r}" for name, value in values.items() if name not in (*ORBIT_KEYS, "fov")]
    orbit = [f"{name}={values[name]!r}" for name in ORBIT_KEYS if name in values]
    if orbit:
        lines.append("orbit " + ", ".join(orbit))
    if "fov" in values:
        lines.append(f"fov {values['fov']!r}")
    return "\n".join(lines)


@dataclass(frozen=True)
class Frame:
    """Frame `index`: its values, the complete script that renders it, its resume key and file."""

    index: int
    values: dict[str, float]
    text: str
    key: str
    path: str


@dataclass(frozen=True)
class Plan:
    """Every frame of one animate statement; `base` is the script up to and including it."""

    animate: Animate
    base: str
    source: str
    frames: tuple[Frame, ...]
    pattern: str
    background: tuple[float, float, float] | None

    @property
    def fps(self) -> float:
        return self.animate.fps


def find_animations(text: str, source: str = "<script>") -> list[Animate]:
    """The script's animate statements, in order (parsing reports its errors with a caret)."""
    statements, _ = parse(text, Env(), source=source)
    return [s for s in statements if isinstance(s, Animate)]


def make_plan(
    text: str,
    pattern: str,
    *,
    animate: Animate | None = None,
    source: str = "<script>",
    frames: int | None = None,
) -> Plan:
    """The frames of `animate` (default: the script's one animate statement), to files named by `pattern`.

    `frames` overrides the statement's frame count.
    """
    if animate is None:
        found = find_animations(text, source)
        if not found:
            raise FsurfError(
                f"{source} has no animate statement: add one such as animate theta from 0 to 360, frames 120"
            )
        if len(found) > 1:
            raise FsurfError(
                f"{source} has {len(found)} animate statements (lines {', '.join(str(a.line) for a in found)}); "
                "fsurf animate renders one (fsurf run renders each)"
            )
        animate = found[0]
    if frames is not None:
        if not 1 <= frames <= MAX_FRAMES:
            raise FsurfError(f"--frames takes a whole number from 1 to {MAX_FRAMES}, got {frames}")
        animate = replace(animate, frames=int(frames))
    pattern = output_pattern(pattern)
    base = text[: animate.end]
    scene = scene_from_text(base, source=source)
    if scene.equation is None:
        raise FsurfError(
            "there is no equation to animate yet: the equation must come before the animate statement",
            text=text,
            line=animate.line,
            column=animate.column,
            source=source,
        )
    data = _data_hashes(scene)
    start = eye_angles(scene)  # an eye camera's sweeps of theta and phi turn it from where it stands
    columns = {s.name: [start.get(s.name, 0.0) + v for v in sweep_values(s, animate.frames)] for s in animate.sweeps}
    out = []
    for k in range(animate.frames):
        values = {name: column[k] for name, column in columns.items()}
        frame_text = base + "\n" + frame_statements(values) + "\n"
        key = hashlib.sha256(f"{__version__}\n{data}\n{frame_text}".encode()).hexdigest()[:32]
        out.append(Frame(k, values, frame_text, key, frame_path(pattern, k)))
    return Plan(animate, base, source, tuple(out), pattern, scene.background)


def eye_angles(scene) -> dict[str, float]:
    """{"theta": θ, "phi": φ} of the orbit through the scene's eye, when its camera is an eye (not an orbit).

    A sweep of theta or phi then counts from the eye's own direction (theta 0
    is the view from the eye), and the orbit keeps the eye's distance, so a
    turntable starts from the picture the script shows. An orbit camera's
    sweeps set its angles as written.
    """
    camera = scene.camera
    if hasattr(camera, "theta"):
        return {}
    orbit = orbit_through(camera.eye, camera.look_at, camera.fov)
    return {"theta": orbit.theta, "phi": orbit.phi}


def _data_hashes(scene) -> str:
    """The data files the scene's equation reads (its fourier() terms), each with its content's hash."""
    out = []
    for _, file in scene.data_files():
        try:
            with open(file, "rb") as fh:
                out.append(f"{file}\0{hashlib.file_digest(fh, 'sha256').hexdigest()}\n")
        except OSError as err:
            raise FsurfError(f"cannot read '{file}': {err.strerror}") from None
    return "".join(out)


def output_pattern(pattern: str) -> str:
    """A frame file pattern: `%04d` or `{n}` marks the number; a folder gets frame_%04d.png inside it."""
    pattern = os.fspath(pattern)
    if pattern.endswith(("/", os.sep)) or os.path.isdir(pattern):
        pattern = os.path.join(pattern, DEFAULT_PATTERN)
    marks = FRAME_NUMBER.findall(pattern)
    if len(marks) != 1:
        what = "no frame number" if not marks else "more than one frame number"
        raise FsurfError(f"the frame files' name '{pattern}' has {what}: write it like out/frame_%04d.png")
    image.format_of(FRAME_NUMBER.sub("0", pattern))  # the check `write` makes, before any render
    return pattern


def default_pattern(source: str) -> str:
    """Where `fsurf run` and the REPL put frames: scene.fsurf → scene_frames/frame_%04d.png."""
    stem = Path(source).stem if not source.startswith("<") else "animation"
    return os.path.join(f"{stem}_frames", DEFAULT_PATTERN)


def frame_path(pattern: str, k: int) -> str:
    return FRAME_NUMBER.sub(lambda m: str(k) if m[0] == "{n}" else f"%{m[1]}d" % k, pattern)


def preview_path(pattern: str, ext: str) -> str:
    """Beside the frames: out/frame_%04d.png → out/frame.gif (ext '.gif') or out/frame_sheet.png ('_sheet.png')."""
    folder, name = os.path.split(pattern)
    stem = FRAME_NUMBER.split(name)[0].rstrip("_-. ") or "animation"
    return os.path.join(folder, stem + ext)


# ---- running it ----------------------------------------------------------------------


@dataclass
class Outcome:
    """What a run did: frames rendered and skipped (up to date), where the previews went, the stats."""

    plan: Plan
    rendered: list[int]
    skipped: list[int]
    preview: str | None = None
    sheet: str | None = None
    stats: list[dict] | None = None

    def summary(self) -> str:
        n = len(self.plan.frames)
        parts = [f"{len(self.rendered)} of {n} frames rendered to {self.plan.pattern}"]
        if self.skipped:
            parts.append(f"{len(self.skipped)} up to date, skipped")
        text = "; ".join(parts)
        for what, path in (("preview", self.preview), ("contact sheet", self.sheet)):
            if path:
                text += f"\n{what}: {path}"
        return text


def existing_key(path: str) -> str | None:
    """The resume key stored in a frame file's metadata, read from its header only (no pixels decoded)."""
    return image.header_attribute(path, KEY_ATTRIBUTE)  # an unreadable frame is simply rendered again


def run(
    plan: Plan,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    force: bool = False,
    preview: str | None = "auto",
    sheet: str | None = "auto",
    progress: Callable[[int, int], None] | None = None,
) -> Outcome:
    """Render the plan's missing frames (all with `force`), then write the preview and the contact sheet.

    `preview` and `sheet` are paths, "auto" (beside the frames) or None.
    """
    from fsurf.app import batch

    preview = preview_path(plan.pattern, ".gif") if preview == "auto" else preview
    sheet = preview_path(plan.pattern, "_sheet.png") if sheet == "auto" else sheet
    if preview is not None and os.path.splitext(preview)[1].lower() not in (".gif", ".mp4"):
        raise FsurfError(f"the preview '{preview}' must be a .gif (or an .mp4, with ffmpeg on the PATH)")
    if preview is not None and preview.lower().endswith(".mp4") and shutil.which("ffmpeg") is None:
        raise FsurfError(f"writing '{preview}' needs ffmpeg on the PATH; write a .gif preview instead")
    if sheet is not None:
        image.format_of(sheet)
    folder = os.path.dirname(plan.frames[0].path)
    if folder:
        try:
            os.makedirs(folder, exist_ok=True)
        except OSError as err:
            raise FsurfError(f"cannot make the folder '{folder}': {err.strerror}") from None
    for path in (preview, sheet):  # refuse now, not after every frame has rendered
        if path is not None:
            check_folder(path)
    todo = [f for f in plan.frames if force or existing_key(f.path) != f.key]
    skipped = sorted(set(range(len(plan.frames))) - {f.index for f in todo})
    outcome = Outcome(plan, [], skipped, stats=[])
    exr = [f.path.lower().endswith(".exr") for f in todo]
    tasks = [batch.Task(f.text, source=plan.source, aovs=aov, key=f.index) for f, aov in zip(todo, exr, strict=True)]
    shown = _Previews(plan) if (preview or sheet) else None
    for task, result in batch.run(tasks, workers=workers, scheduler=scheduler, progress=progress):
        frame = plan.frames[task.key]
        metadata = {
            **result.metadata,
            KEY_ATTRIBUTE: frame.key,
            "fsurf:frame": str(frame.index),
            "fsurf:frame_values": frame_statements(frame.values).replace("\n", "; "),
        }
        image.write(
            frame.path,
            result.rgba,
            depth=result.depth,
            normal=result.normal,
            position=result.position,
            evals=result.evals,
            proof=result.proof,
            metadata=metadata,
        )
        outcome.rendered.append(frame.index)
        outcome.stats.append(result.stats)
        if shown is not None:
            shown.add(frame.index, result.rgba)
    outcome.rendered.sort()
    if shown is not None:
        for k in skipped:
            pixels = image.read(plan.frames[k].path)
            shown.add(k, _rgba_of(pixels))
        if preview:
            shown.write_preview(preview)
            outcome.preview = preview
        if sheet:
            shown.write_sheet(sheet)
            outcome.sheet = sheet
    return outcome


def _rgba_of(data) -> np.ndarray:
    index = [data.channels.index(c) for c in "RGBA" if c in data.channels]
    rgba = data.pixels[..., index]
    if rgba.shape[2] == 3:
        rgba = np.concatenate([rgba, np.ones_like(rgba[..., :1])], axis=2)
    return rgba


# ---- previews -------------------------------------------------------------------------


def _resize(rgba: np.ndarray, longest: int) -> np.ndarray:
    """`rgba` scaled down (never up) so its longest side is at most `longest`, by a box filter."""
    h, w = rgba.shape[:2]
    scale = min(1.0, longest / max(h, w))
    if scale == 1.0:
        return rgba
    out = image.resize(np.asarray(rgba, dtype=np.float32), max(1, round(h * scale)), max(1, round(w * scale)))
    return out.astype(np.float32)


def thumbnail_size(width: int, height: int) -> tuple[int, int]:
    """A contact-sheet thumbnail's size for frames of width × height."""
    scale = min(1.0, THUMB_MAX / max(width, height))
    return (max(1, round(width * scale)), max(1, round(height * scale))) if scale < 1 else (width, height)


def sheet_layout(frames: int) -> tuple[list[int], int, int]:
    """Which frames a contact sheet shows (at most SHEET_MAX_FRAMES, evenly spaced), and its columns and rows."""
    shown = frames if frames <= SHEET_MAX_FRAMES else SHEET_MAX_FRAMES
    indices = sorted({round(i * (frames - 1) / max(shown - 1, 1)) for i in range(shown)})
    columns = math.ceil(math.sqrt(len(indices)))
    return indices, columns, math.ceil(len(indices) / columns)


class _Previews:
    """Small copies of the frames, collected as they finish, for the animated preview and the contact sheet."""

    def __init__(self, plan: Plan):
        self.plan = plan
        self.small: dict[int, np.ndarray] = {}  # preview-size sRGB bytes, composited
        self.thumbs: dict[int, np.ndarray] = {}  # linear premultiplied RGBA
        self.sheet_frames = set(sheet_layout(len(plan.frames))[0])

    def add(self, k: int, rgba: np.ndarray) -> None:
        rgba = np.nan_to_num(np.asarray(rgba, dtype=np.float32))
        small = _resize(rgba, PREVIEW_MAX)
        background = np.asarray(self.plan.background or (1.0, 1.0, 1.0), dtype=np.float32)
        colour = small[..., :3] + (1.0 - np.clip(small[..., 3:4], 0.0, 1.0)) * background
        self.small[k] = np.floor(srgb_encode(np.clip(colour, 0.0, 1.0)) * 255 + 0.5).astype(np.uint8)
        if k in self.sheet_frames:
            tw, th = thumbnail_size(rgba.shape[1], rgba.shape[0])
            self.thumbs[k] = _resize(rgba, max(tw, th))

    def write_preview(self, path: str) -> None:
        frames = [self.small[k] for k in sorted(self.small)]
        if path.lower().endswith(".mp4"):
            _write_mp4(path, frames, self.plan.fps)
        else:
            image.write_gif(path, frames, self.plan.fps)

    def write_sheet(self, path: str) -> None:
        indices, columns, rows = sheet_layout(len(self.plan.frames))
        th, tw = self.thumbs[indices[0]].shape[:2]
        sheet = np.zeros((rows * th + (rows + 1) * SHEET_GAP, columns * tw + (columns + 1) * SHEET_GAP, 4), np.float32)
        for i, k in enumerate(indices):
            r, c = divmod(i, columns)
            y, x = SHEET_GAP + r * (th + SHEET_GAP), SHEET_GAP + c * (tw + SHEET_GAP)
            sheet[y : y + th, x : x + tw] = self.thumbs[k]
        image.write(path, sheet, metadata={"Software": f"fsurf {__version__}", "fsurf:frames": str(len(indices))})


def _write_mp4(path: str, frames: list[np.ndarray], fps: float) -> None:
    """An H.264 MP4 through ffmpeg, fed raw RGB frames on its standard input."""
    h, w = frames[0].shape[:2]
    command = [
        "ffmpeg", "-loglevel", "error", "-y", "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{w}x{h}",
        "-r", f"{fps:g}", "-i", "-", "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2", "-pix_fmt", "yuv420p",
    ]  # fmt: skip
    with atomic_path(path, sync=False) as tmp:
        done = subprocess.run(
            [*command, "-f", "mp4", tmp], input=b"".join(f.tobytes() for f in frames), capture_output=True
        )
        if done.returncode != 0:
            detail = done.stderr.decode(errors="replace").strip().splitlines()[-1:] or ["ffmpeg failed"]
            raise FsurfError(f"cannot write '{path}': {detail[0]}")
