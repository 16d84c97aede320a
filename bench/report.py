"""benchmark rows → aligned plain-text tables, Markdown, CSV and the Pareto plot.

A part returns Tables: a title, columns (key, header, format) and rows as
plain dicts of raw values, so the same rows print on the terminal, go into
RESULTS.md and into the CSV file unchanged.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field


@dataclass(frozen=True)
class Column:
    key: str
    header: str
    fmt: str = ""  # a format spec for numbers ('.3g', '.1%'); strings print as they are


@dataclass
class Table:
    title: str
    columns: list[Column]
    rows: list[dict] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    skipped: str | None = None  # why the table has no rows ("skipped: install fsurf[bench]")


def cell(value, fmt: str) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    if isinstance(value, str) or not fmt:
        return str(value)
    return format(value, fmt)


def _cells(table: Table) -> tuple[list[str], list[list[str]]]:
    headers = [c.header for c in table.columns]
    body = [[cell(row.get(c.key), c.fmt) for c in table.columns] for row in table.rows]
    return headers, body


def text(table: Table) -> str:
    """The table as aligned plain text: text columns to the left, numbers to the right."""
    lines = [table.title, "=" * len(table.title)]
    if table.skipped:
        return "\n".join([*lines, table.skipped, *table.notes, ""])
    headers, body = _cells(table)
    widths = [max(len(h), *(len(r[i]) for r in body)) if body else len(h) for i, h in enumerate(headers)]
    left = [not c.fmt for c in table.columns]

    def line(values):
        parts = [v.ljust(w) if lf else v.rjust(w) for v, w, lf in zip(values, widths, left, strict=True)]
        return "  ".join(parts).rstrip()

    lines += [line(headers), line(["-" * w for w in widths]), *(line(r) for r in body)]
    return "\n".join([*lines, *table.notes, ""])


def markdown(table: Table) -> str:
    """The table as GitHub Markdown, with its notes as a paragraph below."""
    lines = [f"### {table.title}", ""]
    if table.skipped:
        return "\n".join([*lines, table.skipped, "", *table.notes, ""])
    headers, body = _cells(table)
    align = ["---" if not c.fmt else "---:" for c in table.columns]
    lines += ["| " + " | ".join(headers) + " |", "| " + " | ".join(align) + " |"]
    lines += ["| " + " | ".join(r) + " |" for r in body]
    if table.notes:
        lines += ["", *table.notes]
    return "\n".join([*lines, ""])


def write_csv(tables: list[tuple[str, Table]], path) -> None:
    """Every row of every table, one CSV: part and table columns first, then the union of the keys."""
    keys: list[str] = []
    for _, table in tables:
        for row in table.rows:
            keys += [k for k in row if k not in keys and not k.startswith("_")]
    with open(path, "w", newline="") as fh:
        writer = csv.DictWriter(fh, ["part", "table", *keys], extrasaction="ignore")
        writer.writeheader()
        for part, table in tables:
            for row in table.rows:
                writer.writerow({"part": part, "table": table.title, **row})


def plot_pareto(points: list[dict], path) -> bool:
    """Time against depth error (p99) and against hit/miss disagreement, one panel row per scene.

    `points` are rows with scene, method, point, frame_s, err_p99 and
    mismatch; a curve per method joins its Pareto-optimal points, the others
    are dots, and a star marks fsurf's defaults.
    Returns False (and draws nothing) without matplotlib.
    """
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return False
    scenes = list(dict.fromkeys(p["scene"] for p in points))
    methods = list(dict.fromkeys(p["method"] for p in points))
    colours = dict(zip(methods, plt.rcParams["axes.prop_cycle"].by_key()["color"], strict=False))
    fig, axes = plt.subplots(len(scenes), 2, figsize=(11, 3.2 * len(scenes)), squeeze=False)
    for row, scene in zip(axes, scenes, strict=True):
        panels = ((row[0], "err_p99", "depth error p99 / scene size"), (row[1], "mismatch", "hit/miss differs"))
        for ax, metric, label in panels:
            floor = 1e-17 if metric == "err_p99" else 0.0
            for method in methods:
                mine = [p for p in points if p["scene"] == scene and p["method"] == method]
                if not mine:
                    continue
                xs = [p["frame_s"] for p in mine]
                ys = [max(p[metric], floor) for p in mine]
                ax.scatter(xs, ys, s=14, color=colours[method], alpha=0.6)
                front = pareto_front(list(zip(xs, ys, strict=True)))
                ax.plot(*zip(*front, strict=True), "-o", ms=4, color=colours[method], label=method)
            default = [p for p in points if p["scene"] == scene and p["method"] == "robust" and p["point"] == "default"]
            for p in default:
                ax.scatter(
                    [p["frame_s"]],
                    [max(p[metric], floor)],
                    s=160,
                    marker="*",
                    color="black",
                    zorder=5,
                    label="fsurf defaults",
                )
            ax.set_xscale("log")
            if metric == "err_p99":
                ax.set_yscale("log")
            else:
                ax.set_yscale("symlog", linthresh=1e-4)
                ax.set_ylim(bottom=0)
            ax.set_xlabel("time per frame (s)")
            ax.set_ylabel(label)
            ax.set_title(scene, fontsize=10)
            ax.grid(True, which="both", alpha=0.25)
        row[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def pareto_front(points: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """The (time, error) points no other point beats on both, sorted by time."""
    front, best = [], math.inf
    for t, e in sorted(points):
        if e < best:
            front.append((t, e))
            best = e
    return front
