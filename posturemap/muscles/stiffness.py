"""The stiffness of the standing body about a posture: one model K(q, a) for statics, stance stability and
every controller designed on postures the body must hold.

At a posture z (the model's coordinates: base position, base roll-pitch-yaw, joint angles) with both soles
welded to the floor (:func:`posturemap.model.closed_chain.sole_residuals`, g(z) = 0, 12 rows), a small motion
dz on the chain's motion subspace (J_g dz = 0) meets the restoring generalized force -K dz with

    K(z, a, lambda) = grad^2 U_g                                   gravity (U_g = M g z_CoM, g = GRAVITY)
                      - sum_k lambda_k grad^2 g_k                  the closed chain's geometric stiffness
                      + sym(-d tau_passive / d theta)              the passive joint moments' Jacobian
                      + sum_i [k_i grad l_i grad l_i^T + F_i grad^2 l_i]     the muscles
                      + K_support                                  the supports' springs (arms, walker)

* lambda: the multipliers of the sole constraints at equilibrium, Q(z) + J_g^T lambda = 0 with Q every
  generalized force on the body (gravity, muscles, passive moments, reserves, supports): what the feet
  push.  The constraint-curvature term is independent of how the constraint is written (on the motion
  subspace lambda^T grad^2 g is the same for any g' = A(z) g); with gravity it makes up gravity's
  geometric stiffness on the closed chain.
* The passive moments (:class:`~posturemap.muscles.passive.PassiveJoints`): -dM/dtheta of the same
  published fits the simulator applies; their bi-articular coupling makes it slightly non-symmetric, and
  the symmetric part is what a potential (and the eigenvalues) can hold.
* The muscles: the simulator's own rigid-tendon Hill forces at zero fibre velocity
  (:meth:`~posturemap.muscles.hill.MuscleSet.force_expr`), F_i = a_i F_act,i(l_i) + F_pas,i(l_i); with
  the moment arms r = -dl/dq, k_i grad l_i grad l_i^T = r_i k_i r_i^T (k_i = dF_i/dl_i, the force-length
  slope through the pennation geometry: :meth:`~posturemap.muscles.hill.MuscleSet.isometric_slope_function`)
  and F_i grad^2 l_i = -F_i dr_i/dq (the moment arms' change with posture).  No short-range stiffness:
  the simulator's muscles have none either, and the design rule and the simulation describe one body.
  K is affine in the activations: K = K_0 + sum_i a_i A_i (:attr:`StiffnessTerms.muscle_per_activation`).
* The supports: matrices the simulation layer computes (:func:`posturemap.simulation.stability.support_matrix`:
  the arms' PD springs at the shoulders and the walker's torso-pitch spring) and passes in, so this module
  needs nothing above the muscles layer.

Motion subspace.  Parameterised by an orthonormal basis of joint-angle motions: Z = N (N_j^T N_j)^(-1/2),
N a null-space basis of the 12 x nz sole-constraint Jacobian J_g (the base's motion follows the joints'
with the feet fixed) and N_j its joint rows, so every column of Z moves the joints by a unit vector (rad)
and the reduced stiffness Z^T K Z is in N m/rad.  Its eigenvalues (8 for the 14-joint human: 20
coordinates less 12 constraints) are the stiffnesses of the chain's modes; a mode's joint components are
Z v's joint rows (unit norm).  The static deflection under a generalized force f on the subspace is
dtheta = Z (Z^T K Z)^-1 Z^T f, so |dtheta| <= |Z^T f| / lambda_min.
"""

from __future__ import annotations

import dataclasses

import casadi as ca
import numpy as np

from ..config.subject import GRAVITY
from ..infra.errors import PosturemapError
from ..model.closed_chain import sole_residuals
from ..model.standing import StandingModel
from .passive import PassiveJoints


class StiffnessError(PosturemapError, ValueError):
    """A stiffness asked with inputs of the wrong size or at a posture where the chain's basis degenerates."""


@dataclasses.dataclass(frozen=True)
class StiffnessResult:
    """The reduced stiffness of one posture: eigenvalues (N m/rad, ascending), the least one and its mode
    (joint -> component of the unit joint-angle motion; every joint listed)."""
    eigenvalues: tuple
    min_eigenvalue: float
    mode: dict
    equilibrium_residual: float = 0.0      # |Q + J_g^T lambda| at the multipliers used, N or N m
    mode_coordinates: tuple = ()           # the same mode in all nz coordinates (base rows included), Z v

    @property
    def stable(self) -> bool:
        return self.min_eigenvalue > 0

    def main_joints(self, threshold: float = 0.1) -> dict:
        """The mode's components above ``threshold`` (which joints it moves)."""
        return {j: v for j, v in self.mode.items() if abs(v) > threshold}

    def to_dict(self) -> dict:
        return {"min_eigenvalue_Nm_per_rad": self.min_eigenvalue, "mode": dict(self.mode),
                "eigenvalues_Nm_per_rad": list(self.eigenvalues), "stable": self.stable,
                "equilibrium_residual": self.equilibrium_residual}


@dataclasses.dataclass(frozen=True)
class StiffnessTerms:
    """Everything K(z, a, lambda) needs at one posture z; all matrices nz x nz in the model's coordinates.

    ``gravity``: grad^2 U_g; ``passive``: the passive moments' symmetric stiffness (joint block);
    ``muscle_constant``: the muscles' passive-force part; ``muscle_per_activation`` (nm, nz, nz): A_i;
    ``curvature`` (12, nz, nz): grad^2 g_k of the sole constraints; ``jacobian`` (12, nz): J_g;
    ``basis`` (nz, n): Z (module docstring); ``gravity_force`` (nz): -grad U_g; ``muscle_force_active``
    (nm, nz) and ``muscle_force_passive`` (nz): the muscles' generalized forces per unit activation and
    at zero activation; ``passive_force`` (nz): the passive moments (joint rows); ``support`` (nz, nz)."""
    z: np.ndarray
    joint_names: tuple
    gravity: np.ndarray
    passive: np.ndarray
    muscle_constant: np.ndarray
    muscle_per_activation: np.ndarray
    curvature: np.ndarray
    jacobian: np.ndarray
    basis: np.ndarray
    gravity_force: np.ndarray
    muscle_force_active: np.ndarray
    muscle_force_passive: np.ndarray
    passive_force: np.ndarray
    support: np.ndarray

    def generalized_force(self, activations=None, joint_torques=None, support_force=None) -> np.ndarray:
        """Q (nz): gravity + passive moments + muscles at ``activations`` + extra ``joint_torques`` (e.g. the
        statics' reserves, N m on the joint rows) + ``support_force`` (nz)."""
        Q = self.gravity_force + self.passive_force + self.muscle_force_passive
        if activations is not None:
            Q = Q + np.asarray(activations, float) @ self.muscle_force_active
        if joint_torques is not None:
            Q = Q + np.r_[np.zeros(self.z.size - len(self.joint_names)), np.asarray(joint_torques, float)]
        if support_force is not None:
            Q = Q + np.asarray(support_force, float)
        return Q

    def multipliers(self, generalized_force) -> tuple[np.ndarray, float]:
        """(lambda, residual): the least-squares solution of J_g^T lambda = -Q and |Q + J_g^T lambda|."""
        Q = np.asarray(generalized_force, float)
        lam = np.linalg.lstsq(self.jacobian.T, -Q, rcond=None)[0]
        return lam, float(np.linalg.norm(Q + self.jacobian.T @ lam))

    def full(self, activations=None, multipliers=None) -> np.ndarray:
        """K (nz x nz, symmetric) at ``activations`` (muscle order; None: none active) and the constraint
        ``multipliers`` (None: those balancing gravity, passive moments and those activations)."""
        a = np.zeros(len(self.muscle_per_activation)) if activations is None else np.asarray(activations, float)
        if multipliers is None:
            multipliers = self.multipliers(self.generalized_force(a if len(a) else None))[0]
        K = (self.gravity + self.passive + self.muscle_constant + self.support
             - np.tensordot(np.asarray(multipliers, float), self.curvature, axes=1))
        if len(a):
            K = K + np.tensordot(a, self.muscle_per_activation, axes=1)
        return 0.5 * (K + K.T)

    def muscle(self, activations) -> np.ndarray:
        """The muscles' stiffness alone (nz x nz, symmetric) at ``activations``: K_0 + sum_i a_i A_i."""
        K = self.muscle_constant + np.tensordot(np.asarray(activations, float), self.muscle_per_activation, axes=1)
        return 0.5 * (K + K.T)

    def reduce(self, K) -> np.ndarray:
        """Z^T K Z (n x n, N m/rad) of a full stiffness (nz x nz)."""
        Kr = self.basis.T @ np.asarray(K, float) @ self.basis
        return 0.5 * (Kr + Kr.T)

    def result(self, K, residual: float = 0.0) -> StiffnessResult:
        """Eigen-analysis of a full stiffness (nz x nz) on the motion subspace."""
        w, V = np.linalg.eigh(self.reduce(K))
        mode = self.basis[len(self.z) - len(self.joint_names):] @ V[:, 0]
        k = int(np.argmax(np.abs(mode)))
        full = self.basis @ V[:, 0] * np.sign(mode[k] if mode[k] else 1.0)
        mode = mode * np.sign(mode[k])                # sign convention: the largest component positive
        return StiffnessResult(tuple(float(x) for x in w), float(w[0]),
                               {j: float(v) for j, v in zip(self.joint_names, mode)}, float(residual),
                               tuple(float(x) for x in full))


def motion_basis(J: np.ndarray, n_base: int, tol: float = 1e-9) -> np.ndarray:
    """Z (nz x n): the null space of the constraint Jacobian ``J`` (m x nz) with orthonormal joint rows
    (rows ``n_base:``), the parameterisation of the module docstring."""
    _, s, Vt = np.linalg.svd(J)
    rank = int(np.sum(s > tol * s[0]))
    N = Vt[rank:].T
    Nj = N[n_base:]
    w, U = np.linalg.eigh(Nj.T @ Nj)
    if w.min() <= tol * w.max():
        raise StiffnessError("the motion subspace has a motion of the base with the joints still: the soles do "
                             "not fix the body")
    return N @ (U @ np.diag(w ** -0.5) @ U.T)


class BodyStiffness:
    """K(z, a, lambda) of one standing model, muscle set (or None) and passive model: :meth:`terms` at a
    posture, :meth:`result` for the eigen-analysis at given activations."""

    def __init__(self, model: StandingModel, muscles=None, passive: PassiveJoints = PassiveJoints()):
        self.model, self.muscles, self.passive = model, muscles, passive
        kin = model.kin
        z = kin.z
        self.nz, self.nj = kin.nz, len(model.joint_names)
        self.n_base = self.nz - self.nj
        U = model.total_mass * GRAVITY * kin.com_expr[2]
        g = ca.vertcat(*sole_residuals(model))
        self.n_constraints = g.numel()
        lam = ca.SX.sym("lam", self.n_constraints)
        H_U, grad_U = ca.hessian(U, z)
        Jg = ca.jacobian(g, z)
        curv = ca.jacobian(ca.mtimes(Jg.T, lam), z)                   # sum_k lam_k grad^2 g_k (linear in lam)
        self._chain = ca.Function("chain_terms", [z], [H_U, grad_U, Jg])
        self._curv = ca.Function("chain_curvature", [z, lam], [curv])
        if muscles is not None:
            self._lengths = ca.Function("lengths_terms", [z], [muscles.length_function(z),
                                                               muscles.length_jacobian_function(z)])
            self._hess = muscles.length_hessian_function()
            self._slopes = muscles.isometric_slope_function()

    def terms(self, z, support=None) -> StiffnessTerms:
        """Every term at posture ``z``; ``support``: the supports' stiffness (nz x nz, N m/rad) or None."""
        z = np.asarray(z, dtype=float)
        if z.shape != (self.nz,):
            raise StiffnessError(f"posture must have {self.nz} coordinates, got shape {z.shape}")
        H_U, grad_U, Jg = (np.array(x) for x in self._chain(z))
        eye = np.eye(self.n_constraints)
        curvature = np.stack([np.array(self._curv(z, e)) for e in eye])
        theta = z[self.n_base:]
        names = self.model.joint_names
        Kp = np.zeros((self.nz, self.nz))
        Kp_j = self.passive.stiffness_matrix(names, theta)
        Kp[self.n_base:, self.n_base:] = 0.5 * (Kp_j + Kp_j.T)
        tau_p = np.r_[np.zeros(self.n_base), self.passive.moments(names, theta)]
        nm = 0 if self.muscles is None else self.muscles.n
        A = np.zeros((nm, self.nz, self.nz))
        C = np.zeros((self.nz, self.nz))
        Qa, Q0 = np.zeros((nm, self.nz)), np.zeros(self.nz)
        if nm:
            lmt, dl = (np.array(x) for x in self._lengths(z))
            hess = np.array(self._hess(z)).reshape(self.nz, nm, self.nz).transpose(1, 0, 2)
            f_act, f_pas, k_act, k_pas = (np.array(x).ravel() for x in self._slopes(lmt.ravel()))
            outer = np.einsum("ij,ik->ijk", dl, dl)
            # K_i = k_i grad l_i grad l_i^T + F_i grad^2 l_i, split into the activation's part and the rest
            A = k_act[:, None, None] * outer + f_act[:, None, None] * hess
            C = np.einsum("i,ijk->jk", k_pas, outer) + np.einsum("i,ijk->jk", f_pas, hess)
            Qa, Q0 = -f_act[:, None] * dl, -(f_pas @ dl)                # tau = -dl/dz^T F
        S = np.zeros((self.nz, self.nz)) if support is None else np.asarray(support, float)
        if S.shape != (self.nz, self.nz):
            raise StiffnessError(f"support stiffness must be {self.nz} x {self.nz}, got {S.shape}")
        return StiffnessTerms(z=z, joint_names=tuple(names), gravity=H_U, passive=Kp, muscle_constant=C,
                              muscle_per_activation=A, curvature=curvature, jacobian=Jg,
                              basis=motion_basis(Jg, self.n_base), gravity_force=-np.asarray(grad_U).ravel(),
                              muscle_force_active=Qa, muscle_force_passive=Q0, passive_force=tau_p, support=S)

    def result(self, z, activations=None, support=None, support_force=None, joint_torques=None,
               extra=None) -> StiffnessResult:
        """The reduced stiffness's eigen-analysis at posture ``z`` with the muscles at ``activations``, the
        multipliers balancing every force given (least squares; the residual is reported) and ``extra``
        (nz x nz, e.g. a controller's feedback stiffness) added."""
        T = self.terms(z, support)
        lam, res = T.multipliers(T.generalized_force(activations, joint_torques, support_force))
        K = T.full(activations, lam)
        if extra is not None:
            K = K + 0.5 * (np.asarray(extra, float) + np.asarray(extra, float).T)
        return T.result(K, res)


__all__ = ["BodyStiffness", "StiffnessError", "StiffnessResult", "StiffnessTerms", "motion_basis"]
