"""Many renders (frames, tiles) → results, in this process, in local worker processes, or on a Dask cluster.

A `Task` is a complete scene script and, optionally, a window of the image;
whoever runs it parses the text from scratch and renders it. Nothing but the
text, the bytes of the data files it names and a few settings travels, and
only arrays come back: the caller writes every file, so a lost worker never
leaves a half-written one.

- `workers=1` (or a single task): in this process, with numba's threads.
- `workers=N` / None: N (default: one per core) spawned worker processes that
  stay alive for every task, so each loads its kernel once (kernels are cached
  on disk and their parameters are runtime values: frames never recompile);
  each worker marches with one thread.
- `scheduler="tcp://HOST:PORT"` (or $DASK_SCHEDULER_ADDRESS): Dask's
  distributed scheduler runs each task on some worker and retries it
  elsewhere when a worker fails or is lost. Data files named by `fourier(...)`
  travel as content-addressed blobs: a worker stores each once in its own
  cache and parses the scene in a folder where the names the script uses lead
  to them, so its current directory and file system do not matter.

At most a few tasks per worker are in flight at once, so results (tiles of a
poster) wait in memory only until the caller takes them. Ctrl-C (or closing
the generator) cancels what has not run and stops the workers.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import functools
import hashlib
import multiprocessing
import os
import signal
import threading
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from fsurf.atomic import atomic_write
from fsurf.errors import FsurfError
from fsurf.jitcache import cache_dir

SCHEDULER_ENV = "DASK_SCHEDULER_ADDRESS"
IN_FLIGHT_PER_WORKER = 2  # tasks queued per worker: enough to keep it busy, few enough to bound memory
RETRIES = 3  # a task that raises something other than a user error is tried this many more times on Dask
CONNECT_TIMEOUT_S = 20


@dataclass(frozen=True)
class Task:
    """One render: a complete scene script (its `save` statements are ignored) and what to return.

    `window` (x0, y0, x1, y1) renders only that part of the image (a tile);
    `aovs` also returns depth, normal and position (for EXR outputs); `key`
    is the caller's own label (a frame number, a tile index).
    """

    text: str
    source: str = "<scene>"
    window: tuple[int, int, int, int] | None = None
    aovs: bool = False
    key: object = None


@dataclass
class Result:
    """A task's arrays (row 0 at the top, as in `Render`), the render's metadata and its stats."""

    rgba: np.ndarray
    depth: np.ndarray | None = None
    normal: np.ndarray | None = None
    position: np.ndarray | None = None
    evals: np.ndarray | None = None  # point evaluations per pixel
    proof: np.ndarray | None = None  # the certified method's: 0 proven, 1 decided, 2 unproven (Render.proof)
    metadata: dict = field(default_factory=dict)
    stats: dict = field(default_factory=dict)


def render_task(task: Task, progress: Callable[[float], None] | None = None) -> Result:
    """Parse the task's text from scratch and render it (what every worker runs).

    A task of another kind (fsurf.app.mesh's blocks) has its own `run(progress)`
    and `run_scene(scene)`; it travels and is dispatched the same way.
    """
    from fsurf.render import render_scene
    from fsurf.scene import scene_from_text

    if hasattr(task, "run"):
        return task.run(progress)
    scene = scene_from_text(task.text, source=task.source)
    return _result(render_scene(scene, progress=progress, window=task.window), task.aovs)


def _result(r, aovs: bool) -> Result:
    extra = dict(depth=r.depth, normal=r.normal, position=r.position, evals=r.evals, proof=r.proof) if aovs else {}
    return Result(rgba=r.rgba, metadata=r.metadata(), stats=r.stats, **extra)


def run(
    tasks: Iterable[Task],
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> Iterator[tuple[Task, Result]]:
    """Run every task; yields (task, result) pairs as tasks complete (not in order).

    `scheduler` (else $DASK_SCHEDULER_ADDRESS) sends them to a Dask cluster;
    otherwise `workers` local processes run them (None: one per core; 1: this
    process). `progress(done, total)` is called after each task. A user error
    in a task's scene raises FsurfError here, with its message.
    """
    tasks = list(tasks)
    scheduler = scheduler or os.environ.get(SCHEDULER_ENV) or None
    if workers is not None and workers < 1:
        raise FsurfError(f"--workers takes a whole number of at least 1, got {workers}")
    if scheduler:
        results = _run_dask(tasks, scheduler)
    elif len(tasks) <= 1 or (workers or os.cpu_count() or 1) == 1:
        results = ((task, render_task(task)) for task in tasks)
    else:
        results = _run_processes(tasks, min(workers or os.cpu_count() or 1, len(tasks)))
    with contextlib.closing(results):
        for done, pair in enumerate(results, 1):
            if progress is not None:
                progress(done, len(tasks))
            yield pair


# --- local worker processes ------------------------------------------------------


STOP_SIGNAL = getattr(signal, "SIGUSR1", None)  # the parent's "stop now" to its workers (POSIX)
_stop_requested = threading.Event()  # in a worker: the parent asked it to stop


def _worker_init() -> None:
    """One marching thread per worker (the workers share the cores), and Ctrl-C left to the parent.

    Not through $NUMBA_NUM_THREADS: numba is imported by now (unpickling this
    function imports fsurf), and a changed variable makes its next compile fail.
    The parent stops the workers itself when Ctrl-C reaches it, with
    STOP_SIGNAL: the handler only notes it, and the render in hand stops at
    its next chunk of rays (see _render_in_worker), so a worker is never
    killed half-way through sending a result (half a message in the result
    pipe would leave the parent's pool waiting for the rest for ever).
    """
    import numba

    numba.set_num_threads(1)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if STOP_SIGNAL is not None:
        signal.signal(STOP_SIGNAL, lambda signum, frame: _stop_requested.set())


def _render_in_worker(task: Task) -> Result:
    """render_task in a worker process: it gives up between chunks of rays once asked to stop."""

    def check(_fraction):
        if _stop_requested.is_set():
            raise KeyboardInterrupt

    check(0.0)
    return render_task(task, progress=check)


def _run_processes(tasks: list[Task], workers: int) -> Iterator[tuple[Task, Result]]:
    _prepare(tasks[0])
    context = multiprocessing.get_context("spawn")  # numba's threads do not survive fork
    pool = concurrent.futures.ProcessPoolExecutor(workers, mp_context=context, initializer=_worker_init)
    finished = False
    try:
        pending = iter(tasks)
        running: dict[concurrent.futures.Future, Task] = {}

        def top_up():
            while len(running) < IN_FLIGHT_PER_WORKER * workers:
                task = next(pending, None)
                if task is None:
                    return
                running[pool.submit(_render_in_worker, task)] = task

        top_up()
        while running:
            done, _ = concurrent.futures.wait(running, return_when=concurrent.futures.FIRST_COMPLETED)
            for future in done:
                task = running.pop(future)
                try:
                    result = future.result()
                except concurrent.futures.process.BrokenProcessPool:
                    raise FsurfError("a worker process died (out of memory?); finished outputs are kept") from None
                top_up()
                yield task, result
        finished = True
    finally:
        if finished:
            pool.shutdown(wait=True)
        else:  # Ctrl-C, an error, or the caller stopped: do not wait for renders nobody will take
            _terminate(pool)


def _prepare(task: Task) -> None:
    """Load what the first task needs here, compiling it once if the cache lacks it: the workers then load it.

    On a machine's first render every worker would otherwise compile the same
    marchers at the same time, each taking the seconds one compile takes
    alone times the number of workers.
    """
    from fsurf.render import compiled
    from fsurf.scene import scene_from_text

    scene = scene_from_text(task.text, source=task.source)
    scene.check()  # a user error shows here, before any worker starts
    compiled(scene)


def _terminate(pool: concurrent.futures.ProcessPoolExecutor) -> None:
    """Cancel what has not started, ask the workers to stop the renders in hand, and wait for them to exit.

    The workers stop between chunks of rays (a fraction of a second) and then
    take the pool's shutdown sentinel, so they exit cleanly and the pool's
    threads end (the pool itself joins them: joining them here as well races
    it). A second Ctrl-C while waiting terminates them.
    """
    processes = list((getattr(pool, "_processes", None) or {}).values())  # shutdown clears it: read it first
    for process in processes:
        with contextlib.suppress(Exception):
            if STOP_SIGNAL is None:
                process.terminate()
            else:
                os.kill(process.pid, STOP_SIGNAL)
    try:
        pool.shutdown(wait=True, cancel_futures=True)  # what a worker still takes, it gives up at once
    except KeyboardInterrupt:
        for process in processes:
            with contextlib.suppress(Exception):
                process.terminate()
        raise


# --- Dask ------------------------------------------------------------------------


@dataclass(frozen=True)
class DataFile:
    """A data file a task's script names: the name as written, and its content's hash and extension."""

    written: str
    sha256: str
    ext: str


def data_files(text: str, source: str = "<scene>") -> tuple[tuple[DataFile, ...], dict[str, bytes]]:
    """The data files a scene script reads (its fourier(...) terms), and their bytes by hash.

    Parsing here also reports a scene's user errors before anything is sent.
    """
    files, blobs = {}, {}
    for written, file in _named_files(text, source):
        try:
            st = os.stat(file)
        except OSError as err:
            raise FsurfError(f"cannot read '{written}': {err.strerror}") from None
        sha, content = _contents(file, st.st_mtime_ns, st.st_size)
        files[written] = DataFile(written, sha, os.path.splitext(file)[1].lower())
        blobs[sha] = content
    return tuple(files[w] for w in sorted(files)), blobs


def _named_files(text: str, source: str) -> tuple[tuple[str, str], ...]:
    return _named_files_from(text, source, os.getcwd())  # relative names resolve against the current folder


@functools.lru_cache(maxsize=64)
def _named_files_from(text: str, source: str, cwd: str) -> tuple[tuple[str, str], ...]:
    """(the name as written, the absolute path) of each data file the scene's surface reads."""
    if "fourier" not in text:  # the one way a script reads a file
        return ()
    from fsurf.scene import scene_from_text

    return scene_from_text(text, source=source).data_files()


@functools.lru_cache(maxsize=16)
def _contents(file: str, mtime_ns: int, size: int) -> tuple[str, bytes]:
    """A file's hash and bytes, read again when it changes."""
    content = Path(file).read_bytes()
    return hashlib.sha256(content).hexdigest(), content


def _store_blob(sha: str, ext: str, content: bytes) -> Path:
    """A data file's bytes in this machine's cache, under its hash; written once, atomically."""
    path = cache_dir() / "data" / f"{sha}{ext}"
    if not path.exists():
        if hashlib.sha256(content).hexdigest() != sha:
            raise FsurfError(f"the data file {sha[:12]}… arrived damaged")
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write(path, content, sync=False)
    return path


def _scene_folder(files: tuple[DataFile, ...], stored: dict[str, Path]) -> Path:
    """A folder in the cache where each name as written (relative, `..` too) leads to its stored file.

    Absolute names cannot be redirected; they must hold the same bytes on the worker.
    """
    relative = [f for f in files if not os.path.isabs(os.path.expanduser(f.written))]
    for f in files:
        if f not in relative and _sha_of(os.path.expanduser(f.written)) != f.sha256:
            raise FsurfError(
                f"'{f.written}' is an absolute path this Dask worker does not have (or holds other data); "
                "name data files by relative paths so that fsurf can send them"
            )
    digest = hashlib.sha256(repr([(f.written, f.sha256) for f in relative]).encode()).hexdigest()[:20]
    ups = max([_leading_ups(f.written) for f in relative] or [0])
    folder = cache_dir() / "scenes" / digest / Path(*(["up"] * ups))
    for f in relative:
        link = folder / f.written
        if not link.exists():
            link.parent.mkdir(parents=True, exist_ok=True)
            tmp = link.with_name(f".{link.name}.{os.getpid()}.{threading.get_ident()}.tmp")
            with contextlib.suppress(FileNotFoundError):
                tmp.unlink()
            os.symlink(stored[f.sha256], tmp)
            os.replace(tmp, link)
    folder.mkdir(parents=True, exist_ok=True)
    return folder


def _leading_ups(written: str) -> int:
    """How many folders `written` climbs above the current one ("../../a.npy": 2)."""
    parts = os.path.normpath(written).split(os.sep)
    return next((i for i, part in enumerate(parts) if part != ".."), len(parts))


def _sha_of(path: str) -> str | None:
    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()
    except OSError:
        return None


_cwd_lock = threading.Lock()  # the current directory is the process's: parse one shipped scene at a time


def render_shipped(task: Task, files: tuple[DataFile, ...], *contents: bytes) -> Result | FsurfError:
    """On a Dask worker: store the task's data files, parse its text where their names lead, render.

    A user error is returned, not raised: Dask retries what raises, and a
    mistake in the scene fails the same way every time.
    """
    try:
        return _render_shipped(task, files, contents)
    except FsurfError as err:
        return err


def _render_shipped(task: Task, files: tuple[DataFile, ...], contents) -> Result:
    from fsurf.render import render_scene
    from fsurf.scene import scene_from_text

    if not files:
        return render_task(task)
    blobs = dict(zip(sorted({f.sha256 for f in files}), contents, strict=True))
    stored = {sha: _store_blob(sha, next(f.ext for f in files if f.sha256 == sha), b) for sha, b in blobs.items()}
    folder = _scene_folder(files, stored)
    with _cwd_lock:
        cwd = os.getcwd()
        os.chdir(folder)
        try:
            scene = scene_from_text(task.text, source=task.source)
        finally:
            os.chdir(cwd)
    if hasattr(task, "run_scene"):
        return task.run_scene(scene)
    return _result(render_scene(scene, window=task.window), task.aovs)


def _blob(content: bytes) -> bytes:
    return content


def _client(address: str):
    try:
        from distributed import Client
    except ImportError:
        raise FsurfError(
            "--scheduler needs Dask's distributed package: pip install 'fsurf[dask]' (or pip install distributed)"
        ) from None
    try:
        return Client(address, timeout=CONNECT_TIMEOUT_S, set_as_default=False)
    except (OSError, TimeoutError, ValueError) as err:
        raise FsurfError(f"cannot reach the Dask scheduler at '{address}': {err}") from None


def _run_dask(tasks: list[Task], address: str) -> Iterator[tuple[Task, Result]]:
    prepared = [(task, *data_files(task.text, task.source)) for task in tasks]  # user errors show before sending
    client = _client(address)
    from distributed import as_completed

    blobs = {}  # hash → a future holding the bytes: recomputable, so a lost worker loses nothing
    running = {}  # future → its task
    try:
        pending = iter(prepared)
        slots = max(2, IN_FLIGHT_PER_WORKER * max(1, sum(client.nthreads().values())))
        queue = as_completed(loop=client.loop)

        def top_up():
            while len(running) < slots:
                item = next(pending, None)
                if item is None:
                    return
                task, files, contents = item
                for sha, content in contents.items():
                    if sha not in blobs:
                        blobs[sha] = client.submit(_blob, content, key=f"fsurf-data-{sha}", pure=False)
                args = [blobs[sha] for sha in sorted({f.sha256 for f in files})]
                future = client.submit(render_shipped, task, files, *args, pure=False, retries=RETRIES)
                running[future] = task
                queue.add(future)

        top_up()
        for future in queue:
            task = running.pop(future)
            if future.status == "error":
                error = future.exception()
                raise FsurfError(f"{task.source}: the render failed on a Dask worker: {error!r}") from None
            result = future.result()
            if isinstance(result, FsurfError):
                raise result
            future.release()  # the worker may drop the arrays now
            top_up()
            yield task, result
    finally:
        with contextlib.suppress(Exception):
            client.cancel([*running, *blobs.values()])
        with contextlib.suppress(Exception):
            client.close()
