"""Benchmark of the posture-shift trajectory optimisation (issue: one 6-s ramp solved in <= 60 s).

Prints, measured in this run on this machine: the number of variables and constraints, IPOPT
iterations, the time to build the NLP and the time to solve it (wall and CPU), for the forward
shift of seed 002's protocol (10 cm in 6 s, between the least-effort hold postures, 40 intervals)
with the exact Hessian and with L-BFGS.  For comparison: Moco's 4-DOF, 9-muscle squat-to-stand
took about 3 minutes (Dembia et al. 2020, PLoS Comput Biol 16:e1008493).

Compared in interleaved rounds (min and median wall time, build + solve):

* the exact Hessian (the default) against IPOPT's L-BFGS (``--hessian limited-memory``) on the same NLP
  from the same guess, when both are asked for; when L-BFGS stops at ``--max-iter`` without converging
  the ratio is only a lower bound (said so in the output);
* the per-node Jacobian and Hessian compiled to C (``-O1``, the default when a compiler is there; compiled once
  before the rounds, its time printed) against CasADi's interpreter, exact Hessian, same guess (``--no-compiled``
  skips it);
* with ``--mesh-check``, the mesh check's solve (every interval halved) started from the first optimum:
  primal + dual with a small barrier parameter (the warm start ``solve_posture_shift`` uses) against
  primal only (cold, the baseline).

``--quick``: 6 intervals, at most 100 iterations.

    python benchmarks/bench_trajopt.py [--intervals 40] [--hessian exact limited-memory]
                                       [--endpoints least-effort|posture-optimisation] [--guess simulation]
                                       [--mesh-check] [--max-iter 1000] [--rounds 3] [--quick] [--json PATH]
"""

import _rounds

_rounds.pin_blas_env()

import argparse
import json
import time
from pathlib import Path

import numpy as np

from posturemap import trajopt as to
from posturemap.muscles.activation_map import seed002_muscles
from posturemap.model.standing import human_model
from posturemap.posture.solver import neutral_posture
from posturemap.simulation.simulator import SimulationResult

ROOT = Path(__file__).resolve().parents[1]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--intervals", type=int, default=None, help="collocation intervals (default 40; --quick: 6)")
    ap.add_argument("--hessian", nargs="+", default=["exact", "limited-memory"], choices=["exact", "limited-memory"])
    ap.add_argument("--endpoints", default="least-effort", choices=["least-effort", "posture-optimisation"])
    ap.add_argument("--guess", default="quasi-static", choices=["quasi-static", "simulation"],
                    help="initial guess: quasi-static holds, or the posture follower's simulation "
                         "(results/audu2014/simulations/posture_follower_forward.npz)")
    ap.add_argument("--max-iter", type=int, default=None, help="IPOPT iterations (default 1000; --quick: 100)")
    ap.add_argument("--mesh-check", action="store_true", help="also time the halved-mesh solve, cold and warm")
    ap.add_argument("--no-compiled", action="store_true",
                    help="skip the compiled-vs-interpreted comparison of the per-node functions")
    _rounds.add_arguments(ap)
    a = ap.parse_args(argv)
    intervals = a.intervals or (6 if a.quick else 40)
    max_iter = a.max_iter or (100 if a.quick else 1000)
    opts = {"max_iter": max_iter}
    report = _rounds.Report("bench_trajopt", a)
    t0 = time.perf_counter()
    model = human_model("audu2014")
    muscles = seed002_muscles(model)
    neutral = neutral_posture(model)
    print(f"model + muscles: {time.perf_counter() - t0:.1f} s")
    base = to.PostureShiftProblem(model, muscles, neutral.z, neutral.z, neutral.z, duration=6.0,
                                  n_intervals=intervals, label="forward 10 cm, 6 s")
    c0 = neutral.com[:2]
    t = time.perf_counter()
    z0 = to.shift_endpoint(base, c0, neutral.z, a.endpoints)
    z1 = to.shift_endpoint(base, c0 + np.array([0.10, 0.0]), neutral.z, a.endpoints)
    print(f"end postures ({a.endpoints}): {time.perf_counter() - t:.2f} s")
    problem = base.with_(z_start=z0, z_end=z1)
    t = time.perf_counter()
    if a.guess == "simulation":
        res = SimulationResult.load(ROOT / "results" / "audu2014" / "simulations" / "posture_follower_forward.npz")
        guess = to.guess_from_simulation(problem, res, t_offset=5.0)
    else:
        guess = to.quasi_static_guess(problem)
    print(f"initial guess ({guess['source']}): {time.perf_counter() - t:.2f} s")
    what = f"posture-shift NLP (forward 10 cm in 6 s, {intervals} intervals)"
    hessians = list(dict.fromkeys(a.hessian))
    res = _rounds.run_rounds(
        [_rounds.Contender(h, lambda h=h: to.solve_posture_shift(problem, guess, hessian=h, ipopt_options=opts))
         for h in hessians], a.rounds, blas_threads=a.blas_threads)
    rows, solutions = [], res.values
    for h in hessians:
        sol, tm = solutions[h], res.timings[h]
        rows.append({"hessian": h, "variables": sol.n_variables, "constraints": sol.n_constraints,
                     "iterations": sol.iterations, "build_s": round(sol.build_time_s, 2),
                     "solve_s": round(sol.solve_time_s, 2), "wall_min_s": round(tm.min, 2),
                     "wall_median_s": round(tm.median, 2), "status": sol.status, "converged": sol.converged,
                     "objective": round(sol.objective, 5), "mean_effort_N": round(sol.mean_effort_N, 4),
                     "max_violation": float(f"{sol.max_constraint_violation:.2e}"),
                     "within_60_s": bool(tm.min <= 60.0)})
        print(json.dumps(rows[-1]))
    print("target: one 6-s ramp solved in <= 60 s (build + solve, wall clock)")
    if len(hessians) == 2:
        lb = solutions["limited-memory"]
        ex = solutions["exact"]
        if not ex.converged:
            note = f"the exact-Hessian solve did not converge ({ex.status}): not comparable"
            report.add(_rounds.Comparison.missing(f"{what}: exact Hessian vs L-BFGS", "exact", "limited-memory",
                                                  note, a.rounds, a.blas_threads))
        else:
            note = ("both converged" if lb.converged else
                    f"L-BFGS stopped unconverged after {lb.iterations} iterations ({lb.status}): the ratio is a lower bound")
            report.add(res.compare("exact", "limited-memory", f"{what}: exact Hessian vs L-BFGS", note=note))
    if not a.no_compiled:
        t = time.perf_counter()
        to.node_physics(problem).compiled(problem.weights, compile=True)      # compiled once, before the rounds
        print(f"compiling the per-node constraints, Jacobian and Hessian (-O1, cached by hash): "
              f"{time.perf_counter() - t:.1f} s")
        before = {**opts, "mumps_pivot_order": 7}          # MUMPS's automatic ordering, the default until 0.3
        settings = {"compiled, METIS": (True, opts), "interpreted, METIS": (False, opts),
                    "interpreted, MUMPS auto (before)": (False, before)}
        comp = _rounds.run_rounds(
            [_rounds.Contender(name, lambda c=c, o=o: to.solve_posture_shift(problem, guess, ipopt_options=o,
                                                                             compile=c))
             for name, (c, o) in settings.items()], a.rounds, blas_threads=a.blas_threads)
        for label, sol in comp.values.items():
            tm = comp.timings[label]
            rows.append({"derivatives_and_ordering": label, "iterations": sol.iterations,
                         "wall_min_s": round(tm.min, 2), "wall_median_s": round(tm.median, 2),
                         "objective": round(sol.objective, 8), "converged": sol.converged})
            print(json.dumps(rows[-1]))
        v = comp.values
        report.add(comp.compare("compiled, METIS", "interpreted, METIS",
                                f"{what}: per-node functions compiled vs interpreted",
                                note=f"iterations {v['compiled, METIS'].iterations} / "
                                     f"{v['interpreted, METIS'].iterations}; objectives differ by "
                                     f"{abs(v['compiled, METIS'].objective - v['interpreted, METIS'].objective):.1e}"))
        report.add(comp.compare("compiled, METIS", "interpreted, MUMPS auto (before)",
                                f"{what}: this release's solver vs the interpreted, automatic-ordering one",
                                note=f"iterations {v['compiled, METIS'].iterations} / "
                                     f"{v['interpreted, MUMPS auto (before)'].iterations}"))
    if a.mesh_check:
        first = solutions.get("exact") or to.solve_posture_shift(problem, guess, ipopt_options=opts)
        fine = problem.halved()
        mesh = _rounds.run_rounds(
            [_rounds.Contender("warm (primal + dual)",
                               lambda: to.solve_posture_shift(fine, first, warm_start=True, ipopt_options=opts)),
             _rounds.Contender("cold (primal only)",
                               lambda: to.solve_posture_shift(fine, first, warm_start=False, ipopt_options=opts))],
            a.rounds, blas_threads=a.blas_threads)
        for label, sol in mesh.values.items():
            tm = mesh.timings[label]
            rows.append({"mesh_check": label, "intervals": fine.n_intervals, "iterations": sol.iterations,
                         "wall_min_s": round(tm.min, 2), "wall_median_s": round(tm.median, 2), "status": sol.status,
                         "objective": round(sol.objective, 5)})
            print(json.dumps(rows[-1]))
        w, c = mesh.values["warm (primal + dual)"], mesh.values["cold (primal only)"]
        report.add(mesh.compare("warm (primal + dual)", "cold (primal only)",
                                f"mesh-check solve ({fine.n_intervals} intervals) from the {intervals}-interval "
                                "optimum: warm vs cold start",
                                note=f"iterations warm {w.iterations}, cold {c.iterations}; converged "
                                     f"{w.converged}/{c.converged}"))
    report.timing("posture-shift solves", 0.0, rows=rows)
    report.finish()
    return rows


if __name__ == "__main__":
    main()
