"""The acceleration-stimulation map QP (seed 000 Step 2, Eq. 1-2)."""

import numpy as np
import pytest
from scipy.optimize import minimize

from posturemap.feedback.accel_map import (AccelMapProblem, directional_maximum, map_summary, point_in_reachable_set,
                                  polygon_area, serpentine, solve_grid, solve_grid_slsqp, target_grid,
                                  zonotope_area, zonotope_polygon)
from posturemap.feedback.induced import SEED_RETAINED, induced_accelerations
from posturemap.feedback.setup import standing_setup


def seed_like_problem(rng=None):
    """12 channels whose summed maxima are the seed's (B 570, F 190, L 870, R 490 mm/s^2)."""
    rng = rng or np.random.default_rng(0)
    n = 12
    ang = np.linspace(0, 2 * np.pi, n, endpoint=False) + 0.1
    mag = rng.uniform(0.05, 0.25, n)
    ap, ml = mag * np.cos(ang), mag * np.sin(ang)
    ap = np.where(ap > 0, ap * 0.190 / ap[ap > 0].sum(), ap * 0.570 / -ap[ap < 0].sum())
    ml = np.where(ml > 0, ml * 0.870 / ml[ml > 0].sum(), ml * 0.490 / -ml[ml < 0].sum())
    return AccelMapProblem(tuple(f"c{i}" for i in range(n)), ap, ml)


def exact_solution(p, t):
    """Independent oracle from the KKT conditions: W = clip(A^T mu / 2, 0, 1), mu maximising the dual."""
    A = p.A

    def negdual(mu):
        c = A.T @ mu
        w = np.clip(c / 2, 0, 1)
        return -(np.sum(w * w - c * w) + mu @ t), -(t - A @ w)
    r = minimize(negdual, np.zeros(2), jac=True, method="BFGS", options={"gtol": 1e-13, "maxiter": 2000})
    w = np.clip(A.T @ r.x / 2, 0, 1)
    return w, float(np.max(np.abs(A @ w - t)))


@pytest.fixture(scope="module")
def seedlike():
    p = seed_like_problem()
    return p, solve_grid(p)


def test_grid_has_the_seed_size_for_the_seed_maxima(seedlike):
    p, g = seedlike
    ap, ml = target_grid(p)
    assert len(ap) * len(ml) == 2584 == len(g.targets)       # the seed's 2584 targets
    assert np.allclose(ap / 0.02, np.round(ap / 0.02)) and 0.0 in np.round(ap, 12) and 0.0 in np.round(ml, 12)
    assert ap.min() >= -0.570 - 1e-12 and ap.max() <= 0.190 + 1e-12
    # serpentine: consecutive targets are grid neighbours
    steps = np.abs(np.diff(serpentine(ap, ml), axis=0)).max(axis=1)
    assert np.allclose(steps, 0.02)


def test_osqp_solutions_are_the_exact_minimisers(seedlike):
    p, g = seedlike
    rng = np.random.default_rng(3)
    idx = rng.choice(np.nonzero(g.feasible & ~g.relaxed)[0], 60, replace=False)
    for i in idx:
        w, viol = exact_solution(p, g.targets[i])
        assert viol < 1e-8
        assert np.max(np.abs(g.W[i] - w)) < 1e-6
        assert g.residual[i] < 1e-5                       # far below the seed's 10 mm/s^2
    assert np.all((g.W[g.feasible] >= 0) & (g.W[g.feasible] <= 1))


def test_feasibility_matches_the_geometry(seedlike):
    """Feasible <=> the target is within the seed's 10 mm/s^2 of the reachable set (independent LP)."""
    p, g = seedlike
    rng = np.random.default_rng(4)
    for i in rng.choice(len(g.targets), 150, replace=False):
        assert g.feasible[i] == point_in_reachable_set(p, g.targets[i], tolerance=g.tolerance), g.targets[i]
    assert 0 < g.n_feasible < len(g.targets)
    assert g.feasible[np.argmin(np.abs(g.targets).sum(axis=1))]        # zero acceleration is feasible


def test_area_and_directional_maxima(seedlike):
    p, g = seedlike
    poly = zonotope_polygon(p)
    assert polygon_area(poly) == pytest.approx(zonotope_area(p), rel=1e-12)
    # the grid count approximates the exact area (cells of 20 x 20 mm/s^2, tolerance band adds a rim)
    assert g.area_mm2_s4 == pytest.approx(1e6 * zonotope_area(p), rel=0.1)
    grid_max = g.directional_maxima()
    unit = {"front": (1, 0), "back": (-1, 0), "left": (0, 1), "right": (0, -1)}
    for d in ("front", "back", "left", "right"):
        exact = directional_maximum(p, d)
        u = np.array(unit[d], float)
        # the largest feasible axis target is within the tolerance of the reachable set, the next one is not
        assert point_in_reachable_set(p, grid_max[d] * u, g.tolerance)
        assert not point_in_reachable_set(p, (grid_max[d] + g.step) * u, g.tolerance)
        assert grid_max[d] >= exact - g.step - 1e-9
        assert exact <= p.summed_maxima()[d] + 1e-12
    s = map_summary(g)
    assert s["n_targets"] == 2584 and s["seed"]["area_mm2_s4"] == 6.08e5


def test_polygon_is_convex_and_contains_the_reachable_points(seedlike):
    p, _ = seedlike
    poly = zonotope_polygon(p)
    edges = np.roll(poly, -1, axis=0) - poly
    cross = edges[:, 0] * np.roll(edges, -1, axis=0)[:, 1] - edges[:, 1] * np.roll(edges, -1, axis=0)[:, 0]
    assert np.all(cross >= -1e-12)                        # counter-clockwise, convex
    W = np.random.default_rng(5).uniform(0, 1, (500, p.n))
    pts = W @ p.A.T
    normals = np.stack([edges[:, 1], -edges[:, 0]], axis=1)
    assert np.all(pts @ normals.T <= np.einsum("ij,ij->i", normals, poly) + 1e-12)


def test_slsqp_agrees_on_a_subset(seedlike):
    p, g = seedlike
    sub = g.targets[:120]
    s = solve_grid_slsqp(p, targets=sub)
    exact = ~g.relaxed[:120]
    # the same classification wherever the equality problem itself is feasible or clearly infeasible
    assert np.array_equal(s.feasible[exact], g.feasible[:120][exact])
    both = s.feasible & g.feasible[:120] & exact & ~s.relaxed
    assert both.sum() > 30
    assert np.nanmax(np.abs(s.W[both] - g.W[:120][both])) < 1e-4


def test_on_our_model():
    s = standing_setup("nataraj2012")
    ind = induced_accelerations(s.model, s.muscles, s.table, s.z, channels=list(SEED_RETAINED))
    p = AccelMapProblem.from_induced(ind)
    g = solve_grid(p, step=0.1)          # coarse grid: the test stays fast
    assert g.n_feasible > 10
    X, Y = g.feasible_data()
    assert np.allclose(Y @ p.A.T, X, atol=g.tolerance + 1e-9)


def test_bad_problems_are_refused():
    with pytest.raises(ValueError):
        AccelMapProblem(("a", "b"), [0.1], [0.1, 0.2])
    with pytest.raises(ValueError):
        AccelMapProblem(("a",), [np.nan], [0.1])


def test_the_grid_in_pieces_is_the_serpentine_sweep_up_to_its_joins():
    """Pieces of the serpentine solved apart (inline and on an executor) give the one-piece sweep's targets and
    feasibility, and the same solutions but within OSQP's tolerance where a piece starts cold."""
    import concurrent.futures
    from posturemap.feedback.accel_map import solve_grid_in_pieces
    problem = AccelMapProblem(("a", "b", "c", "d"), [0.3, -0.2, 0.1, 0.05], [0.1, 0.25, -0.3, 0.2])
    one = solve_grid(problem, step=0.02)
    with pytest.raises(ValueError, match="pieces"):
        solve_grid_in_pieces(problem, 0, step=0.02)
    with concurrent.futures.ThreadPoolExecutor(2) as ex:
        for grid in (solve_grid_in_pieces(problem, 3, step=0.02), solve_grid_in_pieces(problem, 3, ex, step=0.02)):
            assert np.array_equal(grid.targets, one.targets) and np.array_equal(grid.feasible, one.feasible)
            both = grid.feasible
            assert np.max(np.abs(grid.W[both] - one.W[both])) < 1e-4
            assert grid.n_feasible > 50


def test_within_tolerance_is_the_lp_distance_test():
    """The exact geometric test equals the independent LP (distance to the reachable set <= tolerance) on targets
    spread over and around the set, near its widened boundary included."""
    from posturemap.feedback.accel_map import within_tolerance
    p = seed_like_problem(np.random.default_rng(7))
    rng = np.random.default_rng(8)
    T = rng.uniform([-0.65, -0.55], [0.27, 0.95], (400, 2))
    got = within_tolerance(p, T, 0.010)
    want = np.array([point_in_reachable_set(p, t, tolerance=0.010) for t in T])
    assert np.array_equal(got, want)
    assert 0 < got.sum() < len(T)
    assert np.array_equal(within_tolerance(p, T, 0.0), [point_in_reachable_set(p, t) for t in T])


def test_feasibility_does_not_depend_on_rounding_noise_of_the_inputs():
    """Induced accelerations differing in their last bits (another CPU's BLAS kernels) give the same feasible
    targets: feasibility is geometry, not the solver's path along its warm starts."""
    p = seed_like_problem(np.random.default_rng(11))
    g = solve_grid(p)
    bumped = AccelMapProblem(p.names, p.a_ap * (1 + 3e-14), p.a_ml * (1 - 2e-14))
    h = solve_grid(bumped)
    assert np.array_equal(g.targets, h.targets) and np.array_equal(g.feasible, h.feasible)
    assert g.n_solver_failures == 0 and map_summary(g)["n_solver_failures"] == 0
