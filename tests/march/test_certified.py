"""The certified marcher's own claims: which hits it proves, fourier() bounds, roots beside poles, its budget.

Its first hits against exact answers — thin shells, the double root, thin
tori, fine oscillation, poles, branch cuts, every scale — are checked with
every other method's in tests/march/test_conformance.py.
"""

import math

import numpy as np
import pytest
from helpers.cases import THIN, wrong_hits

import fsurf


def test_certified_fraction_is_the_share_of_hits_proven_first():
    """(z − 0.5)² (x − 0.3) = 0: the plane x = 0.3 is crossed (a sign change on a monotone stretch:
    proven), the plane z = 0.5 only touched (no sign change: a hit, not proven)."""
    r = fsurf.render(
        "(z - 0.5)^2 (x - 0.3) = 0", width=64, height=64, bounds=(-2, 2), eye=(4, 3, 5), method="certified"
    )
    p = r.position[r.hit]
    crossed = np.abs(p[:, 0] - 0.3) < np.abs(p[:, 2] - 0.5)
    assert 0.2 < crossed.mean() < 0.8  # both planes are in the picture
    assert r.stats["certified_fraction"] == pytest.approx(crossed.mean(), abs=0.5 / r.hit.sum())
    assert r.stats["interval_evals_per_ray_mean"] > 0
    for case, proven in [("thin shell", 1.0), ("thin torus 0.02", 1.0), ("double root", 0.0)]:
        c = THIN[case]
        r = fsurf.render(c.equation, width=48, height=48, bounds=c.box, eye=c.eye, method="certified")
        assert r.hit.any() and r.stats["certified_fraction"] == proven, case


def test_an_exhausted_budget_is_counted_never_a_silent_miss():
    """With set max_steps=200 the double-root sphere's touches need more splits than the budget
    allows: each pixel it gives up on must be counted in stats["unproven_fraction"], never shown
    as a miss nobody hears of (the per-ray bisection marcher lost 30 hits and no statistic said so)."""
    c = THIN["double root"]
    r = fsurf.render(
        c.equation, width=96, height=96, bounds=c.box, eye=c.eye, method="certified", settings={"max_steps": 200}
    )
    exact, t0, t1 = c.exact(r.origins, r.directions)
    missed, extra = wrong_hits(r.hit, exact, c.sdf, r.origins, r.directions, t0, t1, 1e-6 * r.scene.size())
    assert extra == 0
    unproven = round(r.stats.get("unproven_fraction", 0.0) * r.hit.size)
    assert missed <= unproven, f"{missed} hits lost, {unproven} pixels counted unproven"


def test_fourier_terms_are_bounded_too(tmp_path):
    """A band-limited field sampled periodically: its series is exact, so the certified
    render of fourier(...) must match the analytic equation's robust render."""
    from fsurf.ui import cli

    data = tmp_path / "bl.npz"
    assert (
        cli.main(
            ["sample", "cos(x) + cos(y) + cos(z)", "--grid", "16", "--bounds=-pi:pi", "--periodic", "-o", str(data)]
        )
        == 0
    )
    view = dict(width=48, height=48, bounds=(-math.pi, math.pi), eye=(7, 5, 9))
    exact = fsurf.render("cos(x) + cos(y) + cos(z) = 0", **view)
    r = fsurf.render(f'fourier("{data}", eval=spline) = 0', method="certified", **view)
    assert (r.hit == exact.hit).all()
    assert np.abs(r.depth[r.hit] - exact.depth[r.hit]).max() < 1e-6 * r.scene.size()


@pytest.mark.parametrize("equation", ["tan(x) = y", "1/x + 1/y + 1/z = 3", "x^2 + y^2 = z^-2"])
def test_poles_do_not_hide_roots(equation):
    """sec² ≥ 1 everywhere, yet tan jumps at its poles: a bounded gradient alone proves nothing.
    Every hit the robust marcher finds (each is on the surface: tests/stress) is found too,
    never further away (the certified one may find a root beside a pole that robust stepped
    over), and every certified hit is on the surface."""
    view = dict(width=48, height=48, bounds=(-2, 2), eye=(4, 3, 5))
    robust = fsurf.render(equation, **view)
    r = fsurf.render(equation, method="certified", **view)
    tol = 1e-6 * r.scene.size()
    assert (robust.hit & ~r.hit).sum() == 0
    both = robust.hit & r.hit
    assert (r.depth[both] <= robust.depth[both] + tol).all()
    p = r.kernel.parameter_array({})
    for x, y, z in r.position[r.hit]:
        f, fx, fy, fz = r.kernel.surface(x, y, z, p)
        assert abs(f) <= tol * math.sqrt(fx * fx + fy * fy + fz * fz)


@pytest.mark.parametrize(
    "equation, view, most",
    [
        ("tan(x) = y", dict(bounds=(-2, 2), eye=(4, 3, 5)), 6.0),
        ("1/x + 1/y + 1/z = 3", dict(bounds=(-2, 2), eye=(4, 3, 5)), 6.0),
        ("1 / (x - 0.3) + z = 0", dict(bounds=(-2, 2), eye=(4, 3, 5)), 6.0),
        ("exp(-x^2) + log(1 + y^2) + atan2(z, x) = 0.8", dict(bounds=(-3, 3)), 4.0),
        ("x^2 + y^2 = z^-2", dict(bounds=(-2, 2), eye=(4, 3, 5)), 0.5),
    ],
)
def test_a_pole_or_a_jump_is_closed_in_on_not_halved_down_to(equation, view, most):
    """F is unbounded on every piece that holds a pole (and its derivative on every piece across
    atan2's cut), so interval bounds never rule such a piece out: halved down to tol, a pole crossed
    cost a ray 20-50 interval evaluations (own, per ray at 48² before `proven.pole`: tan 30.0,
    1/x + 1/y + 1/z 11.2, 1/(x - 0.3) + z 20.0, the atan2 scene 7.1). Found by Newton's method on 1/F
    (bisection at a jump) and cut out in a piece of tol, it costs a few (3.0, 1.2, 1.9, 2.1). An even
    pole keeps its sign on both sides: 1/z² over z in [lo, hi] ∋ 0 is at least 1/max(lo², hi²) (the
    half-line iinv gives), so its neighbourhood is ruled out whole (z^-2: 2.6 before, 0.03)."""
    r = fsurf.render(equation, width=48, height=48, method="certified", **view)
    own = r.stats["interval_evals_per_ray_mean"] - r.stats["shared_interval_evals_per_ray_mean"]
    assert r.hit.mean() > 0.1 and r.stats["unproven_fraction"] == 0.0
    assert own < most, f"{own:.1f} interval evaluations a ray of its own"


def test_a_touch_is_cut_out_in_a_piece_of_tol():
    """A tangential touch (the double-root sphere) is decided in a piece of tol around the candidate the
    robust steps found: its rays, proven one by one (as those the polynomial solver hands back are), need about
    3 interval evaluations (11 while the piece around a touch was 8 tol wide and halved down to tol);
    rays that graze the sphere need more (quartic contact), and are counted, never lost."""
    from fsurf import camera as cameras
    from fsurf.kernels.pruned import compile_pruned
    from fsurf.kernels.surface import compile_surface
    from fsurf.march import frustum
    from fsurf.scene import scene_from_text

    c = THIN["double root"]
    eye = ",".join(str(v) for v in c.eye)
    scene = scene_from_text(f"{c.equation}; size 32x32; bounds {c.box[0]}:{c.box[1]}; eye {eye}")
    expr = scene.equation.expr
    kernel = compile_surface(expr)
    origins, directions = cameras.rays(scene.camera, 32, 32, (0.5, 0.5), None)
    o, d = origins.reshape(-1, 3), directions.reshape(-1, 3)  # each ray alone, as the solver's fallbacks are
    hits = frustum.march(
        kernel.surface, compile_pruned(expr), kernel.parameter_array({}), o, d, scene.bounds, scene.march_settings()
    )
    hit = np.isfinite(hits.t)
    assert hit.mean() > 0.2
    assert np.median(hits.interval_evals[hit]) <= 4, np.percentile(hits.interval_evals[hit], [50, 90])
    exact, t0, t1 = c.exact(o, d)
    assert np.array_equal(hit, np.isfinite(exact))  # every touch found, none made up
    assert np.abs(hits.t[hit] - exact[hit]).max() < 1e-7 * scene.size()


def test_newton_on_one_over_f_lands_on_a_simple_pole():
    """proven.pole on F = 1/(x - 0.3) + z along a ray: the pole's place to within tol, in a few evaluations
    (bisection would take about 30 for this bracket)."""
    from fsurf.kernels.signatures import pointer, surface_type
    from fsurf.march import proven

    r = fsurf.render("1 / (x - 0.3) + z = 0", width=4, height=4, bounds=(-2, 2), eye=(4, 3, 5))
    surface, p = pointer(r.kernel.surface, surface_type), r.kernel.parameter_array({})
    o, d = np.array([-1.0, 0.2, 0.4]), np.array([0.8, 0.0, 0.6])  # x = 0.3 at t = 1.625
    tol = 1e-9
    ends = []
    for t in (1.0, 3.0):
        f, gx, gy, gz = r.kernel.surface(*(o + t * d), p)
        ends.append((t, f, gx * d[0] + gy * d[1] + gz * d[2]))
    (a, fa, ga), (b, fb, gb) = ends
    assert (fa < 0.0) != (fb < 0.0)
    t, evals = proven.pole(surface, *o, *d, p, a, fa, ga, b, fb, gb, tol)
    assert abs(t - 1.625) <= tol and evals <= 10


def test_threads_share_the_tiles_and_give_the_same_answers_as_one():
    """Threads take tiles as they finish (fsurf.march.frustum._on_threads): the hits, their proofs and the
    work per pixel must be the same on one thread as on two."""
    import numba

    text = "max(sqrt(x^2 + y^2 + z^2) - 0.8, abs(sin(20x) cos(20y) + sin(20y) cos(20z) + sin(20z) cos(20x)) - 0.3) = 0"
    view = dict(width=80, height=64, bounds=(-1, 1), eye=(0, 0, 3.2), fov=36)
    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("numba has one thread here")
    before = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        one = fsurf.render(text, **view)
        numba.set_num_threads(2)
        two = fsurf.render(text, **view)
    finally:
        numba.set_num_threads(before)
    assert one.hit.mean() > 0.3
    assert np.array_equal(one.depth, two.depth) and np.array_equal(one.proof, two.proof)
    assert np.array_equal(one.evals, two.evals)
    assert one.stats["cells"] == two.stats["cells"]


def test_ctrl_c_during_a_threaded_march_stops_every_thread(monkeypatch):
    """KeyboardInterrupt in the caller's thread (here from the progress callback, as Ctrl-C lands between
    chunks) leaves the march at once: the threads take no more chunks, and none is left running."""
    import threading

    import numba

    from fsurf import camera as cameras
    from fsurf.kernels.pruned import compile_pruned
    from fsurf.kernels.surface import compile_surface
    from fsurf.march import frustum
    from fsurf.scene import scene_from_text

    scene = scene_from_text("sin(x) sin(y) sin(z) = -0.1; size 128x128")
    expr = scene.equation.expr
    kernel = compile_surface(expr)
    origins, directions = cameras.rays(scene.camera, 128, 128, (0.5, 0.5), None)
    calls, started_after = [], []
    compiled = frustum.load()

    def counted(*args):
        if calls:  # a chunk begun after Ctrl-C
            started_after.append(len(args[6]))
        return compiled(*args)

    monkeypatch.setattr(frustum, "load", lambda packets=False: counted)

    def progress(fraction):
        calls.append(fraction)
        raise KeyboardInterrupt

    if numba.get_num_threads() < 2:
        pytest.skip("one thread: nothing to stop")
    with pytest.raises(KeyboardInterrupt):
        frustum.march(
            kernel.surface, compile_pruned(expr), kernel.parameter_array({}), origins, directions,
            scene.bounds, scene.march_settings(), progress,
        )  # fmt: skip
    assert calls == calls[:1]
    # between the interrupt and the stop it sets, a thread may have taken one more chunk; none takes another
    assert len(started_after) < numba.get_num_threads(), f"{len(started_after)} chunks begun after Ctrl-C"
    assert not [t for t in threading.enumerate() if t.name.startswith("fsurf-march")]
