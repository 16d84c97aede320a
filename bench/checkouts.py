"""two (or more) checkouts of fsurf → march seconds of the same scene, in fresh processes taken in turns.

    python -m bench.checkouts OLD NEW [--scene eggcrate|lattice|torus] [--method certified] [--threads N] [--runs 5]

OLD and NEW are folders holding an fsurf checkout (`git worktree add /tmp/old
<commit>`). Each run is a fresh process that imports fsurf from one of them
(PYTHONPATH, started outside both: `python -m` would put the current folder
first and both arms would run the same code), renders the scene once to
compile or load, then five times, and reports the median `stats["march_s"]`.
The checkouts take turns, the order rotating each round, because this
machine's speed drifts by tens of percent within an hour: only runs close in
time compare. Prints each checkout's median over the runs, its range, and the
ratio to the first.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from bench.hard_scenes import TIMED

SCENES = {  # name → (equation, render options): the issue 16 timings' scenes (bench.hard_scenes) and a polynomial one
    "eggcrate": TIMED["bounded eggcrate 500²"],
    "lattice": TIMED["lattice in a sphere 512²"],
    "torus": ("(x^2+y^2+z^2+3)^2 = 16(x^2+y^2)", dict(width=500, height=500, bounds=(-5, 5), eye=(12, 9, 15))),
}

_RUN = """
import json, statistics, sys
import fsurf
text, view = json.loads(sys.argv[1])
fsurf.render(text, **view)
times = [fsurf.render(text, **view).stats["march_s"] for _ in range(5)]
print(json.dumps([fsurf.__file__, statistics.median(times)]))
"""


def one_run(checkout: Path, text: str, view: dict, threads: int | None) -> float:
    """The median march seconds of five renders in a fresh process importing fsurf from `checkout`."""
    env = dict(os.environ, PYTHONPATH=str(checkout))
    if threads:
        env["NUMBA_NUM_THREADS"] = str(threads)
    with tempfile.TemporaryDirectory() as outside:
        done = subprocess.run(
            [sys.executable, "-c", _RUN, json.dumps([text, view])],
            cwd=outside, env=env, capture_output=True, text=True, check=True,
        )  # fmt: skip
    where, seconds = json.loads(done.stdout.splitlines()[-1])
    if not Path(where).resolve().is_relative_to(checkout.resolve()):
        raise SystemExit(f"{checkout} was not the fsurf imported ({where})")
    return seconds


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.checkouts", description=__doc__.splitlines()[0])
    parser.add_argument("checkouts", nargs="+", type=Path)
    parser.add_argument("--scene", choices=sorted(SCENES), default="eggcrate")
    parser.add_argument("--method", default="certified")
    parser.add_argument("--threads", type=int, default=None, help="NUMBA_NUM_THREADS (default: numba's)")
    parser.add_argument("--runs", type=int, default=5, help="processes per checkout (default: 5)")
    args = parser.parse_args(argv)
    text, view = SCENES[args.scene]
    view = dict(view, method=args.method)
    times = {c: [] for c in args.checkouts}
    for k in range(args.runs):
        order = args.checkouts[k % len(args.checkouts) :] + args.checkouts[: k % len(args.checkouts)]
        for checkout in order:
            times[checkout].append(one_run(checkout, text, view, args.threads))
    first = statistics.median(times[args.checkouts[0]])
    print(f"{args.scene} ({args.method}), threads {args.threads or 'numba default'}, {args.runs} runs each:")
    for checkout, values in times.items():
        median = statistics.median(values)
        print(f"  {checkout}: march {median:.4f} s (runs {min(values):.3f}-{max(values):.3f}), × {median / first:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
