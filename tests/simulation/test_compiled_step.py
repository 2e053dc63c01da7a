"""The compiled step's right-hand side is Pinocchio's constrained dynamics; its step is RK4 of the Pinocchio engine."""

import numpy as np
import pytest

from posturemap.simulation.compiled_step import CompiledStep, constrained_rhs, step_parameters


@pytest.fixture(scope="module")
def rhs(sim):
    d = sim.dynamics
    return constrained_rhs(d.model, d.muscles, d.passive, d.theta_ref)


def _random_state(sim, rng):
    d = sim.dynamics
    z = sim.neutral_z.copy()
    z[6:] += rng.normal(0.0, 0.08, d.nz - 6)
    z[:3] += rng.normal(0.0, 0.01, 3)
    return z, rng.normal(0.0, 0.4, d.nv), rng.uniform(0.0, 1.0, d.nm)


def test_rhs_equals_pinocchio_constraint_dynamics_at_random_states(sim, rhs):
    d = sim.dynamics
    rng = np.random.default_rng(7)
    saved = d.loads
    try:
        for _ in range(20):
            z, v, a = _random_state(sim, rng)
            u = rng.uniform(0.0, 1.0, d.nm)
            f, m, tau_ext = rng.normal(0.0, 30.0, 6), rng.normal(0.0, 5.0), rng.normal(0.0, 5.0, d.nv)
            d.loads = [lambda t, q, dyn, te=tau_ext: te]
            d.begin_step(0.0)
            zdot, vdot, adot = d.evaluate(z, v, a, u, f.reshape(2, 3), m)
            out = [np.asarray(x).ravel() for x in rhs(z, v, a, u, f, m, tau_ext,
                                                      np.r_[d.baumgarte, d.muscles.max_isometric_force])]
            np.testing.assert_allclose(out[0], zdot, atol=1e-12)
            np.testing.assert_allclose(out[1], vdot, rtol=1e-9, atol=1e-8)
            np.testing.assert_allclose(out[2], adot, atol=1e-12)
            np.testing.assert_allclose(out[3], d.contact_wrenches().ravel(), rtol=1e-9, atol=1e-7)  # sole wrenches
            np.testing.assert_allclose(out[4], d.last_muscle_forces, rtol=1e-12, atol=1e-9)
    finally:
        d.loads = saved


def test_the_strength_is_an_input_not_a_constant(sim, rhs):
    d = sim.dynamics
    z, v, a = _random_state(sim, np.random.default_rng(3))
    p = np.r_[d.baumgarte, d.muscles.max_isometric_force]
    F1 = np.asarray(rhs(z, v, a, a, np.zeros(6), 0.0, np.zeros(d.nv), p)[4]).ravel()
    p[2:] *= 2.0
    F2 = np.asarray(rhs(z, v, a, a, np.zeros(6), 0.0, np.zeros(d.nv), p)[4]).ravel()
    np.testing.assert_allclose(F2, 2.0 * F1, rtol=1e-12)


def test_one_step_is_rk4_of_the_pinocchio_right_hand_side_with_the_pd_forces(sim):
    d, ul = sim.dynamics, sim.upper_limb
    cs = CompiledStep(d.model, d.muscles, d.passive, d.theta_ref, chunk=2)
    z, v, a = _random_state(sim, np.random.default_rng(11))
    v *= 0.1
    u = np.clip(a + 0.1, 0, 1)
    nz, nv, nm = d.nz, d.nv, d.nm
    sh = d.kinematics(z, v)[2]
    cps = sh + 0.01
    e_prev = cps - sh + 0.002                     # a previous error: the derivative term acts
    x = np.r_[z, v, a, np.full(6, 3.0), e_prev.ravel(), 0.0, 0.0]
    s = np.r_[cps.ravel(), 0.0, np.zeros(nv)]
    values = {"u": u, "h": 0.005, "baumgarte_kp": d.baumgarte[0], "baumgarte_kd": d.baumgarte[1],
              "max_isometric_force": d.muscles.max_isometric_force, "ul_kp": ul.gains.KP.ravel(),
              "ul_a": ul.derivative.a.ravel(), "ul_b": ul.derivative.b.ravel(), "ul_mask": np.ones(6),
              "walker_k": 0.0, "walker_a": 0.0, "walker_b": 0.0}
    p = np.concatenate([np.atleast_1d(values[n]) for n, _ in step_parameters(nm)])
    x1, y = (np.asarray(r).ravel() for r in cs.step(x, s, p))
    # the same by hand: the PD law (Eq. 11-13) and RK4 on the Pinocchio engine's evaluate()
    e = cps - sh
    D = ul.derivative.a * 3.0 + ul.derivative.b * (e - e_prev)
    forces = ul.gains.KP * e + D
    h = 0.005
    k1 = d.evaluate(z, v, a, u, forces, 0.0)
    k2 = d.evaluate(z + h / 2 * k1[0], v + h / 2 * k1[1], a + h / 2 * k1[2], u, forces, 0.0)
    k3 = d.evaluate(z + h / 2 * k2[0], v + h / 2 * k2[1], a + h / 2 * k2[2], u, forces, 0.0)
    k4 = d.evaluate(z + h * k3[0], v + h * k3[1], a + h * k3[2], u, forces, 0.0)
    np.testing.assert_allclose(x1[:nz], z + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0]), atol=1e-12)
    np.testing.assert_allclose(x1[nz:nz + nv], v + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1]), atol=1e-8)
    np.testing.assert_allclose(x1[nz + nv:nz + nv + nm],
                               np.clip(a + h / 6 * (k1[2] + 2 * k2[2] + 2 * k3[2] + k4[2]), 0, 1), atol=1e-12)
    out = cs.unpack(y[:, None])
    np.testing.assert_allclose(out["shoulder_forces"].ravel(), forces.ravel(), rtol=1e-12)
    np.testing.assert_allclose(out["vdot"].ravel(), k1[1], rtol=1e-9, atol=1e-8)
    # two steps in one call equal two single calls
    S2 = np.c_[s, s]
    X2, Y2 = (np.asarray(r) for r in cs.steps(x, S2, p))
    xa, ya = (np.asarray(r).ravel() for r in cs.step(x1, s, p))
    np.testing.assert_array_equal(X2.ravel(), xa)
    np.testing.assert_array_equal(Y2[:, 1], ya)
