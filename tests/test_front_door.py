"""The top-level package is a documented library: its names resolve, it imports cheaply, every layer says what it is."""

import importlib
import pydoc
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

import posturemap as pm

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = sorted(p.parent.name for p in (ROOT / "posturemap").glob("*/__init__.py"))


def test_every_front_door_name_resolves_and_is_documented():
    help_text = pydoc.render_doc(pm, renderer=pydoc.plaintext)
    for name in pm.__all__:
        assert getattr(pm, name) is not None, name
        assert name in pm.__doc__, f"{name} is exported but the package docstring does not name it"
        assert name in help_text
    assert set(pm.__all__) <= set(dir(pm))
    with pytest.raises(AttributeError, match="no attribute 'nothing_here'"):
        pm.nothing_here


def test_the_names_are_the_subpackages_objects():
    from posturemap.posture.in_memory import solve_grid
    from posturemap.simulation.posture_shift import simulate_posture_shift
    assert pm.solve_grid is solve_grid and pm.simulate_posture_shift is simulate_posture_shift


def test_importing_the_package_imports_no_subpackage():
    code = "import sys, posturemap; print(sorted(m for m in sys.modules if m.startswith('posturemap.')))"
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_the_version_is_declared_once():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert "version" not in project["project"] and "version" in project["project"]["dynamic"]
    assert project["tool"]["setuptools"]["dynamic"]["version"] == {"attr": "posturemap.__version__"}
    assert pm.__version__.count(".") == 2


@pytest.mark.parametrize("package", PACKAGES)
def test_every_subpackage_says_what_it_holds_and_may_import(package):
    doc = importlib.import_module(f"posturemap.{package}").__doc__ or ""
    assert len(doc.split()) >= 20, f"posturemap.{package} has no real docstring: {doc!r}"
    assert "import" in doc, f"posturemap.{package}'s docstring does not say what it may import"
