"""Seed 002's posture-shift stages (Audu et al. 2014), each cached by the hash of its inputs: the Eq. 14
upper-limb gain search (``gains.json``) and the 30-s protocol's runs: five shifts under the seed's three conditions
and our standing-minimum variant (20 runs)
(``simulations/*.npz``, ``protocol_summary.json``, ``protocol_percent_differences.csv``)."""

from __future__ import annotations

import dataclasses
import time

import numpy as np
from pathlib import Path

from ..infra.artifacts import atomic_write_csv, input_hash
from ..infra.executors import make_executor
from ..infra.stage_cache import reusable, write_summary
from ..simulation.gain_search import SCHEMA as GAIN_SCHEMA
from ..simulation.gain_search import BOUND_TOLERANCE, GainSearchSettings, run_gain_search
from ..simulation.protocol import (CONDITIONS, SUMMARY_SCHEMA, TARGETS, VARIANT_CONDITIONS, ProtocolSpec, run_protocol, spec_from_artifacts,
                                   summarise, target_offset)
from ..simulation.upper_limb import UpperLimbGains
from .folders import subject_source


def protocol_key(spec: ProtocolSpec, gains: UpperLimbGains) -> str:
    """The protocol stage's cache key: the spec (map files by content) and the gains."""
    files = [Path(p) for p in (spec.joint_map_path, spec.activation_map_path) if p]
    return input_hash(SUMMARY_SCHEMA, 4, spec.identity(), [f.read_text() for f in files], gains.to_dict())


def protocol_companions(subject_dir: Path) -> list[Path]:
    """The run files the protocol stage writes beside ``protocol_summary.json``."""
    return [Path(subject_dir) / "simulations" / f"{c}_{t}.npz" for c in CONDITIONS + VARIANT_CONDITIONS for t in TARGETS]


def run_protocol_stage(subject_dir: Path, gains: UpperLimbGains | None = None, *, gains_source: str = "paper",
                       spec: ProtocolSpec | None = None, scheduler=None, workers=None) -> dict:
    """The 20 runs (five shifts, four conditions) into ``<subject_dir>/simulations/``, summary in ``protocol_summary.json`` (cached)."""
    subject_dir = Path(subject_dir)
    spec = spec or spec_from_artifacts(subject_dir, subject_source(subject_dir))
    gains = gains or UpperLimbGains.paper()
    key = protocol_key(spec, gains)
    out = subject_dir / "simulations"
    path = subject_dir / "protocol_summary.json"
    old = reusable(path, key, protocol_companions(subject_dir))
    if old is not None:
        return old
    t0 = time.perf_counter()
    with make_executor(scheduler, workers, label="posture-shift runs") as ex:
        metrics = run_protocol(spec, gains, out, executor=ex, conditions=CONDITIONS + VARIANT_CONDITIONS)
    summary = {"schema": SUMMARY_SCHEMA, "schema_version": 1, "key": key, "gains": gains.to_dict(),
               "gains_source": gains_source, "targets": {t: target_offset(t, spec.amplitude, spec.diagonal).tolist()
                                                         for t in TARGETS},
               "diagonal": spec.diagonal, "timing": dataclasses.asdict(spec.timing),
               "config": spec.config.to_dict(), "metrics": metrics, **summarise(metrics),
               "wall_time_s": time.perf_counter() - t0,
               "effort_definition": "sum over both shoulders of |3-D shoulder force|, mean over 0.25-30 s",
               "stability": {c: {t: {k: m.get(k) for k in ("max_knee_flexion_deg", "max_joint_drift_first_5s_deg",
                                                         "drift_joint")} for t, m in d.items()}
                             for c, d in metrics.items()},
               "stability_definition": "max_knee_flexion_deg: the largest knee flexion of either knee over the run; "
                                       "max_joint_drift_first_5s_deg: the largest distance of any joint from the "
                                       "joint-angle map's posture at the commanded CoM during 0-5 s "
                                       "(posturemap.simulation.protocol.posture_stability)"}
    write_summary(path, summary)
    rows = [[r["reference"], r["other"], r["target"], r["reference_effort_N"], r["other_effort_N"],
             r["percent_difference"]] for r in summary["percent_differences"]]
    atomic_write_csv(subject_dir / "protocol_percent_differences.csv",
                     ["reference", "other", "target", "reference_effort_N", "other_effort_N", "percent_difference"],
                     rows)
    return summary


def run_gain_search_stage(subject_dir: Path, settings: GainSearchSettings = GainSearchSettings(), *,
                          spec: ProtocolSpec | None = None, scheduler=None, workers=None, progress=None) -> dict:
    """Gain search into ``<subject_dir>/gains.json`` (cached by the inputs' hash)."""
    subject_dir = Path(subject_dir)
    spec = spec or spec_from_artifacts(subject_dir, subject_source(subject_dir))
    files = [Path(p) for p in (spec.joint_map_path, spec.activation_map_path) if p]
    key = input_hash(GAIN_SCHEMA, 4, spec.identity(), [f.read_text() for f in files], dataclasses.asdict(settings))
    path = subject_dir / "gains.json"
    old = reusable(path, key)
    if old is not None:
        return old
    with make_executor(scheduler, workers, label="gain search") as ex:
        out = run_gain_search(spec, settings, ex, progress)
    out["convergence_criterion"] = (
        f"compass search (Kolda, Lewis & Torczon 2003) in log-gains: converged when the poll step falls below "
        f"log({np.exp(settings.min_step):.3g}), i.e. no change of any gain by that factor lowers Eq. 14 by the "
        f"sufficient decrease, and no gain lies within {100 * BOUND_TOLERANCE:g} % of a search bound "
        f"(1/{settings.bound_factor:g} to {settings.bound_factor:g} x the Table; such a gain is at_bound and the "
        f"search not converged); budgets {settings.max_evaluations_per_condition} evaluations per condition and "
        f"{settings.max_evaluations_joint} for the joint search")
    out.update({"schema": GAIN_SCHEMA, "schema_version": 1, "key": key})
    write_summary(path, out)
    return out
