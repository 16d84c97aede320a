"""The benchmark suite's smoke test: `fsurf bench --quick` runs, and its errors stay within what it claims.

It never asserts a time: the machine is shared and noisy. It checks that
every part produced its table (or said why it skipped), that each point of
the time-against-error sweep meets the depth error it claims, that the
paper's algorithm in NumPy renders the same eggcrate as fsurf's `monotone`
method, that a finer marching-cubes grid is more accurate, and that the
CSV, plot and Markdown are written.
"""

import argparse
import importlib.util

import pytest

from bench import report, runner


@pytest.fixture(scope="module")
def results():
    return runner.run(quick=True, log=lambda *args: None)


def rows(results, part):
    return [row for table in results[part] for row in table.rows]


def test_every_part_reports(results):
    assert list(results) == list(runner.PARTS)
    for part, tables in results.items():
        for table in tables:
            assert table.rows or table.skipped, f"{part}: '{table.title}' has no rows and no reason"
            assert table.title in report.text(table)


def test_each_point_meets_the_error_it_claims(results):
    points = rows(results, "pareto")
    assert points
    claimed = [p for p in points if p["claim"] is not None]
    assert claimed
    for p in claimed:
        assert p["within"] == "yes", f"{p['scene']} {p['method']} {p['point']}: median {p['err_median']:.2g}"
    for p in points:
        if p["method"] == "robust" and p["point"] == "default":
            assert p["err_max"] < 1e-6 and p["mismatch"] < 0.01, p


def test_the_paper_baseline_renders_the_same_scene(results):
    for row in rows(results, "paper"):
        if isinstance(row.get("fsurf_s"), float) and row["scene"].startswith("eggcrate"):
            assert row["same_hits"] > 0.99, row


@pytest.mark.skipif(importlib.util.find_spec("skimage") is None, reason="needs fsurf[bench]")
def test_a_finer_mesh_is_more_accurate(results):
    by_scene = {}
    for row in rows(results, "mesh"):
        by_scene.setdefault(row["scene"], []).append(row)
    assert by_scene
    for scene, grid_rows in by_scene.items():
        grid_rows.sort(key=lambda r: r["grid"])
        assert grid_rows[-1]["err_median"] < grid_rows[0]["err_median"], scene


def test_latency_rerender_does_not_recompile(results):
    rerender = [r for r in rows(results, "latency") if r["what"].startswith("re-render")]
    assert rerender and rerender[0]["recompiles"] == 0


def test_outputs_are_written(results, tmp_path):
    tables = [(name, t) for name, ts in results.items() for t in ts]
    report.write_csv(tables, tmp_path / "bench.csv")
    assert (tmp_path / "bench.csv").read_text().startswith("part,table,")
    plot = tmp_path / "pareto.png"
    drew = report.plot_pareto(runner.plot_points(results), plot)
    assert drew == plot.exists()
    runner.write_markdown(results, tmp_path / "RESULTS.md", plot if drew else None, quick=True, seconds=1.0)
    text = (tmp_path / "RESULTS.md").read_text()
    assert "## 2. Time against error" in text and "Machine:" in text


def test_the_stress_part_holds_the_readme_s_miss_table():
    """`fsurf bench --stress` is the source of the README's miss rates: at a tiny size, the default
    marcher misses none of the thin shell, the thin torus and the double root at max_step S/50 and S/10,
    certified misses nothing, and monotone misses the double root entirely."""
    from bench import stress

    cost, thin, hard = stress.run(quick=True, pixels=24, log=lambda *args: None)
    assert cost.rows and all(row["evals"] > 0 and row["frame_s"] > 0 for row in cost.rows)
    cases = {row["case"] for row in thin.rows}
    assert len(cases) == 3 and not thin.skipped
    for row in thin.rows:
        expected = 1.0 if row["method"] == "monotone" and row["case"].startswith("double root") else 0.0
        assert row["missed"] == expected, row
    assert {row["method"] for row in hard.rows} == {"robust", "certified"} and len(hard.rows) == 4
    for row in hard.rows:
        assert row["reference_hits"] > 0, row
        if row["method"] == "certified":  # its earlier hits are slivers the dense reference stepped over
            assert row["missed"] == 0 and row["earlier"] == row["crossing"], row
    assert {(row["method"], row["max_step"]) for row in thin.rows} == {
        ("robust", 1 / 50),
        ("robust", 1 / 10),
        ("certified", None),
        ("monotone", 1 / 50),
        ("monotone", 1 / 10),
    }


def test_the_hard_part_counts_each_method_s_missed_first_hits(results):
    """The quick hard part: the lattice in a sphere and the CSG difference at 32², robust and certified,
    each judged against the dense reference; the default marcher misses none."""
    table = results["hard"][0]
    assert {row["scene"] for row in table.rows} == {"lattice in a sphere (30x)", "sphere minus 3 cylinders"}
    for row in table.rows:
        assert row["reference_hits"] > 0 and row["march_s"] > 0, row
        if row["method"] == "certified":
            assert row["missed"] == 0 and row["unproven"] == 0 and row["earlier"] == row["crossing"], row


def test_bench_stress_runs_only_the_stress_part(monkeypatch):
    seen = []
    monkeypatch.setattr(runner, "run", lambda quick, parts: seen.append((quick, parts)) or {})
    parser = argparse.ArgumentParser()
    runner.add_arguments(parser)
    assert runner.from_args(parser.parse_args(["--stress", "--quick"])) == 0
    assert seen == [(True, ["stress"])]


def test_the_cell_shape_scan_compares_hits_and_puts_the_shape_back():
    from bench import shape
    from fsurf.march import frustum

    before = frustum.hierarchy()
    chosen = [s for s in shape.scenes() if s[0] in ("bounded eggcrate", "sphere minus 3 cylinders")]
    table = shape.scan([1.0, 2.5], 24, 1, chosen)
    assert [row["scene"] for row in table.rows] == ["sphere minus 3 cylinders", "bounded eggcrate"]
    for row in table.rows:
        assert row["hits2.5"].startswith("same") and row["x2.5"] > 0 and row["base_ms"] > 0
    assert frustum.hierarchy().tolist() == before.tolist()


def test_the_ratio_table_compares_both_methods_on_every_kind_of_scene():
    from bench import ratios

    names = [s[0] for s in ratios.scenes()]
    for kind in ("lattice in a sphere (30x)", "tan(x) = y", "double root (|p|²-1)² = 0", "bounded eggcrate"):
        assert kind in names  # hard, singular, thin and smooth scenes
    chosen = [s for s in ratios.scenes() if s[0] in ("tan(x) = y", "bounded eggcrate")]
    table = ratios.compare(24, 1, chosen)
    assert [row["scene"] for row in table.rows] == ["tan(x) = y", "bounded eggcrate"]
    for row in table.rows:
        assert row["robust_ms"] > 0 and row["certified_ms"] > 0
        assert row["ratio"] == pytest.approx(row["certified_ms"] / row["robust_ms"])
        assert row["interval_evals"] > 0  # the certified rows are the certified marcher's
    assert table.notes[-1].startswith("more than 1.1× robust:")
