"""A script's statements → renders, saves, meshes and animations, in order: what `fsurf run` and the REPL execute.

`play` is the one statement loop: definitions and settings change the scene,
`save` renders the scene so far and writes it, `mesh` meshes it
(fsurf.app.mesh), `animate` renders its frames of the scene so far; an
error in any of them points at its statement.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable, Iterator

from fsurf import image
from fsurf.app import animate
from fsurf.atomic import check_writable
from fsurf.errors import FsurfError
from fsurf.lang.meaning import parse
from fsurf.lang.statements import Animate, Env, Mesh, Save
from fsurf.render import render_scene
from fsurf.scene import Scene


@contextlib.contextmanager
def at_statement(statement, text: str, source: str):
    """An FsurfError raised inside that has no position of its own points at `statement` in `text`."""
    try:
        yield
    except FsurfError as err:
        if err.line is None:
            err.line, err.column = statement.line, statement.column
        raise err.located(text, source) from None


def check_output(path) -> None:
    """Refuse an image path before anything renders: an extension fsurf does not write, a missing folder,
    a folder that cannot be written. Each is the sentence the write itself would give, minutes earlier."""
    image.format_of(os.fspath(path))
    check_writable(path)


def check_saves(statements, text: str, source: str) -> None:
    """Every `save` of a script checked before its first statement runs, each error at its own statement."""
    for statement in statements:
        if isinstance(statement, Save):
            with at_statement(statement, text, source):
                check_output(statement.path)


def play(
    statements,
    scene: Scene,
    *,
    text: str,
    source: str,
    save: Callable[[Save, Scene], None],
    animation: Callable[[Animate, Scene], None],
    mesh: Callable[[Mesh, Scene], object] | None = None,
) -> Iterator[tuple[object, Scene]]:
    """Apply `statements` to `scene` in order, yielding each statement with the scene after it.

    `save(statement, scene)`, `animation(statement, scene)` and
    `mesh(statement, scene)` (default: `write_mesh`) run for those statements
    with the scene as it stands there (they do not change it).
    """
    mesh = mesh or (lambda statement, now: write_mesh(statement.path, now, statement.resolution))
    for statement in statements:
        if isinstance(statement, Save):
            with at_statement(statement, text, source):
                save(statement, scene)
        elif isinstance(statement, Animate):
            with at_statement(statement, text, source):
                animation(statement, scene)
        elif isinstance(statement, Mesh):
            with at_statement(statement, text, source):
                mesh(statement, scene)
        else:
            scene = scene.apply(statement)
        yield statement, scene


def run_script(
    text: str,
    source: str = "<script>",
    default_output=None,
    on_render=None,
    *,
    on_animation=None,
    on_mesh=None,
    workers: int | None = None,
    scheduler: str | None = None,
    progress=None,
) -> list:
    """Run a script's statements in order; each `save` renders the scene so far and writes it.

    Each `animate` renders its frames of the scene so far (fsurf.app.animate),
    to `default_output` when that names numbered files (out/frame_%04d.png),
    else to SCRIPT_frames/frame_%04d.png; `on_animation(outcome)` hears of
    each, and `workers`, `scheduler` and `progress(done, total)` go to its
    dispatch. Each `mesh` writes the scene's triangles (fsurf.app.mesh);
    `on_mesh(path, Mesh)` hears of each. With no `save` (and no `animate` or
    `mesh`) in the script, the final scene is written to `default_output`.
    Returns the (path, Render) pairs written.
    """
    statements, _ = parse(text, Env(), source=source)
    written, animated, meshed = [], [], []
    frames_to = default_output if default_output and animate.FRAME_NUMBER.search(str(default_output)) else None
    check_saves(statements, text, source)  # a bad save on line 4 fails before line 1 renders
    saves = any(isinstance(s, Save) for s in statements)
    animates = any(isinstance(s, Animate) for s in statements)
    if default_output is not None and not saves and not frames_to and not animates:
        check_output(default_output)

    def write(path, scene):
        result = render_scene(scene)
        result.save(path)
        written.append((path, result))
        if on_render:
            on_render(path, result)

    def animation(statement, scene):
        pattern = frames_to or animate.default_pattern(source)
        plan = animate.make_plan(text, pattern, animate=statement, source=source)
        outcome = animate.run(plan, workers=workers, scheduler=scheduler, progress=progress)
        animated.append(outcome)
        if on_animation:
            on_animation(outcome)

    def mesh(statement, scene):
        made = write_mesh(statement.path, scene, statement.resolution)
        meshed.append(statement.path)
        if on_mesh:
            on_mesh(statement.path, made)

    scene = Scene()
    steps = play(
        statements, scene, text=text, source=source, save=lambda s, now: write(s.path, now), animation=animation,
        mesh=mesh,
    )  # fmt: skip
    for _, after in steps:
        scene = after
    if not written and not ((animated or meshed) and (default_output is None or frames_to)):
        if default_output is None:
            raise FsurfError(f'{source} saves nothing: add a line such as save "out.png", or pass -o FILE')
        write(default_output, scene)
    return written


def write_mesh(path: str, scene: Scene, resolution: int | None = None):
    """What a `mesh` statement does: mesh the scene as it stands (fsurf.app.mesh) and write the file; the Mesh."""
    from fsurf.app import mesh

    mesh.check_format(path)  # before any work
    made = mesh.mesh(scene, resolution=resolution or mesh.DEFAULT_RESOLUTION)
    made.save(path)
    return made
