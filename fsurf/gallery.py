"""gallery scripts → images, a README.md table and a self-contained index.html.

`fsurf gallery [DIR]` renders every `*.fsurf` script in DIR (default: the
project's `gallery/`), one scene each, into DIR/images/, in worker processes
when there are cores for them. A scene is rendered again only when its
script, the data files it names, or the fsurf version changed since its image
was made: `images/manifest.json` keeps a key per scene.
"""

from __future__ import annotations

import base64
import concurrent.futures
import hashlib
import html
import json
import multiprocessing
import os
import re
from dataclasses import dataclass
from pathlib import Path

from fsurf import __version__

DATA_FILE = re.compile(r"[\w./-]+\.npz?\b")


@dataclass
class Entry:
    """One gallery scene and what its last render measured."""

    name: str
    description: str
    equation: str
    method: str
    march_s: float
    evals_per_ray: float
    size: str
    key: str


def default_folder() -> Path:
    return Path(__file__).resolve().parent.parent / "gallery"


def scene_key(script: Path) -> str:
    """What a scene's image depends on: the script, the data files it names, and fsurf's version."""
    h = hashlib.sha256(__version__.encode())
    text = script.read_bytes()
    h.update(text)
    for name in sorted(set(DATA_FILE.findall(text.decode(errors="replace")))):
        path = script.parent / name
        if path.exists():
            h.update(path.read_bytes())
    return h.hexdigest()[:24]


def description(text: str) -> str:
    """The script's leading comment, joined into one paragraph."""
    lines = []
    for line in text.splitlines():
        if not line.startswith("#"):
            break
        lines.append(line.lstrip("# ").strip())
    return " ".join(lines)


def make_data(script: Path) -> None:
    """Run the script's `# data: fsurf sample ...` lines whose output file is missing.

    The gallery's data files are made by commands anyone can rerun, from the
    script's own folder, never checked in by hand.
    """
    import shlex

    from fsurf import cli
    from fsurf.errors import FsurfError

    for line in script.read_text().splitlines():
        if not line.startswith("# data: fsurf sample "):
            continue
        args = shlex.split(line[len("# data: fsurf ") :])
        output = script.parent / args[args.index("-o") + 1]
        if output.exists():
            continue
        output.parent.mkdir(parents=True, exist_ok=True)
        cwd = os.getcwd()
        os.chdir(script.parent)
        try:
            if cli.main(args) != 0:
                raise FsurfError(f"{script.name}: '{line[8:]}' failed")
        finally:
            os.chdir(cwd)


def render_script(script: Path, output: Path, size: tuple[int, int] | None = None) -> Entry:
    """Render the final scene of one script to `output` (its `save` statements are ignored)."""
    from fsurf.render import render_scene, scene_from_text

    make_data(script)
    text = script.read_text()
    cwd = os.getcwd()
    os.chdir(script.parent)  # data files are named relative to the script
    try:
        scene = scene_from_text(text, source=str(script))
        if size is not None:
            scene = scene.set("size", size)
        result = render_scene(scene)
    finally:
        os.chdir(cwd)
    result.save(output)
    return Entry(
        name=script.stem,
        description=description(text),
        equation=scene.equation.text,
        method=scene.method,
        march_s=result.stats["march_s"],
        evals_per_ray=result.stats["evals_per_ray_mean"],
        size=f"{scene.width}x{scene.height}",
        key=scene_key(script),
    )


def _worker_init():
    os.environ["NUMBA_NUM_THREADS"] = "1"  # one process per core instead


def build(folder: Path | None = None, *, force: bool = False, jobs: int | None = None, log=print) -> list[str]:
    """Render what changed, then write the index; returns the names of the scenes rendered."""
    folder = Path(folder) if folder is not None else default_folder()
    scripts = sorted(folder.glob("*.fsurf"))
    if not scripts:
        from fsurf.errors import FsurfError

        raise FsurfError(f"no .fsurf scripts in '{folder}'")
    images = folder / "images"
    images.mkdir(exist_ok=True)
    manifest_path = images / "manifest.json"
    manifest = json.loads(manifest_path.read_text()) if manifest_path.exists() else {}
    for script in scripts:
        make_data(script)  # before the keys: they hash the data
    todo = [
        s
        for s in scripts
        if force or manifest.get(s.stem, {}).get("key") != scene_key(s) or not (images / f"{s.stem}.png").exists()
    ]
    jobs = max(1, min(jobs or os.cpu_count() or 1, len(todo)))
    entries = {}
    if jobs == 1:
        for script in todo:
            entries[script.stem] = render_script(script, images / f"{script.stem}.png")
            log(f"rendered {script.stem}")
    elif todo:
        context = multiprocessing.get_context("spawn")  # numba's threads do not survive fork
        with concurrent.futures.ProcessPoolExecutor(jobs, mp_context=context, initializer=_worker_init) as pool:
            futures = {pool.submit(render_script, s, images / f"{s.stem}.png"): s for s in todo}
            for future in concurrent.futures.as_completed(futures):
                entry = future.result()
                entries[entry.name] = entry
                log(f"rendered {entry.name}")
    for name, entry in entries.items():
        manifest[name] = entry.__dict__
    names = {s.stem for s in scripts}
    manifest = {k: v for k, v in sorted(manifest.items()) if k in names}
    manifest_path.write_text(json.dumps(manifest, indent=1) + "\n")
    write_index(folder, [Entry(**manifest[s.stem]) for s in scripts])
    return sorted(entries)


def write_index(folder: Path, entries: list[Entry]) -> None:
    """gallery/README.md (a table of thumbnails) and gallery/index.html (a contact sheet)."""
    rows = [
        "# fsurf gallery",
        "",
        "Every image is rendered by `fsurf gallery` from the script beside it; times are the",
        "march on the machine that last rendered it.",
        "",
        "| image | scene | equation | method | march | evaluations per ray |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for e in entries:
        equation = e.equation.replace("|", "\\|")
        rows.append(
            f'| <img src="images/{e.name}.png" width="160"> | **{e.name}** ({e.size}): {e.description} '
            f"| `{equation}` | {e.method} | {e.march_s:.3f} s | {e.evals_per_ray:.1f} |"
        )
    (folder / "README.md").write_text("\n".join(rows) + "\n")

    cards = []
    for e in entries:
        data = base64.b64encode((folder / "images" / f"{e.name}.png").read_bytes()).decode()
        cards.append(
            f'<figure><img src="data:image/png;base64,{data}" alt="{html.escape(e.name)}">'
            f"<figcaption><b>{html.escape(e.name)}</b><br><code>{html.escape(e.equation)}</code><br>"
            f"{html.escape(e.method)}, {e.march_s:.3f} s, {e.evals_per_ray:.1f} evaluations per ray"
            f"</figcaption></figure>"
        )
    page = (
        "<!doctype html><html><head><meta charset='utf-8'><title>fsurf gallery</title><style>"
        "body{font-family:sans-serif;background:#1d1f21;color:#ddd;margin:2em}"
        "main{display:grid;grid-template-columns:repeat(auto-fill,minmax(260px,1fr));gap:1.2em}"
        "figure{margin:0;background:#2a2c2e;padding:.6em;border-radius:6px}"
        "img{width:100%;background:repeating-conic-gradient(#333 0 25%,#3a3a3a 0 50%) 0 0/16px 16px}"
        "figcaption{font-size:.8em;margin-top:.4em;word-break:break-word}code{color:#f0c674}"
        "</style></head><body><h1>fsurf gallery</h1><main>" + "".join(cards) + "</main></body></html>\n"
    )
    (folder / "index.html").write_text(page)
