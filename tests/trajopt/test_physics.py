"""posturemap.trajopt.physics: one node's CasADi physics."""

import casadi as ca
import numpy as np

from posturemap import trajopt as to
from posturemap.muscles.hill import activation_rate
from posturemap.trajopt.physics import posture_bounds, sole_placement_residuals


def test_activation_rate_matches_muscles():
    rng = np.random.default_rng(0)
    e, a = rng.uniform(0, 1, 50), rng.uniform(0, 1, 50)
    es, as_ = ca.SX.sym("e", 50), ca.SX.sym("a", 50)
    f = ca.Function("r", [es, as_], [to.activation_rate_expr(es, as_)])
    np.testing.assert_allclose(np.array(f(e, a)).ravel(), activation_rate(e, a), rtol=1e-13, atol=1e-12)


def test_sole_residuals_and_bounds_at_a_standing_posture(tiny):
    model = tiny.model
    phi = ca.Function("phi", [model.kin.z], [ca.vertcat(*sole_placement_residuals(model))])
    assert np.max(np.abs(np.array(phi(tiny.z_start)))) < 1e-6            # both soles on the floor
    lo, hi = posture_bounds(model)
    assert lo.shape == hi.shape == (model.kin.nz,)
    assert np.all(lo <= tiny.z_start) and np.all(tiny.z_start <= hi)
    ph = to.node_physics(tiny)
    assert to.node_physics(tiny.with_(label="same physics")) is ph        # built once per physics
    assert ph.tangent_basis(tiny.z_start, "z").shape[0] == 8 == ph.tangent_basis(tiny.z_start, "v").shape[0]


def test_compiled_node_functions_equal_the_interpreted_ones(tiny, tiny_solution):
    """The per-node constraints, Jacobian and Hessian compiled to C (-O1; about a minute, once per machine) give the
    interpreter's values, and a solve with them takes the same iterates to the same optimum."""
    import shutil

    import pytest
    if shutil.which("gcc") is None and shutil.which("cc") is None:
        pytest.skip("no C compiler")
    from posturemap.trajopt.physics import node_physics
    ph = node_physics(tiny)
    C, J, H = ph.compiled(tiny.weights, compile=False)
    Cc, Jc, Hc = ph.compiled(tiny.weights, compile=True)
    assert Jc is not J and Hc is not H and Jc.name() == J.name() and Cc.is_a("External") and not C.is_a("External")
    rng = np.random.default_rng(4)
    y = np.concatenate([tiny.z_start, rng.normal(0, 0.1, ph.nv), rng.uniform(0, 1, ph.nm), rng.uniform(0, 1, ph.nm),
                        rng.normal(0, 1, 7), rng.normal(0, 1, ph.nv), rng.normal(0, 0.5, 12)])
    xuw = (y[:ph.nx], y[ph.nx:ph.nx + ph.nu], y[ph.nx + ph.nu:])
    for a, b in zip(C(*xuw), Cc(*xuw)):
        np.testing.assert_array_equal(np.array(b), np.array(a))
    for a, b in zip(J(y), Jc(y)):
        np.testing.assert_allclose(np.array(b), np.array(a), rtol=1e-13, atol=1e-13)
    args = [y, 0.7, rng.normal(size=ph.nx), rng.normal(size=ph.n_path), rng.normal(size=2)]
    np.testing.assert_allclose(np.array(Hc(*args)), np.array(H(*args)), rtol=1e-13, atol=1e-12)
    fast = to.solve_posture_shift(tiny, compile=True)
    assert fast.iterations == tiny_solution.iterations
    assert abs(fast.objective - tiny_solution.objective) <= 1e-9 * max(1.0, abs(tiny_solution.objective))


def test_node_functions_being_compiled_elsewhere_are_interpreted_and_not_kept(tiny, monkeypatch):
    """While another process compiles the node functions (compile_concurrently gives them back with None),
    compiled() hands out the interpreted functions without keeping them: the next call asks again and
    keeps what it gets once the libraries are there."""
    from posturemap.trajopt import physics
    ph = physics._NodePhysics(tiny)
    calls = []

    def fake(groups, enable=None, optimisation="-O2", wait=True):
        calls.append(wait)
        state = None if len(calls) < 3 else True
        return [(list(g), state) for g in groups]
    monkeypatch.setattr(physics, "compile_concurrently", fake)
    monkeypatch.setattr(physics, "AUTO_COMPILE", True)
    w = tiny.weights
    first = ph.compiled(w, compile=None)
    assert [f.name() for f in first] == ["node_constraints", "node_jacobian", "node_hessian"] and calls == [False]
    assert first.kinds() == (False, False, False)
    ph.compiled(w, compile=None)
    assert len(calls) == 2                                  # pending: asked again
    ph.compiled(w, compile=None)
    ph.compiled(w, compile=None)
    assert len(calls) == 3                                  # there: kept
    assert [f.name() for f in ph.compiled_function_list(w)] == ["node_constraints", "node_jacobian", "node_hessian"]
