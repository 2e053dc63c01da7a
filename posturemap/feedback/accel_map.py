"""The acceleration-stimulation map (seed 000, Methods D Step 2, Eq. 1-2, Figure 5 top).

For a target CoM acceleration (AP, ML) find the normalised stimulation changes
W in [0, 1]^N (0 = standing minimum, 1 = maximum) that minimise sum W_i^2 subject to

    ACC_AP = sum_i a_AP,i W_i ,   ACC_ML = sum_i a_ML,i W_i          (Eq. 1, 2)

with a_i the per-channel induced accelerations (:mod:`posturemap.induced`).
Seed 000 solved it with MATLAB's constrained minimiser (10,000 iterations,
constraint tolerance 10 mm/s^2, function tolerance 1 us^2) over a rectangular
grid of targets at 20 mm/s^2 spacing bounded by the summed per-direction maxima,
and called a target *feasible* when both constraints met the tolerance.

Here: OSQP (a convex QP: P = 2 I, constraints [a_AP; a_ML; I]) set up once and
re-solved with the right-hand sides updated in place, warm-started along a
serpentine path through the grid (each target is next to the previous one).
Solver tolerances eps_abs = eps_rel = 1e-5 (m/s^2 on the equalities, i.e.
0.01 mm/s^2, three orders below the seed's 10 mm/s^2; 1e-5 in W^2 matches the
seed's 1 us^2 function tolerance, (1 us / 250 us)^2 = 1.6e-5), with polishing.
Classification exactly as the seed's tolerance: a target whose exact equality
problem OSQP proves infeasible is re-solved with the equalities relaxed to
+- 10 mm/s^2 (the seed's accepted constraint violation); feasible if that
succeeds.  Everything else is infeasible.

The set of reachable accelerations {sum a_i W_i : W in [0,1]^N} is a zonotope
(a convex polygon, the Minkowski sum of the channel vectors); its exact area and
directional extents are given alongside the grid count for comparison.  The
same grid solved by SciPy's SLSQP (same warm starts) gives the benchmark ratio.
"""

from __future__ import annotations

import dataclasses
import math
import time

from scipy.optimize import linprog, minimize
import numpy as np
import osqp
import scipy.sparse as sp

from .induced import summed_maxima


SEED_STEP = 0.020          # m/s^2 (20 mm/s^2)
SEED_TOLERANCE = 0.010     # m/s^2 (10 mm/s^2 constraint tolerance)
SEED_RESULTS = {"area_mm2_s4": 6.08e5, "left": 738.0, "right": 379.0, "back": 532.0, "front": 130.0,
                "n_targets": 2584, "summed": {"back": 570.0, "front": 190.0, "left": 870.0, "right": 490.0}}
DIRECTIONS = {"front": (1.0, 0.0), "back": (-1.0, 0.0), "left": (0.0, 1.0), "right": (0.0, -1.0)}


@dataclasses.dataclass(frozen=True)
class AccelMapProblem:
    """Per-channel induced accelerations (m/s^2) of the channels under feedback control."""
    names: tuple
    a_ap: np.ndarray
    a_ml: np.ndarray

    def __post_init__(self):
        a_ap = np.asarray(self.a_ap, float)
        a_ml = np.asarray(self.a_ml, float)
        if a_ap.shape != (len(self.names),) or a_ml.shape != a_ap.shape or not len(self.names):
            raise ValueError(f"need one AP and one ML acceleration per channel ({len(self.names)}), "
                             f"got {a_ap.shape} and {a_ml.shape}")
        if not (np.all(np.isfinite(a_ap)) and np.all(np.isfinite(a_ml))):
            raise ValueError("induced accelerations must be finite")
        object.__setattr__(self, "names", tuple(self.names))
        object.__setattr__(self, "a_ap", a_ap)
        object.__setattr__(self, "a_ml", a_ml)

    @classmethod
    def from_induced(cls, induced, names=None) -> "AccelMapProblem":
        sub = induced.subset(names) if names is not None else induced
        return cls(sub.names, sub.ap, sub.ml)

    @property
    def A(self) -> np.ndarray:
        return np.vstack([self.a_ap, self.a_ml])

    @property
    def n(self) -> int:
        return len(self.names)

    def summed_maxima(self) -> dict:
        return summed_maxima(self.a_ap, self.a_ml)


def target_grid(problem: AccelMapProblem, step: float = SEED_STEP):
    """Grid axes (AP values, ML values), multiples of ``step`` within the summed maxima (zero included)."""
    m = problem.summed_maxima()
    eps = 1e-9
    ap = step * np.arange(-math.floor(m["back"] / step + eps), math.floor(m["front"] / step + eps) + 1)
    ml = step * np.arange(-math.floor(m["right"] / step + eps), math.floor(m["left"] / step + eps) + 1)
    return ap, ml


def serpentine(ap_axis, ml_axis) -> np.ndarray:
    """Targets (K x 2, AP then ML) ordered so that consecutive targets are grid neighbours."""
    rows = []
    for i, ap in enumerate(ap_axis):
        mls = ml_axis if i % 2 == 0 else ml_axis[::-1]
        rows.extend((ap, ml) for ml in mls)
    return np.array(rows)


@dataclasses.dataclass
class MapGrid:
    """Solutions of the map QP over the target grid."""
    problem: AccelMapProblem
    ap_axis: np.ndarray
    ml_axis: np.ndarray
    targets: np.ndarray        # (K, 2) m/s^2, serpentine order
    W: np.ndarray              # (K, N), NaN where infeasible
    feasible: np.ndarray       # (K,) bool
    residual: np.ndarray       # (K,) max |A W - target|, m/s^2 (NaN where infeasible)
    relaxed: np.ndarray        # (K,) bool: feasible only within the seed's tolerance
    solver: str
    time: float
    step: float = SEED_STEP
    tolerance: float = SEED_TOLERANCE
    # (K,) bool: within the tolerance of the reachable set (exact geometry) but the QP solver found no W there;
    # left out of the feasible targets and counted in map_summary (None: not recorded)
    solver_failures: np.ndarray | None = None

    @property
    def n_solver_failures(self) -> int:
        return 0 if self.solver_failures is None else int(self.solver_failures.sum())

    @property
    def n_feasible(self) -> int:
        return int(self.feasible.sum())

    @property
    def area_mm2_s4(self) -> float:
        """Feasible area as the seed counts it: feasible targets x (grid spacing)^2, (mm/s^2)^2."""
        return self.n_feasible * (1e3 * self.step) ** 2

    def directional_maxima(self) -> dict:
        """Largest feasible grid target along each half-axis from zero (m/s^2)."""
        out = {}
        for name, (dx, dy) in DIRECTIONS.items():
            on_axis = np.isclose(self.targets[:, 1 if dx != 0 else 0], 0.0, atol=1e-12) & self.feasible
            proj = self.targets @ np.array([dx, dy])
            sel = on_axis & (proj >= -1e-12)
            out[name] = float(proj[sel].max()) if sel.any() else 0.0
        return out

    def feasible_data(self):
        """(inputs (M, 2) AP/ML m/s^2, outputs (M, N) W) of the feasible targets: the ANN's data set."""
        return self.targets[self.feasible].copy(), self.W[self.feasible].copy()


class _OSQPRunner:
    """One OSQP problem re-solved with new equality bounds.

    Uses OSQP 1.x's public ``update``/``warm_start``/``solve``; when the compiled
    solver object is reachable (``OSQP._solver``, OSQP >= 1.0) the same calls are
    made on it directly, which skips ~40 us of Python bookkeeping per solve
    (results namespace, derivative cache) and gives identical iterates.
    """

    def __init__(self, problem: AccelMapProblem, eps: float, polish: bool, max_iter: int, eps_inf: float = 1e-6):
        n = problem.n
        P = sp.csc_matrix(2.0 * sp.eye(n))
        A = sp.csc_matrix(np.vstack([problem.A, np.eye(n)]))
        self.lo = np.r_[0.0, 0.0, np.zeros(n)]
        self.hi = np.r_[0.0, 0.0, np.ones(n)]
        self.osqp = osqp.OSQP()
        self.osqp.setup(P, np.zeros(n), A, self.lo, self.hi, verbose=False, eps_abs=eps, eps_rel=eps,
                        eps_prim_inf=eps_inf, eps_dual_inf=eps_inf, polishing=polish, warm_starting=True,
                        max_iter=max_iter)
        raw = getattr(self.osqp, "_solver", None)
        self._raw = raw if raw is not None and hasattr(raw, "update_data_vec") and hasattr(raw, "solution") else None

    def solve(self, lo2, hi2, warm=None):
        """Solve with equality-row bounds (lo2, hi2); returns (ok, x, y)."""
        self.lo[:2] = lo2
        self.hi[:2] = hi2
        if self._raw is not None:
            self._raw.update_data_vec(q=None, l=self.lo, u=self.hi)
            if warm is not None:
                self._raw.warm_start(warm[0], warm[1])
            self._raw.solve()
            status = self._raw.info.status_val
            ok = status in (osqp.SolverStatus.OSQP_SOLVED, osqp.SolverStatus.OSQP_SOLVED_INACCURATE)
            sol = self._raw.solution
            return ok, (np.array(sol.x) if ok else None), (np.array(sol.y) if ok else None)
        self.osqp.update(l=self.lo, u=self.hi)
        if warm is not None:
            self.osqp.warm_start(x=warm[0], y=warm[1])
        r = self.osqp.solve(raise_error=False)
        ok = r.info.status in ("solved", "solved inaccurate")
        return ok, (r.x if ok else None), (r.y if ok else None)


def solve_grid(problem: AccelMapProblem, step: float = SEED_STEP, tolerance: float = SEED_TOLERANCE,
               eps: float = 1e-5, polish: bool = True, max_iter: int = 10000, targets=None) -> MapGrid:
    """Solve the map QP at every grid target with OSQP (warm-started along the grid).

    Which targets are feasible is decided by geometry, not by the solver: a target is feasible when it lies
    within ``tolerance`` (max-norm, m/s^2) of the reachable set, i.e. inside the zonotope widened by the
    tolerance's square (:func:`within_tolerance`).  Left to OSQP (its infeasibility detection and a violation
    test at the tolerance, both at the solver's accuracy, along a warm-started chain), targets at the
    tolerance's edge were classified by solver noise: inputs differing by 1e-13 (another CPU's BLAS kernels)
    flipped 17 of 125,490 targets and with them the network trained on the feasible set.  OSQP gives the
    stimulation W at the feasible targets; one where it finds none is counted (``solver_failures``), not
    silently kept or dropped."""
    ap_axis, ml_axis = target_grid(problem, step)
    T = serpentine(ap_axis, ml_axis) if targets is None else np.asarray(targets, float).reshape(-1, 2)
    n, K = problem.n, len(T)
    A = problem.A
    W = np.full((K, n), np.nan)
    feas = np.zeros(K, bool)
    relaxed = np.zeros(K, bool)
    failures = np.zeros(K, bool)
    res = np.full(K, np.nan)
    reachable = within_tolerance(problem, T, tolerance)
    t0 = time.perf_counter()
    runner = _OSQPRunner(problem, eps, polish, max_iter)
    last = None
    def relaxed_solve(solver, t, warm, box):
        ok, x, y = solver.solve(t - box, t + box, warm)
        if not ok:
            return False, None, None, np.nan
        x = np.clip(x, 0.0, 1.0)
        viol = float(np.max(np.abs(A @ x - t)))
        return viol <= tolerance * (1 + 1e-3), x, y, viol

    for k, t in enumerate(T):
        if not reachable[k]:
            continue
        ok, x, y = runner.solve(t, t, last)
        if ok:
            x = np.clip(x, 0.0, 1.0)
            viol = float(np.max(np.abs(A @ x - t)))
            ok = viol <= tolerance
        if not ok:   # the seed's tolerance: accept a constraint violation of up to 10 mm/s^2
            ok, x, y, viol = relaxed_solve(runner, t, last, tolerance)
            if not ok:
                # the chain's solver carries state from target to target (the last iterate, its adapted step
                # size rho) and can stall, or stop inaccurate, at a degenerate target: once more on a fresh
                # solver with more iterations (geometry says this target is feasible), its box a little wider
                # than the tolerance -- a target at exactly the tolerance's distance leaves a box of exactly
                # the tolerance a single feasible point, which OSQP may call infeasible
                ok, x, y, viol = relaxed_solve(_OSQPRunner(problem, eps, polish, 10 * max_iter), t, None,
                                               tolerance * (1 + 5e-4))
            relaxed[k] = ok
        if ok:
            W[k], feas[k], res[k] = x, True, viol
            last = (x, y)
        else:
            failures[k] = True
    return MapGrid(problem, ap_axis, ml_axis, T, W, feas, res, relaxed, "osqp", time.perf_counter() - t0,
                   step, tolerance, failures)


def solve_grid_in_pieces(problem: AccelMapProblem, pieces: int, executor=None, step: float = SEED_STEP,
                         tolerance: float = SEED_TOLERANCE, **kw) -> MapGrid:
    """:func:`solve_grid` with the serpentine cut into ``pieces`` contiguous runs, each warm-started along itself
    from a cold start (on ``executor``'s workers when given), then joined in the serpentine's order.  The pieces
    are fixed by ``pieces``, not by the workers, so the result does not depend on how many cores solve it; it
    differs from the one-piece sweep only by the warm starts at the pieces' joins (OSQP's tolerance)."""
    if pieces < 1:
        raise ValueError(f"pieces must be >= 1, got {pieces}")
    ap_axis, ml_axis = target_grid(problem, step)
    T = serpentine(ap_axis, ml_axis)
    parts = [p for p in np.array_split(T, pieces) if len(p)]
    t0 = time.perf_counter()
    if executor is None:
        grids = [solve_grid(problem, step, tolerance, targets=p, **kw) for p in parts]
    else:
        futures = [executor.submit(solve_grid, problem, step, tolerance, targets=p, **kw) for p in parts]
        grids = [f.result() for f in futures]
    return MapGrid(problem, ap_axis, ml_axis, T, np.vstack([g.W for g in grids]),
                   np.concatenate([g.feasible for g in grids]), np.concatenate([g.residual for g in grids]),
                   np.concatenate([g.relaxed for g in grids]), "osqp", time.perf_counter() - t0, step, tolerance,
                   np.concatenate([g.solver_failures for g in grids]))


def solve_grid_slsqp(problem: AccelMapProblem, step: float = SEED_STEP, tolerance: float = SEED_TOLERANCE,
                     targets=None, ftol: float = 1e-10, maxiter: int = 200) -> MapGrid:
    """The same grid with SciPy's SLSQP (for the benchmark), warm-started from the previous feasible solution."""
    ap_axis, ml_axis = target_grid(problem, step)
    T = serpentine(ap_axis, ml_axis) if targets is None else np.asarray(targets, float).reshape(-1, 2)
    n, K = problem.n, len(T)
    A = problem.A
    W = np.full((K, n), np.nan)
    feas = np.zeros(K, bool)
    res = np.full(K, np.nan)
    bounds = [(0.0, 1.0)] * n
    x0 = np.zeros(n)
    t0 = time.perf_counter()
    relaxed = np.zeros(K, bool)
    opts = {"ftol": ftol, "maxiter": maxiter}
    for k, t in enumerate(T):
        cons = {"type": "eq", "fun": lambda w, t=t: A @ w - t, "jac": lambda w: A}
        r = minimize(lambda w: w @ w, x0, jac=lambda w: 2 * w, bounds=bounds, constraints=[cons], method="SLSQP",
                     options=opts)
        x = np.clip(r.x, 0.0, 1.0)
        viol = float(np.max(np.abs(A @ x - t)))
        ok = bool(r.success) and viol <= tolerance
        if not ok:      # same second stage as the OSQP path: constraints relaxed to the seed's tolerance
            band = {"type": "ineq", "fun": lambda w, t=t: np.r_[A @ w - t + tolerance, t + tolerance - A @ w],
                    "jac": lambda w: np.vstack([A, -A])}
            r = minimize(lambda w: w @ w, x0, jac=lambda w: 2 * w, bounds=bounds, constraints=[band],
                         method="SLSQP", options=opts)
            x = np.clip(r.x, 0.0, 1.0)
            viol = float(np.max(np.abs(A @ x - t)))
            ok = bool(r.success) and viol <= tolerance * (1 + 1e-3)
            relaxed[k] = ok
        if ok:
            W[k], feas[k], res[k] = x, True, viol
            x0 = x
    return MapGrid(problem, ap_axis, ml_axis, T, W, feas, res, relaxed, "slsqp",
                   time.perf_counter() - t0, step, tolerance)


# --- exact geometry of the reachable set ----------------------------------------------------------
def zonotope_polygon(problem: AccelMapProblem) -> np.ndarray:
    """Vertices (counter-clockwise, (M, 2) AP/ML m/s^2) of {A W : W in [0, 1]^N}."""
    g = problem.A.T.copy()                      # generators (N, 2)
    g = g[np.linalg.norm(g, axis=1) > 1e-15]
    # orient every generator into the upper half-plane; start from the sum of the flipped ones
    flip = (g[:, 1] < 0) | ((g[:, 1] == 0) & (g[:, 0] < 0))
    start = g[flip].sum(axis=0)
    g[flip] *= -1
    g = g[np.argsort(np.arctan2(g[:, 1], g[:, 0]))]
    pts = [start]
    for v in np.vstack([g, -g]):
        pts.append(pts[-1] + v)
    # the lowest point of the walk is the sum of negatives; rotate so the polygon is CCW from it
    return np.array(pts[:-1])


def within_tolerance(problem: AccelMapProblem, targets, tolerance: float) -> np.ndarray:
    """(K,) bool: is each target (K x 2, m/s^2) within ``tolerance`` (max-norm, m/s^2) of {A W : W in [0, 1]^N}?

    That set widened by the square [-tol, tol]^2 is again a zonotope -- the channels' generators plus
    (2 tol, 0) and (0, 2 tol), shifted by (-tol, -tol) -- so the test is exact: inside every edge's half-plane
    of its convex polygon (:func:`zonotope_polygon`), to a rounding allowance of 1e-12 of the set's size."""
    T = np.asarray(targets, float).reshape(-1, 2)
    tol = float(tolerance)
    A = np.hstack([problem.A, [[2.0 * tol, 0.0], [0.0, 2.0 * tol]]]) if tol > 0 else problem.A
    widened = AccelMapProblem(tuple(problem.names) + (("_tolerance_ap", "_tolerance_ml") if tol > 0 else ()),
                              A[0], A[1])
    poly = zonotope_polygon(widened) - tol
    edges = np.roll(poly, -1, axis=0) - poly
    keep = np.linalg.norm(edges, axis=1) > 0
    poly, edges = poly[keep], edges[keep]
    scale = max(float(np.abs(poly).max()), 1e-300)
    # cross product of each edge with (target - edge start): >= 0 on the left of a counter-clockwise edge
    cross = (edges[None, :, 0] * (T[:, None, 1] - poly[None, :, 1])
             - edges[None, :, 1] * (T[:, None, 0] - poly[None, :, 0]))
    return np.all(cross >= -1e-12 * scale * np.linalg.norm(edges, axis=1)[None, :], axis=1)


def polygon_area(poly) -> float:
    p = np.asarray(poly, float)
    x, y = p[:, 0], p[:, 1]
    return float(0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def zonotope_area(problem: AccelMapProblem) -> float:
    """Exact area of the reachable set, (m/s^2)^2: sum over channel pairs of |det(a_i, a_j)|."""
    A = problem.A
    det = np.abs(np.outer(A[0], A[1]) - np.outer(A[1], A[0]))
    return float(np.triu(det, 1).sum())


def directional_maximum(problem: AccelMapProblem, direction) -> float:
    """Exact largest acceleration along a half-axis from zero (the other component held at 0), m/s^2 (LP)."""
    d = np.asarray(DIRECTIONS[direction] if isinstance(direction, str) else direction, float)
    d = d / np.linalg.norm(d)
    perp = np.array([-d[1], d[0]])
    r = linprog(-(d @ problem.A), A_eq=(perp @ problem.A)[None, :], b_eq=[0.0], bounds=[(0, 1)] * problem.n,
                method="highs")
    if not r.success:
        raise RuntimeError(f"directional maximum LP failed: {r.message}")
    return float(-r.fun)


def point_in_reachable_set(problem: AccelMapProblem, target, tolerance: float = 0.0) -> bool:
    """Is ``target`` within ``tolerance`` (max-norm, m/s^2) of the reachable set?  (LP check, independent of OSQP)."""
    t = np.asarray(target, float)
    n = problem.n
    # variables W (n), slack s >= 0: |A W - t| <= s, minimise s
    c = np.r_[np.zeros(n), 1.0]
    A = problem.A
    A_ub = np.block([[A, -np.ones((2, 1))], [-A, -np.ones((2, 1))]])
    b_ub = np.r_[t, -t]
    r = linprog(c, A_ub=A_ub, b_ub=b_ub, bounds=[(0, 1)] * n + [(0, None)], method="highs")
    return bool(r.success and r.fun <= tolerance + 1e-12)


def map_summary(grid: MapGrid) -> dict:
    """Numbers beside the seed's (mm/s^2 and (mm/s^2)^2)."""
    p = grid.problem
    exact = {k: 1e3 * directional_maximum(p, k) for k in DIRECTIONS}
    return {
        "channels": list(p.names), "n_targets": int(len(grid.targets)), "n_feasible": grid.n_feasible,
        "n_relaxed": int(grid.relaxed.sum()), "n_solver_failures": grid.n_solver_failures,
        "feasibility": "exact geometry (within the tolerance of the reachable zonotope); W by the solver",
        "solver": grid.solver, "time_s": grid.time,
        "area_mm2_s4_grid": grid.area_mm2_s4, "area_mm2_s4_exact": 1e6 * zonotope_area(p),
        "directional_maxima_mm_s2_grid": {k: 1e3 * v for k, v in grid.directional_maxima().items()},
        "directional_maxima_mm_s2_exact": exact,
        "summed_maxima_mm_s2": {k: 1e3 * v for k, v in p.summed_maxima().items()},
        "max_residual_mm_s2": float(1e3 * np.nanmax(grid.residual)) if grid.n_feasible else None,
        "seed": SEED_RESULTS,
    }


def problem_from_induced_json(induced: dict, source: str = "trials") -> AccelMapProblem:
    """The map problem of the retained channels, from the trial means (the seed's a_COM) or the EoM values."""
    rows = {r["channel"]: r for r in induced["channels"]}
    names = induced.get("map_channels", induced["retained"])
    if source == "trials":
        ap = [1e-3 * rows[n]["trials_mm_s2"]["ap_mean"] for n in names]
        ml = [1e-3 * rows[n]["trials_mm_s2"]["ml_mean"] for n in names]
    elif source == "instantaneous":
        ap = [1e-3 * rows[n]["instantaneous_mm_s2"]["ap"] for n in names]
        ml = [1e-3 * rows[n]["instantaneous_mm_s2"]["ml"] for n in names]
    else:
        raise ValueError(f"source must be 'trials' or 'instantaneous', got {source!r}")
    return AccelMapProblem(tuple(names), ap, ml)


def map_maxima_from_polygon(polygon) -> dict:
    """Largest reachable acceleration along each half-axis of a convex polygon containing 0 (m/s^2)."""
    P = np.asarray(polygon, float)
    out = {}
    for name, d in (("front", (1, 0)), ("back", (-1, 0)), ("left", (0, 1)), ("right", (0, -1))):
        d = np.asarray(d, float)
        best = 0.0
        for a, b in zip(P, np.roll(P, -1, axis=0)):
            # intersection of the ray s d (s >= 0) with segment a + u (b - a), u in [0, 1]
            M = np.column_stack([d, a - b])
            if abs(np.linalg.det(M)) < 1e-15:
                continue
            s, u = np.linalg.solve(M, a)
            if s >= 0 and -1e-12 <= u <= 1 + 1e-12:
                best = max(best, s)
        out[name] = float(best)
    return out
