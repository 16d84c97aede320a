"""batch.run: the same arrays in this process, in worker processes and on a real Dask cluster that loses a worker."""

import importlib.util
import os
import signal

import numpy as np
import pytest

from fsurf import image
from fsurf.app import batch, tiles
from fsurf.errors import FsurfError
from fsurf.render import render_scene
from fsurf.scene import scene_from_text

needs_dask = pytest.mark.skipif(importlib.util.find_spec("distributed") is None, reason="distributed is not installed")

FRAME = "a := {a}; x^2 + y^2 + z^2 = a; size 32x32; orbit theta=20, distance=14"


def frames(values, aovs=False):
    return [batch.Task(FRAME.format(a=a), source=f"frame {i}", aovs=aovs, key=i) for i, a in enumerate(values)]


def expected(task):
    return render_scene(scene_from_text(task.text), window=task.window)


def assert_same(result, render, aovs=False):
    np.testing.assert_array_equal(result.rgba, render.rgba)
    assert result.metadata == render.metadata()
    if aovs:
        for name in ("depth", "normal", "position"):
            np.testing.assert_array_equal(getattr(result, name), getattr(render, name))
    else:
        assert result.depth is result.normal is result.position is None


def test_in_process_results_are_the_renders():
    tasks = frames([9, 16], aovs=True)
    seen = []
    results = dict((t.key, r) for t, r in batch.run(tasks, workers=1, progress=lambda d, n: seen.append((d, n))))
    assert seen == [(1, 2), (2, 2)]
    for task in tasks:
        assert_same(results[task.key], expected(task), aovs=True)
    assert results[0].rgba[..., 3].sum() < results[1].rgba[..., 3].sum()  # a bigger sphere covers more


def test_two_worker_processes_return_the_same_arrays():
    tasks = frames([4, 9, 16], aovs=True) + [batch.Task(FRAME.format(a=9), window=(3, 5, 20, 31), key="tile")]
    results = dict((t.key, r) for t, r in batch.run(tasks, workers=2))
    assert sorted(results, key=str) == [0, 1, 2, "tile"]
    for task in tasks:
        assert_same(results[task.key], expected(task), aovs=task.aovs)
    assert results["tile"].rgba.shape == (26, 17, 4)


def test_stopping_early_stops_the_worker_processes():
    import multiprocessing

    tasks = frames([4, 6, 9, 12, 16, 20, 25, 30])
    results = batch.run(tasks, workers=2)
    task, result = next(results)  # the caller takes one frame, then stops (as Ctrl-C does)
    assert_same(result, expected(task))
    results.close()
    assert multiprocessing.active_children() == []


def test_a_user_error_in_a_task_is_an_fsurf_error():
    with pytest.raises(FsurfError, match="unknown function 'sinn'"):
        list(batch.run([batch.Task("sinn(x) = y")], workers=1))
    with pytest.raises(FsurfError, match="at least 1"):
        list(batch.run(frames([1]), workers=0))


def test_a_scheduler_without_distributed_says_how_to_install_it(monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed now fails
    with pytest.raises(FsurfError, match=r"fsurf\[dask\]"):
        list(batch.run(frames([1]), scheduler="tcp://127.0.0.1:1"))


# --- a real Dask cluster on loopback ------------------------------------------------


@pytest.fixture(scope="module")
def cluster():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address=None,
        env={"NUMBA_NUM_THREADS": "1"},
    ) as cluster:
        with distributed.Client(cluster.scheduler_address) as client:  # the test's own view of the cluster
            yield cluster.scheduler_address, client


@needs_dask
def test_dask_renders_every_frame_though_a_worker_dies(cluster):
    address, client = cluster
    tasks = frames([4 + k / 2 for k in range(24)])
    results, killed = {}, []
    for task, result in batch.run(tasks, scheduler=address):
        results[task.key] = result
        busy = [w for w, keys in client.processing().items() if keys]
        if busy and not killed:  # at the first result after which a worker has frames in hand: kill it
            pid = client.run(os.getpid, workers=busy[:1])[busy[0]]
            os.kill(pid, signal.SIGKILL)  # as if the machine went away: no goodbye to the scheduler
            killed.append(busy[0])
    assert killed, "no worker ever had a frame in hand"
    assert sorted(results) == list(range(len(tasks)))
    assert killed[0] not in client.scheduler_info()["workers"]  # the scheduler saw the worker go
    for task in tasks:
        assert_same(results[task.key], expected(task))


@needs_dask
def test_dask_tiles_assemble_the_untiled_image(cluster, tmp_path):
    address, _ = cluster
    text = "x^2 + y^2 + z^2 = 16; size 40x36; aa 2"
    tiles.render_tiled(text, tmp_path / "tiled.exr", tile=16, scheduler=address)
    render_scene(scene_from_text(text)).save(tmp_path / "whole.exr")
    np.testing.assert_array_equal(image.read(tmp_path / "tiled.exr").pixels, image.read(tmp_path / "whole.exr").pixels)


@needs_dask
def test_dask_sends_the_data_files_to_workers_elsewhere(cluster, tmp_path, monkeypatch):
    address, client = cluster
    monkeypatch.chdir(tmp_path)
    (tmp_path / "data").mkdir()
    grid = np.linspace(-1, 1, 8)
    x, y, z = np.meshgrid(grid, grid, grid, indexing="ij")
    np.save(tmp_path / "data" / "ball.npy", x**2 + y**2 + z**2)
    assert all(cwd != str(tmp_path) for cwd in client.run(os.getcwd).values())  # the workers cannot see data/
    task = batch.Task('fourier("data/ball.npy", box=-1:1) = 0.5; bounds -1:1; size 24x24; eye 3, 2, 4', key="f")
    for _ in range(2):  # the second time, the workers read the scene's meaning from the record the first wrote
        ((_, result),) = batch.run([task], scheduler=address)
        assert_same(result, expected(task))
        assert result.rgba[..., 3].any()


@needs_dask
def test_dask_returns_a_scene_error_as_an_fsurf_error(cluster):
    address, _ = cluster
    with pytest.raises(FsurfError, match="unknown function 'sinn'"):
        list(batch.run([batch.Task("sinn(x) = y", source="bad.fsurf")], scheduler=address))


@needs_dask
def test_warmup_reaches_every_worker(cluster):
    from fsurf.app import warmup

    address, client = cluster
    names = {entry.name for entry in warmup.entries()}
    done = warmup.warm_cluster(address)
    assert set(done) == set(client.scheduler_info()["workers"]) and done
    for warmed in done.values():
        assert {w.name for w in warmed} >= names and all(w.seconds >= 0 for w in warmed)
