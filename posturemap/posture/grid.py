"""The posture grid: optimal postures over a grid of CoM targets (seed 002, Figure 1).

Two methods reach the same optima (``GridSettings.method``):

* "continuation" (default; :mod:`posturemap.posture.continuation`): one warm-started solve per
  point along a sweep from the neutral posture, and a global check solving a sample of the points
  from their random starts;
* "multistart" (the seed's method): every point from ``n_starts`` random starts, the best accepted
  solution kept (:func:`posturemap.posture.grid_points.solve_point`).

Points run on a ``concurrent.futures`` executor (the multistart points, or the continuation's
check): local processes by default, or a Dask cluster given its scheduler address (Dask's
``Client.get_executor()``, the same code path).  Finished work is cached under
``.cache/grid-<hash of all inputs>/`` (a file per multistart point; the continuation's sweep as a
log of finished points), so an interrupted run resumes where it stopped; the grid file itself is
written only when every point is done.

Grid file schema versions: 1 (before the continuation method; every point a multistart record)
and 2 (every point records ``method``, ``checked`` and ``check``; the summary the method's counts).
Both load.  ``postures.json`` carries a checksum (:func:`~posturemap.infra.artifacts.write_verified_json`)
checked on every read: :func:`run_grid` recomputes a damaged one (edited, truncated, empty, without a
checksum) from its cache, and :func:`load_grid` refuses one naming the file.  The checksum detects
damage and careless edits, not deliberate ones (anyone can recompute it).
"""

from __future__ import annotations

from pathlib import Path
import concurrent.futures as cf
import dataclasses
import logging
import time

import numpy as np

from .continuation import run_continuation
from .grid_points import (GRID_METHODS, GridSettings, GridSpec, ModelSpec, clear_context, context, point_starts,
                          solve_point)
from ..infra import interrupts, progress as console
from ..infra.artifacts import (ArtifactError, input_hash, read_verified_json,
                               write_verified_json)
from ..infra.executors import make_executor

log = logging.getLogger("posturemap")

__all__ = ["GRID_METHODS", "GRID_SCHEMA", "GRID_SCHEMA_VERSION", "GridSettings", "GridSpec", "ModelSpec",
           "clear_context", "feasible_arrays", "grid_key", "load_grid", "point_starts", "run_grid", "solve_point"]

GRID_SCHEMA = "posturemap.posture_grid"
GRID_SCHEMA_VERSION = 2
READABLE_VERSIONS = (1, 2)


# --- the grid -----------------------------------------------------------------------------------

# the posture objective, part of the key: grids solved with another objective are not reused
OBJECTIVE = "sum (q - q_neutral)^2 + 1 / com_z^2"


def grid_key(spec: ModelSpec, grid: GridSpec, settings: GridSettings, model_hash: str) -> str:
    return input_hash(GRID_SCHEMA_VERSION, dataclasses.asdict(spec), dataclasses.asdict(grid),
                      settings.key_fields(), model_hash, OBJECTIVE)


def _run_multistart(spec: ModelSpec, settings: GridSettings, ap, ml, cache: Path, *, scheduler=None,
                    workers=None) -> tuple[dict, dict]:
    points, todo = {}, []
    for i, a in enumerate(ap):
        for j, m in enumerate(ml):
            f = cache / f"point_{i:03d}_{j:03d}.json"
            if f.exists():
                try:
                    points[(i, j)] = read_verified_json(f)        # checksummed: an edited or cut file is refused
                    continue
                except ArtifactError as exc:
                    log.warning("recomputing a damaged grid point: %s", exc)
            todo.append((i, j, float(a), float(m)))

    def keep(fut, i, j):
        # written the moment the point is solved (with the inline executor: before the next starts), so a
        # killed run loses at most the points in flight
        if fut.cancelled() or fut.exception() is not None:
            return
        write_verified_json(cache / f"point_{i:03d}_{j:03d}.json", fut.result())

    with make_executor(scheduler, workers, label="posture grid") as ex:
        futures = {}
        for i, j, a, m in todo:
            fut = ex.submit(solve_point, spec, settings, i, j, a, m)
            fut.add_done_callback(lambda f, i=i, j=j: keep(f, i, j))
            futures[fut] = (i, j)
        for fut in cf.as_completed(futures):
            i, j = futures[fut]
            points[(i, j)] = fut.result()
    for p in points.values():
        p.update(checked=False, check=None)
    return points, {"method": "multistart", "points_solved_this_run": len(todo)}


def run_grid(spec: ModelSpec, out_dir: str | Path, grid: GridSpec = GridSpec(), settings: GridSettings = GridSettings(),
             *, scheduler: str | None = None, workers: int | None = None, progress: bool = False) -> dict:
    """Solve every grid point (resuming from the cache) and write ``postures.json`` when complete.

    ``progress=True`` turns the console progress on (:mod:`posturemap.infra.progress`)."""
    if progress:
        console.enable()
    out_dir = Path(out_dir)
    model, _, neutral = context(spec, settings)
    key = grid_key(spec, grid, settings, model.model_hash)
    final = out_dir / "postures.json"
    if final.exists():
        try:
            existing = read_verified_json(final)
        except ArtifactError as exc:
            log.warning("recomputing the posture grid: %s", exc)
        else:
            if existing.get("key") == key and existing.get("complete"):
                return existing
    cache = out_dir / ".cache" / f"grid-{key}"
    cache.mkdir(parents=True, exist_ok=True)
    ap, ml = grid.offsets()
    t0 = time.perf_counter()
    run = run_continuation if settings.method == "continuation" else _run_multistart
    with interrupts.watching():         # a Ctrl-C the solver swallows still stops the grid, uncached
        points, method_summary = run(spec, settings, ap, ml, cache, scheduler=scheduler, workers=workers)
    ordered = [points[(i, j)] for i in range(ap.size) for j in range(ml.size)]
    result = {
        "schema": GRID_SCHEMA, "schema_version": GRID_SCHEMA_VERSION, "key": key, "complete": True,
        "model": {"name": model.name, "hash": model.model_hash, "spec": dataclasses.asdict(spec),
                  "joint_names": list(model.joint_names), "total_mass": model.total_mass},
        "frame": "ground: x anterior, y left, z up; origin on the floor between the heels (m)",
        "grid": {**dataclasses.asdict(grid), "ap_offsets": ap.tolist(), "ml_offsets": ml.tolist()},
        "settings": dataclasses.asdict(settings),
        "neutral": {"z": neutral.z.tolist(), "com": neutral.com.tolist(),
                    "joint_angles": dict(zip(model.joint_names, neutral.z[6:].tolist()))},
        "com_height_threshold": settings.acceptance.min_com_height_fraction * float(neutral.com[2]),
        "base_of_support": model.base_of_support().tolist(),
        "sole_polygons": [p.tolist() for p in model.sole_polygons()],
        "summary": {"n_points": len(ordered), "n_feasible": sum(p["feasible"] for p in ordered),
                    "n_outside_support": sum(1 for p in ordered if p["distance_inside_support"] < 0),
                    "solve_time_this_run": time.perf_counter() - t0,
                    "sum_point_time": sum(p["time"] for p in ordered), **method_summary},
        "points": ordered,
    }
    result["summary"].setdefault("points_solved_this_run", method_summary.get("points_swept_this_run", 0)
                                 + method_summary.get("points_checked_this_run", 0))
    write_verified_json(final, result)
    return result


def load_grid(path: str | Path) -> dict:
    """Read a grid file; refuse one that is incomplete or of another schema.

    A version-1 file (every point from random starts) loads with its points marked so
    (``method`` "multistart", ``checked`` False, ``check`` None)."""
    try:
        data = read_verified_json(path)
    except (OSError, ValueError) as exc:
        raise ArtifactError(f"cannot read posture grid {path}: {exc} (rerun 'posturemap grid')") from exc
    if data.get("schema") != GRID_SCHEMA or data.get("schema_version") not in READABLE_VERSIONS:
        raise ValueError(f"{path} is not a posture grid of schema version {' or '.join(map(str, READABLE_VERSIONS))}")
    if not data.get("complete"):
        raise ValueError(f"posture grid {path} is incomplete")
    if data["schema_version"] == 1:
        for p in data.get("points", []):
            p.setdefault("method", "multistart")
            p.setdefault("checked", False)
            p.setdefault("check", None)
        data.setdefault("summary", {}).setdefault("method", "multistart")
    return data


def feasible_arrays(grid: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(com_x, com_y, joint angles (n x 14)) of the feasible points, targets in the ground frame."""
    pts = [p for p in grid["points"] if p["feasible"]]
    x = np.array([p["com_target"][0] for p in pts])
    y = np.array([p["com_target"][1] for p in pts])
    q = np.array([[p["joint_angles"][n] for n in grid["model"]["joint_names"]] for p in pts])
    return x, y, q
