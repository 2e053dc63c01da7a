"""The least upper-limb effort of seed 002's five posture shifts, and how close each controller comes.

A pipeline stage on the seed-002 subject's folder.  For each shift of the protocol (5 s
stabilisation, 6-s ramp, 8-s dwell, 6-s ramp back, 5 s) the optimum is composed of static holds
and two optimal ramps (:mod:`posturemap.trajopt`): hold the end posture at the neutral CoM, ramp
(direct collocation: excitations and shoulder forces free, CoM within 5 mm of the commanded ramp),
hold the posture at the target, ramp back, hold.  Its mean effort over 0.25-30 s (the simulator's
measure) is set beside the controllers' -- upper limbs alone, baseline, posture follower (the
protocol stage), ANN acceleration feedback (seed 000's controller in the same protocol, same
upper-limb gains) and the dynamic activation map fitted here -- as "percent of the possible
reduction achieved" = 100 (E_UL alone - E) / (E_UL alone - E_optimal).

Initial guesses.  A ramp out is solved from the posture follower's run of the same shift and, as a check
within ``check_max_iter`` IPOPT iterations, from quasi-static holds -- two tasks on the executor -- and the
converged solution of least objective is kept (the NLP has local optima: the forward ramp from the
simulation guess stopped at 78x the objective of the quasi-static one).  A
ramp back starts from its ramp out reversed in time (:func:`posturemap.trajopt.guess_from_reversed`),
falling back to the simulation and quasi-static guesses only if that does not converge.  The log of
every ramp says which guesses were tried and which solution was kept.

Every ramp gets a mesh check -- solved again with every interval halved, warm-started -- and, with
``refine_rounds`` > 0, adaptive refinement until halving changes its optimum by less than
``mesh_threshold`` (:func:`posturemap.trajopt.refine_mesh`) or the rounds run out; the result says
which, for each ramp and for the protocol's optimum.  The ramps are solved in parallel on the same
local/Dask executor as the grid; the right-side shifts are the left-side ones mirrored (verified on
their own NLP, else solved).  Each ramp's solution is kept under ``<subject>/trajopt/<endpoints>/``
and reused when its problem has not changed, so an interrupted run resumes.

Reads ``postures.json``, ``protocol_summary.json``, ``simulations/posture_follower_*.npz`` (initial
guesses) and, when present, ``seed000_posture_shift.json``; writes ``lower_bound[_<endpoints>].json``
and ``dynamic_activation_map[_<endpoints>].json``.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import time
from pathlib import Path

import numpy as np

from .. import trajopt as to
from ..control.dynamic_map import DynamicActivationFollower, fit_dynamic_activation_map
from ..infra.memo import ProcessCache
from ..infra.artifacts import atomic_write_json, input_hash, read_json, read_verified_json, require_model, to_json, write_verified_json
from ..infra.stage_cache import content_digest, reusable, write_summary
from ..model.standing import human_model
from ..muscles.activation_map import seed002_muscles
from ..infra.executors import make_executor
from ..posture.grid import load_grid
from ..simulation.protocol import MIRROR_IMAGES, TARGETS, ProtocolContext, spec_from_artifacts, tracking_error
from ..simulation.simulator import SimulationResult
from ..simulation.upper_limb import UpperLimbGains
from .folders import locked, subject_source
from .ramp_solves import (TaskQueue, _solve_cached, derivatives_used, finish_derivative_compile, pick_best,
                          ramp_costs, solve_slots, solver_options, start_derivative_compile)

SCHEMA = "posturemap.lower_bound"
SCHEMA_VERSION = 6          # 2: best of two guesses out, back reversed; 3: candidates; 4: the second only if
# needed; 5: mesh checks from the quadratic interpolant (trajopt.guess_from_solution); 6: another basin re-solved
ENDPOINTS = ("least-effort", "posture-optimisation")
MIRRORS = MIRROR_IMAGES     # target -> its mirror image


@dataclasses.dataclass(frozen=True)
class LowerBoundSettings:
    """What the stage solves.  ``intervals``: the first mesh of every ramp; ``refine_rounds``: adaptive
    refinements allowed per ramp (0: only the mesh check); ``endpoints``: the postures the ramps start and
    end at -- ``"least-effort"`` (the posture held with the least effort at each CoM: the protocol's optimum)
    or ``"posture-optimisation"`` (seed 002's posture optimum: the postures the UL command steers to)."""

    intervals: int = 40
    endpoints: str = "least-effort"
    targets: tuple = TARGETS
    mesh_check: bool = True
    refine_rounds: int = 0
    mesh_threshold: float = 0.01
    max_intervals: int = 200
    replay: bool = True
    dynamic_map: bool = True
    mirror: bool = True          # right-side shifts as verified mirror images of the left-side ones
    com_tracking: str = "ramp"   # or "endpoints": the CoM only at the ramp's ends
    excitation_weight: float = 0.1      # objective weights beside the mean UL effort's 1 (posturemap.trajopt.TrajOptWeights)
    activation_weight: float = 0.0
    acceleration_weight: float = 1e-3
    force_rate_weight: float = 1e-3
    check_max_iter: int = 300   # IPOPT iterations of a ramp out's quasi-static candidate, the first (measured:
                                # 18 forward, 207 left; diagonal: not converged in 300, the simulation guess runs)

    def __post_init__(self):
        if not (isinstance(self.check_max_iter, int) and self.check_max_iter >= 1):
            raise ValueError(f"check_max_iter must be a whole number >= 1, got {self.check_max_iter!r}")
        if not (isinstance(self.intervals, int) and 4 <= self.intervals <= 400):
            raise ValueError(f"intervals must be an integer in 4..400, got {self.intervals!r}")
        if self.endpoints not in ENDPOINTS:
            raise ValueError(f"endpoints must be one of {', '.join(ENDPOINTS)}, got {self.endpoints!r}")
        targets = tuple(self.targets)
        bad = [t for t in targets if t not in TARGETS]
        if not targets or bad:
            raise ValueError(f"targets must be a non-empty subset of {', '.join(TARGETS)}, got {list(targets)}")
        object.__setattr__(self, "targets", targets)
        if not (isinstance(self.refine_rounds, int) and 0 <= self.refine_rounds <= 10):
            raise ValueError(f"refine_rounds must be an integer in 0..10, got {self.refine_rounds!r}")
        if not (0 < self.mesh_threshold < 1):
            raise ValueError(f"mesh_threshold must be a fraction in (0, 1), got {self.mesh_threshold!r}")
        if self.max_intervals < self.intervals:
            raise ValueError(f"max_intervals ({self.max_intervals}) must be >= intervals ({self.intervals})")
        if self.com_tracking not in ("ramp", "endpoints"):
            raise ValueError(f"com_tracking must be 'ramp' or 'endpoints', got {self.com_tracking!r}")
        try:
            self.weights()
        except to.TrajOptError as exc:
            raise ValueError(str(exc)) from None

    def weights(self) -> to.TrajOptWeights:
        return to.TrajOptWeights(effort=1.0, excitation=self.excitation_weight, activation=self.activation_weight,
                                 acceleration=self.acceleration_weight, force_rate=self.force_rate_weight)

    @property
    def suffix(self) -> str:
        return "" if self.endpoints == "least-effort" else f"_{self.endpoints}"

    @classmethod
    def from_config(cls, section: dict) -> "LowerBoundSettings":
        """From a study file's ``[trajopt]`` table (:mod:`posturemap.config`)."""
        targets = TARGETS if section["targets"] == "all" else tuple(t.strip() for t in section["targets"].split(","))
        return cls(intervals=section["intervals"], endpoints=section["endpoints"], targets=targets,
                   mesh_check=section["mesh_check"], refine_rounds=section["refine_rounds"],
                   mesh_threshold=section["mesh_threshold"], max_intervals=section["max_intervals"],
                   replay=section["replay"], dynamic_map=section["dynamic_map"], mirror=section["mirror"],
                   com_tracking=section["com_tracking"], excitation_weight=section["excitation_weight"],
                   activation_weight=section["activation_weight"], acceleration_weight=section["acceleration_weight"],
                   force_rate_weight=section["force_rate_weight"])


# --- one shift (a worker task) ------------------------------------------------------------------------

class _Shifts:
    """Model, muscles, protocol timing and end postures of one subject folder (built once per process)."""

    _cache = ProcessCache("lower-bound subject", maxsize=1)

    def __init__(self, subject_dir: Path, endpoints: str, com_tracking: str = "ramp",
                 weights: to.TrajOptWeights = to.TrajOptWeights()):
        self.subject_dir = subject_dir
        grid = load_grid(subject_dir / "postures.json")
        self.model = human_model(subject_source(subject_dir))
        require_model(subject_dir / "postures.json", grid["model"]["hash"], self.model.model_hash, "posture grid")
        self.muscles = seed002_muscles(self.model)
        self.neutral_z = np.asarray(grid["neutral"]["z"], dtype=float)
        self.summary = read_json(subject_dir / "protocol_summary.json")
        s = self.summary
        self.timing = to.ProtocolTiming(**{k: s["timing"][k] for k in ("stabilise", "ramp", "dwell", "ramp_back",
                                                                       "stabilise_end")},
                                        window=tuple(s["config"]["effort_window"]))
        self.offsets = {t: np.asarray(s["targets"][t], dtype=float) for t in TARGETS}
        self.template = to.PostureShiftProblem(self.model, self.muscles, self.neutral_z, self.neutral_z, self.neutral_z,
                                               duration=self.timing.ramp, com_tracking=com_tracking,
                                               weights=weights)
        self.endpoints = endpoints
        self.c0 = self.model.com(self.neutral_z)[:2]
        self.z0 = to.shift_endpoint(self.template, self.c0, self.neutral_z, endpoints)
        self.hold0 = to.solve_static_hold(self.template, self.z0, effort_smoothing=1e-2)
        self._ends: dict = {}

    @classmethod
    def get(cls, subject_dir, settings: LowerBoundSettings) -> "_Shifts":
        w = settings.weights()
        key = (str(Path(subject_dir).resolve()), settings.endpoints, settings.com_tracking, dataclasses.astuple(w))
        return cls._cache.get(key, lambda: cls(Path(subject_dir), settings.endpoints, settings.com_tracking, w))

    def end(self, target: str):
        if target not in self._ends:
            z1 = to.shift_endpoint(self.template, self.c0 + self.offsets[target], self.neutral_z, self.endpoints)
            self._ends[target] = (z1, to.solve_static_hold(self.template, z1, effort_smoothing=1e-2))
        return self._ends[target]

    def ramps(self, target: str, intervals: int):
        """(up, back) problems of a target's shift on a uniform mesh of ``intervals``."""
        z1, _ = self.end(target)
        base = self.template.with_(n_intervals=intervals)
        return (base.with_(z_start=self.z0, z_end=z1, label=f"{target} up"),
                base.with_(z_start=z1, z_end=self.z0, duration=self.timing.ramp_back, label=f"{target} back"))

    def guess(self, problem, ramp_start: float):
        """The posture follower's run of the same shift, sampled on the problem's nodes, else quasi-static holds."""
        path = self.subject_dir / "simulations" / f"posture_follower_{problem.label.split()[0]}.npz"
        if path.exists():
            try:
                return to.guess_from_simulation(problem, SimulationResult.load(path), ramp_start)
            except (to.TrajOptError, ValueError, KeyError):
                pass
        return to.quasi_static_guess(problem)


def _ramp_problem(sh: "_Shifts", target: str, name: str, intervals: int):
    up, down = sh.ramps(target, intervals)
    return up if name == "up" else down


def _ramp_start(sh: "_Shifts", name: str) -> float:
    tm = sh.timing
    return tm.stabilise if name == "up" else tm.stabilise + tm.ramp + tm.dwell


UP_GUESSES = ("quasi-static", "simulation")      # in this order: the second only when the first did not converge


def solve_ramp(subject_dir: str, settings: LowerBoundSettings, target: str, name: str, guess: str | None = None) -> dict:
    """Worker entry point: one ramp (``name`` "up" or "back") of a target's shift on the first mesh (cached as
    ``<target>_<name>_N<intervals>.json``).  ``guess`` (ramps out): solve from that one guess only, as a
    candidate (``<target>_up_N<intervals>.<guess>.json``; :func:`~posturemap.pipeline.ramp_solves.pick_best`
    keeps the better) -- the quasi-static one within ``settings.check_max_iter`` iterations."""
    t0 = time.perf_counter()
    sh = _Shifts.get(subject_dir, settings)
    out = Path(subject_dir) / "trajopt" / settings.endpoints
    out.mkdir(parents=True, exist_ok=True)
    problem = _ramp_problem(sh, target, name, settings.intervals)
    path = out / f"{target}_{name}_N{settings.intervals}.json"
    log: list = []
    if guess is not None:
        if name != "up" or guess not in UP_GUESSES:
            raise ValueError(f"candidate guesses are for ramps out, one of {UP_GUESSES}; got {name!r}, {guess!r}")
        path = out / f"{target}_up_N{settings.intervals}.{guess}.json"
        make = ((lambda: sh.guess(problem, _ramp_start(sh, name))) if guess == "simulation"
                else (lambda: to.quasi_static_guess(problem)))
        opts = {"max_iter": settings.check_max_iter} if guess == "quasi-static" else None
        sol = _solve_cached(problem, path, [(guess, make)], log, fallback=False, ipopt_options=opts)
        return _ramp_record(target, name, path, sol, log, t0, problem)
    guesses = [("simulation", lambda: sh.guess(problem, _ramp_start(sh, name)))]
    if name == "back":          # the way out reversed first: far fewer iterations (guess_from_reversed)
        up_path = out / f"{target}_up_N{settings.intervals}.json"

        def reversed_up():
            up = to.PostureShiftSolution.load(up_path)
            if not up.converged:
                raise to.TrajOptError(f"{up_path.name} did not converge ({up.status})")
            return to.guess_from_reversed(problem, up)

        guesses.insert(0, ("reversed up-ramp", reversed_up))
    # the ways back from the better way out reversed, the others only if that fails (the ways out come from
    # candidate solves, _solve_ramps)
    sol = _solve_cached(problem, path, guesses, log, keep="best" if name == "up" else "first")
    return _ramp_record(target, name, path, sol, log, t0, problem)


def _ramp_record(target, name, path, sol, log, t0, problem) -> dict:
    reused = bool(getattr(sol, "reused", False))
    wall = time.perf_counter() - t0
    # what this ramp cost when it was solved: the stored solve's own times when reused (the compute ledger)
    cost = float(sol.problem.get("guess_solves_s", sol.solve_time_s + sol.build_time_s)) if reused else wall
    return {"target": target, "ramp": name, "file": str(path), "summary": sol.summary(), "log": log,
            "wall_time_s": wall, "reused": reused, "compute_s": cost,
            "derivatives": "reused" if reused else derivatives_used(problem)}


def refine_ramp(subject_dir: str, settings: LowerBoundSettings, target: str, name: str) -> dict:
    """Worker entry point: the mesh study of one ramp -- the mesh check (every interval halved) and, with
    ``refine_rounds`` > 0, adaptive refinement until it passes (:func:`posturemap.trajopt.refine_mesh`),
    warm-started from the first-mesh solution.  Cached as ``<target>_<name>_N<intervals>_mesh.json`` (+
    ``.solution.json``, ``.check.json``: the final mesh's optimum and its halving)."""
    t0 = time.perf_counter()
    sh = _Shifts.get(subject_dir, settings)
    out = Path(subject_dir) / "trajopt" / settings.endpoints
    problem = _ramp_problem(sh, target, name, settings.intervals)
    first = to.PostureShiftSolution.load(out / f"{target}_{name}_N{settings.intervals}.json")
    path = out / f"{target}_{name}_N{settings.intervals}_mesh.json"
    want = {"problem": json.loads(to_json(problem.to_dict())), "first_objective": first.objective,
            "threshold": settings.mesh_threshold, "max_rounds": settings.refine_rounds,
            "max_intervals": settings.max_intervals, "solver_options": solver_options(), "version": 3}
    if path.exists():
        try:
            old, files = read_verified_json(path), {k: str(path.with_suffix(f".{k}.json")) for k in ("solution", "check")}
            if old.get("request") == want:     # its solutions whole and beside it (not where it was first written)
                [to.PostureShiftSolution.load(f) for f in files.values()]
                return {**old, "files": files, "log": [f"{path.name}: reused ({old['stopped']})"], "reused": True,
                        "compute_s": float(old.get("wall_time_s", 0.0))}
        except (ValueError, KeyError, TypeError, OSError) as exc:
            logging.getLogger("posturemap").warning("recomputing the mesh study %s: %s", path, exc)
    r = to.refine_mesh(problem, coarse=first, threshold=settings.mesh_threshold, max_rounds=settings.refine_rounds,
                       max_intervals=settings.max_intervals)
    files = {"solution": str(path.with_suffix(".solution.json")), "check": str(path.with_suffix(".check.json"))}
    r["solution"].save(files["solution"])
    r["check"].save(files["check"])
    last = r["rounds"][-1]
    rec = {"request": want, "target": target, "ramp": name, "passed": r["passed"], "stopped": r["stopped"],
           "rounds": r["rounds"], "n_intervals": int(r["problem"].n_intervals),
           "mesh": None if r["problem"].mesh is None else list(r["problem"].mesh), "files": files,
           "solution": r["solution"].summary(), "check": r["check"].summary(), "wall_time_s": time.perf_counter() - t0}
    write_verified_json(path, rec)
    line = (f"{path.name}: {r['stopped']} after {len(r['rounds'])} round(s); {last['n_intervals'][0]} intervals, "
            f"halving changes the objective {100 * last['relative_change_objective']:.2f} %")
    return {**rec, "reused": False, "compute_s": rec["wall_time_s"], "derivatives": derivatives_used(problem),
            "log": [line]}


# --- the stage --------------------------------------------------------------------------------------

def _mirror_ramp(sh: "_Shifts", settings: LowerBoundSettings, target: str, source: str, name: str,
                 first: dict, mesh: dict | None) -> tuple[dict, dict | None]:
    """A ramp of ``target`` as the verified mirror image of ``source``'s (:func:`posturemap.trajopt.mirror_solution`):
    the first-mesh solution and, with a mesh study, its final and check solutions; saved like solved ones."""
    out = Path(sh.subject_dir) / "trajopt" / settings.endpoints
    N = settings.intervals
    problem = _ramp_problem(sh, target, name, N)
    path = out / f"{target}_{name}_N{N}.json"
    src = to.PostureShiftSolution.load(first["file"])
    sol = to.mirror_solution(problem, src)
    sol.save(path)
    log = [f"{path.name}: mirror image of {Path(first['file']).name}, constraints within "
           f"{sol.max_constraint_violation:.1e}"]
    new_first = {"target": target, "ramp": name, "file": str(path), "summary": sol.summary(), "log": log,
                 "mirror_of": source, "wall_time_s": 0.0}
    if mesh is None:
        return new_first, None
    fine_problem = problem.with_(n_intervals=mesh["n_intervals"], mesh=None if mesh["mesh"] is None else tuple(mesh["mesh"]))
    files = {}
    for kind, prob in (("solution", fine_problem), ("check", fine_problem.halved())):
        mirrored = to.mirror_solution(prob, to.PostureShiftSolution.load(mesh["files"][kind]))
        files[kind] = str(out / f"{target}_{name}_N{N}_mesh.{kind}.json")
        mirrored.save(files[kind])
    new_mesh = {**{k: v for k, v in mesh.items() if k not in ("log", "request")}, "target": target, "files": files,
                "mirror_of": source, "log": [f"{target} {name}: mesh study mirrored from {source}"]}
    return new_first, new_mesh


def _ann_efforts(subject_dir: Path, summary: dict, notes: list) -> tuple[dict, dict]:
    """ANN feedback efforts (and tracking) in the protocol, when run with the protocol's upper-limb gains."""
    path = subject_dir / "seed000_posture_shift.json"
    if not path.exists():
        notes.append(f"ANN feedback: {path.name} is missing (run the seed-000 stages with the seed-002 subject); "
                     "its column is empty")
        return {}, {}
    d = read_json(path)
    if d.get("protocol_key") != summary.get("key"):
        notes.append(f"ANN feedback: {path.name} was run with other upper-limb gains or maps than protocol_summary.json "
                     "(its protocol key differs); its efforts are not comparable and are left out")
        return {}, {}
    efforts = {c: {t: row.get(c) for t, row in d["effort_N"].items() if row.get(c) is not None}
               for c in ("ann_feedback", "ann_feedback_no_deadband", "combined")}
    return efforts, {c: d.get("tracking_rms_m", {}).get(c, {}) for c in efforts}


def stage_key(subject_dir: Path, settings: LowerBoundSettings) -> str:
    """The upstream results' content, not their keys: the bound's table compares their efforts."""
    return input_hash(SCHEMA, SCHEMA_VERSION, dataclasses.asdict(settings), to.SCHEMA_VERSION,
                      (Path(subject_dir) / "postures.json").read_text(),
                      *(content_digest(Path(subject_dir) / f) for f in ("protocol_summary.json",
                                                                        "seed000_posture_shift.json")))


def run_lower_bound_stage(subject_dir, settings: LowerBoundSettings = LowerBoundSettings(), *, scheduler=None,
                          workers=None) -> dict:
    """Solve every ramp on the first mesh, then its mesh study (in parallel, ramp by ramp); compose the protocol
    bounds; fit and run the dynamic activation map; replay the forward up-ramp in the simulator; write
    ``lower_bound[_<endpoints>].json`` (cached by its inputs).  Holds the subject folder's lock."""
    subject_dir = Path(subject_dir)
    with locked(subject_dir):
        return _lower_bound_stage(subject_dir, settings, scheduler, workers)


def _lower_bound_stage(subject_dir: Path, settings: LowerBoundSettings, scheduler, workers) -> dict:
    for name in ("postures.json", "protocol_summary.json"):
        if not (subject_dir / name).exists():
            raise FileNotFoundError(f"{subject_dir / name} is missing: run the posture and posture-shift stages first")
    key = stage_key(subject_dir, settings)
    path = subject_dir / f"lower_bound{settings.suffix}.json"
    old = reusable(path, key)
    if old is not None:
        return old
    t0 = time.perf_counter()
    sh = _Shifts.get(subject_dir, settings)
    summary, notes = sh.summary, []
    mirrored = ({t: MIRRORS[t] for t in settings.targets if MIRRORS.get(t) in settings.targets}
                if settings.mirror and sh.model.has_mirror else {})
    first, mesh = _solve_ramps(subject_dir, settings, [t for t in settings.targets if t not in mirrored],
                               scheduler, workers)
    for t, src in mirrored.items():
        try:
            for n in ("up", "back"):
                first[(t, n)], m = _mirror_ramp(sh, settings, t, src, n, first[(src, n)], mesh.get((src, n)))
                if m is not None:
                    mesh[(t, n)] = m
        except to.TrajOptError as exc:
            notes.append(f"{t}: not mirrored from {src} ({exc}); solved instead")
            f2, m2 = _solve_ramps(subject_dir, settings, [t], scheduler, workers)
            first.update(f2)
            mesh.update(m2)
    per_target, solutions = {}, {}
    for t in settings.targets:
        per_target[t], solutions[t] = _compose_target(sh, settings, t, first, mesh)
    efforts = {c: dict(v) for c, v in summary["efforts_N"].items()}
    tracking = {c: dict(v) for c, v in summary.get("tracking_rms_m", {}).items()}
    ann, ann_tracking = _ann_efforts(subject_dir, summary, notes)
    efforts.update(ann)
    tracking.update(ann_tracking)
    replay = _replay_forward(sh, solutions["forward"]["up"]) if settings.replay and "forward" in solutions else None
    dmap_rec = None
    if settings.dynamic_map:
        dmap_rec = _dynamic_map(sh, subject_dir, settings, solutions, per_target, efforts, tracking, notes)
    notes += _mesh_notes(per_target, efforts, settings)
    ramps = ramp_costs(first, mesh, workers)
    report = {"schema": SCHEMA, "schema_version": SCHEMA_VERSION, "key": key, "settings": dataclasses.asdict(settings),
              "timing": dataclasses.asdict(sh.timing), "weights": dataclasses.asdict(sh.template.weights),
              "com_tolerance_m": sh.template.com_tolerance, "targets": per_target, "controller_efforts_N": efforts,
              "tracking_rms_m": tracking, "replay_forward_up": replay, "dynamic_activation_map": dmap_rec,
              "percent_of_possible": percent_of_possible(efforts, {t: r["bound"]["mean_effort_N"]
                                                                   for t, r in per_target.items()}),
              "notes": notes, "ramp_solves": ramps, "reused_compute_wall_s": ramps["reused_wall_estimate_s"],
              "wall_time_s": time.perf_counter() - t0}
    write_summary(path, report)
    return report


def _compose_target(sh: "_Shifts", settings: LowerBoundSettings, t: str, first: dict, mesh: dict) -> tuple[dict, dict]:
    """One target's record: holds, the protocol bound on the first mesh and on the final mesh, the mesh check of
    the protocol's optimum (with every ramp's check solution), the ramps' summaries; and its final solutions."""
    z1, hold1 = sh.end(t)
    sols = {n: to.PostureShiftSolution.load(first[(t, n)]["file"]) for n in ("up", "back")}
    rec = {"target": t, "offset_m": sh.offsets[t].tolist(),
           "hold_start": {k: sh.hold0[k] for k in ("status", "converged", "mean_effort_N", "z")},
           "hold_target": {k: hold1[k] for k in ("status", "converged", "mean_effort_N", "z")},
           "bound_first_mesh": to.protocol_lower_bound(sols["up"], sols["back"], sh.hold0, hold1, sh.timing),
           "log": [line for n in ("up", "back") for line in first[(t, n)]["log"] + mesh.get((t, n), {}).get("log", [])],
           "mesh": {}, "files": {n: first[(t, n)]["file"] for n in ("up", "back")},
           "mirror_of": first[(t, "up")].get("mirror_of")}
    final, check = dict(sols), dict(sols)
    for n in ("up", "back"):
        m = mesh.get((t, n))
        if m is None:
            continue
        rec["mesh"][n] = {k: m[k] for k in ("passed", "stopped", "rounds", "n_intervals", "files", "wall_time_s",
                                            "mirror_of") if k in m}
        final[n] = to.PostureShiftSolution.load(m["files"]["solution"])
        check[n] = to.PostureShiftSolution.load(m["files"]["check"])
        rec["files"][n] = m["files"]["solution"]
    rec["bound"] = to.protocol_lower_bound(final["up"], final["back"], sh.hold0, hold1, sh.timing)
    if rec["mesh"]:
        halved = to.protocol_lower_bound(check["up"], check["back"], sh.hold0, hold1, sh.timing)
        e, e2 = rec["bound"]["mean_effort_N"], halved["mean_effort_N"]
        rec["protocol_mesh_check"] = {"mean_effort_N": [e, e2], "change_N": abs(e - e2),
                                      "relative_change": abs(e - e2) / max(abs(e2), 1e-12),
                                      "passed": bool(abs(e - e2) < settings.mesh_threshold * abs(e2)
                                                     and rec["bound"]["converged"] and halved["converged"])}
    for n in ("up", "back"):
        rec[n] = final[n].summary()
        rec[n]["n_intervals"] = int(final[n].t.size - 1)
    return rec, final


def _replay_forward(sh: "_Shifts", sol: to.PostureShiftSolution) -> dict:
    """The forward up-ramp replayed in the simulator's dynamics (interval by interval, open loop, with the UL PD)."""
    r = to.replay_open_loop(_problem_of(sh, sol), sol, compile=None,
                            feedback_gains=UpperLimbGains.from_dict(sh.summary["gains"]))
    replay = {k: r[k] for k in ("dt_s", "integrator", "dynamics", "local_max_joint_gap_rad", "local_max_com_gap_m",
                                "local_rms_com_gap_m", "local_max_activation_gap", "local_com_gap_m")}
    replay["open_loop"] = {k: r["open_loop"][k] for k in ("time_to_divergence_s", "com_gap_m")}
    replay["stabilised"] = {k: r["stabilised"][k] for k in ("max_com_gap_m", "final_com_gap_m", "mean_extra_effort_N",
                                                            "com_gap_m")}
    replay["optimal_mean_effort_N"] = sol.mean_effort_N
    replay["n_intervals"] = int(sol.t.size - 1)
    return replay


def _mesh_notes(per_target: dict, efforts: dict, settings: LowerBoundSettings) -> list:
    """Notes on what did not pass or converge; adds each protocol check's effect on the percents of the possible."""
    notes = []
    ramp_checks = [m["passed"] for rec in per_target.values() for m in rec["mesh"].values()]
    if ramp_checks and not all(ramp_checks):
        worst = max(((m["rounds"][-1]["relative_change_objective"], f"{t} {n}") for t, rec in per_target.items()
                     for n, m in rec["mesh"].items()), key=lambda w: w[0])
        notes.append(f"ramps alone: the mesh check passes for {sum(ramp_checks)} of {len(ramp_checks)} (largest change "
                     f"of a ramp's objective on halving: {100 * worst[0]:.1f} %, {worst[1]})")
    for t, rec in per_target.items():
        pm = rec.get("protocol_mesh_check")
        if pm:
            # what the change does to the reported metric: percent of the possible reduction, in points
            e_ul = efforts.get("ul_alone", {}).get(t)
            pp = {}
            for c, row in efforts.items():
                if row.get(t) is None or e_ul is None:
                    continue
                a, b = (percent_of_possible({"ul_alone": {t: e_ul}, c: {t: row[t]}}, {t: e})[c][t]
                        for e in pm["mean_effort_N"])
                if a is not None and b is not None:
                    pp[c] = abs(a - b)
            pm["percent_of_possible_change_pp"] = pp
            if not pm["passed"]:
                notes.append(f"{t}: the protocol's optimum changes {100 * pm['relative_change']:.1f} % "
                             f"({1000 * pm['change_N']:.2f} mN of {pm['mean_effort_N'][0]:.4f} N) when every ramp "
                             f"interval is halved (criterion {100 * settings.mesh_threshold:.0f} %); the percent of "
                             f"the possible reduction moves by at most "
                             f"{max(pm['percent_of_possible_change_pp'].values(), default=0.0):.3f} points")
        for n in ("up", "back"):
            for rb in (r["resolved_from_halved"] for r in rec["mesh"].get(n, {}).get("rounds", []) if "resolved_from_halved" in r):
                notes.append(f"{t} {n}-ramp: the halved mesh found another basin; the first mesh solved again from it: "
                             f"objective {rb['objective'][0]:.4g} -> {rb['objective'][1]:.4g} ({'kept' if rb['kept'] else 'not kept'})")
            if not rec[n]["converged"]:
                notes.append(f"{t} {n}-ramp: NOT CONVERGED ({rec[n]['status']})")
    return notes


def _solve_ramps(subject_dir, settings, targets, scheduler, workers) -> tuple[dict, dict]:
    """First-mesh solves, then the mesh studies, of both ramps of every target (parallel, no barrier between them).

    A ramp out starts from the quasi-static guess; only if that does not converge (in ``check_max_iter``) from the
    posture follower's run, the better kept (:func:`~posturemap.pipeline.ramp_solves.pick_best`; measured: forward,
    the run's guess converged to 78x the quasi-static optimum, left to the same one).  Each task is submitted as soon as what it needs is
    done: a ramp back once its way out is chosen (it starts from the reversed way out), a mesh study once its
    ramp's first mesh is solved -- the workers never wait for the slowest ramp of a phase.  Ramps go before mesh
    studies (ramps are what other tasks wait for), and while the node functions compile on this machine each
    compiler takes a worker's core (:func:`~posturemap.pipeline.ramp_solves.solve_slots`)."""
    if not targets:
        return {}, {}
    out = Path(subject_dir) / "trajopt" / settings.endpoints
    first, mesh = {}, {}
    compiling = start_derivative_compile(_Shifts.get(subject_dir, settings).template, out, targets, settings.intervals)
    local = None if scheduler else (workers or os.cpu_count() or 1)
    # (joined below, within the executor: its workers may still be solving on the interpreter)
    with make_executor(scheduler, workers, label="trajectory optimisation") as ex:
        queue = TaskQueue(ex, lambda: solve_slots(compiling, local))
        cands = {t: [] for t in targets}
        for t in targets:
            queue.add(("candidate", t, "up"), solve_ramp, str(subject_dir), settings, t, "up", UP_GUESSES[0])

        def first_mesh_done(t, n):
            if settings.mesh_check and first[(t, n)]["summary"]["converged"]:
                # (after the ramps: nothing waits for a mesh study)
                queue.add(("mesh", t, n), refine_ramp, str(subject_dir), settings, t, n, priority=1)

        for (kind, t, n), rec in queue.results():
            if kind == "candidate":
                cands[t].append(rec)                     # (in UP_GUESSES order: one after the other)
                if not rec["summary"]["converged"] and len(cands[t]) < len(UP_GUESSES):
                    queue.add(("candidate", t, "up"), solve_ramp, str(subject_dir), settings, t, "up",
                              UP_GUESSES[len(cands[t])])
                else:
                    first[(t, "up")] = pick_best(cands[t], out / f"{t}_up_N{settings.intervals}.json")
                    queue.add(("first", t, "back"), solve_ramp, str(subject_dir), settings, t, "back")
                    first_mesh_done(t, "up")
            elif kind == "first":
                first[(t, n)] = rec
                first_mesh_done(t, n)
            else:
                mesh[(t, n)] = rec
        finish_derivative_compile(compiling)
    ramps = [(t, n) for t in targets for n in ("up", "back")]
    return {r: first[r] for r in ramps}, {r: mesh[r] for r in ramps if r in mesh}


def _problem_of(sh: _Shifts, sol: to.PostureShiftSolution) -> to.PostureShiftProblem:
    p = sol.problem
    return sh.template.with_(z_start=np.asarray(p["z_start"]), z_end=np.asarray(p["z_end"]), duration=p["duration_s"],
                             n_intervals=p["n_intervals"], mesh=None if p.get("mesh") is None else tuple(p["mesh"]),
                             label=p["label"])


def _dynamic_map(sh, subject_dir, settings, solutions, per_target, efforts, tracking, notes) -> dict:
    """Fit the optimal activations to CoM position and velocity and run the map as a controller in the protocol."""
    samples = []
    for t, sols in solutions.items():
        for sol in sols.values():
            samples.append((sol.com, to.com_velocities(_problem_of(sh, sol), sol), sol.activations))
        z1 = np.asarray(per_target[t]["hold_target"]["z"])
        _, hold1 = sh.end(t)
        samples.append((np.array([sh.model.com(sh.z0), sh.model.com(z1)]), np.zeros((2, 3)),
                        np.array([sh.hold0["activations"], hold1["activations"]])))
    dmap = fit_dynamic_activation_map(samples, sh.muscles.names, degree=3)
    dmap_path = subject_dir / f"dynamic_activation_map{settings.suffix}.json"
    atomic_write_json(dmap_path, dmap.to_dict())
    rec = {"fit": dmap.fit, "domain": dmap.domain, "file": str(dmap_path), "tracking_rms_m": {}}
    ctx = ProtocolContext.get(spec_from_artifacts(subject_dir, subject_source(subject_dir)))
    sim = ctx.simulator(UpperLimbGains.from_dict(sh.summary["gains"]))
    efforts["dynamic_map"], tracking["dynamic_map"] = {}, {}
    out = subject_dir / "trajopt" / settings.endpoints
    for t in settings.targets:
        res = sim.run(DynamicActivationFollower(dmap), ctx.command(t), label=f"dynamic_map/{t}")
        if res.metrics["failed"]:
            notes.append(f"dynamic activation map, {t}: the simulation failed ({res.metrics['failure']})")
            continue
        efforts["dynamic_map"][t] = res.metrics["mean_effort_N"]
        tracking["dynamic_map"][t] = rec["tracking_rms_m"][t] = tracking_error(res, sh.timing.window)["rms_m"]
        res.save(out / f"dynamic_map_{t}.npz")
    return rec


def percent_of_possible(efforts: dict, optimal: dict) -> dict:
    """{condition: {target: 100 (E_UL alone - E) / (E_UL alone - E_optimal)}}; None where undefined."""
    out = {}
    for c, row in efforts.items():
        out[c] = {}
        for t, e_opt in optimal.items():
            e, e_ul = row.get(t), efforts.get("ul_alone", {}).get(t)
            ok = e is not None and e_ul is not None and e_ul > e_opt
            out[c][t] = 100.0 * (e_ul - e) / (e_ul - e_opt) if ok else None
    return out
