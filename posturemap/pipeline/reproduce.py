"""The order of ``posturemap reproduce``: every stage of both seeds, then the studies, the report and the manifest.

Seed 002 (the subject's posture stages → posture shifts and gain search → the sensitivity of the body's
assumed elements, :mod:`posturemap.pipeline.sensitivity`) → seed 002's studies → seed 000
(its subject's stages, studies and controller export) → seed 002's controller export → the
trajectory-optimisation lower bound (it compares the controllers of both seeds) → the meshcat page →
``manifest.json``, ``REPORT.md`` and ``REPORT.html``.  The studies write into ``<results>/<subject>/figures/``
and ``tables/`` (seed 002's subject, seed 000's) and ``<results>/comparisons/``
(:mod:`posturemap.studies._common`). Each stage reuses its cached artifact when its inputs are unchanged.
"""
from __future__ import annotations

import importlib
import logging
import time
from pathlib import Path

from ..infra.executors import make_executor
from .compute_ledger import update_ledger
from .folders import locked, stage_dir
from .lower_bound import LowerBoundSettings, run_lower_bound_stage
from .report import write_manifest, write_report
from .sensitivity import run_sensitivity_stage
from .stages import (PostureStageConfig, run_accel_export_stage, run_export_stage, run_posture_stages,
                     run_seed000_stages, run_shift_stages)

log = logging.getLogger("posturemap")

# studies run by `reproduce`, in order; each is posturemap/studies/<name>.py with main(results, subject_dir)
STUDIES = ("fig1_grid", "fig4_joint_maps", "joint_strategies", "fig5_activation_maps", "moment_arms",
           "gait2392_geometry", "gain_table", "fig6_10_posture_shifts", "run_timeseries", "sensitivity")
# seed 000's studies, run on <results>/<seed000 subject>/ after its stages
STUDIES_000 = ("table1_induced", "fig5_accel_map", "table2_regression", "fig7_tuning", "fig8_9_evaluation")
# the trajectory-optimisation lower bound (after both seeds: it compares their controllers)
STUDIES_TRAJOPT = ("trajopt_lower_bound",)
# the four controllers (baseline, follower, ANN feedback, combined) in both protocols (after the lower bound)
STUDIES_COMBINED = ("combined_controller",)
# the report's sections, in order (reproduce and `posturemap report` build it the same way)
REPORT_ORDER = STUDIES + STUDIES_000 + STUDIES_TRAJOPT + STUDIES_COMBINED
# the meshcat pages (skipped by --no-html): the grid postures; every seed-002 shift played back (human subjects)
STUDIES_HTML = ("postures_page", "shift_animations")
# the source tree whose git commit the manifest records
SOURCE_ROOT = Path(__file__).resolve().parents[2]


def run_study(name: str, results: str, subject_dir: str) -> list[str]:
    """One study (a thin script: read artifacts, draw) into ``results``: the files it wrote (a worker task)."""
    t = time.perf_counter()
    module = importlib.import_module(f"posturemap.studies.{name}")
    written = [str(p) for p in module.main(Path(results), Path(subject_dir))]
    log.info("study %s: %.1f s", name, time.perf_counter() - t)
    return written


def run_studies(results: Path, subject_dir: Path, names=STUDIES, *, scheduler=None, workers=None) -> list[Path]:
    """Run the named studies into ``results``; the files written, in the order of ``names``.  With ``workers``
    other than 1 (or a ``scheduler``) they run in parallel on the executor -- each reads only the stages'
    artifacts and writes its own files, so the files do not depend on the order -- except those that draw
    with meshcat (a study module's ``IN_PROCESS = True``), which run here meanwhile: a ZMQ context is not
    safe to fork, and a later run's forked workers would inherit this process's."""
    names = tuple(names)
    if len(names) < 2 or (workers == 1 and scheduler is None):
        return [Path(p) for name in names for p in run_study(name, str(results), str(subject_dir))]
    here = {n for n in names if getattr(importlib.import_module(f"posturemap.studies.{n}"), "IN_PROCESS", False)}
    with make_executor(scheduler, workers, label="studies") as ex:
        futures = {n: ex.submit(run_study, n, str(results), str(subject_dir)) for n in names if n not in here}
        done = {n: run_study(n, str(results), str(subject_dir)) for n in names if n in here}
        done.update({n: f.result() for n, f in futures.items()})
    return [Path(p) for n in names for p in done[n]]


def run_trajopt(cfg: dict, out: Path, *, scheduler=None, workers=None) -> list[Path]:
    """The lower-bound stage and its study; the files written."""
    settings = LowerBoundSettings.from_config(cfg["trajopt"])
    rep = run_lower_bound_stage(out, settings, scheduler=scheduler, workers=workers)
    log.info("trajopt lower bound: %.0f s; %s", rep["wall_time_s"], "; ".join(rep["notes"]) or "no notes")
    study = importlib.import_module("posturemap.studies.trajopt_lower_bound")
    written = [Path(p) for p in study.main(Path(cfg["study"]["results"]), out, endpoints=settings.endpoints)]
    return written + [out / f"lower_bound{settings.suffix}.json"]


def reproduce(cfg: dict, stage_cfg: PostureStageConfig, *, scheduler=None, workers=None, progress: bool = True,
              seed000: bool = True, html: bool = True) -> dict:
    """Every stage and study in order; returns the posture stages' summary plus ``written`` and ``total_s``.

    Holds the results root's lock (``manifest.json``, the report and ``comparisons/`` are the whole root's) and
    the subject folder's throughout (each stage takes the folders it writes as well)."""
    with locked(Path(cfg["study"]["results"])), locked(stage_dir(cfg["study"]["results"], stage_cfg.spec)):
        return _reproduce(cfg, stage_cfg, scheduler, workers, progress, seed000, html)


def _reproduce(cfg, stage_cfg, scheduler, workers, progress, seed000, html) -> dict:
    t0 = time.perf_counter()
    started = time.time()                     # artifacts written after this were computed by this run (the ledger)
    results = Path(cfg["study"]["results"])
    human = stage_cfg.spec.kind == "human"
    timings, summaries, written = {}, [], []
    res = run_posture_stages(stage_cfg, results, scheduler=scheduler, workers=workers, progress=progress)
    out = Path(res["out"])
    summaries.append(res)
    timings.update({f"{out.name}/{k}": v for k, v in res["timings_s"].items()})
    if human:
        shifts = run_shift_stages(cfg, out, scheduler=scheduler, workers=workers,
                                  progress=(lambda s: log.info("gains: %s", s)) if progress else None)
        timings.update({f"{out.name}/{k}": v for k, v in shifts["timings_s"].items()})
        t = time.perf_counter()
        run_sensitivity_stage(out, scheduler=scheduler, workers=workers)
        timings[f"{out.name}/sensitivity"] = time.perf_counter() - t
    t = time.perf_counter()
    written += run_studies(results, out, STUDIES if human else STUDIES[:3], scheduler=scheduler, workers=workers)
    timings["studies"] = time.perf_counter() - t
    if human and seed000:
        s0 = run_seed000_stages(cfg, results, out)
        timings.update({f"seed000/{k}": v for k, v in s0["timings_s"].items()})
        t = time.perf_counter()
        written += run_studies(results, Path(s0["out"]).parent, STUDIES_000, scheduler=scheduler, workers=workers)
        timings["studies_seed000"] = time.perf_counter() - t
        written += run_accel_export_stage(Path(s0["out"]), cfg["seed000"]["subject"])
    if human:
        t = time.perf_counter()
        written += run_export_stage(out, cfg["study"]["subject"])
        timings["export"] = time.perf_counter() - t
    if human and cfg["trajopt"]["run"]:
        t = time.perf_counter()
        written += run_trajopt(cfg, out, scheduler=scheduler, workers=workers)
        timings["trajopt_lower_bound"] = time.perf_counter() - t
    if human and seed000:
        written += run_studies(results, out, STUDIES_COMBINED)
    if html:
        t = time.perf_counter()
        written += run_studies(results, out, STUDIES_HTML if human else STUDIES_HTML[:1])
        timings["meshcat_page"] = time.perf_counter() - t
    timings["total"] = time.perf_counter() - t0
    compute = update_ledger(results, timings, out.name, Path(cfg["seed000"]["subject"]).stem, started)
    manifest = write_manifest(results, cfg, summaries, timings, SOURCE_ROOT, compute)
    report = write_report(results, manifest, order=REPORT_ORDER,
                          folders={"002": out.name, "000": Path(cfg["seed000"]["subject"]).stem})
    written += [manifest, report, report.with_name("REPORT.html")]
    return {**res, "written": [str(p) for p in written], "total_s": timings["total"]}
