"""fsurf.memory.keep_freed_pages: a render's arrays reuse the pages of the last one's, so a second "render"
(the same arrays allocated, written and freed again) touches no fresh pages, counted as the process's minor page
faults; FSURF_MALLOC_TUNING=0 leaves the C library's allocator as it was, where a third of them or more are fresh
pages from the system each time."""

import json
import os
import subprocess
import sys

import pytest

_FAULTS = """
import json, resource
import numpy as np
from fsurf.memory import keep_freed_pages
tuned = keep_freed_pages()
SIZES = (6, 2, 8, 2, 16, 0.25, 2, 6)  # MiB: a 500² render's rays, depths, gradients, work, image ...
def render():
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    arrays = []
    for mib in SIZES:
        a = np.empty(int(mib * 2**20) // 8)
        a[:] = 1.0
        arrays.append(a)
    del arrays
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before
render()
print(json.dumps([tuned, max(render() for _ in range(3))]))
"""
PAGES = int(sum((6, 2, 8, 2, 16, 0.25, 2, 6)) * 2**20) // 4096


def _faults(env_value):
    env = dict(os.environ)
    env.pop("FSURF_MALLOC_TUNING", None)
    if env_value is not None:
        env["FSURF_MALLOC_TUNING"] = env_value
    done = subprocess.run([sys.executable, "-c", _FAULTS], env=env, capture_output=True, text=True, check=True)
    return json.loads(done.stdout)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")
def test_a_second_render_s_arrays_reuse_the_first_one_s_pages():
    tuned, faults = _faults(None)
    if not tuned:
        pytest.skip("the C library has no mallopt (not glibc)")
    assert faults < PAGES // 100, f"{faults} fresh pages of {PAGES}"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")
def test_fsurf_malloc_tuning_0_leaves_the_allocator_alone():
    tuned, faults = _faults("0")
    assert not tuned
    assert faults > PAGES // 4, f"{faults} fresh pages of {PAGES}: glibc's own settings reuse more than expected"
