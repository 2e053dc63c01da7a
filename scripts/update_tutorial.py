"""Run docs/tutorial.md's commands and the README's quick start, and rewrite their expected-output blocks.

    python scripts/update_tutorial.py [--check] [--keep DIR]

The tutorial's fenced blocks are of three kinds: a block whose first line is ``# file: NAME`` (``// file:
NAME`` in C) is written to NAME; a ```` ```bash ```` block is run by bash (``set -euo pipefail``, in an
empty folder, with ``posturemap`` and ``python`` bound to this interpreter and this source tree on
PYTHONPATH); a ```` ```text ```` block right after a bash block is that command's expected standard
output (its standard error -- progress, log lines -- is not shown).  This script rewrites every text block
with what its command printed, and the README's ``quickstart-output`` block with what the quick start
printed.  ``--check`` rewrites nothing and exits 1 when a printed line differs from its block beyond
:data:`REL_TOL` (what ``tests/test_tutorial.py`` asserts).

Run it after a change that moves the tutorial's numbers (the model, the solvers, the statics, the
simulator) and commit the rewritten pages.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TUTORIAL = ROOT / "docs" / "tutorial.md"
README = ROOT / "README.md"
FENCE = re.compile(r"^```(\w+)\n(.*?)^```$", re.S | re.M)
FILE_LINE = re.compile(r"^(?:#|//) file: (\S+)\n")
QS_BEGIN, QS_END = "<!-- quickstart-output:begin -->", "<!-- quickstart-output:end -->"
NUMBER = re.compile(r"[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?")
# printed numbers may differ from the page's by this much (relative) or by one unit of their last printed
# digit: the solvers' last digits move between BLAS builds and machines
REL_TOL = 0.02


def blocks(text: str) -> list[tuple[str, str, tuple[int, int]]]:
    """(language, body, span of the body in ``text``) of every fenced block, in order."""
    return [(m.group(1), m.group(2), m.span(2)) for m in FENCE.finditer(text)]


def _last_digit(number: str) -> float:
    """One unit in the last printed digit of a decimal number ("61.3" -> 0.1); 0 for an integer."""
    mantissa = number.lower().split("e")[0]
    if "." not in mantissa:
        return 0.0
    exponent = int(number.lower().split("e")[1]) if "e" in number.lower() else 0
    return 10.0 ** (exponent - len(mantissa.split(".")[1]))


def lines_match(printed: list[str], expected: list[str], rel_tol: float = REL_TOL) -> bool:
    """Whether ``printed`` equals ``expected`` line by line (blank lines and trailing spaces aside), the text
    exactly and each number within ``rel_tol`` of the page's or one unit of its last printed digit."""
    printed = [p.rstrip() for p in printed if p.strip()]
    expected = [e.rstrip() for e in expected if e.strip()]
    if len(printed) != len(expected):
        return False
    for p, e in zip(printed, expected):
        if NUMBER.sub("#", p).split() != NUMBER.sub("#", e).split():
            return False
        for a, b in zip(NUMBER.findall(p), NUMBER.findall(e)):
            if abs(float(a) - float(b)) > max(rel_tol * abs(float(b)), _last_digit(b)) + 1e-12:
                return False
    return True


def _env() -> dict:
    path = os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH")) if p)
    return {**os.environ, "PYTHONPATH": path, "PY": sys.executable, "OPENBLAS_NUM_THREADS": "1"}


PRELUDE = 'posturemap() { "$PY" -m posturemap.cli "$@"; }\npython() { "$PY" "$@"; }\nset -euo pipefail\n'


def run_tutorial(folder: Path, text: str | None = None) -> list[dict]:
    """Write the tutorial's files and run its commands in ``folder``; per command: its body, exit status,
    stdout, stderr and the expected block's body and span (None when the tutorial shows no output)."""
    text = TUTORIAL.read_text() if text is None else text
    found = blocks(text)
    runs = []
    for i, (lang, body, span) in enumerate(found):
        m = FILE_LINE.match(body)
        if m:
            (folder / m.group(1)).write_text(body)
            continue
        if lang != "bash":
            continue
        res = subprocess.run(["bash", "-c", PRELUDE + body], cwd=folder, env=_env(), capture_output=True, text=True,
                             timeout=900)
        nxt = found[i + 1] if i + 1 < len(found) else None
        expected = nxt if nxt is not None and nxt[0] == "text" and text[span[1]:nxt[2][0]].count("```") == 2 else None
        runs.append({"command": body, "returncode": res.returncode, "stdout": res.stdout, "stderr": res.stderr,
                     "expected": None if expected is None else expected[1],
                     "expected_span": None if expected is None else expected[2]})
        if res.returncode != 0:
            break
    return runs


def quick_start_block(text: str | None = None) -> str:
    """The python block under the README's "Quick start" heading."""
    text = README.read_text() if text is None else text
    section = text.split("## Quick start", 1)[1].split("\n## ", 1)[0]
    found = [body for lang, body, _ in blocks(section) if lang == "python"]
    if len(found) != 1:
        raise ValueError(f"the README's quick start should be one python block, found {len(found)}")
    return found[0]


def quick_start_output(text: str | None = None) -> list[str]:
    """The lines the README says the quick start prints."""
    text = README.read_text() if text is None else text
    inner = text.split(QS_BEGIN, 1)[1].split(QS_END, 1)[0]
    return [body for lang, body, _ in blocks(inner) if lang == "text"][0].splitlines()


def run_quick_start(folder: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", quick_start_block()], cwd=folder, env=_env(), capture_output=True,
                          text=True, timeout=600)


def rewrite(text: str, runs: list[dict]) -> str:
    """``text`` with every expected block replaced by what its command printed."""
    for r in sorted((r for r in runs if r["expected_span"]), key=lambda r: r["expected_span"][0], reverse=True):
        a, b = r["expected_span"]
        text = text[:a] + r["stdout"].rstrip("\n") + "\n" + text[b:]
    return text


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="compare only; exit 1 on a difference")
    ap.add_argument("--keep", type=Path, default=None, help="run in this (empty) folder and keep it")
    a = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="posturemap-tutorial-") as tmp:
        folder = a.keep or Path(tmp)
        folder.mkdir(parents=True, exist_ok=True)
        runs = run_tutorial(folder)
        failed = [r for r in runs if r["returncode"] != 0]
        if failed:
            r = failed[0]
            print(f"$ {r['command']}\nexit {r['returncode']}\n{r['stdout'][-2000:]}\n{r['stderr'][-3000:]}")
            return 2
        (folder / "quickstart").mkdir(exist_ok=True)
        qs = run_quick_start(folder / "quickstart")
        if qs.returncode != 0:
            print(f"the README's quick start failed:\n{qs.stdout[-2000:]}\n{qs.stderr[-3000:]}")
            return 2
    differ = [r for r in runs if r["expected"] is not None
              and not lines_match(r["stdout"].splitlines(), r["expected"].splitlines())]
    qs_differs = not lines_match(qs.stdout.splitlines(), quick_start_output())
    for r in differ:
        print(f"$ {r['command'].strip()}\n--- the tutorial shows\n{r['expected']}--- it printed\n{r['stdout']}")
    if qs_differs:
        print("--- the README's quick start shows\n" + "\n".join(quick_start_output()) + f"\n--- it printed\n{qs.stdout}")
    if a.check:
        return 1 if differ or qs_differs else 0
    TUTORIAL.write_text(rewrite(TUTORIAL.read_text(), runs))
    readme = README.read_text()
    head, rest = readme.split(QS_BEGIN, 1)
    _, tail = rest.split(QS_END, 1)
    README.write_text(f"{head}{QS_BEGIN}\n```text\n{qs.stdout.rstrip()}\n```\n{QS_END}{tail}")
    print(f"rewrote {TUTORIAL.relative_to(ROOT)} ({len([r for r in runs if r['expected_span']])} output blocks) "
          f"and the quick start's output in {README.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
