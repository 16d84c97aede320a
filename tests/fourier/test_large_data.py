"""Large fourier() data: memory a small multiple of the file, the lowest terms without the whole spectrum,
a note while a long preparation runs, its time reported as preparing data, and a refusal with sizes.

Sizes that would take gigabytes are stand-ins: the functions that choose are called with shapes alone,
and the machine's free memory is patched.
"""

import numpy as np
import pytest

import fsurf
from fsurf.errors import FsurfError
from fsurf.fourier import series

RNG = np.random.default_rng(18)


@pytest.mark.parametrize("periodic", [False, True])
def test_the_lowest_frequencies_alone_equal_the_full_spectrum_s(periodic):
    values = RNG.normal(size=(9, 10, 11))
    ks, c = series.centred_coefficients(values, periodic)
    small_ks, small = series.lowest_coefficients(values, periodic, 2)
    centre = [len(k) // 2 for k in ks]
    block = c[tuple(slice(z - 2, z + 3) for z in centre)]
    assert [list(k) for k in small_ks] == [[-2, -1, 0, 1, 2]] * 3
    np.testing.assert_allclose(small, block, rtol=0, atol=1e-14 * np.abs(c).max())


@pytest.mark.parametrize("periodic", [False, True])
@pytest.mark.parametrize("terms", [27, 125, 100])
def test_lowest_terms_are_prepared_the_same_either_way(tmp_path, monkeypatch, periodic, terms):
    path = tmp_path / f"d{terms}{periodic}.npy"
    np.save(path, RNG.normal(size=(12, 13, 14)))
    options = dict(box=((-1, 1),) * 3, terms=terms, select="lowest", periodic=periodic, eval="direct")
    cheap = series.series(path, **options).prepared
    series._prepare_cached.cache_clear()
    monkeypatch.setattr(series, "_lowest_cube", lambda m, terms: None)  # the whole spectrum, weighed
    full = series.series(path, **options).prepared
    series._prepare_cached.cache_clear()
    assert (cheap.mode, cheap.shape, cheap.aux, cheap.count, cheap.terms) == (
        full.mode,
        full.shape,
        full.aux,
        full.count,
        full.terms,
    )
    np.testing.assert_allclose(cheap.data, full.data, rtol=0, atol=1e-14)


def test_the_spline_passes_in_slabs_give_the_grid_of_one_pass(tmp_path, monkeypatch):
    path = tmp_path / "slabs.npy"
    np.save(path, RNG.normal(size=(10, 12, 9)))
    whole = series.series(path, box=((-1, 1),) * 3, eval="spline").prepared
    series._prepare_cached.cache_clear()
    monkeypatch.setattr(series, "SLAB_BYTES", 2000)  # slabs of one or two lines
    slabs = series.series(path, box=((-1, 1),) * 3, eval="spline").prepared
    series._prepare_cached.cache_clear()
    assert slabs.shape == whole.shape and slabs.slope == pytest.approx(whole.slope, rel=1e-12)
    np.testing.assert_allclose(slabs.data, whole.data, rtol=0, atol=1e-13)


def test_data_that_fine_is_splined_at_its_own_resolution_within_a_small_multiple_of_the_file():
    assert series.default_upsample((64, 64, 64), False) == 3
    assert series.default_upsample((128, 128, 128), False) == 2
    samples = (296, 296, 296)
    assert series.default_upsample(samples, False) == 1
    q = tuple(n - 1 for n in samples)
    file = 8 * 296**3  # 207 MB of float64
    assert series.spline_bytes(samples, q) < 2 * 10**9 and series.spline_bytes(samples, q) < 8 * file


def test_weighing_a_spectrum_that_cannot_fit_is_refused_with_the_sizes(tmp_path, monkeypatch):
    path = tmp_path / "big.npy"
    np.save(path, RNG.normal(size=(20, 20, 20)))
    monkeypatch.setattr(series, "free_memory", lambda: 2**20)
    with pytest.raises(FsurfError) as err:
        series.series(path, box=((-1, 1),) * 3, terms=125)  # the largest 125: every term must be weighed
    message = str(err.value)
    assert "needs about 6 MiB of memory to weigh all 54,872 terms of its series (38 × 38 × 38)" in message
    assert "1 MiB is free" in message
    prepared = series.series(path, box=((-1, 1),) * 3, terms=125, select="lowest").prepared  # needs only those
    assert prepared.terms >= 125


def test_a_long_preparation_says_so_and_its_time_is_preparing_data(tmp_path, monkeypatch):
    path = tmp_path / "field.npy"
    x = np.linspace(-1, 1, 24)
    np.save(path, np.sqrt(x[:, None, None] ** 2 + x[None, :, None] ** 2 + x[None, None, :] ** 2))
    notes = []
    monkeypatch.setattr(series, "announce", notes.append)
    monkeypatch.setattr(series, "LARGE_PREPARE", 1)
    r = fsurf.render(f'fourier("{path}", box=-1:1) = 0.7', width=24, height=24, bounds=(-1, 1))
    assert r.hit.any()
    assert len(notes) == 1 and notes[0].startswith(f'preparing fourier("{path}"') and "spline grid" in notes[0]
    assert r.stats["prepare_s"] > 0 and r.stats["total_s"] >= r.stats["prepare_s"] + r.stats["compile_s"]
    again = fsurf.render(f'fourier("{path}", box=-1:1) = 0.7', width=24, height=24, bounds=(-1, 1))
    assert again.stats["prepare_s"] == 0 and len(notes) == 1  # prepared once, kept
