"""Solving one ramp of the lower bound: the stored solution reused when its problem is unchanged, else solved
from a list of initial guesses (the first that converges, or the best of all); and what the ramps cost.

Used by :mod:`posturemap.pipeline.lower_bound` (its workers ``solve_ramp`` / ``refine_ramp``) and by the
compute ledger through ``lower_bound.json``'s ``ramp_solves`` / ``reused_compute_wall_s``.
"""

from __future__ import annotations

import concurrent.futures
import json
import logging
import os
import time
from pathlib import Path

from .. import trajopt as to
from ..infra.codegen import BackgroundCompile
from ..infra.artifacts import to_json


def solver_options(ipopt_options: dict | None = None) -> dict:
    """The IPOPT options a ramp is solved with (the defaults and ``ipopt_options``), as stored with its solution:
    another pivot order or tolerance finds another iterate path and can end in another local optimum."""
    return json.loads(to_json({**to.IPOPT_DEFAULTS, **(ipopt_options or {})}))


def _same_problem(stored: dict, problem, ipopt_options: dict | None = None) -> bool:
    a = dict(stored)
    a.pop("initial_guess", None)
    a.pop("guess_solves_s", None)
    options = a.pop("solver_options", None)
    return a == json.loads(to_json(problem.to_dict())) and options == solver_options(ipopt_options)


def _solve_cached(problem, path: Path, guesses, log: list, keep: str = "first", fallback: bool = True,
                  ipopt_options: dict | None = None) -> to.PostureShiftSolution:
    """Solve, or reuse the stored solution of the same problem.  ``guesses``: (name, function) pairs, then the
    quasi-static guess.  ``keep="first"``: try them in order until a solve converges; ``"best"``: solve from
    every one and keep the converged solution of least objective (a small multistart: the NLP has local
    optima).  A guess that cannot be made is skipped, saying why; every attempt goes into ``log`` and the
    solution records the guess it came from.  ``fallback=False``: no quasi-static guess after the given ones;
    ``ipopt_options``: for every solve (e.g. an iteration budget)."""
    if keep not in ("first", "best"):
        raise ValueError(f"keep must be 'first' or 'best', got {keep!r}")
    if path.exists():
        try:
            old = to.PostureShiftSolution.load(path)
            if _same_problem(old.problem, problem, ipopt_options):
                log.append(f"{path.name}: reused ({old.status})")
                old.reused = True
                return old
        except (ValueError, KeyError, TypeError) as exc:
            log.append(f"{path.name}: not reused ({exc}); solved again")
    best, best_source, tried, spent = None, None, set(), 0.0
    last = [("quasi-static holds", lambda: to.quasi_static_guess(problem))] if fallback else []
    for name, make in [*guesses, *last]:
        try:
            guess = make()
        except (to.TrajOptError, ValueError, KeyError, OSError) as exc:
            log.append(f"{path.name}: no {name} guess ({exc})")
            continue
        source = guess["source"] if isinstance(guess, dict) else name
        if source in tried:                 # (the simulation guess is quasi-static when there is no run)
            continue
        tried.add(source)
        sol = to.solve_posture_shift(problem, guess, ipopt_options=ipopt_options)
        spent += sol.solve_time_s + sol.build_time_s
        log.append(f"{path.name}: {sol.status}, {sol.iterations} iterations, {sol.solve_time_s:.1f} s, objective "
                   f"{sol.objective:.6g} (guess: {source})")
        better = best is None or (sol.converged and (not best.converged or sol.objective < best.objective))
        if better:
            best, best_source = sol, source
        if sol.converged and keep == "first":
            break
    if best is None:
        raise to.TrajOptError(f"{path.name}: no initial guess could be made")
    if keep == "best" and len(tried) > 1:
        log.append(f"{path.name}: kept the solution from the {best_source} guess")
    best.problem = dict(best.problem, initial_guess=best_source, guess_solves_s=spent,   # what all attempts cost
                        solver_options=solver_options(ipopt_options))
    best.save(path)
    return best


def start_derivative_compile(problem, out: Path, targets, intervals: int):
    """The node derivatives' libraries compiled in threads of this process while the workers solve
    (:class:`~posturemap.infra.codegen.BackgroundCompile`): until they are there the workers evaluate with
    CasADi's interpreter (the same bits) instead of waiting -- measured, the Hessian's compile alone takes a
    minute of one core.  None when every ramp's first-mesh file is there (a rerun reuses them)."""
    files = [out / f"{t}_{r}_N{intervals}.json" for t in targets for r in ("up", "back")]
    if all(f.exists() for f in files):
        return None
    funs = to.node_physics(problem).compiled_function_list(problem.weights)
    return BackgroundCompile([[f] for f in funs], optimisation="-O1")


def solve_slots(job, local_workers: int | None, cores: int | None = None) -> int:
    """How many ramps to solve at once on ``local_workers`` processes of this machine (``cores``: its cores, default
    all) while ``job`` (:func:`start_derivative_compile`'s) runs: each running compiler keeps a core.  Measured on the
    left ramp back (110 iterations): 10.7 s with the compiled functions, 26.1 s on the interpreter (the Hessian
    alone 0.6 -> 10.7 s); in a from-scratch run of the stage with every worker solving beside the compilers, two
    ramps begun meanwhile took 170 s, about 47 s of work once compiled.  No limit for a cluster (None); once no
    compiler runs, every worker (at least one)."""
    if local_workers is None:
        return 1 << 30
    running = 0 if job is None else job.running()
    if not running:
        return max(1, local_workers)
    free = (cores or os.cpu_count() or 1) - running
    return max(0, min(local_workers, free))


class TaskQueue:
    """Tasks handed to an executor by priority (lowest first), then in the order they were added, no more at once
    than ``slots()`` says (asked again as tasks end, and every second while tasks wait: a compiler's end frees a
    slot); :meth:`results` yields (tag, result) as they finish, and tasks added meanwhile join the queue."""

    def __init__(self, executor, slots):
        self.executor, self.slots = executor, slots
        self.ready, self.pending, self._added = [], {}, 0

    def add(self, tag, fn, *args, priority: int = 0) -> None:
        self.ready.append(((priority, self._added), tag, fn, args))
        self._added += 1
        self.ready.sort(key=lambda r: r[0])

    def results(self):
        while self.ready or self.pending:
            while self.ready and len(self.pending) < self.slots():
                _, tag, fn, args = self.ready.pop(0)
                self.pending[self.executor.submit(fn, *args)] = tag
            if not self.pending:
                time.sleep(0.2)
                continue
            done, _ = concurrent.futures.wait(list(self.pending), timeout=1.0 if self.ready else None,
                                              return_when=concurrent.futures.FIRST_COMPLETED)
            for f in done:
                yield self.pending.pop(f), f.result()


def finish_derivative_compile(job) -> None:
    """Wait for :func:`start_derivative_compile`'s job (None: nothing to wait for); a failed compile is logged (the
    workers then compile or interpret themselves, :func:`~posturemap.infra.codegen.compile_functions`)."""
    if job is None:
        return
    record = job.join()
    for error in record["errors"]:
        logging.getLogger("posturemap").warning("compiling the node derivatives failed: %s", error)


def derivatives_used(problem) -> str:
    """How this process evaluates the per-node derivatives of ``problem``'s NLPs now (a task asks when it ends):
    "compiled" (the C libraries of :meth:`~posturemap.trajopt.physics._NodePhysics.compiled`), "interpreted"
    (no compiler, turned off, or still being compiled) or "partly compiled"."""
    kinds = set(to.node_physics(problem).compiled(problem.weights).kinds()) - {None}
    return "compiled" if kinds == {True} else "interpreted" if kinds == {False} else "partly compiled"


def ramp_costs(first: dict, mesh: dict, workers) -> dict:
    """What the ramps' solves cost: seconds solved in this run and seconds of reused solutions (their own
    recorded solve times, summed over ramps), and the wall time the reused ones would take again on this
    run's workers (their sum / the workers: an estimate, the compute ledger adds it to the stage's time)."""
    tasks = list(first.values()) + list(mesh.values())
    reused = [r.get("compute_s", 0.0) for r in tasks if r.get("reused")]
    now = [r.get("compute_s", 0.0) for r in tasks if not r.get("reused") and not r.get("mirror_of")]
    n = max(1, min(int(workers or os.cpu_count() or 1), max(1, len(reused))))
    how = [r.get("derivatives", "unknown") for r in tasks if not r.get("reused") and not r.get("mirror_of")]
    return {"solved_now_s": float(sum(now)), "reused_s": float(sum(reused)), "n_reused": len(reused),
            "n_solved_now": len(now), "workers": n, "reused_wall_estimate_s": float(sum(reused)) / n,
            "derivatives": {k: how.count(k) for k in sorted(set(how))}}


def pick_best(candidates: list[dict], path: Path) -> dict:
    """Of the candidate solves of one ramp (each :func:`solve_ramp`-style record of one guess), keep the converged
    one of least objective (else the first) as ``path``; the record says what all of them cost and logs the choice."""
    sols = [to.PostureShiftSolution.load(c["file"]) for c in candidates]
    order = sorted(range(len(sols)), key=lambda i: (not sols[i].converged, sols[i].objective))
    k = order[0]
    best = sols[k]
    cost = float(sum(c["compute_s"] for c in candidates))
    best.problem = dict(best.problem, guess_solves_s=cost)
    best.save(path)
    log = [line for c in candidates for line in c["log"]]
    log.append(f"{path.name}: kept the solution from the {best.problem.get('initial_guess')} guess "
               f"(objective {best.objective:.6g}; candidates {', '.join(f'{s.objective:.6g}' for s in sols)})")
    return {"target": candidates[k]["target"], "ramp": candidates[k]["ramp"], "file": str(path),
            "summary": best.summary(), "log": log, "wall_time_s": float(sum(c["wall_time_s"] for c in candidates)),
            "reused": all(c["reused"] for c in candidates), "compute_s": cost,
            "derivatives": "/".join(sorted({c.get("derivatives", "unknown") for c in candidates}))}


__all__ = ["TaskQueue", "derivatives_used", "finish_derivative_compile", "pick_best", "ramp_costs", "solve_slots",
           "solver_options", "start_derivative_compile"]
