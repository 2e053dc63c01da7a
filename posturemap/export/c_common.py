"""What the generated C sources share: exact double literals and checked identifiers and strings."""

from __future__ import annotations

import json
import re


def c_double(v) -> str:
    """A C double literal of ``v``: the shortest round-trip decimal, so the C constant is the same double."""
    return repr(float(v))


FAST_MATH_REFUSAL = "refuses -ffast-math"     # in the #error every generated .c raises under fast math


def fast_math_guard(filename: str) -> str:
    """The ``#error`` a generated ``.c`` starts with: under ``-ffast-math`` / ``-Ofast`` / ``-ffinite-math-only``
    the compiler may assume no NaN or inf exists (dropping ``isfinite`` checks: NaN inputs would count as
    valid) and reassociate (the frames would no longer be the Python reference's bit for bit)."""
    return (f"#if defined(__FAST_MATH__) || (defined(__FINITE_MATH_ONLY__) && __FINITE_MATH_ONLY__)\n"
            f"#error \"{filename} {FAST_MATH_REFUSAL}, -Ofast and -ffinite-math-only: they may drop its NaN "
            f"checks and change its rounding\"\n#endif\n")


def check_prefix(prefix: str) -> None:
    """Refuse a C prefix that is not an ASCII identifier."""
    if not (prefix.isidentifier() and prefix.isascii()):
        raise ValueError(f"C prefix must be an ASCII identifier, got {prefix!r}")


def c_names(names) -> str:
    """The channel names as a C initialiser list of plain string literals (refusing names that need escapes)."""
    bad = [s for s in names if not re.fullmatch(r"[A-Za-z0-9_. -]+", s)]
    if bad:
        raise ValueError(f"channel names {bad} cannot be written as plain C string literals")
    return ", ".join(json.dumps(s) for s in names)
