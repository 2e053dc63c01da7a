"""The physics of one collocation node: implicit constrained dynamics of the standing model in CasADi.

:class:`_NodePhysics` holds the per-node functions every NLP of a problem family is built from:
x = [z, v, act], u = [e, F / FORCE_SCALE, M / MOMENT_SCALE], w = [dv/dt, lambda / (m g)] -> state derivatives, the
dynamics and weld residuals, the CoM, the objective's integrands; their Jacobian and Lagrangian
Hessian; and the closed chain's tangent bases.  M is the walker's moment on the torso about the
world y axis (:mod:`posturemap.simulation.walker`), the same upper-limb interaction the simulator
has; its hand force |M| / d counts in the effort.  RNEA and the weld rows come from
:mod:`posturemap.model.dynamics_sym`; the muscles from :mod:`posturemap.muscles`.  Built once per
physics (:func:`node_physics`).
"""

from __future__ import annotations

import dataclasses
import weakref
from typing import NamedTuple

import casadi as ca
import numpy as np

from ..infra.codegen import compile_concurrently
from ..infra.memo import ProcessCache
from ..config.subject import GRAVITY
from ..model.dynamics_sym import DynamicsFunctions
from ..model.standing import StandingModel
from ..muscles import hill as muscles_module
from ..model.closed_chain import sole_residuals
from ..simulation.upper_limb import torso_frame
from .problem import PostureShiftProblem, TrajOptWeights

# ``compile=None`` compiles the per-node derivatives when a compiler is there; the test suite turns this off
# (tests/conftest.py: each physics it builds would cost a minute of compiling) and tests compiling explicitly
AUTO_COMPILE = True
FORCE_SCALE = 100.0          # N: shoulder-force variables are in units of 100 N
MOMENT_SCALE = 10.0          # N m: the torso-moment variable is in units of 10 N m

_DYN_CACHE: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()
_NODE_CACHE = ProcessCache("trajopt node physics")


def model_dynamics(model: StandingModel) -> DynamicsFunctions:
    """The model's :class:`DynamicsFunctions` (built once per model object)."""
    if model not in _DYN_CACHE:
        _DYN_CACHE[model] = DynamicsFunctions(model.model, model.kin)
    return _DYN_CACHE[model]


def activation_rate_expr(e, a):
    """da/dt (CasADi) of :func:`posturemap.muscles.hill.activation_rate` (same constants, same formula)."""
    m = muscles_module
    factor = 0.5 + 1.5 * a
    f = 0.5 * ca.tanh(m.ACTIVATION_SMOOTHING * (e - a))
    return ((f + 0.5) / (m.TAU_ACTIVATION * factor) + (0.5 - f) * factor / m.TAU_DEACTIVATION) * (e - a)


def sole_placement_residuals(model: StandingModel) -> list:
    """CasADi residuals (of ``model.kin.z``) of the soles' floor placements: [position (3), rotation (3)] per sole."""
    return sole_residuals(model)


def posture_bounds(model: StandingModel) -> tuple[np.ndarray, np.ndarray]:
    """Box bounds of the NLP coordinates z: base xyz (m), base rpy (rad), the model's joint limits."""
    lo = np.concatenate([[-2.0, -2.0, -0.5, -np.pi / 3, -np.pi / 3, -np.pi], model.joint_lower])
    hi = np.concatenate([[2.0, 2.0, 3.0, np.pi / 3, np.pi / 3, np.pi], model.joint_upper])
    return lo, hi


class NodeFunctions(NamedTuple):
    """What an NLP of a physics evaluates at every iterate, per node: compiled libraries or CasADi functions."""
    constraints: ca.Function          # (x, u, w) -> (xdot, g_path, com)
    jacobian: ca.Function             # y -> (dxdot/dy, dg_path/dy, dcom_xy/dy)
    hessian: ca.Function | None       # the Lagrangian's upper triangle; None with a quasi-Newton Hessian

    def kinds(self) -> tuple:
        """Per function (None for a missing Hessian): True when it is a compiled library."""
        return tuple(None if f is None else f.is_a("External") for f in self)


class _NodePhysics:
    """CasADi functions of one collocation node for a problem's physics.

    x = [z, v, act], u = [e, F / FORCE_SCALE (right xyz, left xyz), M / MOMENT_SCALE], w = [dv/dt, lambda / (m g)].
    ``i_force`` (6 rows) and ``i_moment`` index u; ``hand_lever`` = d (1 without a walker: M is held at 0).
    """

    def __init__(self, problem: PostureShiftProblem):
        model, mus = problem.model, problem.muscles
        dyn = model_dynamics(model)
        kin = model.kin
        self.nz, self.nv, self.nm = kin.nz, dyn.nv, mus.n
        self.nx = self.nz + self.nv + self.nm
        self.nu = self.nm + 7
        self.i_force = slice(self.nm, self.nm + 6)
        self.i_moment = self.nm + 6
        self.hand_lever = problem.hand_lever or 1.0
        self.nw = self.nv + 12
        self.weight = model.total_mass * GRAVITY
        z, v, acc = dyn.z, dyn.v, dyn.a
        act = ca.SX.sym("act", self.nm)
        e = ca.SX.sym("e", self.nm)
        fs = ca.SX.sym("fs", 6)
        mt = ca.SX.sym("mt", 1)
        lam = ca.SX.sym("lam", 12)
        x = ca.vertcat(z, v, act)
        u = ca.vertcat(e, fs, mt)
        w = ca.vertcat(acc, lam)
        # generalized forces of muscles and passive joints (joint rows)
        F_m = mus.force_function()(act, z, v)
        J_l = mus.length_jacobian_function(z)
        tau_j = -ca.mtimes(J_l[:, kin.joint_slice].T, F_m)
        if problem.passive is not None:
            tau_j = tau_j + ca.vertcat(*problem.passive.expression(
                model.joint_names, z[kin.joint_slice], v[kin.joint_slice], problem.neutral_z[6:]))
        tau = ca.vertcat(ca.SX.zeros(6), tau_j)
        # external forces: sole wrenches (LOCAL sole frames) and shoulder forces (ground frame)
        forces = []
        for i, frame in enumerate(model.stance.sole_frames):
            forces.append(dyn.frame_wrench_to_joint(frame, self.weight * lam[6 * i:6 * i + 6]))
        for i, frame in enumerate(model.stance.shoulder_frames):
            forces.append(dyn.point_force_to_joint(frame, FORCE_SCALE * fs[3 * i:3 * i + 3]))
        forces.append(dyn.moment_to_joint(torso_frame(model), ca.vertcat(0, MOMENT_SCALE * mt, 0)))
        fext = dyn.fext_vector(forces)
        res_dyn = (dyn.rnea_external(z, v, acc, fext) - tau) / self.weight
        welds = [dyn.weld_residual_expr(f, T, problem.baumgarte_kp, problem.kd)
                 for f, T in zip(model.stance.sole_frames, model.sole_targets)]
        g_path = ca.vertcat(res_dyn, *welds)
        xdot = ca.vertcat(dyn.zdot(z, v), acc, activation_rate_expr(e, act))
        eps = problem.weights.effort_smoothing
        effort = sum(ca.sqrt(ca.sumsqr(FORCE_SCALE * fs[3 * i:3 * i + 3]) + eps**2) - eps for i in range(2))
        effort = effort + (ca.sqrt((MOMENT_SCALE * mt) ** 2 + eps**2) - eps) / self.hand_lever   # the hands' |M| / d
        self.node = ca.Function("node", [x, u, w], [xdot, g_path, kin.com_expr, effort, ca.sumsqr(e), ca.sumsqr(act),
                                                    ca.sumsqr(acc)],
                                ["x", "u", "w"], ["xdot", "g", "com", "effort", "e2", "a2", "acc2"])
        # the objective's integrands alone: the NLP's objective and its gradient are evaluated from this one, which
        # holds none of the dynamics (through ``node`` every objective evaluation ran the whole RNEA and muscle graph
        # on CasADi's interpreter: measured, 3.0 of the 5.8 s of function evaluations of the left ramp back); same
        # expressions
        self.node_objective = ca.Function("node_objective", [x, u, w], [effort, ca.sumsqr(e), ca.sumsqr(act),
                                                                        ca.sumsqr(acc)],
                                          ["x", "u", "w"], ["effort", "e2", "a2", "acc2"])
        # the constraints' values alone (for IPOPT's g and the g beside its Jacobian), compiled with the derivatives
        self.node_constraints = ca.Function("node_constraints", [x, u, w], [xdot, g_path, kin.com_expr],
                                            ["x", "u", "w"], ["xdot", "g", "com"])
        self.n_path = int(g_path.numel())
        self._hessians = {}
        self._jacobian = None
        self._compiled = {}
        shoulders = ca.vertcat(*[kin.frame_expr(f)[0] for f in model.stance.shoulder_frames])
        self.shoulders = ca.Function("shoulders", [z], [shoulders])
        self.muscle_forces = ca.Function("muscle_forces", [x], [F_m])
        # closed-chain geometry: placement residuals and their Jacobian (for tangent bases)
        phi = ca.vertcat(*sole_placement_residuals(model))
        self.phi_jacobian = ca.Function("phi_jac", [z], [ca.jacobian(phi, z)])
        self.contact_jacobian = ca.Function("Jc", [z], [ca.vertcat(*[dyn.frame_jacobian_expr(f)
                                                                     for f in model.stance.sole_frames])])

    def node_jacobian(self) -> ca.Function:
        """y -> (dxdot/dy, dg_path/dy, dcom_xy/dy) of one node (sparse)."""
        if self._jacobian is None:
            y = ca.SX.sym("y", self.nx + self.nu + self.nw)
            x, u, w = y[:self.nx], y[self.nx:self.nx + self.nu], y[self.nx + self.nu:]
            xdot, g, com, *_ = self.node(x, u, w)
            self._jacobian = ca.Function("node_jacobian", [y], [ca.jacobian(xdot, y), ca.jacobian(g, y),
                                                                ca.jacobian(com[0:2], y)])
        return self._jacobian

    def node_hessian(self, weights: TrajOptWeights) -> ca.Function:
        """Upper triangle of the Hessian, in y = [x, u, w], of one node's share of the Lagrangian:
        sigma * (objective integrand) + m . xdot + mu . g_path + mu_com . com_xy."""
        key = dataclasses.astuple(weights)
        if key not in self._hessians:
            y = ca.SX.sym("y", self.nx + self.nu + self.nw)
            x, u, w = y[:self.nx], y[self.nx:self.nx + self.nu], y[self.nx + self.nu:]
            sigma = ca.SX.sym("sigma")
            m = ca.SX.sym("m", self.nx)
            mu = ca.SX.sym("mu", self.n_path)
            mu_com = ca.SX.sym("mu_com", 2)
            xdot, g, com, effort, e2, a2, acc2 = self.node(x, u, w)
            L = (sigma * (weights.effort * effort + weights.excitation * e2 + weights.activation * a2
                          + weights.acceleration * acc2)
                 + ca.dot(m, xdot) + ca.dot(mu, g) + ca.dot(mu_com, com[0:2]))
            H = ca.triu(ca.hessian(L, y)[0])
            self._hessians[key] = ca.Function("node_hessian", [y, sigma, m, mu, mu_com], [H])
        return self._hessians[key]

    def compiled(self, weights: TrajOptWeights, hessian: bool = True, compile: bool | None = None) -> "NodeFunctions":
        """The per-node functions an NLP evaluates at every iterate -- the constraints, their Jacobian and (``hessian``)
        the Lagrangian's Hessian -- compiled to C at ``-O1`` when a compiler is there (``compile`` None; True demands
        it, False never), all libraries at once (one core each), cached by the hash of their source
        (:mod:`posturemap.infra.codegen`).  Measured on the forward ramp out (40 intervals, 18 IPOPT iterations):
        the derivatives' evaluations 2.11 -> 0.86 s, the solve 4.6 -> 2.8 s, same iterates.  The constraints too, on
        the left ramp back (110 iterations): IPOPT's constraint and Jacobian evaluations 1.96 -> 0.43 s, with the
        objective from :attr:`node_objective` (3.0 -> 0.03 s) the solve 18.4 -> 10.7 s, the same iterates and
        objective to the last bit (the constraints' library compiles in about 2 s).  ``-O1`` because the Hessian's
        383k instructions take minutes at ``-O2`` (about 1 min at ``-O1``, once per machine), while ``-O0`` gains
        nothing over CasADi's interpreter."""
        if compile is None:
            compile = None if AUTO_COMPILE else False
        key = (dataclasses.astuple(weights), bool(hessian), compile)
        if key not in self._compiled:
            funs = self.compiled_function_list(weights, hessian)
            pending = False
            if compile is not False:
                # a library another process is compiling (the lower-bound stage's BackgroundCompile) is not waited
                # for: the interpreter gives the same bits (tested), and this call is not cached, so a later
                # NLP loads the library once it is there
                done = compile_concurrently([[f] for f in funs], enable=compile, optimisation="-O1", wait=False)
                pending = any(ok is None for _, ok in done)
                funs = [f[0] for f, _ in done]
            found = NodeFunctions(funs[0], funs[1], funs[2] if hessian else None)
            if pending:
                return found
            self._compiled[key] = found
        return self._compiled[key]

    def compiled_function_list(self, weights: TrajOptWeights, hessian: bool = True) -> list:
        """The per-node functions :meth:`compiled` compiles (for :class:`~posturemap.infra.codegen.BackgroundCompile`)."""
        return [self.node_constraints, self.node_jacobian()] + ([self.node_hessian(weights)] if hessian else [])

    def tangent_basis(self, z, kind: str) -> np.ndarray:
        """Orthonormal rows spanning the null space of the placement (``"z"``) or velocity (``"v"``) constraints."""
        A = np.array(self.phi_jacobian(z) if kind == "z" else self.contact_jacobian(z))
        _, s, Vt = np.linalg.svd(A)
        rank = int(np.sum(s > 1e-9 * s[0]))
        return Vt[rank:]


def _physics_key(problem: PostureShiftProblem):
    passive = dataclasses.astuple(problem.passive) if problem.passive is not None else None
    walker = dataclasses.astuple(problem.walker) if problem.walker is not None else None
    return (id(problem.model), id(problem.muscles), passive, walker, problem.neutral_z.tobytes(),
            float(problem.baumgarte_kp), problem.kd, problem.weights.effort_smoothing)


def node_physics(problem: PostureShiftProblem) -> _NodePhysics:
    return _NODE_CACHE.get(_physics_key(problem), lambda: _NodePhysics(problem), guards=(problem.model, problem.muscles))
