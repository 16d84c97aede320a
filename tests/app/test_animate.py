"""fsurf.animate: the frame plan, frames equal to single renders, resuming, previews, the CLI and `fsurf run`."""

from __future__ import annotations

import dataclasses
import math
import os
import subprocess
import sys

import numpy as np
import OpenImageIO as oiio
import pytest

import fsurf
from fsurf import image
from fsurf.app import animate
from fsurf.app.script import run_script
from fsurf.errors import FsurfError
from fsurf.lang.statements import Sweep
from fsurf.scene import scene_from_text

SPHERE = "size 32x32\na := 1\nx^2 + y^2 + z^2 = 4 + 5 a^2 + 2 y z\n"  # not round, so the turntable shows


def sweep(name="a", start=0.0, end=1.0, ease="linear") -> Sweep:
    return Sweep(name, start, end, ease, 1, 1)


def frame_files(folder) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("f_"))


# ---- the plan -----------------------------------------------------------------------


def test_linear_sweeps_reach_both_ends_and_turntables_do_not_repeat_their_first_frame():
    assert animate.sweep_values(sweep(), 5) == [0.0, 0.25, 0.5, 0.75, 1.0]
    assert animate.sweep_values(sweep(start=2.0, end=-2.0), 3) == [2.0, 0.0, -2.0]
    assert animate.sweep_values(sweep(), 1) == [0.0]
    assert animate.sweep_values(sweep("theta", 0, 360), 4) == [0.0, 90.0, 180.0, 270.0]
    assert animate.sweep_values(sweep("phi", 30, -690), 4) == [30.0, -150.0, -330.0, -510.0]  # two turns
    assert animate.sweep_values(sweep("theta", 0, 180), 3) == [0.0, 90.0, 180.0]  # not a loop
    assert animate.sweep_values(sweep("a", 0, 360), 3) == [0.0, 180.0, 360.0]  # a parameter never loops


def test_eases():
    ts = np.linspace(0, 1, 11)
    for kind, formula in (
        ("in-out", lambda t: (1 - math.cos(math.pi * t)) / 2),
        ("in", lambda t: 1 - math.cos(math.pi * t / 2)),
        ("out", lambda t: math.sin(math.pi * t / 2)),
    ):
        values = animate.sweep_values(sweep(start=10.0, end=20.0, ease=kind), 11)
        assert values[0] == 10.0 and values[-1] == 20.0  # exact ends
        assert values == pytest.approx([10 + 10 * formula(t) for t in ts], abs=1e-12)
        assert np.all(np.diff(values) > 0)
    linear = np.array(animate.sweep_values(sweep(), 11))
    assert np.all(np.array(animate.sweep_values(sweep(ease="in"), 11))[1:-1] < linear[1:-1])
    assert np.all(np.array(animate.sweep_values(sweep(ease="out"), 11))[1:-1] > linear[1:-1])
    smooth = animate.sweep_values(sweep(ease="in-out"), 11)
    first, middle, last = smooth[1] - smooth[0], smooth[6] - smooth[5], smooth[10] - smooth[9]
    assert first < 0.2 * middle and first == pytest.approx(last)  # starts and ends slowly


def test_frame_texts_reproduce_every_value_exactly():
    text = (
        "a := 1\nx^2 + y^2 + z^2 = a\nanimate a from 0.1 to 0.7 ease, theta from 1/3 to 2, fov from 20 to 30, frames 7"
    )
    plan = animate.make_plan(text, "out/f_%04d.png")
    assert len(plan.frames) == 7 and len({f.key for f in plan.frames}) == 7
    for frame in plan.frames:
        scene = scene_from_text(frame.text)
        assert scene.env.parameters["a"] == frame.values["a"]
        assert (scene.camera.theta, scene.camera.fov) == (frame.values["theta"], frame.values["fov"])
        assert frame.text.startswith(text)
    assert [f.path for f in plan.frames[:2]] == ["out/f_0000.png", "out/f_0001.png"]


def test_frame_file_patterns(tmp_path):
    assert animate.frame_path("o/f_%04d.png", 7) == "o/f_0007.png"
    assert animate.frame_path("o/f_{n}.exr", 12) == "o/f_12.exr"
    assert animate.output_pattern(str(tmp_path)) == str(tmp_path / "frame_%04d.png")
    assert animate.preview_path("o/frame_%04d.png", ".gif") == os.path.join("o", "frame.gif")
    assert animate.preview_path("o/%04d.png", "_sheet.png") == os.path.join("o", "animation_sheet.png")
    with pytest.raises(FsurfError, match="has no frame number: write it like out/frame_%04d.png"):
        animate.output_pattern("out/frame.png")
    with pytest.raises(FsurfError, match="unknown image format '.bmp'"):
        animate.output_pattern("out/frame_%04d.bmp")


def test_a_script_needs_exactly_one_animate_statement_after_its_equation():
    with pytest.raises(FsurfError, match="has no animate statement: add one such as animate theta from 0 to 360"):
        animate.make_plan(SPHERE, "f_%d.png")
    with pytest.raises(FsurfError, match=r"has 2 animate statements \(lines 4, 5\)"):
        animate.make_plan(SPHERE + "animate a from 0 to 1\nanimate theta from 0 to 360\n", "f_%d.png")
    with pytest.raises(FsurfError) as info:
        animate.make_plan("a := 1\nanimate a from 0 to 1\nx^2 + y^2 + z^2 = a\n", "f_%d.png")
    assert "there is no equation to animate yet" in info.value.message and info.value.line == 2


# ---- rendering ------------------------------------------------------------------------


def test_frame_k_equals_a_single_render_with_the_kth_values(tmp_path):
    text = SPHERE + "animate a from 0 to 1, theta from 0 to 360, frames 4\n"
    plan = animate.make_plan(text, str(tmp_path / "f_%04d.exr"))
    outcome = animate.run(plan, workers=1, preview=None, sheet=None)
    assert (
        outcome.rendered == [0, 1, 2, 3]
        and outcome.skipped == []
        and frame_files(tmp_path)
        == [
            "f_0000.exr",
            "f_0001.exr",
            "f_0002.exr",
            "f_0003.exr",
        ]
    )
    scene = scene_from_text(SPHERE)
    start = animate.eye_angles(scene)["theta"]  # an eye camera turns from its own direction
    for k in range(4):
        with_a = dataclasses.replace(scene, env=scene.env.with_parameter("a", k / 3))
        expected = fsurf.render(with_a, theta=start + 90.0 * k)
        written = image.read(tmp_path / f"f_{k:04d}.exr")
        rgba = written.pixels[..., [written.channels.index(c) for c in "RGBA"]]
        depth = written.pixels[..., written.channels.index("Z")]
        assert np.array_equal(rgba, expected.rgba)
        assert np.array_equal(depth, expected.depth.astype(np.float32))
        assert written.metadata["fsurf:frame"] == str(k)
    first, second = (image.read(tmp_path / f"f_{k:04d}.exr").pixels for k in (0, 1))
    assert not np.array_equal(first, second)  # the sweep shows


@pytest.mark.parametrize("camera", ["", "eye 3, -2, 4\nlook_at 0.5, 0, 0\n"])
def test_a_turntable_starts_from_the_eye(camera):
    """Frame 0 of a theta sweep on an eye camera is the eye's own view: same place, same distance."""
    text = SPHERE + camera + "animate theta from 0 to 360, phi from 0 to 10, frames 4\n"
    scene = scene_from_text(text)
    first = scene_from_text(animate.make_plan(text, "f_%04d.png").frames[0].text)
    np.testing.assert_allclose(first.camera.basis()[0], scene.camera.basis()[0], atol=1e-9)
    np.testing.assert_allclose(first.camera.look_at, scene.camera.look_at)


def test_resume_renders_only_missing_or_changed_frames(tmp_path):
    pattern = str(tmp_path / "f_%04d.png")
    plan = animate.make_plan(SPHERE + "animate a from 0 to 1, frames 5\n", pattern)
    assert animate.run(plan, workers=1, preview=None, sheet=None).rendered == [0, 1, 2, 3, 4]
    kept = {k: (tmp_path / f"f_{k:04d}.png").stat().st_mtime_ns for k in (0, 2, 4)}
    (tmp_path / "f_0001.png").unlink()
    (tmp_path / "f_0003.png").unlink()
    outcome = animate.run(plan, workers=1, preview=None, sheet=None)
    assert (outcome.rendered, outcome.skipped) == ([1, 3], [0, 2, 4])
    assert {k: (tmp_path / f"f_{k:04d}.png").stat().st_mtime_ns for k in kept} == kept  # untouched
    assert "2 of 5 frames rendered" in outcome.summary() and "3 up to date, skipped" in outcome.summary()
    assert animate.run(plan, workers=1, preview=None, sheet=None).rendered == []
    assert animate.run(plan, workers=1, preview=None, sheet=None, force=True).rendered == [0, 1, 2, 3, 4]
    changed = animate.make_plan(
        SPHERE.replace("size 32x32", "size 32x24") + "animate a from 0 to 1, frames 5\n", pattern
    )
    assert animate.run(changed, workers=1, preview=None, sheet=None).rendered == [0, 1, 2, 3, 4]
    # a frame from another scene (or a file that is no frame) is rendered again
    image.write(tmp_path / "f_0002.png", np.zeros((4, 4, 4), np.float32))
    assert animate.run(changed, workers=1, preview=None, sheet=None).rendered == [2]


def test_changed_data_files_change_every_frame_key(tmp_path, monkeypatch):
    """A frame's key covers the bytes of the data files it reads (not rendered here: a fourier kernel
    compiles for seconds; a changed key re-renders its frame, as the resume test shows)."""
    monkeypatch.chdir(tmp_path)
    grid = np.linspace(-1, 1, 8)
    x, y, z = np.meshgrid(grid, grid, grid, indexing="ij")
    np.save("blob.npy", x**2 + y**2 + z**2)
    text = "size 24x24\nbounds -1:1\nr := 0.5\nfourier(blob.npy, box=-1:1) = r\nanimate r from 0.3 to 0.6, frames 3\n"

    def keys():
        return [f.key for f in animate.make_plan(text, "frames/f_%04d.png").frames]

    before = keys()
    assert keys() == before
    np.save("blob.npy", x**2 + y**2 + 0.5 * z**2)  # same name and size, other bytes
    after = keys()
    assert len(set(after)) == 3 and not set(after) & set(before)


def test_ctrl_c_keeps_every_finished_frame_whole(tmp_path):
    plan = animate.make_plan(SPHERE + "animate a from 0 to 1, frames 4\n", str(tmp_path / "f_%04d.png"))

    def stop_at_the_second(done, total):
        if done == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        animate.run(plan, workers=1, progress=stop_at_the_second)
    assert sorted(os.listdir(tmp_path)) == ["f_0000.png"]  # whole, no temporary files, no previews
    assert animate.existing_key(str(tmp_path / "f_0000.png")) == plan.frames[0].key
    assert animate.run(plan, workers=1, preview=None, sheet=None).rendered == [1, 2, 3]


def test_preview_gif_and_contact_sheet(tmp_path):
    plan = animate.make_plan(SPHERE + "animate theta from 0 to 360, frames 5, fps 10\n", str(tmp_path / "f_%04d.png"))
    outcome = animate.run(plan, workers=1)
    assert outcome.preview == str(tmp_path / "f.gif") and outcome.sheet == str(tmp_path / "f_sheet.png")
    gif = oiio.ImageInput.open(outcome.preview)
    subimages = 0
    while gif.seek_subimage(subimages, 0):
        subimages += 1
    gif.seek_subimage(0, 0)
    spec = gif.spec()
    attributes = {a.name: a.value for a in spec.extra_attribs}
    gif.close()
    assert subimages == 5 and (spec.width, spec.height) == (32, 32)
    assert attributes["FramesPerSecond"][0] / attributes["FramesPerSecond"][1] == 10
    sheet = image.read(outcome.sheet)
    gap = animate.SHEET_GAP
    assert sheet.pixels.shape[:2] == (2 * 32 + 3 * gap, 3 * 32 + 4 * gap)  # 3 columns, 2 rows
    # a resumed run still previews every frame
    (tmp_path / "f_0002.png").unlink()
    os.remove(outcome.preview)
    assert animate.run(plan, workers=1, sheet=None).rendered == [2] and os.path.isfile(outcome.preview)


def test_contact_sheet_layout():
    assert animate.sheet_layout(5)[1:] == (3, 2)
    indices, columns, rows = animate.sheet_layout(1000)
    assert len(indices) == animate.SHEET_MAX_FRAMES and indices[0] == 0 and indices[-1] == 999
    assert (columns, rows) == (10, 10)
    assert animate.thumbnail_size(32, 24) == (32, 24) and animate.thumbnail_size(512, 256) == (128, 64)


def test_run_script_renders_its_animate_statements(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    seen = []
    text = SPHERE + "animate a from 0 to 1, frames 2\nsave one.png\n"
    written = run_script(text, source="scene.fsurf", on_animation=seen.append, workers=1)
    assert [path for path, _ in written] == ["one.png"]
    assert sorted(os.listdir("scene_frames")) == ["frame.gif", "frame_0000.png", "frame_0001.png", "frame_sheet.png"]
    assert seen[0].rendered == [0, 1]
    run_script(SPHERE + "animate a from 0 to 1, frames 3\n", default_output="o/f_{n}.png", workers=1)
    assert sorted(os.listdir("o")) == ["f.gif", "f_0.png", "f_1.png", "f_2.png", "f_sheet.png"]


# ---- the command line -------------------------------------------------------------------


def fsurf_cli(*args, cwd):
    return subprocess.run([sys.executable, "-m", "fsurf", *args], capture_output=True, text=True, cwd=cwd, timeout=300)


def test_cli_animate_writes_frames_previews_and_resumes(tmp_path):
    (tmp_path / "spin.fsurf").write_text(SPHERE + "animate theta from 0 to 360, frames 4\n")
    done = fsurf_cli("animate", "spin.fsurf", "-o", "out/f_%04d.png", "--workers", "1", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    expected = ["f.gif", "f_0000.png", "f_0001.png", "f_0002.png", "f_0003.png", "f_sheet.png"]
    assert sorted(os.listdir(tmp_path / "out")) == expected
    assert "4 of 4 frames rendered to out/f_%04d.png" in done.stdout and "preview: out/f.gif" in done.stdout
    (tmp_path / "out" / "f_0001.png").unlink()
    again = fsurf_cli(
        "animate", "spin.fsurf", "-o", "out/f_%04d.png", "--workers", "1", "--preview", "none", cwd=tmp_path
    )
    assert again.returncode == 0 and "1 of 4 frames rendered" in again.stdout and "3 up to date" in again.stdout


def test_cli_animate_errors_exit_2_with_one_message(tmp_path):
    (tmp_path / "bad.fsurf").write_text("a := 1\nx^2 + y^2 + z^2 = a\nanimate a from 0 to 1, frames 0\n")
    done = fsurf_cli("animate", "bad.fsurf", "-o", "out/f_%04d.png", cwd=tmp_path)
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert done.stderr.splitlines() == [
        "error: bad.fsurf: line 3, column 31: frames must be a whole number from 1 to 100000, got 0",
        "  animate a from 0 to 1, frames 0",
        "                                ^",
    ]
    assert not (tmp_path / "out").exists()
