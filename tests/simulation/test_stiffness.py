"""posturemap.muscles.stiffness: the body's one stiffness model K(q, a) against the simulator's own generalized
forces (finite differences), the muscles' formula, and the closed chain's motion subspace (issue 29 item 1)."""

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

from posturemap.config.subject import GRAVITY
from posturemap.muscles import osim_export
from posturemap.muscles.passive import PassiveJoints
from posturemap.muscles.stiffness import BodyStiffness
from posturemap.simulation.dynamics import body_function
from posturemap.simulation.stability import muscle_stiffness, support_matrix
from posturemap.simulation.upper_limb import UpperLimbGains, shoulder_positions
from posturemap.simulation.walker import WalkerSupport, torso_pitch_expr

H = 1e-6        # central differences: truncation ~H^2, rounding ~1e-16 / H


@pytest.fixture(scope="module")
def postures(human, human_neutral):
    rng = np.random.default_rng(29)
    out = [np.array(human_neutral.z)]
    for _ in range(4):
        z = np.array(human_neutral.z)
        z[3:6] += rng.uniform(-0.03, 0.03, 3)
        z[6:] += rng.uniform(-0.08, 0.08, z.size - 6)
        out.append(z)
    return out


def _fd_stiffness(Q, z):
    """-dQ/dz by central differences (nz x nz)."""
    return -np.column_stack([(Q(z + H * e) - Q(z - H * e)) / (2 * H) for e in np.eye(z.size)])


class _Simulated:
    """The simulator's generalized forces mapped to the model's coordinates z (Q_z = B^-T tau_v: the virtual work
    tau_v . dv = Q_z . dz with dz_base = B dv_base)."""

    def __init__(self, human, muscles, passive, theta_ref):
        self.human, self.nv, self.nm = human, human.model.nv, muscles.n
        self.f = body_function(human, muscles, passive, theta_ref)
        self.data = human.model.createData()

    def __call__(self, z, shoulder_force=np.zeros(6), torso_moment=0.0):
        out = self.f(z, np.zeros(self.nv), np.zeros(self.nm), np.zeros(self.nm), shoulder_force, torso_moment)
        B = np.array(out[2]).reshape(6, 6, order="F")
        tau = np.array(out[3]).ravel()
        T = np.eye(self.nv)
        T[:6, :6] = B
        return np.linalg.solve(T.T, tau)

    def gravity(self, z):
        g = pin.computeGeneralizedGravity(self.human.model, self.data, self.human.q_from_z(z))
        out = self.f(z, np.zeros(self.nv), np.zeros(self.nm), np.zeros(self.nm), np.zeros(6), 0.0)
        T = np.eye(self.nv)
        T[:6, :6] = np.array(out[2]).reshape(6, 6, order="F")
        return -np.linalg.solve(T.T, g)


def _rel(A, B):
    return np.abs(A - B).max() / np.abs(B).max()


def test_one_gravity_constant(human):
    assert human.model.gravity.linear[2] == -GRAVITY and osim_export.GRAVITY is GRAVITY


def test_gravity_passive_and_support_parts_are_the_simulators_forces(human, human_neutral, muscles, postures):
    passive = PassiveJoints()
    body = BodyStiffness(human, None, passive)
    with_p = _Simulated(human, muscles, passive, human_neutral.z[6:])
    without = _Simulated(human, muscles, PassiveJoints.none(), human_neutral.z[6:])
    gains, walker = UpperLimbGains.paper(), WalkerSupport()
    pitch = ca.Function("pitch", [human.kin.z], [torso_pitch_expr(human)])
    for z0 in postures:
        S, f_S = support_matrix(human, z0, gains, walker)
        T = body.terms(z0, S)
        assert np.abs(f_S).max() < 1e-9                               # anchored at z0: no force there
        assert _rel(_fd_stiffness(with_p.gravity, z0), T.gravity) < 1e-6
        Kp = _fd_stiffness(lambda z: with_p(z) - without(z), z0)
        assert _rel(0.5 * (Kp + Kp.T), T.passive) < 1e-6
        cps, phi0 = shoulder_positions(human, z0), float(pitch(z0))

        def supports(z):
            f = (gains.KP * (cps - shoulder_positions(human, z))).ravel()
            return without(z, f, walker.stiffness * (phi0 - float(pitch(z)))) - without(z)
        Ks = _fd_stiffness(supports, z0)
        assert _rel(0.5 * (Ks + Ks.T), S) < 1e-6


def test_muscle_part_is_the_force_length_slopes_through_the_moment_arms(human, muscles, postures):
    """K_m = R^T diag(k) R - sum_i F_i dr_i/dq, k_i = dF_i/dl_i: each term by differences of the numpy muscle
    model (MuscleSet.forces, moment_arms), and the whole against the simulator's muscle generalized forces."""
    body = BodyStiffness(human, muscles, PassiveJoints.none())
    rng = np.random.default_rng(7)
    nb = human.kin.nz - len(human.joint_names)
    h = 1e-6
    for z0 in postures[:3]:
        a = rng.uniform(0.0, 1.0, muscles.n)
        Km = body.terms(z0).muscle(a)[nb:, nb:]
        tau = lambda z: muscles.generalized_forces(a, z)[6:]             # noqa: E731 (joint rows)
        fd = _fd_stiffness(tau, z0)[:, nb:]
        assert _rel(fd, Km) < 1e-6
        R, F = muscles.moment_arms(z0), muscles.forces(a, z0)
        k = np.empty(muscles.n)
        for i in range(muscles.n):          # along the muscle's own moment arm: dl = -|r_i|^2 ds
            d = np.r_[np.zeros(nb), R[i]]
            dF = muscles.forces(a, z0 + h * d)[i] - muscles.forces(a, z0 - h * d)[i]
            dl = muscles.lengths(z0 + h * d)[i] - muscles.lengths(z0 - h * d)[i]
            k[i] = dF / dl
        dR = np.stack([(muscles.moment_arms(z0 + h * e) - muscles.moment_arms(z0 - h * e)) / (2 * h)
                       for e in np.eye(human.kin.nz)[nb:]], axis=2)           # (muscle, joint, joint)
        formula = R.T @ np.diag(k) @ R - np.einsum("i,ijk->jk", F, dR)
        assert _rel(0.5 * (formula + formula.T), Km) < 1e-5
        # the old muscle_stiffness is this term (one formula)
        np.testing.assert_allclose(muscle_stiffness(human, muscles, a, z0)[nb:, nb:], Km, atol=1e-9)


def test_eigenvalues_are_the_closed_chains(human, human_neutral):
    """On the chain z(xi) (xi: the basis Z's coordinates, the soles held by solving g(z) = 0 along J_g^T), the
    Hessian of a potential at an equilibrium is Z^T K Z: gravity + a joint spring + constant joint torques that
    put the neutral posture in equilibrium (the chain's geometric stiffness enters through the multipliers)."""
    from posturemap.model.closed_chain import sole_residuals
    body = BodyStiffness(human, None, PassiveJoints.none())
    z0 = np.array(human_neutral.z)
    nb = z0.size - len(human.joint_names)
    T0 = body.terms(z0)
    Z = T0.basis
    assert Z.shape == (z0.size, 8) and np.abs(T0.jacobian @ Z).max() < 1e-9
    np.testing.assert_allclose(Z[nb:].T @ Z[nb:], np.eye(8), atol=1e-12)        # orthonormal joint motions
    Zj = Z[nb:]
    tau0 = -Zj @ (Z.T @ T0.gravity_force)                 # joint torques balancing gravity on the chain
    rng = np.random.default_rng(1)
    Kj = np.diag(rng.uniform(20.0, 80.0, len(human.joint_names)))
    Ksup = np.zeros((z0.size, z0.size))
    Ksup[nb:, nb:] = Kj
    T = body.terms(z0, Ksup)
    lam, res = T.multipliers(T.generalized_force(joint_torques=tau0))
    assert res < 1e-8
    expected = T.reduce(T.full(None, lam))
    g = ca.Function("g", [human.kin.z], [ca.vertcat(*sole_residuals(human))])
    Jg = T0.jacobian

    def chart(xi):
        z = z0 + Z @ xi
        for _ in range(20):
            r = np.array(g(z)).ravel()
            if np.abs(r).max() < 1e-15:
                break
            J = np.array(ca.Function("J", [human.kin.z], [ca.jacobian(ca.vertcat(*sole_residuals(human)),
                                                                           human.kin.z)])(z))
            z = z - Jg.T @ np.linalg.solve(J @ Jg.T, r)
        return z

    def U(xi):
        z = chart(xi)
        th = z[nb:] - z0[nb:]
        return human.total_mass * GRAVITY * human.com(z)[2] - tau0 @ z[nb:] + 0.5 * th @ Kj @ th
    h = 1e-3
    E = np.eye(8)
    Hfd = np.array([[(U(h * (E[i] + E[j])) - U(h * (E[i] - E[j])) - U(h * (E[j] - E[i])) + U(-h * (E[i] + E[j])))
                     / (4 * h * h) for j in range(8)] for i in range(8)])
    assert _rel(Hfd, expected) < 1e-4
    # and the eigen-analysis reports that matrix's spectrum
    w = np.linalg.eigvalsh(expected)
    np.testing.assert_allclose(T.result(T.full(None, lam)).eigenvalues, w, rtol=1e-12, atol=1e-9)
