"""Static stability of the standing model's stance on the closed chain, with the body's one stiffness model.

:func:`stance_stability` tells whether a posture is statically stable under gravity, the passive joint moments,
the muscles (at given activations), the upper-limb springs and the walker's torso support, and which joints
the least stable mode moves: the eigen-analysis of :class:`posturemap.muscles.stiffness.BodyStiffness` on the
closed chain's motion subspace (its docstring gives the model and the parameterisation).
:func:`support_matrix` is the supports' part of that model (the simulation layer owns the supports), which
the statics receive as a matrix.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..model.standing import StandingModel
from ..muscles.passive import PassiveJoints
from ..muscles.stiffness import BodyStiffness
from .upper_limb import UpperLimbGains, shoulder_positions
from .walker import WalkerSupport, support_stiffness


def support_matrix(model: StandingModel, z, gains: UpperLimbGains | None = None, walker: WalkerSupport | None = None,
                   commanded_shoulders=None) -> tuple[np.ndarray, np.ndarray]:
    """(stiffness nz x nz in N m/rad, generalized force nz) of the supports about posture z: the upper limbs' P
    springs (seed 002 Eq. 9, gains ``gains``, default the paper's) anchored at ``commanded_shoulders`` (default
    the shoulders at z, then no force) -- the Hessian of sum_i |K_P,i (p_i - p_cmd,i)|^2 / 2 -- and ``walker``'s
    torso-pitch spring anchored at z's torso pitch (:func:`~posturemap.simulation.walker.support_stiffness`).
    The springs' derivative terms act on velocities only and have no static stiffness."""
    gains = gains or UpperLimbGains.paper()
    kin = model.kin
    z = np.asarray(z, dtype=float)
    cps = shoulder_positions(model, z) if commanded_shoulders is None else np.asarray(commanded_shoulders, float)
    U = 0
    for i, frame in enumerate(model.stance.shoulder_frames):
        p, _ = kin.frame_expr(frame)
        U += 0.5 * ca.sum1(ca.DM(gains.KP[i]) * (p - ca.DM(cps[i])) ** 2)
    H, grad = ca.hessian(U, kin.z)
    H, grad = (np.array(x) for x in ca.Function("support", [kin.z], [H, grad])(z))
    if walker is not None:
        H = H + support_stiffness(model, z, walker)
    return H, -grad.ravel()


def stance_stability(model: StandingModel, z, gains=None, passive: PassiveJoints = PassiveJoints(),
                     commanded_shoulders=None, extra_stiffness=None, walker: WalkerSupport | None = None,
                     muscles=None, activations=None) -> dict:
    """Eigen-analysis of the body's stiffness on the closed chain's motion subspace at posture z.

    Stiffness (:class:`~posturemap.muscles.stiffness.BodyStiffness`): gravity and the chain's geometric
    stiffness, the passive moments' Jacobian (symmetric part), the muscles at ``activations`` (when
    ``muscles`` is given), the supports (:func:`support_matrix`: the upper-limb P springs anchored at
    ``commanded_shoulders``, default the shoulders at z; ``walker``'s torso-pitch spring) and
    ``extra_stiffness`` (nz x nz, symmetric part; e.g. a controller's feedback).  The sole multipliers are those
    balancing every force modelled (least squares; ``equilibrium_residual`` says how far z is from
    equilibrium).  Eigenvalues in N m/rad per unit joint-angle motion; > 0 = statically stable.
    ``worst_mode``: the least stable mode in z (nz); ``worst_mode_joints``: its joint components above 0.1.
    """
    S, f_S = support_matrix(model, z, gains, walker, commanded_shoulders)
    body = BodyStiffness(model, muscles, passive)
    a = None if muscles is None else np.clip(np.asarray(activations, float), 0.0, 1.0)
    r = body.result(z, a, support=S, support_force=f_S, extra=extra_stiffness)
    w = np.array(r.eigenvalues)
    return {"eigenvalues": w.tolist(), "min_eigenvalue": r.min_eigenvalue, "stable": r.stable,
            "n_unstable": int(np.sum(w <= 0)), "worst_mode_joints": r.main_joints(), "worst_mode": list(r.mode_coordinates),
            "mode": dict(r.mode), "equilibrium_residual": r.equilibrium_residual}


def muscle_stiffness(model: StandingModel, muscles, activations, z) -> np.ndarray:
    """The muscles' stiffness in z (nz x nz, N m/rad; symmetric) at posture z and fixed activations: the muscle
    term of :class:`~posturemap.muscles.stiffness.BodyStiffness` (force-length slopes through the moment arms
    and the moment arms' change; no short-range stiffness, which the simulator's muscles do not have either)."""
    return BodyStiffness(model, muscles, PassiveJoints.none()).terms(z).muscle(np.asarray(activations, float))


def follower_stiffness(model: StandingModel, muscles, activation_map, z, step: float = 1e-6,
                       feedback_only: bool = False) -> np.ndarray:
    """The muscles' stiffness in z (nz x nz, N m/rad; symmetric part) under the posture follower at posture z.

    The activations follow the map at the body's CoM, a = A(c(z)) (clipped to 0-1, as
    :class:`~posturemap.control.base.PostureFollower` evaluates it), so beyond :func:`muscle_stiffness` at
    a = A(c(z)) the stiffness has the map's feedback term -d tau/da  dA/dc  dc/dz (dA/dc dc/dz by central
    differences of ``step`` in z).  That term is not symmetric (the follower is not a potential force); its
    symmetric part is what :func:`stance_stability`'s potential can hold, like the passive moments'.  The
    activation dynamics and the controller's 20-Hz hold are left out (a static view).  The derivative is the
    map surface's: on the edge of the map's domain (the seed-002 grid starts at the neutral CoM) the
    follower clamps the CoM, so a move out of the domain sees no feedback, a move into it this slope.
    ``feedback_only``: the feedback term alone."""
    z = np.asarray(z, dtype=float)
    index = [activation_map.output_names.index(n) for n in muscles.names]

    def activations(zz):
        c = model.com(zz)
        return activation_map.evaluate(float(c[0]), float(c[1]), extrapolate=True, clip=(0.0, 1.0))[index]

    a0 = activations(z)
    kin = model.kin
    a = ca.SX.sym("a", muscles.n)
    F = muscles.force_function()(a, kin.z, ca.DM.zeros(kin.nz))
    tau = -ca.mtimes(muscles.length_jacobian_function(kin.z).T, F)
    dtau_da = np.array(ca.Function("dtau_da", [a, kin.z], [ca.jacobian(tau, a)])(a0, z))
    da_dz = np.column_stack([(activations(z + step * e) - activations(z - step * e)) / (2 * step)
                             for e in np.eye(z.size)])
    Kf = -dtau_da @ da_dz
    if feedback_only:          # the map's feedback term alone (stance_stability adds the muscles at a0 itself)
        return 0.5 * (Kf + Kf.T)
    return muscle_stiffness(model, muscles, a0, z) + 0.5 * (Kf + Kf.T)


__all__ = ["follower_stiffness", "muscle_stiffness", "stance_stability", "support_matrix"]
