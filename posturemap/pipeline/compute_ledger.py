"""What a from-scratch run costs: the wall time of the computation that produced each stage's artifact.

A run that finds a stage cached spends almost nothing on it, so its own timings say little about what
the results cost. The ledger (``<results>/stage_compute.json``) remembers, per stage, the SHA-256 of the
artifact the stage produced and the wall time of the run that produced it: when this run's artifact is
byte-identical to the ledger's, the stage was reused and the recorded time stands; otherwise the stage
was recomputed now and this run's time replaces it -- plus, when the artifact says it reused cached
sub-results (``reused_compute_wall_s``: the trajectory optimisation's stored ramp solves), their recorded
cost, so a stage that only reassembled cached solves is not counted as cheap. ``manifest.json`` carries the result as
``stage_compute_s`` and its sum.
"""
from __future__ import annotations

import hashlib
from pathlib import Path

from ..infra.artifacts import atomic_write_json, read_json

LEDGER = "stage_compute.json"
# timing key (as in manifest.timings_s, "<subject folder>/<stage>" or "seed000/<stage>") -> the artifact
# that identifies its result, relative to the results folder; {s} is the seed-002 subject folder,
# {s0} the seed-000 subject folder
ARTIFACTS = {
    "{s}/model": "{s}/model/model.json",
    "{s}/grid": "{s}/postures.json",
    "{s}/maps": "{s}/map_check.json",
    "{s}/statics_and_activation_map": "{s}/statics.json",
    "{s}/gain_search": "{s}/gains.json",
    "{s}/posture_shifts": "{s}/protocol_summary.json",
    "{s}/sensitivity": "{s}/sensitivity.json",
    "seed000/calibration": "{s0}/seed000/calibration.json",
    "seed000/induced": "{s0}/seed000/induced.json",
    "seed000/accel_map_and_ann": "{s0}/seed000/accel_map.json",
    "seed000/regression": "{s0}/seed000/regression.json",
    "seed000/tuning": "{s0}/seed000/tuning.json",
    "seed000/evaluation": "{s0}/seed000/evaluation.json",
    "seed000/combined_evaluation": "{s0}/seed000/combined_evaluation.json",
    "seed000/seed002_posture_shift": "{s}/seed000_posture_shift.json",
    "trajopt_lower_bound": "{s}/lower_bound.json",
}


def _digest(path: Path) -> str | None:
    return hashlib.sha256(path.read_bytes()).hexdigest() if path.exists() else None


def _reused_inside(artifact: Path) -> float:
    """An artifact's ``reused_compute_wall_s`` (the wall time of cached sub-results it reused), 0 without one."""
    if artifact.suffix != ".json" or not artifact.exists():
        return 0.0
    try:
        value = read_json(artifact).get("reused_compute_wall_s", 0.0)
    except (ValueError, OSError, AttributeError):
        return 0.0
    return float(value) if isinstance(value, (int, float)) and value > 0 else 0.0


def update_ledger(results: Path, timings: dict, subject: str, seed000_subject: str,
                  started: float | None = None) -> dict:
    """Stage -> compute seconds of its current artifact; the ledger file is updated atomically.

    Stages without a cached artifact (studies, export, the meshcat page) always cost this run's time.
    """
    results = Path(results)
    path = results / LEDGER
    old = read_json(path) if path.exists() else {}
    ledger, out = {}, {}
    for key, seconds in timings.items():
        if key == "total":
            continue
        template = next((a for k, a in ARTIFACTS.items() if k.format(s=subject) == key), None)
        if template is None:
            out[key] = float(seconds)
            continue
        artifact = results / template.format(s=subject, s0=seed000_subject)
        digest = _digest(artifact)
        prev = old.get(key)
        # written in this run (``started``: the run's start, epoch seconds): computed now, whatever its bits -- a
        # stage recomputed to the same artifact by faster code costs what it cost now
        written_now = started is not None and artifact.exists() and artifact.stat().st_mtime >= started
        if prev and digest is not None and prev.get("sha256") == digest and not written_now:
            ledger[key] = prev                              # reused: the time of the run that computed it
        else:
            entry = {"sha256": digest, "compute_s": float(seconds)}
            reused = _reused_inside(artifact)
            if reused:
                # the stage ran now but reused cached sub-results (the trajectory optimisation's ramp solves):
                # their own recorded cost counts, or the ledger would understate a from-scratch run
                entry.update(compute_s=float(seconds) + reused, run_s=float(seconds), reused_inside_s=reused)
            ledger[key] = entry
        out[key] = ledger[key]["compute_s"]
    atomic_write_json(path, ledger)
    return out
