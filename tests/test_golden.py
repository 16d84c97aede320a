"""Golden images: small renders of gallery scenes compared with OpenImageIO.

Each scene is rendered at 96×96 from its gallery script and compared with
tests/golden/ by `ImageBufAlgo.compare`: a pixel fails when a channel differs
by more than FAIL_THRESHOLD, and the test fails when more than the scene's
allowed share of pixels fail. On failure the new image and a difference image
(×10) are written to tests/output/golden/ so the change can be seen. After an
intended change to shading or marching, look at those images, then run
`pytest tests/test_golden.py --update-golden` and commit the new goldens.

The scenes cover every method (newton, monotone, robust), bounded and
unbounded scenes, supersampling, custom colours, and EXR output (Z, N, P).
"""

import shutil
from pathlib import Path

import pytest

from fsurf import image
from fsurf.app.gallery import render_script

ROOT = Path(__file__).resolve().parent.parent
GOLDEN = ROOT / "tests" / "golden"
OUTPUT = ROOT / "tests" / "output" / "golden"
SIZE = (96, 96)
FAIL_THRESHOLD = 0.02  # per channel, linear units (Z, N and P in world units)

# scene → (file type, share of pixels allowed past the threshold)
SCENES = {
    "fig1a-newton": (".png", 0.02),  # classic Newton is chaotic near its artefacts: allow more
    "fig2a-monotone": (".png", 0.005),
    "fig3-robust": (".png", 0.002),  # bounded, aa 3
    "torus": (".png", 0.002),  # orbit camera, aa 2
    "heart": (".png", 0.002),  # custom colours, z up
    "sphere": (".exr", 0.002),  # EXR with Z, N and P
}


@pytest.mark.parametrize("name", SCENES)
def test_golden_image(name, update_golden):
    ext, allowed = SCENES[name]
    OUTPUT.mkdir(parents=True, exist_ok=True)
    new = OUTPUT / f"{name}{ext}"
    render_script(ROOT / "gallery" / f"{name}.fsurf", new, size=SIZE)
    golden = GOLDEN / f"{name}{ext}"
    if update_golden:
        GOLDEN.mkdir(exist_ok=True)
        shutil.copyfile(new, golden)
        pytest.skip(f"wrote {golden.relative_to(ROOT)}")
    assert golden.exists(), f"no golden image {golden.relative_to(ROOT)}: run pytest --update-golden"
    rendered, kept = image.read(new), image.read(golden)
    # the golden's own channels, by name: a channel added since (EXR's evals, the marcher's work) is not compared
    pixels = rendered.pixels[..., [rendered.channels.index(c) for c in kept.channels]]
    result = image.compare(pixels, kept.pixels, failthresh=FAIL_THRESHOLD)
    if result.fail_fraction > allowed:
        diff = OUTPUT / f"{name}.diff.png"
        image.write_difference(diff, new, golden)
        pytest.fail(
            f"{name}: {100 * result.fail_fraction:.2f}% of pixels differ by more than {FAIL_THRESHOLD} "
            f"(allowed {100 * allowed:.2f}%); see {new.relative_to(ROOT)} and {diff.relative_to(ROOT)}. "
            f"{result.summary()}"
        )


def test_golden_files_are_small():
    for path in GOLDEN.iterdir():
        assert path.stat().st_size < 200_000, path
