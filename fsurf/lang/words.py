"""The language's vocabulary in one place: keywords, functions, constants, methods, settings, orbit keys.

The parser (fsurf.lang.parse), the REPL's completion and highlighting, the
CLI and the scene all take their words from here, so a word added to the
language is known everywhere at once. Nothing here imports sympy: the
highlighter and completion load fast.
"""

from __future__ import annotations

# name -> (fewest arguments, most or None)
FUNCTIONS = {
    "sin": (1, 1),
    "cos": (1, 1),
    "tan": (1, 1),
    "asin": (1, 1),
    "acos": (1, 1),
    "atan": (1, 1),
    "atan2": (2, 2),
    "sinh": (1, 1),
    "cosh": (1, 1),
    "tanh": (1, 1),
    "exp": (1, 1),
    "log": (1, 1),
    "sqrt": (1, 1),
    "cbrt": (1, 1),
    "abs": (1, 1),
    "sign": (1, 1),
    "min": (1, None),
    "max": (1, None),
    "hypot": (2, 2),
}
BUILTIN_FUNCTIONS = FUNCTIONS  # the name the REPL and the highlighter know it by
FOURIER = "fourier"  # fourier(file, options): its own grammar rule, built by fsurf.fourier
COORDINATES = ("x", "y", "z")
CONSTANTS = ("pi", "e", "tau")
KEYWORDS = (
    "size", "bounds", "eye", "look_at", "lookat", "up", "fov", "orbit",
    "method", "view", "front", "back", "background", "aa", "set", "save", "none", "animate", "mesh",
)  # fmt: skip
# animate: the words it takes (keywords only inside it), what it sweeps besides parameters, its eases
ANIMATE_WORDS = ("from", "to", "ease", "frames", "fps")
RANGE_WORD = "in"  # a := 0.3 in 0:1: a parameter's range (a keyword only after a definition's value)
MESH_WORDS = ("resolution",)  # a keyword only inside mesh
CAMERA_SWEEPS = ("theta", "phi", "distance", "fov")
EASES = ("in-out", "in", "out")
DEFAULT_FRAMES = 60
DEFAULT_FPS = 24.0
MAX_FRAMES = 100_000
MARCH_KEYS = ("max_steps", "min_step", "max_step", "tol", "max_distance")
# work-skipping optimisations, on (1) by default; `set polynomial=0` turns one off (benchmarks compare both)
SWITCH_KEYS = ("polynomial", "adaptive_aa", "skip_empty")
SETTINGS_KEYS = MARCH_KEYS + SWITCH_KEYS
METHODS = ("certified", "robust", "newton", "monotone")  # the first is the default (never misses a first root)
VIEWS = ("shaded", "evals", "fit")  # view shaded | evals (what the image shows); view fit (where the camera stands)
ORBIT_KEYS = ("theta", "phi", "distance")
COLOURS = {
    "white": "#ffffff", "black": "#000000", "grey": "#808080", "gray": "#808080",
    "silver": "#c0c0c0", "red": "#ff0000", "green": "#008000", "blue": "#0000ff",
    "gold": "#ffd700", "orange": "#ffa500", "yellow": "#ffff00", "purple": "#800080",
    "teal": "#008080", "cyan": "#00ffff", "magenta": "#ff00ff", "pink": "#ffc0cb",
    "brown": "#a52a2a", "navy": "#000080",
}  # fmt: skip
# How each setting is written, for syntax errors inside one.


def reserved(name: str) -> str | None:
    """Why `name` cannot be defined by the user, or None."""
    if name in COORDINATES:
        return f"'{name}' is a coordinate and cannot be redefined"
    if name in CONSTANTS:
        return f"'{name}' is a constant and cannot be redefined"
    if name in FUNCTIONS or name == FOURIER:
        return f"'{name}' is a built-in function and cannot be redefined"
    if name in KEYWORDS:
        return f"'{name}' is a keyword and cannot be redefined"
    return None
