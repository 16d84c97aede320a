"""Golden images: small renders of gallery scenes compared with tests/golden/.

Each scene is a gallery script (with a statement or two added for some),
rendered small and compared in three ways:

- hit or miss: no pixel's coverage (alpha) may change except on the
  silhouettes, the pixels whose 3×3 neighbourhood in the golden image is
  neither all hit nor all empty; a hole in a surface or a speck beside it
  fails, however few;
- colour: OpenImageIO's `compare`: a pixel fails when a channel differs by
  more than FAIL_THRESHOLD, and the test fails when more than the scene's
  allowed share of pixels fail (classic Newton's chaotic fringes are allowed
  a little more than the others);
- EXR depth and positions relatively (RELATIVE of the value; P of the
  scene's size), normals to ABSOLUTE, where both images hit.

On failure the new image and a difference image (×10) are written to
tests/output/golden/. After an intended change to shading or marching, look
at those images, then run `pytest tests/test_golden.py --update-golden`
and commit the new goldens (look at them first: never to make an unexplained
difference go away).

The scenes cover every method (newton, monotone, robust marching, the
polynomial solver and the same scene marched with `set polynomial=0`,
certified), bounded and unbounded scenes, supersampling, custom colours and
EXR output (Z, N, P).
"""

import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from fsurf import image
from fsurf.app.gallery import render_script
from fsurf.scene import scene_from_text

ROOT = Path(__file__).resolve().parent.parent
GOLDEN = ROOT / "tests" / "golden"
OUTPUT = ROOT / "tests" / "output" / "golden"
FAIL_THRESHOLD = 0.02  # per colour channel, linear units
COVERAGE = 0.5 / 255  # an alpha change past half an 8-bit step is a change of coverage
RELATIVE = 1e-6  # EXR Z (and P, of the scene size): float32 rounds at 6e-8, a marcher's tol is 1e-9 S
ABSOLUTE = 1e-5  # EXR normals, unit vectors


@dataclass(frozen=True)
class Golden:
    script: str  # gallery/<script>.fsurf
    ext: str
    allowed: float  # the share of pixels whose colour may fail
    extra: str = ""  # statements appended to the script
    size: int = 96


SCENES = {
    "fig1a-newton": Golden("fig1a-newton", ".png", 0.005),
    # classic Newton's far roots all over the eggcrate: chaotic, so larger (a Newton miss that never
    # converges stops at max_steps: 500 gives the image of 10 000 but one pixel, in a twentieth of the time)
    "fig3-newton": Golden("fig3-robust", ".png", 0.005, "method newton\nset max_steps=500\naa 1", size=128),
    "fig2a-monotone": Golden("fig2a-monotone", ".png", 0.005),
    "fig3-robust": Golden("fig3-robust", ".png", 0.002),  # bounded, marched, aa 3
    "fig3-certified": Golden("fig3-robust", ".png", 0.002, "method certified"),
    "torus": Golden("torus", ".png", 0.002),  # the polynomial solver, orbit camera, aa 2
    "torus-marched": Golden("torus", ".png", 0.002, "set polynomial=0"),  # the same torus, marched
    "heart": Golden("heart", ".png", 0.002),  # custom colours, z up
    "sphere": Golden("sphere", ".exr", 0.002),  # EXR with Z, N and P
}


def render_golden(name: str, g: Golden, output: Path) -> float:
    """Render the scene to `output`; returns its size (the scale of its positions)."""
    script = ROOT / "gallery" / f"{g.script}.fsurf"
    if g.extra:  # the script with the statements added, beside the output (these scenes read no data files)
        text = f"{script.read_text().rstrip()}\n{g.extra}\n"
        script = OUTPUT / f"{name}.fsurf"
        script.write_text(text)
    render_script(script, output, size=(g.size, g.size))
    return scene_from_text(script.read_text()).size()


def silhouettes(alpha: np.ndarray) -> np.ndarray:
    """Pixels whose 3×3 neighbourhood (this one included) holds both a pixel not fully covered and one
    not empty: where a surface's edge passes, or a partly covered pixel."""
    covered, full = alpha > COVERAGE, alpha >= 1 - COVERAGE
    h, w = alpha.shape
    pad_any, pad_full = np.pad(covered, 1, mode="edge"), np.pad(full, 1, mode="edge")
    some = np.zeros((h, w), bool)
    every = np.ones((h, w), bool)
    for dy in range(3):
        for dx in range(3):
            some |= pad_any[dy : dy + h, dx : dx + w]
            every &= pad_full[dy : dy + h, dx : dx + w]
    return some & ~every


def coverage_changes(new: np.ndarray, golden: np.ndarray) -> np.ndarray:
    """Pixels whose coverage changed away from the golden image's silhouettes."""
    changed = np.abs(new[..., 3] - golden[..., 3]) > COVERAGE
    return changed & ~silhouettes(golden[..., 3])


def exr_changes(new, golden, channels, size: float) -> dict[str, int]:
    """Pixels hit in both images whose Z (relative), P (of the scene size) or N differ past their bounds;
    a pixel hit in one image and not the other must be on a silhouette (its coverage is checked too)."""
    index = {c: i for i, c in enumerate(channels)}
    z_new, z_old = new[..., index["Z"]], golden[..., index["Z"]]
    both = np.isfinite(z_new) & np.isfinite(z_old)
    out = {"Z hit/miss": int((np.isfinite(z_new) != np.isfinite(z_old))[~silhouettes(golden[..., 3])].sum())}
    out["Z"] = int((np.abs(z_new[both] - z_old[both]) > RELATIVE * np.abs(z_old[both])).sum())
    p = [index[f"P.{a}"] for a in "xyz"]
    out["P"] = int((np.abs(new[..., p] - golden[..., p])[both] > RELATIVE * size).any(axis=-1).sum())
    n = [index[f"N.{a}"] for a in "xyz"]
    out["N"] = int((np.abs(new[..., n] - golden[..., n])[both] > ABSOLUTE).any(axis=-1).sum())
    return out


def fail(name, message, new, golden, pixels):
    """Fail with `message`, beside a difference image of `pixels` (the new and the golden image's
    pixels in the golden's channels: a new image may hold more, such as EXR's evals)."""
    diff = OUTPUT / f"{name}.diff.png"
    image.write_difference(diff, *pixels)
    pytest.fail(f"{name}: {message}; see {new.relative_to(ROOT)} and {diff.relative_to(ROOT)}")


@pytest.mark.parametrize("name", SCENES)
def test_golden_image(name, update_golden):
    g = SCENES[name]
    OUTPUT.mkdir(parents=True, exist_ok=True)
    new = OUTPUT / f"{name}{g.ext}"
    size = render_golden(name, g, new)
    golden = GOLDEN / f"{name}{g.ext}"
    if update_golden:
        GOLDEN.mkdir(exist_ok=True)
        shutil.copyfile(new, golden)
        pytest.skip(f"wrote {golden.relative_to(ROOT)}")
    assert golden.exists(), f"no golden image {golden.relative_to(ROOT)}: run pytest --update-golden"
    got, want = image.read(new), image.read(golden)
    # the golden's own channels, by name: a channel added since (EXR's evals, the marcher's work) is not compared
    got.pixels = got.pixels[..., [got.channels.index(c) for c in want.channels]]
    got.channels = list(want.channels)
    pixels = (got.pixels, want.pixels)
    assert got.pixels.shape == want.pixels.shape
    holes = coverage_changes(got.pixels, want.pixels)
    if holes.any():
        fail(name, f"{holes.sum()} pixels hit or miss differently away from silhouettes, e.g. (row, column) "
             f"{np.argwhere(holes)[:5].tolist()}", new, golden, pixels)  # fmt: skip
    if g.ext == ".exr":
        changes = exr_changes(got.pixels, want.pixels, got.channels, size)
        if any(changes.values()):
            fail(name, f"EXR channels differ where both images hit: {changes}", new, golden, pixels)
    result = image.compare(got.pixels[..., :4], want.pixels[..., :4], failthresh=FAIL_THRESHOLD)
    if result.fail_fraction > g.allowed:
        fail(name, f"{100 * result.fail_fraction:.2f}% of pixels differ by more than {FAIL_THRESHOLD} "
             f"(allowed {100 * g.allowed:.2f}%). {result.summary()}", new, golden, pixels)  # fmt: skip


def test_golden_files_are_small():
    for path in GOLDEN.iterdir():
        assert path.stat().st_size < 200_000, path


def test_the_comparison_sees_a_hole_and_a_shifted_depth():
    """What the checks above must catch: one dropped pixel inside a surface, and depth moved by 1e-5
    of itself; a silhouette moved by a pixel is allowed."""
    alpha = np.zeros((12, 12), np.float32)
    alpha[3:9, 3:9] = 1
    rgba = np.dstack([alpha, alpha, alpha, alpha])
    holed = rgba.copy()
    holed[5, 5] = 0
    assert coverage_changes(holed, rgba).sum() == 1
    moved = rgba.copy()
    moved[3:9, 9] = 1  # the right edge one pixel further
    assert coverage_changes(moved, rgba).sum() == 0
    channels = ["R", "G", "B", "A", "Z", "N.x", "N.y", "N.z", "P.x", "P.y", "P.z"]
    depth = np.where(alpha > 0, 4.5, np.inf).astype(np.float32)[..., None]
    exr = np.concatenate([rgba, depth, np.zeros((12, 12, 6), np.float32)], axis=-1)
    shifted = exr.copy()
    shifted[..., 4] *= 1 + 1e-5
    assert exr_changes(exr, exr, channels, 1.0) == {"Z hit/miss": 0, "Z": 0, "P": 0, "N": 0}
    assert exr_changes(shifted, exr, channels, 1.0)["Z"] == 36
