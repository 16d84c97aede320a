"""command line → renders, scripts and reports; user errors exit 2 with one clear message.

    fsurf render "EQUATION" -o out.png [--size 512x512] [--bounds -5:5] [--eye 12,9,15]
                 [--look-at 0,0,0] [--up 0,1,0] [--fov 40] [--theta 30 --phi -20 --distance 20]
                 [--method robust|newton|monotone] [--aa N] [--set tol=1e-9] [--stats] [--show-code]
                 [--tiles 1024 [--workers N] [--scheduler tcp://HOST:PORT]]
    fsurf run scene.fsurf [-o out.png] [--stats] [--workers N] [--scheduler ADDR]
    fsurf animate scene.fsurf -o out/frame_%04d.png [--frames N] [--workers N] [--scheduler ADDR]
                  [--preview out.gif|out.mp4|none] [--sheet sheet.png|none] [--force] [--stats]
    fsurf mesh "EQUATION" -o out.stl|.ply|.obj|.glb|.off [--bounds -1:1] [--resolution 128] [--cap]
               [--set tol=1e-9] [--stats] [--workers N] [--scheduler tcp://HOST:PORT]
    fsurf sample "EXPRESSION" --grid 32 [--bounds -1:1] [--periodic] -o data.npz
    fsurf sample model.stl --grid 64 [--bounds -1:1] [--unsigned] -o field.npz
    fsurf repl [scene.fsurf] [-o out.png] [--images auto|kitty|iterm|blocks|off] [--no-preview]
    fsurf bench [--quick] [--parts paper,pareto,mesh,latency,scaling,skip] [--csv FILE] [--plot FILE.png]

Scene options are read by the language's own grammar (`--eye` becomes the
statement `eye ...`), so they accept the same constant expressions
(`--eye "pi/2, pi/2, pi/2"`) and fail with the same messages. Values that
begin with a minus sign (`--bounds -5:5`) work as typed.
"""

from __future__ import annotations

import argparse
import sys
import time

from fsurf.errors import FsurfError
from fsurf.lang.words import ORBIT_KEYS
from fsurf.ui.terminal import IMAGE_MODES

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


def _parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="fsurf", description="Render implicit surfaces typed as equations.")
    sub = parser.add_subparsers(dest="command", parser_class=_Parser)

    render = sub.add_parser("render", help="render one equation to an image")
    render.add_argument("equation", help='e.g. "sin(x) sin(y) sin(z) = -0.1" (definitions may precede it, with ;)')
    render.add_argument("-o", "--output", help="image file: .png, .exr (with Z, N, P channels), .tif, .jpg")
    for option in SCENE_OPTIONS:
        render.add_argument(option, metavar="VALUE")
    for option in ORBIT_OPTIONS:
        render.add_argument(option, metavar="DEGREES" if option != "--distance" else "LENGTH")
    render.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="tol, min_step, max_step, ...")
    render.add_argument("--stats", action="store_true", help="print evaluations per ray and timings")
    render.add_argument("--show-code", action="store_true", help="print the generated kernel source")
    render.add_argument("--tiles", type=int, metavar="N", help="render in N×N-pixel tiles, for images too big to hold")
    add_dispatch_arguments(render)  # where the tiles run

    run = sub.add_parser("run", help="run a .fsurf script (the statements the REPL takes)")
    run.add_argument("script")
    run.add_argument("-o", "--output", help="where to write the final scene when the script has no save")
    run.add_argument("--stats", action="store_true")
    add_dispatch_arguments(run)  # for its animate statements

    animate = sub.add_parser("animate", help="render a script's animate statement: numbered frames and previews")
    animate.add_argument("script", help="a .fsurf script with an animate statement")
    animate.add_argument("-o", "--output", required=True, help="frame files: out/frame_%%04d.png (or {n}; .png, .exr)")
    animate.add_argument("--frames", type=int, metavar="N", help="the number of frames (overrides the statement's)")
    add_dispatch_arguments(animate)
    animate.add_argument("--preview", help="animated preview: .gif, or .mp4 with ffmpeg; none (default: FRAME.gif)")
    animate.add_argument("--sheet", help="contact sheet, a grid of thumbnails (.png); none (default: FRAME_sheet.png)")
    animate.add_argument("--force", action="store_true", help="render every frame, even those up to date")
    animate.add_argument("--stats", action="store_true", help="print evaluations per ray and timings per frame")

    mesh = sub.add_parser("mesh", help="mesh one equation's surface: triangles for 3D printing, CAD, renderers")
    mesh.add_argument("equation", help='e.g. "x^2 + y^2 + z^2 = 1" (definitions may precede it, with ;)')
    mesh.add_argument("-o", "--output", required=True, help="mesh file: .stl, .ply, .obj, .glb or .off")
    mesh.add_argument("--bounds", metavar="LO:HI", help="the box to mesh in: -1:1 or -1:1,-1:1,0:2 (default -5:5)")
    mesh.add_argument("--resolution", metavar="N", help="cells on the box's longest side (default 128)")
    mesh.add_argument("--cap", action="store_true", help="close the surface on the box's faces: a printable solid")
    mesh.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="tol=... (world units)")
    mesh.add_argument("--stats", action="store_true", help="print counts and timings")
    add_dispatch_arguments(mesh)  # where the blocks run (default: this process, one thread per core)

    sample = sub.add_parser(
        "sample", help="sample an expression (or a closed mesh's distance) on a grid: data for fourier(...)"
    )
    sample.add_argument(
        "expression", help='e.g. "abs(x) + abs(y) + abs(z) - 1" (definitions may precede it, with ;), or a mesh file'
    )
    sample.add_argument("--grid", required=True, metavar="N", help="samples per axis: 32, or 32x32x16")
    sample.add_argument("--bounds", metavar="LO:HI", help="the box the samples span: -1:1 or -1:1,-1:1,0:2")
    sample.add_argument("--periodic", action="store_true", help="N samples per period (the far face left out)")
    sample.add_argument("-o", "--output", required=True, help=".npz (data, box, periodic) or .npy (the array only)")
    sample.add_argument("--unsigned", action="store_true", help="a mesh file's unsigned distance (for open meshes)")

    repl = sub.add_parser("repl", help="the interactive shell (also: fsurf with no arguments on a terminal)")
    repl.add_argument("script", nargs="?", help="a .fsurf script to run first")
    repl.add_argument("-o", "--output", help="also write every render to this file ({n} numbers them)")
    repl.add_argument("--images", choices=IMAGE_MODES, default="auto")
    repl.add_argument("--no-preview", action="store_true", help="skip the quick low-resolution preview")

    gallery = sub.add_parser("gallery", help="render gallery/*.fsurf and write the gallery index")
    gallery.add_argument("folder", nargs="?", help="a folder of .fsurf scripts (default: the project's gallery/)")
    gallery.add_argument("--force", action="store_true", help="render every scene, changed or not")
    gallery.add_argument("--jobs", type=int, help="worker processes (default: one per core)")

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
    return out


def _print_stats(stats: dict, out=sys.stdout) -> None:
    cached = "kernel from cache" if stats["kernel_cached"] else f"kernel compiled in {stats['kernel_compile_s']:.2f} s"
    if stats.get("marcher_load_s", 0.0) > 1.0:
        cached += f"; marcher compiled for this machine in {stats['marcher_load_s']:.1f} s, once"
    print(
        f"rays {stats['rays']}, hits {100 * stats['hit_fraction']:.1f}%, method {stats['method']}\n"
        f"evaluations per ray: mean {stats['evals_per_ray_mean']:.2f}, max {stats['evals_per_ray_max']}, "
        f"mean over rays in the box {stats['evals_per_box_ray_mean']:.2f}\n"
        f"time: parse {stats['parse_s']:.3f} s, compile {stats['compile_s']:.3f} s ({cached}), "
        f"march {stats['march_s']:.3f} s, shade {stats['shade_s']:.3f} s, total {stats['total_s']:.3f} s",
        file=out,
    )
    if "solver" in stats:
        fell = stats.get("polynomial_fallback_fraction")
        print(f"solver: {stats['solver']}" + (f", {100 * fell:.2f}% of rays marched" if fell else ""), file=out)
    if stats.get("skip_empty"):
        per_ray = stats.get("interval_evals_per_ray_mean", 0.0)
        print(f"empty space skipped by interval bounds: {per_ray:.2f} interval evaluations per ray", file=out)
    if stats.get("aa", 1) > 1 and "supersampled_fraction" in stats:
        share = 100 * stats["supersampled_fraction"]
        print(f"supersampled ({stats['aa']}x{stats['aa']}): {share:.1f}% of pixels", file=out)


def _render(args) -> int:
    from fsurf.lang.parse import parse
    from fsurf.lang.statements import Animate, Env
    from fsurf.render import kernel_source, render_scene
    from fsurf.scene import scene_from_text

    start = time.perf_counter()
    scene = scene_from_text(args.equation)
    if any(isinstance(s, Animate) for s in parse(args.equation, Env())[0]):
        raise FsurfError("fsurf render draws one image: put the animate statement in a script for 'fsurf animate'")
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
    if args.tiles is not None:
        return _render_tiled(args)
    if args.workers is not None or args.scheduler is not None:
        raise FsurfError("--workers and --scheduler spread a render's tiles: add --tiles N (e.g. --tiles 1024)")
    result = render_scene(scene, parse_s=time.perf_counter() - start)
    result.save(args.output)
    if args.stats:
        _print_stats(result.stats)
    return 0


def _render_tiled(args) -> int:
    """`fsurf render --tiles N`: the equation and its options as one script, rendered tile by tile."""
    from fsurf.app import tiles

    text = "\n".join([args.equation, *(statement for _, statement in _scene_statements(args))])
    dispatch = dict(workers=args.workers, scheduler=args.scheduler, progress=ProgressBar("tiles"))
    stats = tiles.render_tiled(text, args.output, tile=args.tiles, **dispatch)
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
    made = mesh("\n".join(lines), resolution=resolution, cap=args.cap, **dispatch)
    made.save(args.output)
    s = made.stats
    print(f"wrote {args.output}: {s['triangles']:,} triangles, {len(made.vertices):,} vertices")
    if args.stats:
        print(
            f"cells {'x'.join(map(str, s['cells']))} ({s['cell_size']:.3g} each), blocks {s['blocks']}, "
            f"cells sampled {s['cells_tested']:,}, vertices not moved onto the surface {s['unprojected']:,}, "
            f"tube fans {s['tube_fans']:,}, faces lost {s['faces_lost'] + s['quads_dropped']:,}\n"
            f"time: compile {s['compile_s']:.3f} s, blocks {s['blocks_s']:.3f} s, assemble {s['assemble_s']:.3f} s, "
            f"total {s['total_s']:.3f} s"
        )
    return 0


def _sample(args) -> int:
    import re

    from fsurf.app.sampling import is_mesh_file, mesh_distance_to_file, sample_to_file
    from fsurf.lang.parse import parse
    from fsurf.scene import Scene, scene_from_text

    parts = re.split(r"\s*[x,]\s*", args.grid.strip())
    if len(parts) not in (1, 3) or not all(p.isdigit() for p in parts):
        raise FsurfError(f"--grid takes N or NxNxN (whole numbers), got '{args.grid}'")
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

    path = Path(args.script)
    try:
        text = path.read_text()
    except OSError as err:
        raise FsurfError(f"cannot read '{path}': {err.strerror}") from None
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

    path = Path(args.script)
    try:
        text = path.read_text()
    except OSError as err:
        raise FsurfError(f"cannot read '{path}': {err.strerror}") from None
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


def main(argv: list[str] | None = None) -> int:
    """The `fsurf` command; returns the exit status (2 for user errors, 130 for Ctrl-C)."""
    argv = sys.argv[1:] if argv is None else argv
    parser = _parser()
    args = parser.parse_args(_join_values(argv))
    try:
        if args.command == "render":
            return _render(args)
        if args.command == "run":
            return _run(args)
        if args.command == "animate":
            return _animate(args)
        if args.command == "sample":
            return _sample(args)
        if args.command == "mesh":
            return _mesh(args)
        if args.command == "bench":
            from bench.runner import from_args

            return from_args(args)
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
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


def add_dispatch_arguments(parser) -> None:
    """--workers and --scheduler for a command that renders many frames or tiles."""
    from fsurf.app.batch import SCHEDULER_ENV

    parser.add_argument(
        "--workers", type=int, metavar="N", help="local worker processes (default: one per core; 1: this process)"
    )
    parser.add_argument(
        "--scheduler",
        metavar="tcp://HOST:PORT",
        help=f"run on a Dask distributed cluster instead (default: ${SCHEDULER_ENV} if set)",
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
