"""One grid point: the grid's specification and settings, and a point solved from its random starts.

Defaults follow the seed: CoM targets from 10 cm right to 10 cm left of the neutral CoM and from
neutral to 22 cm forward, 2-cm steps (11 x 12 = 132), 40 random starts per point, best accepted
solution kept (:func:`solve_point`, the seed's method).  :mod:`posturemap.posture.continuation`
reaches the same optima by warm-starting each point from its neighbour, and uses
:func:`solve_point` for its global check and for any point whose warm start fails.

* A target outside the base of support (convex hull of both soles) is reported infeasible with
  that reason and not solved: no static posture can hold it.  A target where no start is
  accepted is reported infeasible with the starts' statuses.  Nothing is dropped or filled in.
* Starts are seeded per point.  For a model with a mirror map, the starts of (x, -y) are the
  mirror images of those of (x, +y), so that the grid's mirror symmetry reflects the formulation
  (both feet constrained alike), not luck in the random draws.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from .solver import IPOPT_SUCCESS, AcceptanceRule, PostureSolution, PostureSolver, neutral_posture, random_starts
from ..model.standing import StandingModel, human_model, load_robot
from ..infra.interrupts import raise_if_interrupted

GRID_METHODS = ("continuation", "multistart")
SWEEP_SOLVERS = ("sqp", "ipopt")


@dataclasses.dataclass(frozen=True)
class GridSpec:
    """CoM targets as offsets from the neutral CoM, m (x anterior, y left)."""
    ap_min: float = 0.0
    ap_max: float = 0.22
    ml_min: float = -0.10
    ml_max: float = 0.10
    step: float = 0.02

    def __post_init__(self):
        if not (self.step > 0):
            raise ValueError(f"grid step must be > 0 m, got {self.step}")
        if self.ap_max < self.ap_min or self.ml_max < self.ml_min:
            raise ValueError(f"grid ranges must have min <= max, got AP [{self.ap_min}, {self.ap_max}], "
                             f"ML [{self.ml_min}, {self.ml_max}]")
        for name in ("ap_min", "ap_max", "ml_min", "ml_max"):
            if abs(getattr(self, name)) > 0.5:
                raise ValueError(f"grid {name} = {getattr(self, name)} m is beyond 0.5 m from neutral")

    def offsets(self) -> tuple[np.ndarray, np.ndarray]:
        """The AP and ML offsets (m): ``min, min + step, ...`` up to the last one not beyond ``max``.

        Every point lies within the requested range.  When the step does not divide the range the last
        point falls short of ``max`` (by less than a step; ``max`` itself is not added: the spacing stays
        uniform); a range that is a whole number of steps up to 1e-9 step (0.22 / 0.02 in floating point)
        ends on ``max``."""
        def axis(lo, hi):
            n = int(np.floor((hi - lo) / self.step + 1e-9)) + 1
            return np.round(np.minimum(lo + self.step * np.arange(n), hi), 10)
        return axis(self.ap_min, self.ap_max), axis(self.ml_min, self.ml_max)


@dataclasses.dataclass(frozen=True)
class GridSettings:
    """How the grid is solved.

    ``method``: "continuation" (default: one warm-started solve per point along a sweep from the
    neutral posture, plus the global check) or "multistart" (the seed's method: ``n_starts``
    random starts at every point).  ``sweep_solver``: the continuation's solver, "sqp" (CasADi
    sqpmethod + qrqp, default) or "ipopt".  ``check_every``: the continuation's global check
    solves every k-th solvable point of the sweep from its ``n_starts`` random starts (IPOPT,
    the same seeded starts as the multistart grid); 0 turns the check off.  The default 40 costs,
    with 40 starts, one cold IPOPT solve per solvable point on average: 1/40 of the multistart
    grid, 3 of the seed grid's 110 solvable points.  (One 40-start point already costs about 1.5x
    the whole sweep, so no 40-start check fits in a fraction of the sweep's time; the check is
    what the continuation grid's time is mostly made of.)  ``check_tol``: a restart beats the
    sweep when its objective is lower by more than ``check_tol`` x max(1, |J|).
    """
    n_starts: int = 40
    seed: int = 2014
    start_spread: float = 0.3
    tol: float = 1e-10
    acceptance: AcceptanceRule = AcceptanceRule()
    method: str = "continuation"
    sweep_solver: str = "sqp"
    check_every: int = 40
    check_tol: float = 1e-8

    def __post_init__(self):
        if self.n_starts < 1:
            raise ValueError(f"n_starts must be >= 1, got {self.n_starts}")
        if not (0 < self.start_spread <= 1):
            raise ValueError(f"start_spread must be in (0, 1], got {self.start_spread}")
        if self.method not in GRID_METHODS:
            raise ValueError(f"grid method must be one of {GRID_METHODS}, got {self.method!r}")
        if self.sweep_solver not in SWEEP_SOLVERS:
            raise ValueError(f"sweep_solver must be one of {SWEEP_SOLVERS}, got {self.sweep_solver!r}")
        if self.check_every < 0:
            raise ValueError(f"check_every must be >= 0 (0: no global check), got {self.check_every}")
        if not (self.check_tol >= 0):
            raise ValueError(f"check_tol must be >= 0, got {self.check_tol}")

    def key_fields(self) -> dict:
        """The settings the grid's result depends on (the continuation's knobs do not touch a multistart grid)."""
        d = dataclasses.asdict(self)
        if self.method == "multistart":
            for k in ("sweep_solver", "check_every", "check_tol"):
                d.pop(k)
        return d


@dataclasses.dataclass(frozen=True)
class ModelSpec:
    """Picklable recipe for a model, so that worker processes can rebuild it."""
    kind: str            # "human" (subject name or TOML path) or "robot" (robot TOML path)
    source: str = "audu2014"

    def build(self) -> StandingModel:
        if self.kind == "human":
            return human_model(self.source)
        if self.kind == "robot":
            return load_robot(self.source)
        raise ValueError(f"model kind must be 'human' or 'robot', got {self.kind!r}")


# --- per-process context ------------------------------------------------------------------------

_WORKER_CACHE: dict = {}


def context(spec: ModelSpec, settings: GridSettings):
    """(model, IPOPT solver, neutral posture), built once per process (forked workers inherit it)."""
    key = (spec, settings.tol)
    if key not in _WORKER_CACHE:
        model = spec.build()
        neutral = neutral_posture(model)
        _WORKER_CACHE[key] = (model, PostureSolver(model, tol=settings.tol), neutral)
    return _WORKER_CACHE[key]


def sweep_solver(spec: ModelSpec, settings: GridSettings) -> PostureSolver:
    """The continuation's solver (``settings.sweep_solver``), built once per process."""
    key = (spec, settings.tol, "sweep", settings.sweep_solver)
    if key not in _WORKER_CACHE:
        model, ipopt, _ = context(spec, settings)
        _WORKER_CACHE[key] = ipopt if settings.sweep_solver == "ipopt" else \
            PostureSolver(model, tol=settings.tol, method="sqp")
    return _WORKER_CACHE[key]


def clear_context() -> None:
    """Forget the per-process models and solvers (a benchmark's cold start)."""
    _WORKER_CACHE.clear()


# --- one point ----------------------------------------------------------------------------------

def point_starts(model: StandingModel, neutral_z, settings: GridSettings, i_ap: int, ml_offset: float,
                 j_ml: int) -> np.ndarray:
    if model.has_mirror:
        rng = np.random.default_rng([settings.seed, i_ap, int(round(abs(ml_offset) * 1e5))])
        starts = random_starts(model, neutral_z, settings.n_starts, rng, settings.start_spread)
        if ml_offset < 0:
            starts = np.array([model.mirror_z(s) for s in starts])
        return starts
    rng = np.random.default_rng([settings.seed, i_ap, j_ml])
    return random_starts(model, neutral_z, settings.n_starts, rng, settings.start_spread)


def base_record(model: StandingModel, neutral: PostureSolution, i_ap: int, j_ml: int, ap: float, ml: float,
                method: str) -> tuple[dict, np.ndarray]:
    """The fields every point record has, and the target; an outside-support target is already final."""
    target = neutral.com[:2] + np.array([ap, ml])
    record = {"index": [i_ap, j_ml], "offset": [ap, ml], "com_target": target.tolist(), "method": method,
              "feasible": False, "reason": None, "starts": []}
    inside = model.distance_inside_support(target)
    record["distance_inside_support"] = inside
    if inside < 0:
        record["reason"] = (f"CoM target outside the base of support by {_distance(-inside)}: "
                            "no static posture can hold it (not solved)")
    return record, target


def _distance(d_m: float) -> str:
    """A positive distance (m) with digits enough to be non-zero: "1.2 cm", "0.064 mm" (not "0.0 cm")."""
    return f"{d_m * 100:.1f} cm" if d_m >= 0.001 else f"{d_m * 1000:.2g} mm"


def posture_fields(model: StandingModel, sol: PostureSolution, target: np.ndarray) -> dict:
    """The accepted posture's fields of a point record."""
    return {"feasible": True, "objective_best": sol.objective, "z": sol.z.tolist(),
            "q_pinocchio": model.q_from_z(sol.z).tolist(),
            "joint_angles": dict(zip(model.joint_names, sol.z[6:].tolist())), "com": sol.com.tolist(),
            "residuals": {"com_xy": (sol.com[:2] - target).tolist(), "soles": model.sole_residuals(sol.z),
                          "max_violation": sol.max_violation}}


def solve_point(spec: ModelSpec, settings: GridSettings, i_ap: int, j_ml: int, ap: float, ml: float) -> dict:
    """Solve one grid point from all its starts (IPOPT); returns the JSON-ready point record."""
    raise_if_interrupted()
    model, solver, neutral = context(spec, settings)
    t0 = time.perf_counter()
    record, target = base_record(model, neutral, i_ap, j_ml, ap, ml, "multistart")
    record["n_starts"] = settings.n_starts
    if record["distance_inside_support"] < 0:
        record["time"] = time.perf_counter() - t0
        return record
    rule = settings.acceptance
    min_height = rule.min_com_height_fraction * neutral.com[2]
    best = None
    for z0 in point_starts(model, neutral.z, settings, i_ap, ml, j_ml):
        sol = solver.solve(target, z0)
        raise_if_interrupted()          # IPOPT returns from a Ctrl-C as from a failed start: never a result
        accepted = rule.accepts(sol, neutral.com[2])
        record["starts"].append({**sol.summary(), "accepted": accepted})
        if accepted and (best is None or sol.objective < best.objective):
            best = sol
    statuses = [s["status"] for s in record["starts"]]
    record["n_converged"] = sum(s in IPOPT_SUCCESS for s in statuses)
    accepted_obj = [s["objective"] for s in record["starts"] if s["accepted"]]
    record["n_accepted"] = len(accepted_obj)
    if best is None:
        low = sum(1 for s in record["starts"] if s["com_z"] < min_height)
        record["reason"] = (f"no start accepted (statuses {status_counts(statuses)}; {low} below the CoM height "
                            f"threshold {min_height:.3f} m)")
    else:
        record.update(posture_fields(model, best, target))
        record["objective_spread"] = {"min": min(accepted_obj), "max": max(accepted_obj),
                                      "std": float(np.std(accepted_obj))}
        # how many starts found the same optimum (within 1e-8 of the objective)
        record["n_at_best"] = int(sum(abs(o - best.objective) <= 1e-8 * max(1.0, abs(best.objective))
                                      for o in accepted_obj))
    record["time"] = time.perf_counter() - t0
    return record


def status_counts(statuses) -> dict:
    statuses = list(statuses)
    return {s: statuses.count(s) for s in sorted(set(statuses))}
