"""Test session settings shared by every test file.

Compiled kernels are shared: the marcher is compiled once per machine
(numba's cache) and each equation once per process (fsurf.kernel's memory),
so tests render the same few equations freely. Numba is pinned to a generic
x86-64 CPU so that golden images agree between machines.
"""

import os

import pytest

os.environ.setdefault("NUMBA_CPU_NAME", "generic")


def pytest_addoption(parser):
    parser.addoption(
        "--update-golden",
        action="store_true",
        help="rewrite tests/golden/ from the current renderer (after an intended change; look at the images first)",
    )


@pytest.fixture
def update_golden(request) -> bool:
    return request.config.getoption("--update-golden")


# Property tests search the same examples on every CI run, so main never goes red by chance;
# locally they explore new ones each time.
from hypothesis import settings  # noqa: E402

settings.register_profile("ci", derandomize=True, print_blob=True)
if os.environ.get("CI"):
    settings.load_profile("ci")
