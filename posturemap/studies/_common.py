"""Shared plotting set-up for the studies (headless matplotlib)."""

import argparse
import os
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from posturemap.infra.artifacts import WRITE_SUFFIX, apply_umask, atomic_write_json, read_json  # noqa: E402
from posturemap.pipeline import summaries  # noqa: E402

PRETTY = {
    "hip_flexion": "Hip flex", "hip_adduction": "Hip add", "hip_rotation": "Hip rot (int)",
    "knee_flexion": "Knee flex", "ankle_dorsiflexion": "Ankle dorsiflex", "subtalar_inversion": "Subtalar inv",
    "trunk_flexion": "Trunk flex (pitch)", "trunk_bending": "Trunk bend (roll, left +)",
}


def pretty_joint(name: str) -> str:
    for key, label in PRETTY.items():
        if name.startswith(key):
            side = name[len(key) + 1:]
            return f"{label} {'R' if side == 'r' else 'L' if side == 'l' else ''}".strip()
    return name


# Every study's output goes through these three (tests/studies/test_paths.py holds them to it):
#   results/<study>/figures/  PNG, the CSV of its data, <name>.caption.json, meshcat pages
#   results/<study>/tables/   markdown tables and their CSV
#   results/comparisons/      paper-vs-ours rows (<study module>.json) and the cross-study lower bound
# where <study> is the folder of the subject the study is about (``subject_dir.name``: audu2014 for seed 002,
# nataraj2012 for seed 000); the stages' own artifacts stay in results/<study>/ beside these two folders.
FIGURES, TABLES, COMPARISONS = "figures", "tables", "comparisons"


def _output(results, study: str, kind: str, name: str) -> Path:
    if Path(name).name != name:
        raise ValueError(f"study output {name!r} must be a file name, not a path")
    folder = Path(results) / COMPARISONS if study == COMPARISONS else Path(results) / study / kind
    folder.mkdir(parents=True, exist_ok=True)
    return folder / name


def figure_path(results, study: str, name: str) -> Path:
    """``results/<study>/figures/<name>`` (``results/comparisons/<name>`` for the cross-study outputs)."""
    return _output(results, study, FIGURES, name)


def table_path(results, study: str, name: str) -> Path:
    """``results/<study>/tables/<name>`` (``results/comparisons/<name>`` for the cross-study outputs)."""
    return _output(results, study, TABLES, name)


def comparison_path(results, name: str) -> Path:
    """``results/comparisons/<name>``: what compares the papers with us, or the two seeds with each other."""
    return _output(results, COMPARISONS, "", name)


def savefig(fig, path):
    path = str(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{os.path.basename(path)}.", suffix=WRITE_SUFFIX,
                               dir=os.path.dirname(path) or ".")
    apply_umask(fd)
    os.close(fd)
    fig.savefig(tmp, dpi=110, bbox_inches="tight", format="png")
    os.replace(tmp, path)
    plt.close(fig)


def write_comparison(results, study: str, rows: list[dict]):
    """Paper-vs-ours rows of one study (``results/comparisons/<study>.json``), collected into the report.

    Each row: seed ("002" or "000"), item, paper (the published value, quoted as text), ours, note.
    """

    for r in rows:
        missing = {"seed", "item", "paper", "ours"} - set(r)
        if missing:
            raise ValueError(f"comparison row of {study} lacks {sorted(missing)}")
    return atomic_write_json(comparison_path(results, f"{study}.json"), {"study": study, "rows": rows})


def write_figure_caption(png, caption: str):
    """``<name>.caption.json`` beside the figure ``<name>.png``: the caption the report shows under it."""
    png = Path(png)
    return atomic_write_json(png.with_name(png.stem + ".caption.json"), {"figure": png.name, "caption": caption})


def read_stage(path, stage: str):
    """An artifact a pipeline stage wrote; a clear error naming the stage when it is missing."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path} is missing: run the {stage} stage first (posturemap reproduce)")
    return read_json(path)


def run_as_script(main, doc: str, subject: str):
    """``python -m posturemap.studies.<name> [--results DIR] [--subject NAME]``: run one study on existing artifacts."""
    ap = argparse.ArgumentParser(description=doc)
    ap.add_argument("--results", type=Path, default=Path("results"))
    ap.add_argument("--subject", default=subject)
    a = ap.parse_args()
    print(summaries.written(main(a.results, a.results / a.subject)))
