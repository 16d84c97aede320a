"""A replayed ray (fsurf.march.replay) is the compiled march of that pixel: same hit, same evaluations."""

import numpy as np
import pytest

import fsurf
from fsurf.march import skip
from fsurf.render import trace_ray

CASES = {
    "robust, skipping": ("sin(x) sin(y) sin(z) = -0.1; method robust", 256),  # 256²: the pre-pass narrows each ray
    "robust": ("(x^2 + y^2 + z^2 - 1)^2 = 0; set polynomial=0; bounds -2:2; method robust", 48),  # dips: double root
    "domain edge": ("sqrt(1 - x^2 - y^2) = z; bounds -1.5:1.5; method robust", 48),
    "monotone": ("sin(x) sin(y) sin(z) = -0.1; method monotone", 48),
    "newton": ("sin(x) sin(y) sin(z) = -0.1; method newton", 48),
    "unbounded": ("sin(x) sin(y) sin(z) = -0.1; bounds none; method robust", 48),
}


@pytest.fixture(scope="module", autouse=True)
def pre_pass():
    skip.ENTRY.load()  # so that the 256² render skips (a machine's first render goes without)


@pytest.mark.parametrize("case", CASES)
def test_the_replay_ends_where_the_render_did(case):
    text, size = CASES[case]
    r = fsurf.render(text, width=size, height=size)
    assert r.stats["skip_empty"] == (case == "robust, skipping")
    rng = np.random.default_rng(5)
    pixels = [tuple(int(v) for v in rng.integers(0, size, 2)) for _ in range(30)]
    hits = [(int(x), int(y)) for x, y in zip(*np.nonzero(r.hit.T), strict=True)][:: max(1, int(r.hit.sum()) // 10)]
    for x, y in pixels + hits:
        trace = trace_ray(r, x, y)
        assert trace.evals == r.evals[y, x], (x, y)
        if r.hit[y, x]:
            assert trace.hit is not None and trace.hit[0] == r.depth[y, x], (x, y)
            np.testing.assert_allclose(trace.hit[1] / np.linalg.norm(trace.hit[1]), r.normal[y, x], atol=1e-12)
        else:
            assert trace.hit is None, (x, y)


def test_what_the_samples_say():
    r = fsurf.render(CASES["domain edge"][0], width=48, height=48)
    kinds = {s.kind for y in range(0, 48, 4) for x in range(0, 48, 4) for s in trace_ray(r, x, y).samples}
    assert {"step", "edge", "refine"} <= kinds
    y, x = (int(v[0]) for v in np.nonzero(r.hit))
    trace = trace_ray(r, x, y)
    a, b = trace.brackets[-1]
    assert a <= trace.hit[0] <= b and trace.t0 <= a
    assert trace.samples[0].t == trace.t0 and trace.samples[0].kind == "step"  # the march starts at the box


def test_outside_the_image():
    r = fsurf.render("x^2 + y^2 + z^2 = 1", width=8, height=8)
    with pytest.raises(fsurf.FsurfError, match="outside the 8x8 image"):
        trace_ray(r, 8, 0)
