"""The fast check beside the slow end-to-end reproduce run (tests/test_cli.py): every study is wired in."""

import importlib
import inspect
from pathlib import Path

from posturemap.pipeline import reproduce

STUDY_LISTS = (reproduce.STUDIES, reproduce.STUDIES_000, reproduce.STUDIES_TRAJOPT, reproduce.STUDIES_COMBINED,
               reproduce.STUDIES_HTML)


def test_every_study_module_is_run_by_reproduce_once():
    names = [n for names in STUDY_LISTS for n in names]
    assert len(names) == len(set(names))
    modules = {p.stem for p in (Path(reproduce.__file__).parents[1] / "studies").glob("*.py")
               if not p.stem.startswith("_")}
    assert set(names) == modules, f"not run by reproduce: {modules - set(names)}; unknown: {set(names) - modules}"


def test_every_study_has_main_of_results_and_subject_dir():
    for name in (n for names in STUDY_LISTS for n in names):
        main = importlib.import_module(f"posturemap.studies.{name}").main
        assert list(inspect.signature(main).parameters)[:2] == ["results", "subject_dir"], name
