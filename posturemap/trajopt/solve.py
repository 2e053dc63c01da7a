"""Solving a posture shift with IPOPT, cold or warm-started from another mesh's optimum.

:func:`solve_posture_shift` builds (or reuses) the problem family's NLP, sets its parameters and
bounds, solves it with deterministic BLAS and returns a :class:`PostureShiftSolution` carrying
IPOPT's multipliers; :func:`map_multipliers` maps them onto a new mesh for a warm start.
"""

from __future__ import annotations

import time

import numpy as np

from ..infra.blas import limit_blas_threads
from .guesses import guess_from_solution, quasi_static_guess
from ..posture.solver import IPOPT_SUCCESS
from .problem import PostureShiftProblem, TrajOptError
from .solution import PostureShiftSolution, _make_solution
from .transcription import _nlp_for, _quadrature


# mumps_pivot_order 5 = METIS nested dissection (default 7 = MUMPS's automatic choice).  Measured on the six
# 40-interval ramps out of seed 002's protocol (issue 16): 1095 IPOPT iterations in all against 1819, the
# KKT solves 3.4x faster per iteration, and the left and left-diagonal ramps reached lower optima (0.14136
# against 0.14401, 0.06445 against 0.06919): the pivoting changes the iterates' rounding, hence the path.
IPOPT_DEFAULTS = {
    "print_level": 0, "sb": "yes", "linear_solver": "mumps", "mumps_pivot_order": 5, "mu_strategy": "adaptive",
    "tol": 1e-4, "constr_viol_tol": 1e-6, "acceptable_tol": 1e-3, "acceptable_constr_viol_tol": 1e-6,
    "acceptable_iter": 10, "max_iter": 1000, "nlp_scaling_method": "gradient-based",
}


WARM_START_OPTIONS = {"warm_start_init_point": "yes", "mu_init": 1e-6, "warm_start_bound_push": 1e-9,
                      "warm_start_bound_frac": 1e-9, "warm_start_slack_bound_push": 1e-9,
                      "warm_start_slack_bound_frac": 1e-9, "warm_start_mult_bound_push": 1e-9}


def solve_posture_shift(problem: PostureShiftProblem, initial_guess=None, *, hessian: str = "exact",
                        ipopt_options: dict | None = None, expand: bool = False,
                        warm_start: bool = True, compile: bool | None = None) -> PostureShiftSolution:
    """Solve the shift's NLP (IPOPT, MUMPS).  ``initial_guess``: a dict from :func:`quasi_static_guess`,
    :func:`guess_from_simulation` or :func:`guess_from_solution`, a :class:`PostureShiftSolution`, or None
    (quasi-static guess).  A solution carrying IPOPT's multipliers (any solve of this module) starts a
    warm start when ``warm_start``: primal and dual variables mapped onto the problem's mesh
    (:func:`map_multipliers`) and a small initial barrier parameter, so a solve on a refined mesh
    continues from the coarse optimum instead of re-entering the barrier path.  A solve that does not
    converge returns its last iterate with ``converged=False`` and IPOPT's status; it does not raise.
    ``compile``: the per-node derivatives as C (:meth:`~posturemap.trajopt.physics._NodePhysics.compiled`;
    None when a compiler is there, same iterates either way)."""
    if not isinstance(problem, PostureShiftProblem):
        raise TrajOptError(f"problem must be a PostureShiftProblem, got {type(problem).__name__}")
    opts = {**IPOPT_DEFAULTS, **(ipopt_options or {})}
    duals = None
    if warm_start and isinstance(initial_guess, PostureShiftSolution) and initial_guess.multipliers is not None:
        opts = {**IPOPT_DEFAULTS, **WARM_START_OPTIONS, **(ipopt_options or {})}
    nlp = _nlp_for(problem, hessian, opts, expand, compile)
    if initial_guess is None:
        initial_guess = quasi_static_guess(problem)
    elif isinstance(initial_guess, PostureShiftSolution):
        if opts.get("warm_start_init_point") == "yes" and initial_guess.multipliers is not None:
            duals = map_multipliers(initial_guess, problem, nlp)
        initial_guess = guess_from_solution(problem, initial_guess)
    try:
        X0, U0, W0 = (np.asarray(initial_guess[k], dtype=float) for k in ("X", "U", "W"))
    except (KeyError, TypeError) as exc:
        raise TrajOptError(f"initial_guess must be a dict with X, U, W arrays or a PostureShiftSolution: {exc!r}") from None
    for name, arr, shape in (("X", X0, nlp.shapes[0]), ("U", U0, nlp.shapes[1]), ("W", W0, nlp.shapes[2])):
        if arr.shape != shape:
            raise TrajOptError(f"initial guess {name} has shape {arr.shape}, the problem needs {shape}")
        if not np.all(np.isfinite(arr)):
            raise TrajOptError(f"initial guess {name} contains NaN or inf")
    p = nlp.parameters(problem)
    lbx, ubx = nlp.bounds(problem)
    x0 = np.clip(nlp.pack(X0, U0, W0), lbx, ubx)
    t0 = time.perf_counter()
    kw = {} if duals is None else {"lam_g0": duals[0], "lam_x0": duals[1]}
    with limit_blas_threads(1):     # deterministic KKT solves, and faster on small systems (posturemap.infra.blas)
        sol = nlp.solver(x0=x0, p=p, lbx=lbx, ubx=ubx, lbg=nlp.lbg, ubg=nlp.ubg, **kw)
    solve_time = time.perf_counter() - t0
    stats = nlp.solver.stats()
    x = np.array(sol["x"]).ravel()
    g = np.array(nlp.g_fun(x, p)).ravel()
    viol = float(max(np.max(np.maximum(nlp.lbg - g, 0.0), initial=0.0), np.max(np.maximum(g - nlp.ubg, 0.0),
                                                                                 initial=0.0)))
    viol = max(viol, float(np.max(np.maximum(lbx - x, 0.0))), float(np.max(np.maximum(x - ubx, 0.0))))
    status = str(stats.get("return_status", "unknown"))
    success = status in IPOPT_SUCCESS
    out = _make_solution(problem, nlp, x, status, success, viol, int(stats.get("iter_count", -1)), solve_time,
                         float(sol["f"]), hessian)
    lam_g = np.array(sol["lam_g"]).ravel()
    out.multipliers = {"g": {name: lam_g[a:b] for name, (a, b) in nlp.g_blocks.items()},
                       "x": np.array(sol["lam_x"]).reshape((nlp.ny, nlp.N + 1), order="F")}
    return out


_NODE_BLOCKS = ("dynamics_and_welds",)          # one column per node
_INNER_BLOCKS = ("com_band_low", "com_band_high")   # one column per interior node


def map_multipliers(source: PostureShiftSolution, problem: PostureShiftProblem, nlp=None):
    """IPOPT multipliers (lam_g, lam_x) of ``source`` mapped onto ``problem``'s mesh (same horizon).

    The multipliers of node-wise terms (path constraints, CoM band, variable bounds) are quadrature weight
    x a continuous density: the density is interpolated in time and multiplied by the new weights; the
    defects' multipliers are the costate (no weight): piecewise constant over the source's intervals,
    read at the new intervals' midpoints; the boundary constraints' are copied."""
    nlp = nlp or _nlp_for(problem, source.hessian, IPOPT_DEFAULTS)
    m = source.multipliers
    if m is None:
        raise TrajOptError("the source solution carries no multipliers")
    ts, tt = np.asarray(source.t, dtype=float), problem.times
    if abs(ts[-1] - tt[-1]) > 1e-9:
        raise TrajOptError("the source solution has another horizon")
    if set(m["g"]) != set(nlp.g_blocks):
        raise TrajOptError(f"the source's constraints {sorted(m['g'])} are not the problem's {sorted(nlp.g_blocks)} "
                           "(another CoM tracking or rest condition): solve with warm_start=False")
    qs, qt = _quadrature(ts), _quadrature(tt)

    def density_map(arr, s_cols, t_cols):
        arr = np.asarray(arr, dtype=float)
        dens = arr / qs[s_cols][None, :]
        return np.stack([np.interp(tt[t_cols], ts[s_cols], d) for d in dens]) * qt[t_cols][None, :]

    N = problem.n_intervals
    lam_g = np.zeros(nlp.n_constraints)
    for name, (a, b) in nlp.g_blocks.items():
        src = np.asarray(m["g"][name], dtype=float)
        if name == "defects":
            src = src.reshape(-1, ts.size - 1, order="F")
            mid = 0.5 * (tt[1:] + tt[:-1])
            k = np.clip(np.searchsorted(ts, mid) - 1, 0, ts.size - 2)
            val = src[:, k]
        elif name in _NODE_BLOCKS:
            val = density_map(src.reshape(-1, ts.size, order="F"), slice(None), slice(None))
        elif name in _INNER_BLOCKS:
            val = density_map(src.reshape(2, ts.size - 2, order="F"), slice(1, -1), slice(1, N))
        else:
            val = src
        lam_g[a:b] = np.asarray(val).ravel(order="F")
    lam_x = density_map(m["x"], slice(None), slice(None))
    # the fixed start state's multipliers carry the start's reaction, not a density
    lam_x[:, 0] = np.asarray(m["x"])[:, 0]
    return lam_g, lam_x.ravel(order="F")
