"""Frames too big for memory: estimated before anything is allocated, tiled on their own or refused with sizes.

The machine's free memory is a stand-in (fsurf.memory.free_memory patched),
so these tests allocate kilobytes, not the gigabytes they describe.
"""

import numpy as np
import pytest

import fsurf
from fsurf import image, memory
from fsurf.app import tiles
from fsurf.errors import FsurfError
from fsurf.render import frame_bytes, render_scene
from fsurf.scene import scene_from_text
from fsurf.ui import cli

SCENE = "x^2 + y^2 + z^2 = 16"
VIEW = ["--size", "70x50", "--eye", "9,6,10"]


def free(monkeypatch, n: int) -> None:
    monkeypatch.setattr(memory, "free_memory", lambda: n)


def test_the_estimate_holds_what_a_render_takes():
    """The per-pixel estimate is above what bench/inputs.py measured, and grows with the pixels and the samples."""
    assert frame_bytes(1024**2) >= 222 * 1024**2  # measured with the PNG written
    assert frame_bytes(1024**2, aa=3) >= 259 * 1024**2
    assert frame_bytes(100, exr=True) > frame_bytes(100)


def test_a_frame_that_does_not_fit_is_refused_before_any_work_with_what_would(monkeypatch):
    free(monkeypatch, 10 * 2**20)  # 6 MiB for a frame: 200x200 needs 9.2 MiB
    with pytest.raises(FsurfError) as err:
        fsurf.render(SCENE, width=200, height=200)
    message = str(err.value)
    assert "200x200 frame needs about 9 MiB and 10 MiB is free" in message
    side = int(message.split("at most about ")[1].split("x")[0])
    assert frame_bytes(side * side) <= 0.6 * 10 * 2**20 < frame_bytes((side + 2) ** 2)
    assert "--tiles" in message
    free(monkeypatch, 20 * 2**20)
    assert fsurf.render(SCENE, width=200, height=200).hit.any()  # with room, the same call renders


def test_the_cli_tiles_a_frame_that_does_not_fit_on_its_own(monkeypatch, tmp_path, capsys):
    free(monkeypatch, 2**20)  # 600 KiB for a frame: 70x50 needs 820 KiB; in 32-pixel tiles it fits
    out = tmp_path / "tiled.png"
    assert cli.main(["render", SCENE, *VIEW, "-o", str(out)]) == 0  # in this process
    assert "70x50 frame needs about 820 KiB and 1 MiB is free: rendering in tiles of 32" in capsys.readouterr().err
    monkeypatch.undo()
    whole = tmp_path / "whole.png"
    render_scene(scene_from_text(f"{SCENE}; size 70x50; eye 9,6,10")).save(whole)
    tiled = image.read(out).pixels
    assert (tiled[..., 3] > 0).any()
    np.testing.assert_array_equal(tiled, image.read(whole).pixels)


def test_the_cli_refuses_an_image_that_fits_in_no_tiles(monkeypatch, tmp_path, capsys):
    free(monkeypatch, 100 * 2**10)
    out = tmp_path / "never.png"
    assert cli.main(["render", SCENE, *VIEW, "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "in tiles it does not fit either" in err and "70x50" in err
    assert not out.exists()


def test_a_tile_size_that_does_not_fit_is_refused_with_one_that_does(monkeypatch, tmp_path):
    free(monkeypatch, 2**20)
    with pytest.raises(FsurfError, match="in tiles of 1024 needs about .* tiles of 32 would"):
        tiles.render_tiled(f"{SCENE}; size 70x50", tmp_path / "x.png", tile=1024, workers=1)
    assert not (tmp_path / "x.png").exists()
