"""A run's results depend only on its inputs: not on the worker count, on which stage caches exist, or on the
order tasks finish; and a downstream stage is reused only while the upstream results it read are unchanged.

The end-to-end checks run ``posturemap reproduce --quick`` three times (slow tier); the key test is fast.
"""
import importlib.util
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from posturemap.infra.artifacts import read_verified_json, write_verified_json
from posturemap.infra.stage_cache import content_digest

ROOT = Path(__file__).resolve().parents[2]
_spec = importlib.util.spec_from_file_location("compare_results", ROOT / "scripts" / "compare_results.py")
compare_results = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(compare_results)


def test_content_digest_follows_results_not_timings_or_keys(tmp_path):
    path = tmp_path / "protocol_summary.json"
    write_verified_json(path, {"key": "k1", "efforts_N": {"baseline": {"forward": 87.0}}, "wall_time_s": 1.0,
                               "runs": [{"real_time_factor": 120.0, "mean_effort_N": 87.0}]})
    first = content_digest(path)
    write_verified_json(path, {"key": "k1", "efforts_N": {"baseline": {"forward": 87.0}}, "wall_time_s": 9.5,
                               "runs": [{"real_time_factor": 61.0, "mean_effort_N": 87.0}]})
    assert content_digest(path) == first                 # another run's timings: the same results
    write_verified_json(path, {"key": "k1", "efforts_N": {"baseline": {"forward": 88.0}}, "wall_time_s": 9.5,
                               "runs": [{"real_time_factor": 61.0, "mean_effort_N": 87.0}]})
    assert content_digest(path) != first                 # the same inputs' key, other results: not reused
    assert content_digest(tmp_path / "missing.json") is None


def _results_differ(a: Path, b: Path) -> list[str]:
    """compare_results' differences, less the stage keys: a key hashes its inputs' text, and an upstream file's
    text holds its wall times, so two from-scratch runs have other keys for the same results (a rerun of one
    of them reuses every stage: the keys there are equal, as the fresh-clone check shows)."""
    return [d for d in compare_results.compare(a, b)
            if not d.startswith("compared ") and not d.split(":", 1)[0].endswith(("key", "_key"))]


def _reproduce(results: Path, workers: int) -> None:
    cmd = [sys.executable, "-m", "posturemap.cli", "-q", "reproduce", "--quick", "--no-html", "--results",
           str(results), "--workers", str(workers)]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=results.parent, timeout=3600)
    assert proc.returncode == 0, proc.stderr[-3000:]


def _stage_caches(results: Path) -> list[Path]:
    """Every cached stage artifact a rerun may reuse: stage summaries, per-point caches, simulation runs."""
    out = [p for p in results.rglob("*") if p.is_file() and (".cache" in p.parts or p.suffix == ".npz")]
    out += [p for p in results.rglob("*.json") if ".cache" not in p.parts and "figures" not in p.parts
            and "tables" not in p.parts and "comparisons" not in p.parts and p.parent != results
            and p.name != "model.json"]
    return sorted(set(out))


@pytest.fixture(scope="module")
def one_worker(tmp_path_factory):
    results = tmp_path_factory.mktemp("w1") / "results"
    results.mkdir()
    _reproduce(results, 1)
    return results


@pytest.mark.slow
def test_worker_count_and_missing_caches_do_not_change_results(one_worker, tmp_path):
    two = tmp_path / "w2" / "results"
    two.mkdir(parents=True)
    _reproduce(two, 2)
    assert _results_differ(one_worker, two) == []
    # half the stage caches gone (every second one, in path order), the rest reused: the same files
    half = tmp_path / "half" / "results"
    shutil.copytree(one_worker, half)
    caches = _stage_caches(half)
    assert len(caches) > 20
    for p in caches[::2]:
        p.unlink()
    _reproduce(half, 2)
    assert _results_differ(one_worker, half) == []
    assert not list(half.rglob("*.lock")), "a finished run leaves no lock file"
    for p in half.rglob("*"):
        if p.is_file() and p.suffix in (".md", ".json", ".csv", ".html"):
            assert "Traceback (most recent call last)" not in p.read_text(errors="replace"), p


@pytest.mark.slow
def test_a_changed_upstream_result_reaches_every_table_that_reads_it(one_worker, tmp_path):
    """An upstream result that changes while its inputs' key does not (what a non-deterministic stage does) is
    not hidden by a reused downstream stage: the lower bound, seed 000's protocol runs and their tables change."""
    run = tmp_path / "changed" / "results"
    shutil.copytree(one_worker, run)
    sub = run / "audu2014"
    summary = read_verified_json(sub / "protocol_summary.json")
    before = {p: p.read_text() for p in (run / "comparisons" / "trajopt_lower_bound.md",
                                         run / "comparisons" / "combined_controller.md",
                                         sub / "seed000_posture_shift.json", sub / "lower_bound.json")}
    for target in summary["efforts_N"]["baseline"]:
        summary["efforts_N"]["baseline"][target] *= 1.5          # same key, other efforts
    write_verified_json(sub / "protocol_summary.json", summary)
    _reproduce(run, 2)
    for p, text in before.items():
        assert p.read_text() != text, f"{p} was reused beside a changed protocol_summary.json"
    assert json.loads((sub / "protocol_summary.json").read_text())["efforts_N"]["baseline"] == \
        summary["efforts_N"]["baseline"]                           # the protocol stage itself was reused
