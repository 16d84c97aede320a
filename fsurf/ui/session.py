"""One input at a time → statements run, commands done, renders drawn: the REPL's state, without prompt_toolkit.

`Session` executes one input — statements of the script language or a
`:command` — keeps the definitions, the scene and the last render, and
prints to a `Screen` (fsurf.ui.terminal); it knows nothing of
prompt_toolkit, so tests drive it directly.

An input either happens whole or not at all: the parser never changes the
Env it is given and a Scene is immutable, so a statement that fails (or a
render that fails) leaves everything as it was. Ctrl-C during a render
stops it between ray chunks and undoes the input that started it (a
`size 2048x2048` that takes too long stays out), and says so. Renders run
in the foreground, so KeyboardInterrupt arrives where it should; progress
comes from `render_scene`'s callback. Parameters are runtime arguments of
the compiled kernel, so `a := 0.2`, a new camera or a new size re-renders
without compiling anything.
"""

from __future__ import annotations

import contextlib
import dataclasses
import difflib
import os
import re
import shlex
import time

import numpy as np

from fsurf.app.script import play
from fsurf.errors import FsurfError
from fsurf.lang.meaning import parse
from fsurf.lang.statements import Animate, Definition, Env, Equation, Setting
from fsurf.lang.words import METHODS
from fsurf.scene import Scene
from fsurf.ui.terminal import IMAGE_MODES, Screen, detect_images

PREVIEW_DIVISOR = 4  # the quick preview is 1/4 of the size each way
PREVIEW_MIN_PIXELS = 160 * 160  # smaller renders are quick enough to skip the preview
EXAMPLE = "sin(x) sin(y) sin(z) = -0.1"
SMALL_SHARE = 0.02  # a render whose hits cover less of the image than this suggests :fit


@dataclasses.dataclass(frozen=True)
class Command:
    """A REPL command: `:name ARGS`."""

    name: str
    args: str
    help: str
    method: str


COMMANDS = (
    Command("help", "", "this list", "_help"),
    Command("save", "FILE", "write the current image (.png, .exr with depth and normals, .tif, .jpg)", "_save"),
    Command(
        "mesh", "FILE [N]", "write the surface's triangles (.stl .ply .obj .glb .off; N cells a side)", "_mesh_command"
    ),
    Command("output", "FILE|off", "also write every render to FILE; {n} in the name numbers them", "_output"),
    Command("load", "FILE", "run the statements of a .fsurf script here", "_load"),
    Command("show", "", "the session as statements: definitions, equation, scene", "_show"),
    Command("code", "", "the generated kernel source for the current equation", "_code"),
    Command("stats", "", "evaluations per ray and timings of the last render", "_stats"),
    Command("fit", "", "place the camera so the surface inside the bounds fills the image", "_fit"),
    Command("ray", "X Y", "F along pixel (X, Y)'s ray: the marcher's samples, its bracket and the root", "_ray"),
    Command("preview", "on|off", "draw a quick 1/4-size preview before each full render", "_preview"),
    Command("image", "MODE", "how images are drawn: " + ", ".join(IMAGE_MODES[:-1]) + " or off", "_image"),
    Command("reset", "", "forget every definition and setting (history stays)", "_reset"),
    Command("quit", "", "leave (also :q, :exit, Ctrl-D)", "_quit"),
)
_ALIASES = {"q": "quit", "exit": "quit", "h": "help", "?": "help"}
_BY_NAME = {c.name: c for c in COMMANDS}


class Session:
    """One user's REPL state and how to execute an input; independent of prompt_toolkit.

    `env` holds the definitions, `scene` the surface and settings, `last` the
    last full Render, `output` a path every render is also written to.
    `execute(text)` runs one input and prints to `screen`; it returns False
    when the input asks to quit. `last_error` is the last error shown.
    """

    def __init__(self, screen: Screen | None = None, *, output: str | None = None, preview: bool = True):
        self.screen = screen or Screen()
        self.output = output
        self.preview = preview
        self.env = Env()
        self.scene = Scene()
        self.definitions: dict[str, str] = {}  # name → its statement as typed, for :show
        self.script: list[str] = []  # every input that took effect, in order: what an animation's frames replay
        self.last = None  # the last full Render
        self.last_s: float | None = None  # wall time of the last render, preview included
        self.last_error: FsurfError | None = None
        self._outputs = 0

    # executing

    def execute(self, text: str, source: str = "<input>") -> bool:
        """Run one input (statements or a :command); False means the user asked to quit."""
        stripped = text.strip()
        self.last_error = None
        if not stripped:
            return True
        try:
            if stripped.startswith(":"):
                return self._command(stripped)
            word = stripped.lower()
            if word in ("quit", "exit") and word not in self.env.names():
                return False
            if word in ("help", "?") and word not in self.env.names():
                self._help("")
                return True
            self._run(text, source)
        except FsurfError as err:
            self.screen.end_progress()
            self.last_error = err
            self.screen.error(err)
        except KeyboardInterrupt:
            self.screen.end_progress()
            self.screen.write("\x1b[0m" if self.screen.colour else "")
            typed = " ".join(stripped.split())
            typed = typed if len(typed) <= 40 else typed[:39] + "…"
            self.screen.line(
                f"interrupted: '{typed}' is not applied; everything stays as it was (↑ brings it back)", "dim"
            )
        except Exception as err:  # a bug, not a user error: one line, the traceback only on request
            self.screen.end_progress()
            if os.environ.get("FSURF_DEBUG"):
                import traceback

                traceback.print_exc(file=self.screen.out)
            detail = f"{type(err).__name__}: {err}".splitlines()[0][:200]
            self.last_error = FsurfError(f"internal error ({detail}); FSURF_DEBUG=1 shows the traceback")
            self.screen.error(self.last_error)
        return True

    def _run(self, text: str, source: str) -> None:
        statements, env = parse(text, self.env, source=source)
        scene = dataclasses.replace(self.scene, env=env)
        definitions = dict(self.definitions)
        last, rendered = self.last, None
        animated = any(isinstance(s, Animate) for s in statements)

        def save(statement, scene):
            nonlocal last
            last = self._current(scene, last)
            self._write(last, statement.path)

        def animation(statement, scene):
            self._animate(text, statement, source)

        def mesh(statement, scene):
            self._mesh(scene, statement.path, statement.resolution)

        steps = play(statements, scene, text=text, source=source, save=save, animation=animation, mesh=mesh)
        try:
            for (statement, after), typed in zip(steps, _statement_texts(text, statements), strict=True):
                scene = after
                if isinstance(statement, Definition):
                    definitions.pop(statement.name, None)
                    definitions[statement.name] = typed
            _check_parameters(scene, statements, text, source)
            asked = any(isinstance(s, (Equation, Setting)) for s in statements)
            if animated:  # the frames are its pictures
                pass
            elif scene.equation is not None and _same_picture(last, scene):
                if asked:  # nothing changed, but the user asked to see it
                    self._redraw(last)
            elif scene.equation is not None:
                try:
                    last = rendered = self._render(scene)
                except FsurfError as err:
                    if err.line is None and len(statements) == 1:  # it can only be this statement's doing
                        err.line, err.column = statements[0].line, statements[0].column
                        err.located(text, source)
                    raise
        except KeyboardInterrupt:
            raise  # nothing is committed: the input did not happen (files it saved before stay)
        self._commit(env, scene, definitions, last)
        self.script.append(text)
        if rendered is not None:
            self._auto_save(rendered)  # after the commit: a file that cannot be written loses nothing

    def _commit(self, env, scene, definitions, last) -> None:
        self.env, self.scene, self.definitions, self.last = env, scene, definitions, last

    def _current(self, scene: Scene, last):
        """A render of `scene`: the last one if it shows the same picture, else a new one (not drawn)."""
        if _same_picture(last, scene):
            return last
        return self._render(scene, show=False)

    def _render(self, scene: Scene, *, show: bool = True):
        """Render (a quick preview first on a live screen), draw it, print one status line."""
        from fsurf.render import kernels_compiled, render_scene

        screen = self.screen
        start = time.perf_counter()
        compiled = kernels_compiled()
        w, h = scene.width, scene.height
        placed, compile_s = None, 0.0
        drawing = show and screen.images != "off"
        if drawing and self.preview and screen.live and w * h >= PREVIEW_MIN_PIXELS:
            small = dataclasses.replace(
                scene, width=max(1, round(w / PREVIEW_DIVISOR)), height=max(1, round(h / PREVIEW_DIVISOR)), aa=1
            )
            quick = render_scene(small, progress=screen.progress(f"preview {small.width}x{small.height}"))
            screen.end_progress()
            placed = screen.show(quick.rgba, size=(w, h))
            compile_s = quick.stats["compile_s"]
        result = render_scene(scene, progress=screen.progress(f"rendering {w}x{h}"))
        screen.end_progress()
        compile_s += result.stats["compile_s"]
        if drawing:
            screen.show(result.rgba, size=(w, h), replace=placed)
        self.last_s = time.perf_counter() - start
        if screen.live:  # an interactive session: its next image of this equation marches in packets
            _packets_for_next_image(scene)
        if show:
            screen.line(self._summary(result, compile_s if kernels_compiled() > compiled else None), "dim")
        return result

    def _animate(self, text: str, statement: Animate, source: str) -> None:
        """Render an animate statement's frames (in this process), then show the contact sheet."""
        from fsurf import image
        from fsurf.app import animate

        prefix = "".join(t + "\n" for t in self.script)
        statement = dataclasses.replace(statement, end=len(prefix) + statement.end)
        pattern = self.output if self.output and animate.FRAME_NUMBER.search(self.output) else None
        pattern = pattern or animate.default_pattern(source if source != "<input>" else "<repl>")
        plan = animate.make_plan(prefix + text, pattern, animate=statement, source=source)
        bar = self.screen.progress(f"{len(plan.frames)} frames")
        start = time.perf_counter()
        outcome = animate.run(
            plan, workers=1, preview="auto", sheet="auto", progress=bar and (lambda done, total: bar(done / total))
        )
        self.screen.end_progress()
        if self.screen.images != "off":
            shown = outcome.sheet or plan.frames[-1].path
            self.screen.show(image.read(shown).pixels[..., :4])
        for line in outcome.summary().splitlines():
            self.screen.line(line, "ok")
        self.screen.line(f"{time.perf_counter() - start:.2f} s", "dim")

    def _redraw(self, result) -> None:
        if self.screen.images != "off":
            self.screen.show(result.rgba)
        self.screen.line(f"{result.scene.width}x{result.scene.height}, unchanged since the last render", "dim")

    def _summary(self, result, compile_s: float | None) -> str:
        """One line: size, wall time, what compiling cost (if anything was compiled), work per ray."""
        s = result.stats
        parts = [f"{result.scene.width}x{result.scene.height} in {self.last_s:.2f} s"]
        if compile_s is not None:
            parts.append(f"kernel compiled in {compile_s:.2f} s")
        parts.append(f"{s['evals_per_box_ray_mean']:.1f} evaluations per ray")
        parts.append(f"{100 * s['hit_fraction']:.0f}% hit")
        text = " · ".join(parts)
        if s["hit_fraction"] == 0:
            text += " — nothing hit: is the surface inside the bounds, and in view? (:fit frames it)"
        elif s["hit_fraction"] < SMALL_SHARE:
            text += f" — the surface covers under {100 * SMALL_SHARE:.0f}% of the image: :fit frames it"
        if result.scene.view == "evals":
            from fsurf.shade import heat_legend

            text += f"\nevals view, point evaluations per pixel: {heat_legend(s['evals_per_ray_max'])}"
        return text

    def _write(self, result, path: str) -> None:
        result.save(path)
        self.screen.line(f"wrote {path}", "ok")

    def _auto_save(self, result) -> None:
        if not self.output:
            return
        self._outputs += 1
        path = self.output.replace("{n}", str(self._outputs)) if "{n}" in self.output else self.output
        self._write(result, path)

    # commands

    def _command(self, text: str) -> bool:
        match = re.match(r":\s*(\S*)\s*(.*)", text, re.S)
        name, args = match[1], match[2].strip()
        name = _ALIASES.get(name, name)
        if name not in _BY_NAME:
            close = difflib.get_close_matches(name, list(_BY_NAME), n=1)
            hint = f" — did you mean ':{close[0]}'?" if close else " (:help lists them)"
            raise FsurfError(f"unknown command ':{name}'{hint}", text=text, line=1, column=text.index(":") + 1)
        result = getattr(self, _BY_NAME[name].method)(args)
        return result is not False

    def _help(self, args: str):
        p = self.screen
        p.line("Type statements of the fsurf language; an equation renders at once:", "head")
        for example, what in (
            (EXAMPLE, "an equation: the surface lhs − rhs = 0"),
            ("a := 0.3", "a parameter (changing it re-renders, never recompiles)"),
            ("g(u, v) := u^2 + v^2", "a function; r := sqrt(x^2 + y^2) names an expression"),
            ("size 512x512   bounds -5:5", "also: eye 12, 9, 15  look_at  up  fov 40"),
            ("orbit theta=30, phi=-20", "the paper's orbit camera; distance=20"),
            ("method robust   aa 2", f"marcher ({' | '.join(METHODS)}), supersampling"),
            ("view fit   view evals", "frame the surface; show evaluations per pixel (view shaded: back)"),
            ('front gold   save "out.png"', "colours: front back background; save renders and writes"),
            ("animate a from 0 to 1, frames 24", "frames (to -o FILE_%04d.png or animation_frames/); also theta"),
        ):
            p.line(f"  {example:<30} {p.styled(what, 'dim')}")
        p.line("Commands:", "head")
        for c in COMMANDS:
            p.line(f"  :{c.name + (' ' + c.args if c.args else ''):<29} {p.styled(c.help, 'dim')}")
        p.line("Keys:", "head")
        p.line(
            "  Tab completes · → takes the grey suggestion · Enter runs (or continues a line with an open '('"
            " or a trailing '\\') · Alt-Enter runs anyway · Ctrl-C stops a render or clears the line · Ctrl-D leaves",
            "dim",
        )

    def _save(self, args: str):
        path = _one_path(args, "a file name, e.g. :save out.png")
        if self.scene.equation is None:
            raise FsurfError("there is nothing to save yet: type an equation first")
        self.last = self._current(self.scene, self.last)
        self._write(self.last, path)

    def _mesh_command(self, args: str):
        parts = args.split()
        resolution = None
        if len(parts) == 2 and parts[1].isdigit():
            args, resolution = parts[0], int(parts[1])
        path = _one_path(args, "a file name, e.g. :mesh out.stl or :mesh out.ply 256")
        self._mesh(self.scene, path, resolution)

    def _mesh(self, scene: Scene, path: str, resolution: int | None) -> None:
        """Mesh `scene` (fsurf.app.mesh) and write it to `path`, saying what was written."""
        from fsurf.app.script import write_mesh

        if scene.equation is None:
            raise FsurfError("there is nothing to mesh yet: type an equation first")
        made = write_mesh(path, scene, resolution)
        self.screen.line(f"wrote {path}: {made.stats['triangles']:,} triangles in {made.stats['total_s']:.2f} s", "ok")

    def _output(self, args: str):
        if args.lower() in ("off", "none"):
            self.output = None
        elif args:
            path = _one_path(args, "a file name, e.g. :output out.png")
            from fsurf.image import format_of  # the check `write` makes, before any render

            format_of(path)
            self.output, self._outputs = path, 0
        self.screen.line(f"every render is also written to {self.output}" if self.output else "output off")

    def _load(self, args: str):
        from fsurf.lang.scripts import read_script

        path = _one_path(args, "a script, e.g. :load scene.fsurf")
        self._run(read_script(path), source=path)

    def _show(self, args: str):
        for typed in self.definitions.values():
            self.screen.line(typed)
        self.screen.line(self.scene.describe())
        colours = {"front": self.scene.front, "back": self.scene.back, "background": self.scene.background}
        defaults = Scene()
        for name, value in colours.items():
            if value is not None and value != getattr(defaults, name):
                self.screen.line(f"{name} " + ", ".join(f"{v:.4g}" for v in value))
        if self.output:
            self.screen.line(f"# every render is also written to {self.output}", "dim")

    def _code(self, args: str):
        if self.scene.equation is None:
            raise FsurfError("there is no equation yet, so no kernel")
        if self.last is not None and self.last.scene.equation == self.scene.equation:
            self.screen.line(self.last.kernel.source.rstrip())
            return
        from fsurf.render import kernel_source

        self.screen.line(kernel_source(self.scene).rstrip())

    def _stats(self, args: str):
        from fsurf.render import kernels_compiled

        if self.last is None:
            raise FsurfError("nothing has been rendered yet")
        s = self.last.stats
        for key, value in s.items():
            shown = f"{value:.4g}" if isinstance(value, float) else str(value)
            self.screen.line(f"  {key:<24} {shown}")
        self.screen.line(f"  {'kernels compiled':<24} {kernels_compiled()} in this process")

    def _fit(self, args: str):
        """Frame the surface once: the camera moves (along its own direction) and stays there for what follows."""
        if args:
            raise FsurfError(f":fit takes nothing after it, not '{args}'")
        if self.scene.equation is None:
            raise FsurfError("there is no surface to frame yet: type an equation first")
        from fsurf.render import fitted_camera

        scene = self.scene
        camera = fitted_camera(dataclasses.replace(scene, fit=True))
        placed = dataclasses.replace(scene, camera=camera, fit=False, auto=scene.auto - {"eye", "look_at", "distance"})
        last = self._render(placed)
        self._commit(self.env, placed, self.definitions, last)
        self.script.append(placed.camera.describe())

    def _ray(self, args: str):
        parts = args.replace(",", " ").split()
        if len(parts) != 2 or not all(p.lstrip("-").isdigit() for p in parts):
            raise FsurfError(f"write :ray X Y, a pixel's column and row (0, 0 is the top left), not ':ray {args}'")
        if self.last is None:
            raise FsurfError("nothing has been rendered yet: :ray looks at a pixel of the last render")
        from fsurf.march import replay
        from fsurf.render import trace_ray
        from fsurf.ui import rayplot

        x, y = int(parts[0]), int(parts[1])
        trace = trace_ray(self.last, x, y)
        method = self.last.stats.get("solver", "")
        replayed_for = None
        if method.startswith("polynomial"):  # the solver answered, whichever method was asked for
            replayed_for = f"the {method} solver"
        elif self.last.scene.method not in replay.REPLAYED:
            replayed_for = f"{self.last.scene.method} marching"
        if trace.t0 <= trace.t1:
            o, d = self.last.origins[y, x], self.last.directions[y, x]
            params = self.last.kernel.parameter_array(self.last.scene.env.parameters)
            ts, fs = replay.curve(self.last.kernel.surface, params, o, d, trace.t0, trace.t1)
            if self.screen.images != "off":
                self.screen.show(rayplot.plot(trace, ts, fs))
            top = rayplot.scale(fs, trace)
        else:
            top = 1.0
        for line in rayplot.describe(trace, x, y, replayed_for, top):
            self.screen.line(line)
        if replayed_for and trace.hit is not None and np.isfinite(self.last.depth[y, x]):
            self.screen.line(f"  the render's hit: t = {self.last.depth[y, x]:.12g}", "dim")

    def _preview(self, args: str):
        if args.lower() not in ("on", "off", ""):
            raise FsurfError(f"write :preview on or :preview off, not '{args}'")
        if args:
            self.preview = args.lower() == "on"
        self.screen.line(f"preview {'on' if self.preview else 'off'}")

    def _image(self, args: str):
        mode = args.lower()
        if mode and mode not in IMAGE_MODES:
            raise FsurfError(f"images are drawn as one of {', '.join(IMAGE_MODES)}, not '{args}'")
        if mode:
            self.screen.images = detect_images({**os.environ, "FSURF_IMAGES": "auto"}) if mode == "auto" else mode
        self.screen.line(f"images: {self.screen.images}")

    def _reset(self, args: str):
        self._commit(Env(), Scene(), {}, None)
        self.script = []
        self.last_s = None
        self.screen.line("definitions and settings reset")

    def _quit(self, args: str):
        return False

    # what the toolbar shows

    def status(self) -> list[tuple[str, str]]:
        """(label, value) pairs describing the scene, for the bottom toolbar."""
        s = self.scene
        items = [("size", f"{s.width}x{s.height}"), ("bounds", _bounds_text(s.bounds)), ("camera", _camera_text(s))]
        if s.method != METHODS[0]:  # the default goes unsaid
            items.append(("method", s.method))
        if s.aa > 1:
            items.append(("aa", str(s.aa)))
        if s.equation is not None:
            used = sorted(_parameters_of(s))
            values = [f"{n}={s.env.parameters[n]:g}" for n in used if n in s.env.parameters]
            if values:
                items.append(("params", " ".join(values[:4]) + (" …" if len(values) > 4 else "")))
        items.append(("last", "—" if self.last_s is None else f"{self.last_s:.2f} s"))
        if self.output:
            items.append(("output", self.output))
        return items


def _statement_texts(text: str, statements) -> list[str]:
    """Each statement as typed: from its start to the next one's, less separators and comments."""
    starts = [0]
    for line in text.splitlines(keepends=True):
        starts.append(starts[-1] + len(line))
    offsets = [starts[s.line - 1] + s.column - 1 for s in statements] + [len(text)]
    out = []
    for begin, end in zip(offsets, offsets[1:], strict=False):
        piece = strip_comments(text[begin:end])
        out.append(re.sub(r"[\s;\\]+$", "", piece))
    return out


def strip_comments(text: str) -> str:
    """`text` without its # comments (a # inside quotes is kept)."""
    return re.sub(r"(\"[^\"\n]*\"|'[^'\n]*')|#[^\n]*", lambda m: m[1] or "", text)


def _check_parameters(scene: Scene, statements, text: str, source: str) -> None:
    """Refuse to turn a parameter of the equation on screen into an expression or a function."""
    if scene.equation is None:
        return
    for statement in statements:
        if isinstance(statement, Definition) and statement.kind != "parameter":
            if statement.name in _parameters_of(scene) and statement.name not in scene.env.parameters:
                raise FsurfError(
                    f"'{statement.name}' is a parameter of the current equation, so it must stay a number"
                    " (type a new equation first)",
                    text=text,
                    line=statement.line,
                    column=statement.column,
                    source=source,
                )


def _parameters_of(scene: Scene) -> set[str]:
    return set(scene.equation.parameters)


def _same_picture(last, scene: Scene) -> bool:
    """Whether `last` rendered exactly what `scene` would (unused definitions aside)."""
    return last is not None and _picture_key(last.scene) == _picture_key(scene)


def _picture_key(scene: Scene) -> Scene:
    if scene.equation is None:
        return scene
    used = _parameters_of(scene)
    return dataclasses.replace(scene, env=Env({k: v for k, v in scene.env.parameters.items() if k in used}))


def _one_path(args: str, usage: str) -> str:
    try:
        parts = shlex.split(args)
    except ValueError:
        parts = []
    if len(parts) != 1:
        raise FsurfError(f"this takes one file name: {usage}" if parts else f"say which file: {usage}")
    return parts[0]


def _bounds_text(bounds) -> str:
    if bounds is None:
        return "none"
    ranges = [f"{lo:g}:{hi:g}" for lo, hi in bounds]
    return ranges[0] if len(set(ranges)) == 1 else " ".join(ranges)


def _camera_text(scene: Scene) -> str:
    cam = scene.camera
    at = ",".join(f"{v:g}" for v in cam.look_at)
    if hasattr(cam, "theta"):
        return f"orbit θ={cam.theta:g} φ={cam.phi:g} d={cam.distance:g} → {at}, fov {cam.fov:g}"
    eye = ",".join(f"{v:g}" for v in cam.eye)
    return f"eye {eye} → {at}, fov {cam.fov:g}"


def _packets_for_next_image(scene: Scene) -> None:
    """The packet kernel compiles in the background after an image is shown, for the next image of the equation."""
    from fsurf.march import packets

    with contextlib.suppress(FsurfError):  # a packet kernel that cannot be made leaves the point kernel's march
        packets.compile_for_next_image(scene)
