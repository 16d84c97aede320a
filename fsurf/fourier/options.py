"""What a fourier(...) term asks for: the file and its options (FourierSpec), without sympy.

The sympy functions that stand for a term in F are fsurf.fourier.spec's; a
render plan (fsurf.kernels.plan) keeps a kernel's specs as `facts` and
rebuilds them with `from_facts`, so a cached fourier() render needs no sympy.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

OPTIONS = ("box", "periodic", "terms", "select", "eval", "upsample", "damping")
SELECTS = ("largest", "lowest")
EVALS = ("spline", "direct")
DAMPINGS = ("none", "lanczos")

Box = tuple[tuple[float, float], tuple[float, float], tuple[float, float]]


@dataclass(frozen=True)
class FourierSpec:
    """One `fourier(...)` as written: the file and its options (None: not given).

    `file` is the absolute path (relative paths resolve against the current
    directory when parsed). `default_box` is the scene's bounds, filled in at
    render time; it is used when neither `box=` nor the file gives a box.
    """

    path: str
    file: str
    box: Box | None = None
    periodic: bool | None = None
    terms: int | None = None
    select: str | None = None
    eval_mode: str | None = None
    upsample: int | None = None
    damping: str | None = None
    default_box: Box | None = None

    def text(self) -> str:
        """The term as the language writes it (options that were given only)."""
        quote = "'" if '"' in self.path else '"'
        parts = [f"{quote}{self.path}{quote}"]
        if self.box is not None:
            ranges = [f"{lo:g}:{hi:g}" for lo, hi in self.box]
            parts.append("box=" + (ranges[0] if len(set(ranges)) == 1 else "(" + ", ".join(ranges) + ")"))
        if self.periodic is not None:
            parts.append(f"periodic={'true' if self.periodic else 'false'}")
        for key, value in (
            ("terms", self.terms),
            ("select", self.select),
            ("eval", self.eval_mode),
            ("upsample", self.upsample),
            ("damping", self.damping),
        ):
            if value is not None:
                parts.append(f"{key}={value}")
        return f"fourier({', '.join(parts)})"


def facts(spec: FourierSpec) -> dict:
    """The spec as JSON's types (what a render plan keeps)."""
    return asdict(spec)


def from_facts(recorded: dict) -> FourierSpec:
    """`facts` of a spec back to the spec (JSON's lists back to the tuples of a box)."""

    def box(value):
        return None if value is None else tuple((float(lo), float(hi)) for lo, hi in value)

    return FourierSpec(**{**recorded, "box": box(recorded["box"]), "default_box": box(recorded["default_box"])})
