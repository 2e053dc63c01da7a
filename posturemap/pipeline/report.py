"""REPORT.md, REPORT.html and manifest.json: what a run produced, and how it compares with the papers.

The report has one section per study folder -- ``results/<subject>/{figures,tables}/`` of seed 002's
subject, then seed 000's, then ``results/comparisons/`` (what compares both seeds' controllers) -- each with
the paper-vs-ours rows the studies wrote (``results/comparisons/<study>.json``; the paper's column quotes the
published value, ours is computed by this run), every figure with its caption (``<name>.caption.json`` beside
``<name>.png``), the studies' markdown tables and the meshcat pages.  ``REPORT.md`` links the files;
``REPORT.html`` (:mod:`posturemap.pipeline.report_html`) embeds the figures, so it opens anywhere without a
server.  The manifest records the versions of every package the pipeline uses, the configuration and its
hash, the model hashes, the git commit and the time of each stage.
"""

from __future__ import annotations

import datetime as _dt
import importlib.metadata as md
import os
import platform
import subprocess
from pathlib import Path

import dataclasses
import re

from ..infra.artifacts import atomic_write_json, atomic_write_text, read_json
from .report_html import INTRO, paper_table, render_html
from .settings import config_hash

PACKAGES = ("posturemap", "numpy", "scipy", "casadi", "pin", "example-robot-data", "osqp", "meshcat", "matplotlib",
            "dask", "distributed", "opensim")
SEEDS = {"002": "Audu et al. 2014, posture-dependent control of stimulation (seed 002)",
         "000": "Nataraj et al. 2012, CoM-acceleration feedback control (seed 000)"}
# the folder (subject) of each seed's studies when the caller does not say
DEFAULT_FOLDERS = {"002": "audu2014", "000": "nataraj2012"}
COMPARISONS = "comparisons"
COMPARISONS_TITLE = "Both seeds: the least upper-limb effort of each posture shift beside every controller"


def package_versions() -> dict:
    out = {}
    for name in PACKAGES:
        try:
            out[name] = md.version(name)
        except md.PackageNotFoundError:
            out[name] = None
    out["python"] = platform.python_version()
    return out


def git_commit(folder: Path) -> str:
    try:
        res = subprocess.run(["git", "rev-parse", "HEAD"], cwd=folder, capture_output=True, text=True, timeout=10)
        commit = res.stdout.strip() if res.returncode == 0 else "unknown (not a git checkout)"
        # the source's state, not the results': a run rewrites committed files under results/ before the
        # manifest is written, which says nothing about the code that made them
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--", ".",
                                ":(exclude)results"], cwd=folder, capture_output=True, text=True,
                               timeout=10).stdout.strip()
        return commit + (" (with uncommitted changes)" if dirty and res.returncode == 0 else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown (git not available)"


def random_seeds(cfg: dict) -> dict:
    """Every random generator's seed a run uses (each stage derives per-task generators from it and the task's
    own index, never from the order tasks run in), as the manifest records them."""
    import inspect
    from ..feedback.ann import TrainSettings
    from ..simulation.simulator import SimulationConfig
    from .seed000 import run_induced_stage, run_regression_stage

    def default(fn):
        return inspect.signature(fn).parameters["seed"].default
    return {"posture_grid_random_starts": cfg["grid"]["seed"], "ann_weights_and_data_split": TrainSettings().seed,
            "seed000_pulse_train_trials": default(run_induced_stage),
            "seed000_accelerometer_regression": default(run_regression_stage),
            "simulator_observation_noise": SimulationConfig().seed}


def write_manifest(results: Path, cfg: dict, stage_summaries: list[dict], timings: dict, source: Path,
                   stage_compute: dict | None = None) -> Path:
    """``timings_s``: this run's wall times; ``stage_compute_s``: what each stage's current artifact cost to
    compute (:mod:`posturemap.pipeline.compute_ledger`), so the manifest says what a from-scratch run costs."""
    return atomic_write_json(Path(results) / "manifest.json", {
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "packages": package_versions(), "platform": platform.platform(), "git_commit": git_commit(source),
        "blas_kernels": os.environ.get("OPENBLAS_CORETYPE", "chosen by OpenBLAS for this CPU"),
        "config": cfg, "config_hash": config_hash(cfg), "seeds": random_seeds(cfg),
        "models": {s["out"]: s.get("model_hash") for s in stage_summaries},
        "timings_s": timings, "stage_compute_s": stage_compute or {},
        "stage_compute_total_s": float(sum((stage_compute or {}).values()))})


@dataclasses.dataclass
class Section:
    """One study folder of the report: paths are relative to the results folder (as the report links them)."""
    title: str
    folder: str
    rows: list = dataclasses.field(default_factory=list)       # paper-vs-ours rows
    figures: list = dataclasses.field(default_factory=list)    # (png, caption)
    tables: list = dataclasses.field(default_factory=list)     # (md file, its text)
    pages: list = dataclasses.field(default_factory=list)      # meshcat pages (html)


def _natural(path: Path):
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", path.name)]


def _caption(png: Path) -> str:
    cap = png.with_name(png.stem + ".caption.json")
    return read_json(cap)["caption"] if cap.exists() else png.stem.replace("_", " ")


def _files(folder: Path, pattern: str) -> list[Path]:
    return sorted(folder.glob(pattern), key=_natural) if folder.is_dir() else []


def collect(results: Path, folders: dict | None = None, order=()) -> list[Section]:
    """The report's sections: seed 002's folder, seed 000's, then the comparisons; empty ones left out.

    ``folders``: seed ("002", "000") -> subject folder under ``results`` (default :data:`DEFAULT_FOLDERS`);
    ``order``: study names in the order their paper-vs-ours rows should appear (others follow by name).
    """
    results = Path(results)
    folders = {**DEFAULT_FOLDERS, **(folders or {})}
    rank = {name: i for i, name in enumerate(order)}
    tables = [read_json(f) for f in _files(results / COMPARISONS, "*.json") if not f.name.endswith(".caption.json")]
    tables.sort(key=lambda tb: (rank.get(tb["study"], len(rank)), tb["study"]))
    sections = []
    for seed, folder in folders.items():
        base = results / folder
        title = SEEDS.get(seed, folder) + ("" if folder == DEFAULT_FOLDERS.get(seed) else f", subject {folder}")
        sec = Section(title, folder,
                      rows=[r for tb in tables for r in tb["rows"] if r["seed"] == seed])
        sec.figures = [(p.relative_to(results).as_posix(), _caption(p)) for p in _files(base / "figures", "*.png")]
        sec.tables = [(p.relative_to(results).as_posix(), p.read_text()) for p in _files(base / "tables", "*.md")]
        sec.pages = [p.relative_to(results).as_posix() for p in _files(base / "figures", "*.html")]
        sections.append(sec)
    base = results / COMPARISONS
    sections.append(Section(COMPARISONS_TITLE, COMPARISONS,
                            figures=[(p.relative_to(results).as_posix(), _caption(p)) for p in _files(base, "*.png")],
                            tables=[(p.relative_to(results).as_posix(), p.read_text()) for p in _files(base, "*.md")],
                            pages=[p.relative_to(results).as_posix() for p in _files(base, "*.html")]))
    return [s for s in sections if s.rows or s.figures or s.tables or s.pages]


def run_summary(manifest: dict | None) -> str:
    """One sentence: when, which commit and configuration, and how long each stage took."""
    if not manifest:
        return ""
    t = manifest["timings_s"]
    out = (f"Run: {manifest['created']}, commit `{manifest['git_commit']}`, configuration hash "
           f"`{manifest['config_hash']}`; total {t.get('total', float('nan')):.1f} s "
           "(" + ", ".join(f"{k} {v:.1f} s" for k, v in t.items() if k != "total") + ").")
    ledger = manifest.get("stage_compute_s") or {}
    if ledger:              # a run that reused stages took little; the ledger says what the results cost
        out += (f" What the current results cost to compute (the compute ledger, `stage_compute_s`): "
                f"{manifest.get('stage_compute_total_s', sum(ledger.values())):.0f} s ("
                + ", ".join(f"{k} {v:.0f} s" for k, v in ledger.items() if v >= 1.0) + ").")
    return out


def demote(md: str, levels: int = 3) -> list[str]:
    """A study's markdown table file with its headings moved ``levels`` down (under the report's own)."""
    return [("#" * levels + line) if line.startswith("#") else line for line in md.strip().splitlines()]


def render_markdown(sections: list[Section], manifest: dict | None) -> str:
    lines = ["# posturemap: results report", "", INTRO, ""]
    if manifest:
        lines += [run_summary(manifest), ""]
    for sec in sections:
        lines += [f"## {sec.title}", "", f"Files: `{sec.folder}/`", ""]
        if sec.rows:
            lines += ["### Paper vs ours", ""] + paper_table(sec.rows) + [""]
        if sec.figures:
            lines += ["### Figures", ""]
            for png, caption in sec.figures:
                lines += [f"#### {caption}", "", f"![{caption}]({png})", ""]
        if sec.tables:
            lines += ["### Tables", ""]
            for _, text in sec.tables:
                lines += demote(text) + [""]
        if sec.pages:
            lines += ["### Interactive pages", ""] + [f"- [{p}]({p}) (meshcat, self-contained)" for p in sec.pages]
            lines.append("")
    return "\n".join(lines) + "\n"


def write_report(results: Path, manifest_path: Path | None = None, order=(), folders: dict | None = None) -> Path:
    """``REPORT.md`` and ``REPORT.html`` in ``results``; returns the markdown file's path.

    ``order``: study names in the order their rows should appear; ``folders``: seed -> subject folder."""
    results = Path(results)
    sections = collect(results, folders, order)
    manifest = read_json(manifest_path) if manifest_path and Path(manifest_path).exists() else None
    atomic_write_text(results / "REPORT.html", render_html(results, sections, manifest))
    return atomic_write_text(results / "REPORT.md", render_markdown(sections, manifest))


# the paper-vs-ours rows `posturemap reproduce` prints when it ends: (study, start of the row's item)
HEADLINE_ROWS = (
    ("fig6_10_posture_shifts", "Figs. 6-10: change in mean UL effort, posture follower vs baseline"),
    ("fig6_10_posture_shifts", "Figs. 6-10: change in mean UL effort, posture follower vs UL alone"),
    ("fig8_9_evaluation", "Figs. 8-9: mean reduction of UE loading, feedback vs constant"),
)


def console_summary(results: Path, total_s: float) -> str:
    """A few lines for the console at the end of ``reproduce``: the report to open, the headline paper-vs-ours
    rows (:data:`HEADLINE_ROWS`, those the run wrote) and the run's wall time (s)."""
    results = Path(results)
    lines = [f"posturemap reproduce: done in {total_s / 60:.1f} min",
             f"  report: {(results / 'REPORT.html').resolve()}  (and REPORT.md beside it)"]
    for study, start in HEADLINE_ROWS:
        path = results / "comparisons" / f"{study}.json"
        if not path.exists():
            continue
        rows = read_json(path)
        for row in rows.get("rows", []) if isinstance(rows, dict) else rows:
            if isinstance(row, dict) and str(row.get("item", "")).startswith(start):
                lines.append(f"  {row['item']}: ours {row['ours']}, paper {row['paper']}")
    return "\n".join(lines)
