"""posturemap.trajopt.guesses: initial guesses have the NLP's shapes and the problem's ends."""

import types

import numpy as np
import pytest

from posturemap import trajopt as to
from posturemap.trajopt.transcription import _nlp_for


def test_guesses_fit_the_problem(tiny, tiny_solution):
    shapes = _nlp_for(tiny, "exact", to.IPOPT_DEFAULTS).shapes
    run = types.SimpleNamespace(t=tiny_solution.t + 1.0, z=tiny_solution.z, v=tiny_solution.v,
                                activations=tiny_solution.activations, excitations=tiny_solution.excitations,
                                shoulder_forces=tiny_solution.shoulder_forces,
                                torso_moments=np.linspace(1.0, 3.0, tiny_solution.t.size))
    ph = to.node_physics(tiny)
    for g in (to.quasi_static_guess(tiny), to.guess_from_simulation(tiny, run, t_offset=1.0),
              to.guess_from_solution(tiny, tiny_solution)):
        assert tuple(g[k].shape for k in ("X", "U", "W")) == shapes, g["source"]
        np.testing.assert_allclose(g["X"][:tiny.model.kin.nz, 0], tiny.z_start, atol=1e-12)
    # the walker's torso moment is a control: taken from the run, and from the solution
    sim_guess = to.guess_from_simulation(tiny, run, t_offset=1.0)
    np.testing.assert_allclose(sim_guess["U"][ph.i_moment] * to.MOMENT_SCALE, run.torso_moments, rtol=1e-12)
    sol_guess = to.guess_from_solution(tiny, tiny_solution)
    np.testing.assert_allclose(sol_guess["U"][ph.i_moment] * to.MOMENT_SCALE, tiny_solution.torso_moments, atol=1e-9)
    with pytest.raises(to.TrajOptError, match="covers"):
        to.guess_from_simulation(tiny, run, t_offset=0.0)
    with pytest.raises(to.TrajOptError, match="postures"):
        to.quasi_static_guess(tiny, "random")


def test_the_reversed_opposite_ramp_is_a_guess_of_the_way_back(tiny, tiny_solution):
    back = tiny.with_(z_start=tiny.z_end, z_end=tiny.z_start, label="tiny back")
    g = to.guess_from_reversed(back, tiny_solution)
    assert g["source"] == "reversed opposite ramp"
    nlp = _nlp_for(back, "exact", to.IPOPT_DEFAULTS)
    for key, shape in zip(("X", "U", "W"), nlp.shapes):
        assert g[key].shape == shape
    nz, nv = tiny.model.kin.nz, tiny.model.model.nv
    np.testing.assert_allclose(g["X"][:nz, 0], tiny_solution.z[-1], atol=1e-12)  # starts where the way out ended
    np.testing.assert_allclose(g["X"][:nz, 0], back.z_start, atol=1e-4)
    np.testing.assert_allclose(g["X"][:nz, -1], back.z_end, atol=1e-4)
    np.testing.assert_allclose(g["X"][nz:nz + nv, 0], -tiny_solution.v[-1], atol=1e-12)   # velocities negated
    np.testing.assert_allclose(g["U"][:tiny.muscles.n, 0], tiny_solution.excitations[-1], atol=1e-12)
    sol = to.solve_posture_shift(back, g)
    assert sol.converged
    with pytest.raises(to.TrajOptError, match="end posture"):
        to.guess_from_reversed(tiny, tiny_solution)                               # not the opposite ramp


def test_a_solution_on_the_halved_mesh_follows_the_trapezoids_quadratic(tiny, tiny_solution):
    """At the solution's own nodes the guess is the solution; at the midpoints the trapezoidal rows (z, v) are its
    quadratic interpolant, h (f_k - f_k+1) / 8 off the straight line; the activations (backward Euler) stay linear."""
    fine = tiny.halved()
    g = to.guess_from_solution(fine, tiny_solution)
    lin = tiny_solution.interpolate(fine.times)
    ph = to.node_physics(tiny)
    nz, nv = ph.nz, ph.nv
    np.testing.assert_allclose(g["X"][:nz, 0::2], tiny_solution.z.T, atol=1e-12)
    np.testing.assert_allclose(g["X"][nz + nv:, 1::2], lin["activations"].T[:, 1::2], atol=1e-12)
    own = to.guess_from_solution(tiny, tiny_solution)
    F = np.array(ph.node.map(tiny_solution.t.size)(own["X"], own["U"], own["W"])[0])
    h = np.diff(tiny_solution.t)
    bulge = g["X"][:nz + nv, 1::2] - np.vstack([lin["z"].T, lin["v"].T])[:, 1::2]
    np.testing.assert_allclose(bulge, h * (F[:nz + nv, :-1] - F[:nz + nv, 1:]) / 8, atol=1e-12)
    assert np.max(np.abs(bulge)) > 1e-6                          # not the straight line
