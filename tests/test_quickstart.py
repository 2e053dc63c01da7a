"""The README's quick start runs as written, in an empty folder, writes nothing, and prints what the README shows.

The expected lines sit between the ``quickstart-output`` markers; ``scripts/update_tutorial.py`` rewrites them
(numbers compared within ``REL_TOL``: the solvers' last digits differ between BLAS builds).
"""

import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

import posturemap

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))
from update_tutorial import lines_match, quick_start_block, quick_start_output  # noqa: E402

REL_TOL = 0.02


def run_quick_start(folder: Path) -> str:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH")) if p)}
    res = subprocess.run([sys.executable, "-c", quick_start_block()], cwd=folder, env=env, capture_output=True,
                         text=True, timeout=300)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-3000:]
    return res.stdout


def test_the_package_docstring_shows_the_same_quick_start():
    assert textwrap.indent(quick_start_block(), "    ") in posturemap.__doc__


def test_the_quick_start_runs_in_memory_and_prints_the_readmes_lines(tmp_path):
    out = run_quick_start(tmp_path)
    assert list(tmp_path.iterdir()) == []                    # nothing written: no results folder
    efforts = {m.group(1): float(m.group(2)) for m in
               re.finditer(r"^(.+?)\s+mean upper-limb effort\s+([\d.]+) N$", out, re.M)}
    assert set(efforts) == {"upper limbs alone", "baseline", "posture follower"}, out
    # stimulation takes load off the arms of this body (its unstimulated knees buckle)
    assert max(efforts["baseline"], efforts["posture follower"]) < 0.5 * efforts["upper limbs alone"]
    expected = quick_start_output()
    assert lines_match(out.splitlines(), expected, REL_TOL), \
        f"the quick start printed\n{out}\nbut the README shows\n" + "\n".join(expected) + \
        "\n(python scripts/update_tutorial.py rewrites the README's lines)"


@pytest.mark.parametrize("printed, ok", [("baseline 61.9 N", True), ("baseline 64.0 N", False), ("baseline N", False),
                                         ("posture 61.3 N", False)])
def test_lines_match_compares_numbers_within_the_tolerance(printed, ok):
    assert lines_match([printed], ["baseline 61.3 N"], REL_TOL) is ok
