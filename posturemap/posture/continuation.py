"""The posture grid by continuation: one warm-started solve per point, and a global check by restarts.

Every point of the seed's 40-start grid reaches one optimum from all its starts (spread <= 1e-10),
so the grid is a smooth family of optima over the CoM target; following it from the neutral
posture gives the same postures with one solve per point.

Sweep order ("spine and ribs").  The first point is the grid point nearest the neutral CoM,
warm-started from the neutral posture.  Rows run along ML: starting from that point's row and
moving outward in AP both ways, each row's point in the neutral column (the spine) is
warm-started from the same column's point of the row before, and the rest of the row from the
centre outward to each side (the ribs), each point from its neighbour towards the centre.  So
every point starts from an adjacent grid point one step nearer neutral, and the chain of warm
starts leading to a point is as short as the grid allows (its Manhattan distance from the first
point: at most 16 solves on the seed's grid, against up to 109 along a serpentine), which limits
how far a switch onto another branch of local optima can propagate.  For a model with a mirror
map the chains of (x, y) and (x, -y) are mirror images of one another.  A point whose neighbour
has no accepted posture starts from the nearest point that has one.  The warm start carries the
neighbour's multipliers too (``lam_x0``, ``lam_g0``).

A point whose warm start is not accepted (:class:`AcceptanceRule`) is solved from its random
starts instead (:func:`solve_point`, the multistart path) and reported (``retry_reason``).

Global check.  Every ``check_every``-th solvable point of the sweep, counted back from its last
point (so the sweep's last point, far from neutral at the end of a long chain, is always checked),
is also solved from its ``n_starts`` random starts by IPOPT -- exactly the multistart grid's
computation at that point -- on the executor, while the sweep runs.  A point where a restart beats the sweep
(objective lower by more than ``check_tol``) takes the restart's posture (``retry_reason``:
beaten in the global check), and the points downstream of it in the sweep are warm-started again
from it, keeping whichever optimum is lower.

Cache.  Finished sweep points are appended to a log (one JSON line per point, flushed, each line
with its own checksum), so a killed sweep resumes at the point after the last one written.  The
log is read up to its first line that is cut, not JSON or does not match its checksum (edited):
that line and the ones after it (warm-started from it) are dropped and solved again, with a
warning naming the line.  The check's point records are cached one file per point, checksummed
like the multistart grid's; a damaged one is solved again.
"""

from __future__ import annotations

from pathlib import Path
import concurrent.futures as cf
import json
import logging
import time

import numpy as np

from .grid_points import (GridSettings, ModelSpec, base_record, context, posture_fields, solve_point, status_counts,
                          sweep_solver)
from ..infra import progress
from ..infra.artifacts import (ArtifactError, canonical_checksum, read_verified_json, to_json_line, verified_payload,
                               write_verified_json)
from ..infra.executors import make_executor
from ..infra.interrupts import raise_if_interrupted

log = logging.getLogger("posturemap")

Index = tuple[int, int]


def sweep_order(ap: np.ndarray, ml: np.ndarray) -> list[tuple[Index, Index | None]]:
    """``[(point, parent), ...]``: every grid point once, each after the neighbour it starts from
    (``None``: the first point, started from the neutral posture)."""
    i0, j0 = int(np.argmin(np.abs(ap))), int(np.argmin(np.abs(ml)))
    rows = [i0] + list(range(i0 + 1, ap.size)) + list(range(i0 - 1, -1, -1))
    order = []
    for i in rows:
        order.append(((i, j0), None if i == i0 else ((i - 1, j0) if i > i0 else (i + 1, j0))))
        order += [((i, j), (i, j + 1)) for j in range(j0 - 1, -1, -1)]
        order += [((i, j), (i, j - 1)) for j in range(j0 + 1, ml.size)]
    return order


def check_indices(order, solvable: set, every: int) -> list[Index]:
    """Every ``every``-th solvable point of the sweep order, counted back from the last one (so the sweep's
    last point, far from neutral, is always checked; none if ``every`` is 0), in sweep order."""
    if every <= 0:
        return []
    return [p for p, _ in order if p in solvable][::-1][::every][::-1]


# --- the sweep ----------------------------------------------------------------------------------

def _log_line(rec: dict) -> str:
    """One sweep-log line: the record with its checksum (SHA-256 of its canonical JSON)."""
    payload = json.loads(to_json_line(rec))
    payload["checksum"] = canonical_checksum(payload)
    return to_json_line(payload) + "\n"


def _read_log(path: Path) -> dict[Index, dict]:
    """Finished sweep points of a log, up to the first line that is cut (a killed write), not JSON or does
    not match its checksum (an edit): the log is cut there, so that point and the ones after it are solved
    again."""
    done, good = {}, 0
    if not path.exists():
        return done
    with open(path, "rb") as fh:
        for number, line in enumerate(fh, 1):
            try:
                if not line.endswith(b"\n"):
                    raise ArtifactError(f"{path}:{number}: cut short")
                rec = verified_payload(json.loads(line), f"{path}:{number}")
                done[tuple(rec["index"])] = rec
            except (ValueError, KeyError, TypeError) as exc:
                log.warning("resuming the sweep before a damaged line: %s", exc)
                break
            good += len(line)
    if good < path.stat().st_size:
        with open(path, "r+b") as fh:
            fh.truncate(good)
    return done


def _warm_source(point: Index, parent: Index | None, done: dict[Index, dict]):
    """(where from, z0, lam_x0, lam_g0): the parent's accepted posture, else the nearest accepted one."""
    rec = done.get(parent) if parent is not None else None
    if rec is None or not rec["feasible"]:
        solved = [p for p, r in done.items() if r["feasible"]]
        if parent is None or not solved:
            return "neutral", None, None, None
        rec = done[min(solved, key=lambda p: (abs(p[0] - point[0]) + abs(p[1] - point[1]), p))]
    return list(rec["index"]), np.asarray(rec["z"]), rec.get("_lam_x"), rec.get("_lam_g")


def sweep_point(spec: ModelSpec, settings: GridSettings, point: Index, offset, source) -> dict:
    """One continuation step: solve ``point`` from ``source`` (see :func:`_warm_source`); the multistart
    path when the warm start is not accepted."""
    raise_if_interrupted()
    model, _, neutral = context(spec, settings)
    solver = sweep_solver(spec, settings)
    t0 = time.perf_counter()
    (i, j), (a, m) = point, offset
    record, target = base_record(model, neutral, i, j, a, m, "continuation")
    if record["distance_inside_support"] < 0:
        record.update(n_starts=0, time=time.perf_counter() - t0)
        return record
    src, z0, lam_x, lam_g = source
    sol = solver.solve(target, neutral.z if z0 is None else z0, lam_x, lam_g)
    raise_if_interrupted()              # the solver returns from a Ctrl-C: never a result
    accepted = settings.acceptance.accepts(sol, neutral.com[2])
    warm = {"from": src, "solver": settings.sweep_solver, **sol.summary(), "accepted": accepted}
    if not accepted:
        retry = solve_point(spec, settings, i, j, a, m)
        retry.update(warm_start=warm, retry_reason=f"warm start from {src} not accepted ({sol.status}, max "
                     f"violation {sol.max_violation:.1e}, CoM height {sol.com[2]:.3f} m)",
                     time=time.perf_counter() - t0)
        return retry
    record.update(posture_fields(model, sol, target))
    record.update(n_starts=1, starts=[warm], n_converged=1, n_accepted=1, warm_start=warm, retry_reason=None,
                  _lam_x=sol.lam_x.tolist(), _lam_g=sol.lam_g.tolist(), time=time.perf_counter() - t0)
    return record


def run_sweep(spec: ModelSpec, settings: GridSettings, ap, ml, order, log_path: Path) -> tuple[dict, int]:
    """Every point of ``order`` by continuation, resuming from (and appending to) the log at ``log_path``.

    Returns (records by index, points solved in this call)."""
    done = _read_log(log_path)
    solved = 0
    todo = [(point, parent) for point, parent in order if point not in done]
    with open(log_path, "a") as out:
        for point, parent in progress.track(todo, "posture grid (continuation)", unit="point"):
            offset = (float(ap[point[0]]), float(ml[point[1]]))
            rec = sweep_point(spec, settings, point, offset, _warm_source(point, parent, done))
            try:
                out.write(_log_line(rec))
                out.flush()
            except OSError as exc:              # a full disk: name the file
                if exc.filename is None:
                    exc.filename = str(log_path)
                raise
            done[point] = rec
            solved += 1
    return done, solved


# --- the grid -----------------------------------------------------------------------------------

def _check_outcome(sweep: dict, check: dict, tol: float) -> dict:
    out = {"n_starts": check["n_starts"], "n_accepted": check.get("n_accepted", 0),
           "statuses": status_counts(s["status"] for s in check["starts"]),
           "objective_best": check.get("objective_best"), "objective_sweep": sweep.get("objective_best"),
           "improvement": None, "max_z_difference": None, "beaten": False}
    if check["feasible"] and sweep["feasible"]:
        out["improvement"] = sweep["objective_best"] - check["objective_best"]
        out["max_z_difference"] = float(np.max(np.abs(np.subtract(sweep["z"], check["z"]))))
        out["beaten"] = bool(out["improvement"] > tol * max(1.0, abs(check["objective_best"])))
    elif check["feasible"]:
        out["beaten"] = True          # the sweep (and its retry) found no accepted posture, a restart did
    return out


def _resweep(spec, settings, ap, ml, order, beaten: list[Index], points: dict) -> list[Index]:
    """Warm-start the sweep again downstream of each beaten point; keep a lower optimum. Returns the improved."""
    children: dict = {}
    for p, parent in order:
        children.setdefault(parent, []).append(p)
    improved, redo = [], {}
    for b in beaten:
        stack = list(children.get(b, ()))
        while stack:
            p = stack.pop(0)
            redo[p] = True
            stack += children.get(p, ())
    for p, parent in order:
        if p not in redo or not points[p]["distance_inside_support"] >= 0:
            continue
        rec = sweep_point(spec, settings, p, (float(ap[p[0]]), float(ml[p[1]])), _warm_source(p, parent, points))
        rec = {k: v for k, v in rec.items() if not k.startswith("_")}
        old = points[p]
        if rec["feasible"] and (not old["feasible"] or rec["objective_best"] < old["objective_best"]
                                - settings.check_tol * max(1.0, abs(rec["objective_best"]))):
            rec.update(resweep_after_beaten=True, objective_before_resweep=old.get("objective_best"),
                       checked=old["checked"], check=old["check"])
            points[p] = rec
            improved.append(p)
    return improved


def run_continuation(spec: ModelSpec, settings: GridSettings, ap, ml, cache: Path, *,
                     scheduler=None, workers=None) -> tuple[dict, dict]:
    """(records by index, summary fields): the sweep, its global check and the re-solves of beaten points."""
    model, _, neutral = context(spec, settings)      # built before the executor forks: workers inherit it
    order = sweep_order(ap, ml)
    solvable = {p for p, _ in order
                if model.distance_inside_support(neutral.com[:2] + [ap[p[0]], ml[p[1]]]) >= 0}
    checks = check_indices(order, solvable, settings.check_every)
    checked, todo = {}, []
    for i, j in checks:
        f = cache / f"point_{i:03d}_{j:03d}.json"
        if f.exists():
            try:
                checked[(i, j)] = read_verified_json(f)
                continue
            except ArtifactError as exc:
                log.warning("recomputing a damaged grid check point: %s", exc)
        todo.append((i, j))
    t0 = time.perf_counter()
    with make_executor(scheduler, workers, label="posture grid check") as ex:
        futures = {ex.submit(solve_point, spec, settings, i, j, float(ap[i]), float(ml[j])): (i, j) for i, j in todo}
        t_sweep = time.perf_counter()
        points, n_swept = run_sweep(spec, settings, ap, ml, order, cache / "sweep.jsonl")
        t_sweep = time.perf_counter() - t_sweep
        for fut in cf.as_completed(futures):
            i, j = futures[fut]
            checked[(i, j)] = fut.result()
            write_verified_json(cache / f"point_{i:03d}_{j:03d}.json", checked[(i, j)])
    points = {p: {k: v for k, v in r.items() if not k.startswith("_")} | {"checked": False, "check": None}
              for p, r in points.items()}
    beaten = []
    for p in checks:
        outcome = _check_outcome(points[p], checked[p], settings.check_tol)
        if outcome["beaten"]:
            beaten.append(p)
            points[p] = dict(checked[p], warm_start=points[p].get("warm_start"),
                             retry_reason="beaten in the global check")
        points[p].update(checked=True, check=outcome)
    improved = _resweep(spec, settings, ap, ml, order, beaten, points) if beaten else []
    for pos, (p, _) in enumerate(order):
        points[p]["sweep_position"] = pos
    retried = [list(p) for p, _ in order if points[p].get("warm_start") and not points[p]["warm_start"]["accepted"]]
    summary = {"method": "continuation", "sweep_solver": settings.sweep_solver, "points_swept_this_run": n_swept,
               "sweep_time_this_run": t_sweep, "check_every": settings.check_every, "n_checked": len(checks),
               "checked": [list(p) for p in checks], "points_checked_this_run": len(todo),
               "n_beaten": len(beaten), "beaten": [list(p) for p in beaten],
               "n_improved_downstream_of_beaten": len(improved),
               "improved_downstream_of_beaten": [list(p) for p in improved],
               "n_retried": len(retried), "retried": retried,
               "sum_check_time": sum(checked[p]["time"] for p in checks),
               "max_check_z_difference": max((points[p]["check"]["max_z_difference"] or 0.0 for p in checks),
                                             default=None),
               "grid_time_this_run": time.perf_counter() - t0}
    return points, summary
