"""Test session settings shared by every test file.

Compiled kernels are shared: the marcher is compiled once per machine
(numba's cache) and each equation once per process (fsurf.kernel's memory),
so tests render the same few equations freely. Numba is pinned to a generic
x86-64 CPU so that golden images agree between machines.
"""

import os

import pytest

os.environ.setdefault("NUMBA_CPU_NAME", "generic")
# a developer's own `fsurf serve` never answers the tests' commands (tests/ui/test_serve.py starts its own)
os.environ["FSURF_SERVER"] = "0"


def pytest_addoption(parser):
    parser.addoption(
        "--update-golden",
        action="store_true",
        help="rewrite tests/golden/ from the current renderer (after an intended change; look at the images first)",
    )


@pytest.fixture
def update_golden(request) -> bool:
    return request.config.getoption("--update-golden")


# Property tests search the same examples on every run, CI's and the README's `pytest` alike, so neither goes
# red by chance; FSURF_EXPLORE=1 lets them explore new ones (and keep what fails in .hypothesis/ to replay).
from hypothesis import settings  # noqa: E402

settings.register_profile("ci", derandomize=True, print_blob=True)
if not os.environ.get("FSURF_EXPLORE"):
    settings.load_profile("ci")


def pytest_configure(config):
    """Before xdist's workers start, compile fsurf's entry points once, a process per core.

    Otherwise every worker, and every fsurf process a test starts, compiles
    each cold marcher for itself (the certified one for a minute), at the same
    time; compiled here once, they all load it from numba's cache. Runs only
    where workers are started and something is not in the cache yet;
    FSURF_TEST_WARMUP=0 turns it off.
    """
    if hasattr(config, "workerinput") or not getattr(config.option, "numprocesses", None):
        return
    if os.environ.get("FSURF_TEST_WARMUP") == "0":
        return
    from fsurf.app import warmup

    if all(entry.cached() for entry in warmup.entries()):
        return
    import time

    reporter = config.pluginmanager.get_plugin("terminalreporter")
    say = reporter.write_line if reporter is not None else print
    start = time.perf_counter()
    jobs = min(warmup.default_jobs(), config.option.numprocesses)
    say(f"compiling fsurf's entry points for this machine first ({jobs} processes; once, then numba's cache)")
    try:
        warmed = warmup.warm(jobs=jobs)
    except RuntimeError as error:  # the tests that need it compile it, and fail there if it cannot be
        say(f"the warm-up failed, so the tests compile what they need ({error})")
        return
    say(f"compiled {sum(w.compiled for w in warmed)} entry points in {time.perf_counter() - start:.0f} s")
