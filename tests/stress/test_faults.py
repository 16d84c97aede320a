"""Faults a user meets: Ctrl-C mid-render, a damaged kernel cache, two processes compiling at once."""

import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from helpers.cache import fresh_cache
from helpers.waiting import wait_for

EQUATION = "x^2 + y^2 + z^2 + 0.3 sin(7x) sin(7y) = 1.0625"


def fsurf(*args, env):
    return subprocess.run([sys.executable, "-m", "fsurf", *args], capture_output=True, text=True, env=env, timeout=300)


def threads(pid: int) -> int:
    """How many threads the process runs now (Linux: /proc), 0 once it has gone."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return 0
    return int(re.search(r"^Threads:\s+(\d+)", status, re.MULTILINE).group(1))


@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="watches the render's threads in /proc")
def test_ctrl_c_leaves_no_partial_file_and_exits_130(tmp_path, tmp_path_factory):
    out = tmp_path / "big.png"
    # every compiled piece this render uses (the 256²-and-up empty-space pre-pass too) is built first,
    # so the Ctrl-C below lands in the march, not in a one-time compile
    warm = tmp_path_factory.mktemp("warm") / "warm.png"
    render = [sys.executable, "-m", "fsurf", "render", "sin(x) sin(y) sin(z) = -0.1", "--set", "adaptive_aa=0"]
    subprocess.run([*render, "--size", "256x256", "--aa", "3", "-o", str(warm)], check=True, capture_output=True)
    # numba's second thread starts with the first parallel loop (the pre-pass, then the march) and no
    # other library starts one: BLAS is kept to the main thread
    env = {**os.environ, "NUMBA_NUM_THREADS": "2", "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    env["MKL_NUM_THREADS"] = "1"
    env["PYTHONFAULTHANDLER"] = "1"  # a render that does not stop is made to print where every thread is
    proc = subprocess.Popen(
        [*render, "--size", "2000x2000", "--aa", "3", "-o", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        # ten full passes of 4 million rays take half a minute and more: the signal lands inside them
        assert wait_for(lambda: threads(proc.pid) >= 2 or proc.poll() is not None, timeout=240)
        assert proc.poll() is None, "the render ended before it was interrupted"
        proc.send_signal(signal.SIGINT)
        try:  # a chunk of rays ends in well under a second on an idle machine; minutes are a render that hangs
            _, stderr = proc.communicate(timeout=240)
        except subprocess.TimeoutExpired:
            proc.send_signal(signal.SIGABRT)  # faulthandler: every thread's stack on stderr
            _, stderr = proc.communicate(timeout=60)
            pytest.fail(f"Ctrl-C did not stop the render within 240 s; where its threads were:\n{stderr[-6000:]}")
    finally:
        proc.kill()
    assert proc.returncode == 130
    assert "Traceback" not in stderr and "interrupted" in stderr
    assert list(tmp_path.iterdir()) == []


def test_a_damaged_kernel_cache_is_rebuilt(tmp_path):
    env = {**os.environ, "FSURF_CACHE_DIR": str(fresh_cache(tmp_path))}
    args = ("render", EQUATION, "--method", "robust", "--size", "8x8", "-o", str(tmp_path / "a.png"), "--stats")
    assert fsurf(*args, env=env).returncode == 0
    entries = list((tmp_path / "kernels" / "__pycache__").iterdir())
    assert entries
    for entry in entries:  # truncate numba's index and data
        entry.write_bytes(entry.read_bytes()[:20])
    r = fsurf(*args, env=env)
    assert r.returncode == 0, r.stderr
    assert "kernel compiled" in r.stdout  # detected, recompiled, replaced
    r = fsurf(*args, env=env)
    assert "kernel from cache" in r.stdout
    (source,) = (tmp_path / "kernels").glob("k_*.py")
    source.write_text(source.read_text()[:50])  # a truncated source file
    r = fsurf(*args, env=env)
    assert r.returncode == 0, r.stderr


def test_two_processes_compiling_the_same_equation_at_once(tmp_path):
    env = {**os.environ, "FSURF_CACHE_DIR": str(fresh_cache(tmp_path))}
    procs = [
        subprocess.Popen(
            [
                sys.executable,
                "-m",
                "fsurf",
                "render",
                EQUATION + " + 0.001",
                "--method",
                "robust",
                "--size",
                "8x8",
                "-o",
                str(tmp_path / f"{i}.png"),
            ],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for i in range(2)
    ]
    for p in procs:
        _, err = p.communicate(timeout=300)
        assert p.returncode == 0, err
    assert (tmp_path / "0.png").exists() and (tmp_path / "1.png").exists()
