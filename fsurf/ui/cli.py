"""command line → renders, scripts and reports; user errors exit 2 with one clear message.

    fsurf render "EQUATION" -o out.png [--size 512x512] [--bounds -5:5] [--eye 12,9,15]
                 [--look-at 0,0,0] [--up 0,1,0] [--fov 40] [--theta 30 --phi -20 --distance 20]
                 [--method certified|robust|newton|monotone] [--aa N] [--set tol=1e-9] [--stats] [--show-code]
                 [--tiles 1024 [--workers N] [--scheduler tcp://HOST:PORT]]
    fsurf run scene.fsurf [-o out.png] [--stats] [--workers N] [--scheduler ADDR]
    fsurf animate scene.fsurf -o out/frame_%04d.png [--frames N] [--workers N] [--scheduler ADDR]
                  [--preview out.gif|out.mp4|none] [--sheet sheet.png|none] [--force] [--stats]
    fsurf mesh "EQUATION" -o out.stl|.ply|.obj|.glb|.off [--bounds -1:1] [--resolution 128] [--cap] [--refine]
               [--set tol=1e-9] [--stats] [--workers N] [--scheduler tcp://HOST:PORT]
    fsurf sample "EXPRESSION" --grid 32 [--bounds -1:1] [--periodic] -o data.npz
    fsurf sample model.stl --grid 64 [--bounds -1:1] [--unsigned] -o field.npz
    fsurf repl [scene.fsurf] [-o out.png] [--images auto|kitty|iterm|blocks|off] [--no-preview]
    fsurf view [scene.fsurf] [--port N] [--no-browser] [--data-root FOLDER] [--token T]
               [--max-pixels N] [--max-aa N] [--max-seconds S]
    fsurf serve [--idle 30]        (later one-shot commands run in this warm process: fsurf.ui.serve)
    fsurf bench [--quick] [--parts paper,pareto,mesh,latency,scaling,skip,hard] [--csv FILE] [--plot FILE.png]

Scene options are read by the language's own grammar (`--eye` becomes the
statement `eye ...`), so they accept the same constant expressions
(`--eye "pi/2, pi/2, pi/2"`) and fail with the same messages. Values that
begin with a minus sign (`--bounds -5:5`) work as typed.
"""

from __future__ import annotations

import argparse
import re
import sys
import time

from fsurf.errors import FsurfError
from fsurf.lang.words import ORBIT_KEYS
from fsurf.ui.terminal import IMAGE_MODES, quiet_stdout
from fsurf.version import __version__

# option → the statement it becomes
SCENE_OPTIONS = {
    "--size": "size",
    "--bounds": "bounds",
    "--eye": "eye",
    "--look-at": "look_at",
    "--up": "up",
    "--fov": "fov",
    "--method": "method",
    "--aa": "aa",
    "--front": "front",
    "--back": "back",
    "--background": "background",
    "--view": "view",
}
ORBIT_OPTIONS = tuple(f"--{key}" for key in ORBIT_KEYS)
VALUE_OPTIONS = {*SCENE_OPTIONS, *ORBIT_OPTIONS, "--set", "-o", "--output"}


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        self.exit(2, f"error: {message} (see '{self.prog} --help')\n")


def _join_values(argv: list[str]) -> list[str]:
    """`--bounds -5:5` → `--bounds=-5:5`, so argparse does not take -5:5 for an option."""
    out, i = [], 0
    while i < len(argv):
        arg = argv[i]
        if arg in VALUE_OPTIONS and i + 1 < len(argv) and argv[i + 1].startswith("-") and argv[i + 1] != "--":
            out.append(f"{arg}={argv[i + 1]}")
            i += 2
        else:
            out.append(arg)
            i += 1
    return out


def _hex(rgb) -> str:
    return "#" + "".join(f"{int(255 * c + 0.5):02x}" for c in rgb)


# Each scene option: (its form, what it does, its default). The defaults are the Scene's and the
# camera's (tests/ui/test_cli.py holds them to it); they are written here so that --help needs no
# sympy or numba.
SCENE_HELP = {
    "--size": ("WxH", "image size in pixels; one number for a square", "512x512"),
    "--bounds": (
        "lo:hi|x0:x1,y0:y1,z0:z1|none",
        "the box the surface is drawn in and rays are clipped to; none for unbounded",
        "-5:5",
    ),
    "--eye": (
        "X,Y,Z",
        "where the camera stands",
        "the box's centre + (12,9,15) x (half the box's largest side)/5, so 12,9,15 for -5:5",
    ),
    "--look-at": ("X,Y,Z", "the point the camera looks at", "the box's centre, 0,0,0 for -5:5"),
    "--up": ("X,Y,Z", "which way is up in the image", "0,1,0"),
    "--fov": ("DEGREES", "vertical field of view", "40"),
    "--method": (
        "certified|robust|monotone|newton",
        "the root finder: certified (never misses a first root: every stretch passed over is proven empty); "
        "robust (faster, can miss thin or fine features); the paper's monotone and newton",
        "certified",
    ),
    "--aa": ("N", "N x N supersampling, where neighbouring pixels differ", "1, none"),
    "--front": ("COLOUR", 'the side where F > 0: a name, "#rrggbb" or r,g,b', _hex((0.95, 0.70, 0.25))),
    "--back": ("COLOUR", "the side where F < 0", _hex((0.30, 0.55, 0.95))),
    "--background": (
        "COLOUR|none",
        "behind the surface",
        "none: transparent; white in .jpg and other formats without alpha",
    ),
    "--view": ("shaded|evals", "evals: evaluations per pixel as a heat map (its scale is printed)", "shaded"),
}
ORBIT_HELP = {
    "--theta": ("DEGREES", "orbit camera: turn about the vertical axis (the paper's R_y)", "30"),
    "--phi": ("DEGREES", "orbit camera: tilt (the paper's R_x; positive looks up from below)", "-20"),
    "--distance": (
        "LENGTH",
        "orbit camera: from the look-at point",
        "20 x (half the box's largest side)/5, 20 for -5:5",
    ),
}
SET_HELP = (
    "march settings in world units (tol, min_step, max_step, max_steps, max_distance) or switches "
    "(polynomial, skip_empty, adaptive_aa: 0 or 1); repeatable"
)
SET_DEFAULT = (
    "relative to the scene's size S (the box's diagonal): tol 1e-9 S, min_step 1e-5 S, max_step S/50, "
    "max_steps 10000, max_distance 10 S; switches on"
)


def _help(text: str, default: str) -> str:
    """An option's help: what it does, then its default, or "(required)" (argparse's % escaped)."""
    tail = f"({default})" if default.startswith("required") else f"(default: {default})"
    return f"{text} {tail}".replace("%", "%%")


def _dash_arguments(argv: list[str]) -> list[str]:
    """An equation that starts with a minus sign (`-x^2-y^2-z^2=-1`) is an argument, not an option.

    argparse takes anything that starts with '-' for an option; fsurf's only
    short options are -o and -h, so any other word that starts with one '-'
    (after the command) is given a leading space, which argparse leaves alone
    and the language ignores. (Option values are joined first, by _join_values.)
    """
    out = list(argv[:1])
    for arg in argv[1:]:
        dashed = arg.startswith("-") and not arg.startswith("--") and len(arg) > 1
        out.append(" " + arg if dashed and not arg.startswith(("-o", "-h")) else arg)
    return out


def _parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="fsurf",
        description="Render implicit surfaces typed as equations.",
        epilog="'fsurf COMMAND --help' lists a command's options; with no command, on a terminal: the REPL.",
    )
    parser.add_argument("--version", action="version", version=f"fsurf {__version__}")
    sub = parser.add_subparsers(dest="command", parser_class=_Parser, metavar="COMMAND")

    render = sub.add_parser("render", help="render one equation to an image")
    render.add_argument("equation", help='e.g. "sin(x) sin(y) sin(z) = -0.1" (definitions may precede it, with ;)')
    render.add_argument(
        "-o",
        "--output",
        metavar="FILE",
        help=_help("the image: .png, .exr (with Z, N, P channels), .tif, .jpg", "required, unless --show-code"),
    )
    for option, (form, text, default) in SCENE_HELP.items():
        render.add_argument(option, metavar=form, help=_help(text, default))
    for option, (form, text, default) in ORBIT_HELP.items():
        render.add_argument(option, metavar=form, help=_help(text, default))
    render.add_argument(
        "--fit",
        action="store_true",
        help=_help("place the camera so the surface inside the bounds fills the image (view fit)", "off"),
    )
    render.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help=_help(SET_HELP, SET_DEFAULT))
    render.add_argument("--stats", action="store_true", help=_help("print evaluations per ray and timings", "off"))
    render.add_argument("--show-code", action="store_true", help=_help("print the generated kernel source", "off"))
    render.add_argument(
        "--tiles",
        type=int,
        metavar="N",
        help=_help("render in N x N-pixel tiles, for images too big to hold", "none: the whole image at once"),
    )
    add_dispatch_arguments(render, "the tiles")

    run = sub.add_parser("run", help="run a .fsurf script (the statements the REPL takes)")
    run.add_argument("script", help="a .fsurf script: its save statements write images, its animate statements frames")
    run.add_argument(
        "-o",
        "--output",
        metavar="FILE",
        help=_help("where to write the final scene when the script has no save", "none"),
    )
    run.add_argument("--stats", action="store_true", help=_help("print evaluations per ray and timings", "off"))
    add_dispatch_arguments(run, "its animations' frames")

    animate = sub.add_parser("animate", help="render a script's animate statement: numbered frames and previews")
    animate.add_argument("script", help="a .fsurf script with one animate statement")
    animate.add_argument(
        "-o",
        "--output",
        required=True,
        metavar="PATTERN",
        help=_help("frame files: out/frame_%04d.png (or {n}; .png, .exr), or a folder", "required"),
    )
    animate.add_argument(
        "--frames", type=int, metavar="N", help=_help("the number of frames", "the statement's frames, else 60")
    )
    add_dispatch_arguments(animate, "the frames")
    animate.add_argument(
        "--preview",
        metavar="FILE|none",
        help=_help("animated preview: .gif, or .mp4 with ffmpeg", "FRAME.gif beside the frames"),
    )
    animate.add_argument(
        "--sheet",
        metavar="FILE|none",
        help=_help("contact sheet, a grid of thumbnails (.png)", "FRAME_sheet.png beside the frames"),
    )
    animate.add_argument(
        "--force",
        action="store_true",
        help=_help("render every frame, even those up to date", "off: finished frames are kept"),
    )
    animate.add_argument(
        "--stats", action="store_true", help=_help("print evaluations per ray and timings per frame", "off")
    )

    mesh = sub.add_parser("mesh", help="mesh one equation's surface: triangles for 3D printing, CAD, renderers")
    mesh.add_argument("equation", help='e.g. "x^2 + y^2 + z^2 = 1" (definitions may precede it, with ;)')
    mesh.add_argument(
        "-o",
        "--output",
        required=True,
        metavar="FILE",
        help=_help("mesh file: .stl, .ply, .obj, .glb or .off", "required"),
    )
    mesh.add_argument(
        "--bounds",
        metavar="lo:hi|x0:x1,y0:y1,z0:z1",
        help=_help("the box to mesh in", "the equation's own bounds statement, else -5:5"),
    )
    mesh.add_argument("--resolution", metavar="N", help=_help("cells on the box's longest side", "128"))
    mesh.add_argument(
        "--cap",
        action="store_true",
        help=_help("close the surface on the box's faces: a printable solid", "off: open where the box cuts it"),
    )
    mesh.add_argument(
        "--refine",
        action="store_true",
        help=_help(
            "where interval bounds find surface the cells' corners miss (a wall thinner than a cell), cut those "
            "cells in half (planes across the lattice: no seams) and mesh again, down to cells 8 times smaller",
            "off",
        ),
    )
    mesh.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE", help=_help("tol=... (world units)", "1e-9 S")
    )
    mesh.add_argument("--stats", action="store_true", help=_help("print counts and timings", "off"))
    add_dispatch_arguments(mesh, "the blocks")  # where the blocks run (default: this process, one thread per core)

    sample = sub.add_parser(
        "sample", help="sample an expression (or a closed mesh's distance) on a grid: data for fourier(...)"
    )
    sample.add_argument(
        "expression", help='e.g. "abs(x) + abs(y) + abs(z) - 1" (definitions may precede it, with ;), or a mesh file'
    )
    sample.add_argument(
        "--grid", required=True, metavar="N|NxNxN", help=_help("samples per axis: 32, or 32x32x16", "required")
    )
    sample.add_argument(
        "--bounds",
        metavar="lo:hi|x0:x1,y0:y1,z0:z1",
        help=_help("the box the samples span", "the expression's own bounds statement, else -5:5"),
    )
    sample.add_argument(
        "--periodic",
        action="store_true",
        help=_help("N samples per period (the far face left out)", "off: both faces sampled"),
    )
    sample.add_argument(
        "-o",
        "--output",
        required=True,
        metavar="FILE",
        help=_help(".npz (data, box, periodic) or .npy (the array only)", "required"),
    )
    sample.add_argument(
        "--unsigned",
        action="store_true",
        help=_help("a mesh file's unsigned distance (for open meshes)", "off: signed, for closed meshes"),
    )

    repl = sub.add_parser("repl", help="the interactive shell (also: fsurf with no arguments on a terminal)")
    repl.add_argument("script", nargs="?", help="a .fsurf script to run first (default: none)")
    repl.add_argument(
        "-o", "--output", metavar="FILE", help=_help("also write every render to this file ({n} numbers them)", "none")
    )
    repl.add_argument(
        "--images",
        choices=IMAGE_MODES,
        default="auto",
        metavar="|".join(IMAGE_MODES),
        help=_help(
            "how images are drawn in the terminal", "auto: $FSURF_IMAGES, else what the terminal says it can show"
        ),
    )
    repl.add_argument(
        "--no-preview",
        action="store_true",
        help=_help("skip the quick low-resolution preview", "off: a preview first for larger renders"),
    )

    view = sub.add_parser("view", help="a local web page: type the script, drag to orbit, slide the parameters")
    view.add_argument("script", nargs="?", help="a .fsurf script to start from (default: an example scene)")
    view.add_argument("--port", type=int, default=0, metavar="N", help=_help("the port on 127.0.0.1", "any free one"))
    view.add_argument(
        "--no-browser", action="store_true", help=_help("print the address, do not open a browser", "off: opens one")
    )
    view.add_argument(
        "--data-root",
        metavar="FOLDER",
        help=_help(
            "the folder fourier() files may come from, absolute names allowed", "this folder, relative names only"
        ),
    )
    view.add_argument(
        "--token", metavar="TEXT", help=_help("the address's token (16 or more letters)", "a new random one each start")
    )
    view.add_argument("--max-pixels", type=int, metavar="N", help=_help("the largest image, in pixels", "2048²"))
    view.add_argument("--max-aa", type=int, metavar="N", help=_help("the most supersampling an image may ask", "4"))
    view.add_argument("--max-seconds", type=float, metavar="S", help=_help("the longest one render may march", "60"))

    gallery = sub.add_parser("gallery", help="render gallery/*.fsurf and write the gallery index")
    gallery.add_argument("folder", nargs="?", help="a folder of .fsurf scripts (default: the project's gallery/)")
    gallery.add_argument(
        "--force",
        action="store_true",
        help=_help("render every scene, changed or not", "off: unchanged scenes are kept"),
    )
    gallery.add_argument("--jobs", type=int, metavar="N", help=_help("worker processes", "one per core"))

    served = ", ".join(f"'fsurf {c}'" for c in ("render", "run", "mesh", "animate", "sample"))
    serve = sub.add_parser(
        "serve",
        help="stay running, so that a one-shot command here skips start-up (about a second)",
        description=f"Keep fsurf loaded in this process: {served} from this user, with the same fsurf and the same"
        " FSURF_*/NUMBA_* settings, then run here (in their folder, with their environment) instead of starting"
        " from nothing. FSURF_SERVER=0 makes a command run on its own. Ctrl-C stops the server.",
    )
    serve.add_argument(
        "--idle",
        type=float,
        default=30.0,
        metavar="MINUTES",
        help=_help("stop after this long without a command", "30"),
    )

    warmup = sub.add_parser(
        "warmup", help="compile fsurf's marchers for this machine (or a cluster's workers) ahead of time"
    )
    warmup.add_argument("--jobs", type=int, metavar="N", help=_help("compile in N processes at once", "one per core"))
    warmup.add_argument(
        "--scheduler",
        metavar="tcp://HOST:PORT",
        help=_help(
            "compile on every worker of this Dask cluster too", f"${SCHEDULER_ENV} if set, else this machine only"
        ),
    )

    try:  # the benchmarks ship beside fsurf (the `bench` package); their parts load only when run
        from bench.runner import add_arguments as add_bench_arguments
    except ImportError:
        add_bench_arguments = None
    if add_bench_arguments is not None:
        bench = sub.add_parser("bench", help="benchmarks: the paper's table, time against error, baselines")
        add_bench_arguments(bench)
    return parser


def _scene_statements(args) -> list[tuple[str, str]]:
    """The scene options as statements of the language: (the option, its statement)."""
    out = []
    for option, statement in SCENE_OPTIONS.items():
        value = getattr(args, option[2:].replace("-", "_"))
        if value is not None:
            out.append((option, f"{statement} {value}"))
    orbit = [f"{o[2:]}={getattr(args, o[2:])}" for o in ORBIT_OPTIONS if getattr(args, o[2:]) is not None]
    if orbit:
        out.append(
            ("/".join(o for o in ORBIT_OPTIONS if getattr(args, o[2:]) is not None), "orbit " + ", ".join(orbit))
        )
    if args.set:
        out.append(("--set", "set " + ", ".join(args.set)))
    if getattr(args, "fit", False):
        out.append(("--fit", "view fit"))  # last: it frames the scene the other options made
    return out


# options that place the camera, and the options each cannot go with (the CLI's options have no order)
CAMERA_CONFLICTS = {
    "--eye": ("--theta", "--phi", "--distance", "--fit"),
    "--up": ("--theta", "--phi", "--distance"),
    "--look-at": ("--fit",),
    "--distance": ("--fit",),
}


def _check_camera_options(args) -> None:
    """Refuse options that place the camera twice (--eye with --theta, --fit with --eye), naming both."""
    given = {o for o in (*SCENE_OPTIONS, *ORBIT_OPTIONS) if getattr(args, o[2:].replace("-", "_"), None) is not None}
    if getattr(args, "fit", False):
        given.add("--fit")
    for option, others in CAMERA_CONFLICTS.items():
        clash = next((o for o in others if o in given), None) if option in given else None
        if clash == "--fit":
            raise FsurfError(f"{option} and --fit both place the camera: --fit chooses where it stands; give one")
        if clash:
            raise FsurfError(
                f"{option} and {clash} both place the camera: an eye (--eye, --up) or an orbit"
                " (--theta, --phi, --distance); give one"
            )


def _script_hint(text: str) -> None:
    """`fsurf render spin.fsurf`: a script given where an equation goes."""
    name = text.strip()
    if re.fullmatch(r"[^\s;=]+\.fsurf", name):
        raise FsurfError(
            f"'{name}' is a script, not an equation: run it with 'fsurf run {name}'"
            f" (or 'fsurf animate {name} -o FRAMES' for its animate statement)"
        )


def _print_stats(stats: dict, out=None) -> None:
    out = out or sys.stdout  # at call time: fsurf serve sends a command's output to its client
    cached = "kernel from cache" if stats["kernel_cached"] else f"kernel compiled in {stats['kernel_compile_s']:.2f} s"
    if stats.get("choose_s", 0.0) > 0.1:
        cached += f", its marcher's kernels in {stats['choose_s']:.2f} s"
    if stats.get("marcher_load_s", 0.0) > 1.0:
        cached += f"; marcher compiled for this machine in {stats['marcher_load_s']:.1f} s, once"
    print(
        f"rays {stats['rays']}, hits {100 * stats['hit_fraction']:.1f}%, method {stats['method']}\n"
        f"evaluations per ray: mean {stats['evals_per_ray_mean']:.2f}, max {stats['evals_per_ray_max']}, "
        f"mean over rays in the box {stats['evals_per_box_ray_mean']:.2f}\n"
        f"time: parse {stats['parse_s']:.3f} s, "
        + (f"prepare data {stats['prepare_s']:.3f} s, " if stats.get("prepare_s", 0.0) >= 0.0005 else "")
        + f"compile {stats['compile_s']:.3f} s ({cached}), "
        f"march {stats['march_s']:.3f} s, shade {stats['shade_s']:.3f} s, total {stats['total_s']:.3f} s",
        file=out,
    )
    if "solver" in stats:
        fell = stats.get("polynomial_fallback_fraction")
        print(f"solver: {stats['solver']}" + (f", {100 * fell:.2f}% of rays marched" if fell else ""), file=out)
    if stats.get("note"):
        print(stats["note"], file=out)
    if stats.get("skip_empty"):
        per_ray = stats.get("interval_evals_per_ray_mean", 0.0)
        print(f"empty space skipped by interval bounds: {per_ray:.2f} interval evaluations per ray", file=out)
    if stats.get("aa", 1) > 1 and "supersampled_fraction" in stats:
        share = 100 * stats["supersampled_fraction"]
        print(f"supersampled ({stats['aa']}x{stats['aa']}): {share:.1f}% of pixels", file=out)


def _render(args) -> int:
    from fsurf.app.script import check_output
    from fsurf.lang.meaning import parse  # a text parsed before comes back without sympy
    from fsurf.lang.statements import Animate, Env
    from fsurf.render import kernel_source, render_scene
    from fsurf.scene import Scene

    start = time.perf_counter()
    _script_hint(args.equation)
    _check_camera_options(args)
    statements, env = parse(args.equation, Env())  # once: a long equation is not parsed twice
    if any(isinstance(s, Animate) for s in statements):
        raise FsurfError("fsurf render draws one image: put the animate statement in a script for 'fsurf animate'")
    scene = Scene(env=env)
    for statement in statements:
        scene = scene.apply(statement)
    for option, text in _scene_statements(args):  # after the equation's own statements, so they win
        for statement in parse(text, scene.env, source=option)[0]:
            scene = scene.apply(statement)
    if args.show_code:
        if scene.equation is None:
            raise FsurfError("there is no equation to show code for")
        print(kernel_source(scene))
        if not args.output:
            return 0
    if not args.output:
        raise FsurfError("say where to write the image with -o FILE (e.g. -o out.png)")
    scene.check()  # every option, and then the output, before any work: a .bmp fails now, not after the render
    check_output(args.output)
    if args.tiles is None and args.scheduler is None:
        args.tiles = _automatic_tiles(scene, args.output, args.workers)
        if args.tiles is not None and args.workers is None:
            args.workers = 1  # in this process: worker processes would each hold their own copy of fsurf
    if args.tiles is not None:
        return _render_tiled(args)
    if args.workers is not None or args.scheduler is not None:
        raise FsurfError("--workers and --scheduler spread a render's tiles: add --tiles N (e.g. --tiles 1024)")
    result = render_scene(scene, parse_s=time.perf_counter() - start)
    result.save(args.output)
    print(f"wrote {args.output}")
    _print_view(result)
    if args.stats:
        _print_stats(result.stats)
    return 0


def _print_view(result, out=None) -> None:
    """What the image shows when it is not the shaded surface: the evals view's scale."""
    if result.scene.view == "evals":
        from fsurf.shade import heat_legend

        legend = heat_legend(result.stats["evals_per_ray_max"])
        print(f"evals view: point evaluations per pixel: {legend}; not marched: background", file=out)


def _automatic_tiles(scene, output: str, workers: int | None) -> int | None:
    """A tile edge when the frame would not fit in memory at once (said on stderr), else None."""
    from fsurf import image, memory
    from fsurf.app import tiles
    from fsurf.memory import gib
    from fsurf.render import frame_budget, frame_bytes

    exr = image.format_of(output) == "openexr"
    budget, need = frame_budget(), frame_bytes(scene.width * scene.height, scene.aa, exr)
    if budget is None or need <= budget:
        return None
    size, free = f"{scene.width}x{scene.height}", gib(memory.free_memory())
    tile = tiles.auto_tile(scene.width, scene.height, scene.aa, image.format_of(output), workers or 1)
    if tile is None:
        raise FsurfError(f"a {size} image needs about {gib(need)} and {free} is free; in tiles it does not fit either")
    print(f"a {size} frame needs about {gib(need)} and {free} is free: rendering in tiles of {tile}", file=sys.stderr)
    return tile


def _render_tiled(args) -> int:
    """`fsurf render --tiles N`: the equation and its options as one script, rendered tile by tile."""
    from fsurf.app import tiles

    text = "\n".join([args.equation, *(statement for _, statement in _scene_statements(args))])
    dispatch = dict(workers=args.workers, scheduler=args.scheduler, progress=ProgressBar("tiles"))
    stats = tiles.render_tiled(text, args.output, tile=args.tiles, **dispatch)
    print(f"wrote {args.output}")
    if args.stats:
        _print_stats(stats)
    return 0


def _mesh(args) -> int:
    from fsurf.app.mesh import DEFAULT_RESOLUTION, check_format, mesh
    from fsurf.lang.parse import parse
    from fsurf.scene import scene_from_text

    check_format(args.output)  # before any work
    resolution = DEFAULT_RESOLUTION
    if args.resolution is not None:
        if not args.resolution.strip().isdigit():
            raise FsurfError(f"--resolution takes a whole number of cells, got '{args.resolution}'")
        resolution = int(args.resolution)
    lines = [args.equation]
    for option, statement in (
        ("--bounds", args.bounds and f"bounds {args.bounds}"),
        ("--set", args.set and "set " + ", ".join(args.set)),
    ):
        if statement:
            parse(statement, scene_from_text(args.equation).env, source=option)  # its errors name the option
            lines.append(statement)
    dispatch = dict(workers=args.workers or 1, scheduler=args.scheduler, progress=ProgressBar("blocks"))
    made = mesh("\n".join(lines), resolution=resolution, cap=args.cap, refine=args.refine, **dispatch)
    made.save(args.output)
    s = made.stats
    print(f"wrote {args.output}: {s['triangles']:,} triangles, {len(made.vertices):,} vertices")
    if args.stats:
        print(
            f"cells {'x'.join(map(str, s['cells']))} ({_cell_sizes(s)}), blocks {s['blocks']}, "
            f"cells sampled {s['cells_tested']:,}, vertices not moved onto the surface {s['unprojected']:,}, "
            f"tube fans {s['tube_fans']:,}, faces lost {s['faces_lost'] + s['quads_dropped']:,}\n"
            f"time: compile {s['compile_s']:.3f} s, blocks {s['blocks_s']:.3f} s, assemble {s['assemble_s']:.3f} s, "
            f"total {s['total_s']:.3f} s"
        )
        if "tried" in s:
            steps = ", ".join(f"{n} ({unseen:,} cells hiding surface)" for n, unseen in s["tried"])
            print(f"refine: resolutions {steps}")
    return 0


def _cell_sizes(stats: dict) -> str:
    """The lattice's cell size ("0.0375 each"), or its smallest and largest where `--refine` cut it."""
    small, large = stats.get("smallest_cell", stats["cell_size"]), stats["cell_size"]
    return f"{large:.3g} each" if small >= large * (1 - 1e-9) else f"{small:.3g} to {large:.3g}"


def _sample(args) -> int:
    from fsurf.app.sampling import is_mesh_file, mesh_distance_to_file, sample_to_file
    from fsurf.fourier.files import check_output
    from fsurf.lang.parse import parse
    from fsurf.memory import free_memory, gib
    from fsurf.scene import Scene, scene_from_text

    parts = re.split(r"\s*[x,]\s*", args.grid.strip())
    if len(parts) not in (1, 3) or not all(p.isdigit() and 2 <= int(p) <= 100_000 for p in parts):
        raise FsurfError(f"--grid takes N or NxNxN, whole numbers from 2 to 100000, got '{args.grid}'")
    shape = [int(p) for p in parts] * (3 if len(parts) == 1 else 1)
    need, free = 16 * shape[0] * shape[1] * shape[2], free_memory()  # the samples, and a copy as they are written
    if free is not None and need > free // 2:
        raise FsurfError(
            f"--grid {args.grid} needs about {gib(need)} of memory and {gib(free)} is free: use a smaller grid"
        )
    check_output(args.output)
    if is_mesh_file(args.expression):  # a mesh's signed distance (fsurf.app.sampling)
        if args.periodic:
            raise FsurfError("a mesh's distance is not periodic: leave out --periodic")
        bounds = None
        if args.bounds is not None:
            (statement,) = parse(f"bounds {args.bounds}", source="--bounds")[0]
            bounds = Scene().apply(statement).bounds
        grid = [int(p) for p in parts]
        data = mesh_distance_to_file(args.expression, grid, args.output, bounds=bounds, unsigned=args.unsigned)
        kind = "unsigned" if args.unsigned else "signed"
        print(f"wrote {args.output}: {' x '.join(map(str, data.shape))} samples of {args.expression}'s {kind} distance")
        return 0
    if args.unsigned:
        raise FsurfError("--unsigned is for mesh files (model.stl); an expression is sampled as it is")
    scene = scene_from_text(args.expression)
    if args.bounds is not None:
        (statement,) = parse(f"bounds {args.bounds}", scene.env, source="--bounds")[0]
        scene = scene.apply(statement)
    data = sample_to_file(scene, [int(p) for p in parts], args.output, periodic=args.periodic)
    print(f"wrote {args.output}: {' x '.join(map(str, data.shape))} samples of {scene.equation.text}")
    return 0


def _run(args) -> int:
    from pathlib import Path

    from fsurf.app.script import run_script
    from fsurf.lang.scripts import read_script

    path = Path(args.script)
    text = read_script(path)
    dispatch = dict(workers=args.workers, scheduler=args.scheduler, progress=ProgressBar("frames"))
    report = dict(on_animation=lambda outcome: print(outcome.summary()))
    report["on_mesh"] = lambda out, made: print(f"wrote {out}: {made.stats['triangles']:,} triangles")
    for out, result in run_script(text, source=str(path), default_output=args.output, **dispatch, **report):
        print(f"wrote {out}")
        if args.stats:
            _print_stats(result.stats)
    return 0


def _animate(args) -> int:
    from pathlib import Path

    from fsurf.app import animate
    from fsurf.lang.scripts import read_script

    path = Path(args.script)
    text = read_script(path)
    plan = animate.make_plan(text, args.output, source=str(path), frames=args.frames)

    def choose(value):  # a path, none, or the default beside the frames
        return "auto" if value is None else None if value.lower() in ("none", "off") else value

    try:
        outcome = animate.run(
            plan,
            workers=args.workers,
            scheduler=args.scheduler,
            force=args.force,
            preview=choose(args.preview),
            sheet=choose(args.sheet),
            progress=ProgressBar("frames"),
        )
    except KeyboardInterrupt:
        print("\ninterrupted: the finished frames are kept; run the same command again to resume", file=sys.stderr)
        return 130
    print(outcome.summary())
    if args.stats and outcome.stats:
        march = sorted(s["march_s"] for s in outcome.stats)
        print(f"march time per frame: median {march[len(march) // 2]:.3f} s, max {march[-1]:.3f} s")
        _print_stats(outcome.stats[-1])
    return 0


def _view(args) -> int:
    import math
    import re

    from fsurf.ui import view

    limits = {}
    for key in ("max_pixels", "max_aa", "max_seconds"):
        value = getattr(args, key)
        if value is not None:
            if not (value > 0 and math.isfinite(value)):
                raise FsurfError(f"--{key.replace('_', '-')} must be a positive number, got {value:g}")
            limits[key] = value
    if args.token is not None and not re.fullmatch(r"[A-Za-z0-9_-]{16,}", args.token):
        raise FsurfError("--token must be at least 16 letters, digits, '-' or '_' (it is all that guards the page)")
    if not 0 <= args.port <= 65535:
        raise FsurfError(f"--port must be from 0 to 65535, got {args.port}")
    options = dict(port=args.port, open_browser=not args.no_browser, data_root=args.data_root, token=args.token)
    return view.run(args.script, limits=view.Limits(**limits), **options)


def _warmup(args) -> int:
    """`fsurf warmup`: compile every entry point here (and on each worker of a cluster), one line each."""
    import os

    from fsurf.app import warmup

    def line(w) -> str:
        return f"{w.name}: {'compiled in' if w.compiled else 'in the cache, loaded in'} {w.seconds:.1f} s"

    jobs = warmup.default_jobs() if args.jobs is None else args.jobs
    if jobs < 1:
        raise FsurfError(f"--jobs must be 1 or more, got {jobs}")
    start = time.perf_counter()
    print("compiling fsurf for this machine (once; a later update compiles again)", flush=True)
    warmup.warm(report=lambda w: print("  " + line(w), flush=True), jobs=jobs)
    print(f"done in {time.perf_counter() - start:.1f} s: first renders here now only load the compiled code")
    scheduler = args.scheduler or os.environ.get(SCHEDULER_ENV)
    if scheduler:
        for worker, warmed in warmup.warm_cluster(scheduler).items():
            compiled = [w for w in warmed if w.compiled]
            print(f"{worker}: {len(compiled)} of {len(warmed)} compiled, {sum(w.seconds for w in warmed):.1f} s")
    return 0


def main(argv: list[str] | None = None) -> int:
    """The `fsurf` command; returns the exit status (2 for user errors, 130 for Ctrl-C).

    From the command line (no `argv`), a one-shot command goes to a running `fsurf serve` for
    this code and these settings when there is one (fsurf.ui.serve), and runs here otherwise.
    """
    if argv is None:
        argv = sys.argv[1:]
        from fsurf.ui import serve

        if serve.wanted(argv) and (server := serve.connect()) is not None:
            status = serve.ask(server, argv)
            if status is not None:
                return status
    parser = _parser()
    args = parser.parse_args(_dash_arguments(_join_values(argv)))
    try:
        if args.command == "render":
            return _render(args)
        if args.command == "run":
            return _run(args)
        if args.command == "animate":
            return _animate(args)
        if args.command == "sample":
            return _sample(args)
        if args.command == "warmup":
            return _warmup(args)
        if args.command == "mesh":
            return _mesh(args)
        if args.command == "bench":
            from bench.runner import from_args

            return from_args(args)
        if args.command == "view":
            return _view(args)
        if args.command == "serve":
            from fsurf.ui.serve import serve

            return serve(main, args.idle)
        if args.command == "gallery":
            from fsurf.app import gallery

            rendered = gallery.build(args.folder, force=args.force, jobs=args.jobs)
            print(f"{len(rendered)} scene(s) rendered; the others were up to date")
            return 0
        if args.command == "repl" or (args.command is None and sys.stdin.isatty() and sys.stdout.isatty()):
            from fsurf.ui import repl

            options = dict(output=getattr(args, "output", None), images=getattr(args, "images", None))
            return repl.run(getattr(args, "script", None), preview=not getattr(args, "no_preview", False), **options)
        parser.print_help()
        return 0
    except FsurfError as err:
        print(err, file=sys.stderr)
        return 2
    except BrokenPipeError:  # `fsurf render ... --stats | head -1`: the reader left; nothing more to say
        quiet_stdout()
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


SCHEDULER_ENV = "DASK_SCHEDULER_ADDRESS"  # fsurf.app.batch reads it too; written here so that --help imports nothing


def add_dispatch_arguments(parser, what: str = "the renders") -> None:
    """--workers and --scheduler for a command that renders many frames or tiles (`what`)."""
    parser.add_argument(
        "--workers",
        type=int,
        metavar="N",
        help=_help(f"local worker processes for {what}; 1 renders in this process", "one per core"),
    )
    parser.add_argument(
        "--scheduler",
        metavar="tcp://HOST:PORT",
        help=_help(f"run {what} on a Dask distributed cluster instead", f"${SCHEDULER_ENV} if set, else local"),
    )


class ProgressBar:
    """A `progress(done, total)` callback drawing "label [####    ] 3/8" on stderr when it is a terminal."""

    WIDTH = 30

    def __init__(self, label: str, stream=None):
        self.label = label
        self.stream = stream or sys.stderr
        self.live = bool(getattr(self.stream, "isatty", lambda: False)())
        self.start = time.perf_counter()

    def __call__(self, done: int, total: int) -> None:
        if not self.live:
            return
        filled = round(self.WIDTH * done / max(total, 1))
        bar = "#" * filled + " " * (self.WIDTH - filled)
        elapsed = time.perf_counter() - self.start
        end = "\n" if done >= total else ""
        self.stream.write(f"\r{self.label} [{bar}] {done}/{total} {elapsed:.0f} s{end}")
        self.stream.flush()
