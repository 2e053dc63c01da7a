"""Static inverse dynamics with muscle force sharing (seed 002, Eq. 4-5), as a QP solved by OSQP.

At a posture q (zero velocity and acceleration) the closed chain is in
equilibrium when, in all generalized coordinates (floating base included),

    g(q) = J_R(q)^T w_R + J_L(q)^T w_L + [0; R(q)^T F(a)] + [0; tau_reserve]

with g Pinocchio's generalized gravity, J the sole-frame Jacobians (LOCAL),
w the ground wrenches under each sole in its own frame (force, moment), R the
muscle moment arms (-dl/dq) and F(a) = a * F_active(q) + F_passive(q) the
rigid-tendon Hill force at zero fibre velocity.  Unknowns: activations a in
[0, 1], both wrenches, and a reserve torque at every joint.

Physically possible wrenches: normal force >= 0; centre of pressure inside
the sole rectangle (x_back fz <= -my <= x_front fz, |mx| <= half_width fz);
tangential force inside a linearised friction cone (|fx|, |fy| <= mu fz /
sqrt 2, the pyramid inscribed in the cone) and the free moment within
|mz| <= mu r fz (r: a third of the sole half-width).

Objective (Eq. 4): the seed minimises sqrt(sum (F_i / A_i)^2).  The square
root is monotonic, so minimising its argument, sum (F_i/A_i)^2, has the same
minimiser, and that argument is a convex quadratic in a: a QP.  Reserve
torques carry a heavy quadratic penalty and the wrenches a tiny one (to make
the minimiser unique: with two feet on the ground the split of load between
them is otherwise not determined).  ``solve_statics_ipopt`` solves the
square root of the same objective with IPOPT as an independent check.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import osqp
import pinocchio as pin
import scipy.sparse as sp

from .model import StandingModel
from .subject import GRAVITY

STRESS_UNIT = 1e6  # Pa: stresses enter the objective in MPa so all terms are of order one


@dataclasses.dataclass(frozen=True)
class StaticsSettings:
    friction: float = 0.8                  # shoe on floor
    reserve_weight: float = 1e4            # per (N m)^2, against MPa^2 of muscle stress
    wrench_weight: float = 1e-8            # per (N or N m / body weight)^2: only breaks the tie between the feet
    reserve_threshold: float = 1.0         # N m: a posture whose reserves exceed this is one the muscles cannot hold
    eps: float = 1e-10

    def __post_init__(self):
        if not (0 < self.friction <= 2):
            raise ValueError(f"friction coefficient must be in (0, 2], got {self.friction}")


class StaticProblem:
    """The force-sharing QP of one model and muscle set, rebuilt in place for each posture."""

    def __init__(self, model: StandingModel, muscles, settings: StaticsSettings = StaticsSettings()):
        self.model, self.muscles, self.settings = model, muscles, settings
        self.nm = len(muscles.names)
        self.nj = len(model.joint_names)
        self.nv = model.model.nv
        self.nx = self.nm + 12 + self.nj
        self.weight = model.total_mass * GRAVITY
        self._solver = None

    # variable layout: [a (nm) | wrench_R (6) | wrench_L (6) | reserves (nj)]; wrenches scaled by body weight
    def _matrices(self, z):
        m, mus, s = self.model, self.muscles, self.settings
        q = m.q_from_z(z)
        g = pin.computeGeneralizedGravity(m.model, m.model.createData(), q)
        data = m.model.createData()
        pin.computeJointJacobians(m.model, data, q)
        pin.updateFramePlacements(m.model, data)
        J = [pin.getFrameJacobian(m.model, data, m.model.getFrameId(f), pin.ReferenceFrame.LOCAL)
             for f in m.stance.sole_frames]
        R = mus.moment_arms(z)                        # (nm, nj)
        f_act, f_pas = mus.force_components(z)
        # equality: A_eq x = b_eq, all nv rows, divided by body weight (units: m)
        A = np.zeros((self.nv, self.nx))
        A[6:, :self.nm] = (R * f_act[:, None]).T / self.weight
        A[:, self.nm:self.nm + 6] = J[0].T
        A[:, self.nm + 6:self.nm + 12] = J[1].T
        A[6:, self.nm + 12:] = np.eye(self.nj) / self.weight
        b = (g - np.concatenate([np.zeros(6), R.T @ f_pas])) / self.weight
        # objective 1/2 x' P x + c' x
        area = mus.pcsa * STRESS_UNIT
        P = np.zeros(self.nx)
        P[:self.nm] = 2 * (f_act / area) ** 2
        P[self.nm:self.nm + 12] = 2 * s.wrench_weight
        P[self.nm + 12:] = 2 * s.reserve_weight                 # reserves are in N m
        c = np.zeros(self.nx)
        c[:self.nm] = 2 * f_act * f_pas / area ** 2
        # reserves enter unscaled (N m) in x; their column in A was divided by the weight above
        return A, b, P, c, g, J, R, f_act, f_pas

    def _inequalities(self):
        s, nm = self.settings, self.nm
        xb, xf, hw = self.model.stance.sole_rect
        mu = s.friction / np.sqrt(2.0)
        rows, lo, hi = [], [], []
        for k in range(2):
            o = nm + 6 * k
            fx, fy, fz, mx, my, mz = (o + i for i in range(6))

            def row(coeffs, lower=0.0, upper=np.inf):
                r = np.zeros(self.nx)
                for idx, v in coeffs:
                    r[idx] = v
                rows.append(r)
                lo.append(lower)
                hi.append(upper)
            row([(fz, 1.0)])                                     # unilateral contact
            row([(fz, mu), (fx, -1.0)]); row([(fz, mu), (fx, 1.0)])      # friction pyramid
            row([(fz, mu), (fy, -1.0)]); row([(fz, mu), (fy, 1.0)])
            row([(fz, hw), (mx, -1.0)]); row([(fz, hw), (mx, 1.0)])      # CoP inside the sole, lateral
            row([(fz, xf), (my, 1.0)]); row([(fz, -xb), (my, -1.0)])     # CoP inside the sole, fore-aft
            r_free = s.friction * hw / 3
            row([(fz, r_free), (mz, -1.0)]); row([(fz, r_free), (mz, 1.0)])
        return np.array(rows), np.array(lo), np.array(hi)

    def solve(self, z) -> dict:
        t0 = time.perf_counter()
        A, b, P, c, g, J, R, f_act, f_pas = self._matrices(z)
        G, glo, ghi = self._inequalities()
        box = np.eye(self.nx)[:self.nm]
        cons = sp.csc_matrix(np.vstack([A, G, box]))
        lower = np.concatenate([b, glo, np.zeros(self.nm)])
        upper = np.concatenate([b, ghi, np.ones(self.nm)])
        solver = osqp.OSQP()
        solver.setup(sp.diags(P).tocsc(), c, cons, lower, upper, verbose=False, eps_abs=self.settings.eps,
                     eps_rel=self.settings.eps, max_iter=200000, polishing=True, scaling=20)
        res = solver.solve()
        x = res.x
        status = str(res.info.status)
        return self._report(z, x, status, A, b, g, J, R, f_act, f_pas, time.perf_counter() - t0,
                            polished=int(getattr(res.info, "status_polish", 0)) == 1)

    def _report(self, z, x, status, A, b, g, J, R, f_act, f_pas, elapsed, polished=False) -> dict:
        nm, nj = self.nm, self.nj
        a = x[:nm]
        wrenches = x[nm:nm + 12] * self.weight       # x holds wrenches per body weight
        reserves = x[nm + 12:]
        forces = a * f_act + f_pas
        tau = J[0].T @ wrenches[:6] + J[1].T @ wrenches[6:] + np.concatenate([np.zeros(6), R.T @ forces + reserves])
        residual = float(np.max(np.abs(tau - g)))
        cops = []
        for w in (wrenches[:6], wrenches[6:]):
            fz = w[2]
            cops.append([float(-w[4] / fz), float(w[3] / fz)] if fz > 1e-9 else [np.nan, np.nan])
        at_bounds = [n for n, v in zip(self.muscles.names, a) if v < 1e-4 or v > 1 - 1e-4]
        needs = {n: float(r) for n, r in zip(self.model.joint_names, reserves) if abs(r) > self.settings.reserve_threshold}
        solved = status in ("solved", "Solve_Succeeded")
        return {
            "status": status, "solved": bool(solved and residual <= 1e-6), "polished": polished,
            "activations": dict(zip(self.muscles.names, a.tolist())),
            "muscle_forces_N": dict(zip(self.muscles.names, forces.tolist())),
            "stress_objective": float(np.sqrt(np.sum((forces / self.muscles.pcsa) ** 2))),
            "wrench_right": wrenches[:6].tolist(), "wrench_left": wrenches[6:].tolist(),
            "wrench_frame": "sole frame (LOCAL): force N then moment N m about the sole origin",
            "cop_right_m": cops[0], "cop_left_m": cops[1],
            "reserves_Nm": dict(zip(self.model.joint_names, reserves.tolist())),
            "max_reserve_Nm": float(np.max(np.abs(reserves))), "needs_reserve": needs,
            "holdable": not needs, "equilibrium_residual": residual, "activations_at_bounds": at_bounds,
            "time": elapsed,
        }


def solve_statics_ipopt(problem: StaticProblem, z) -> dict:
    """The same problem with IPOPT on the square-root objective of Eq. 4 (independent check)."""
    import casadi as ca
    A, b, P, c, g, J, R, f_act, f_pas = problem._matrices(z)
    G, glo, ghi = problem._inequalities()
    x = ca.MX.sym("x", problem.nx)
    quad = 0.5 * ca.dot(x, ca.DM(P) * x) + ca.dot(ca.DM(c), x)
    # the constant term makes the argument the full sum of squared stresses (+ penalties), never negative
    area = problem.muscles.pcsa * STRESS_UNIT
    const = float(np.sum((f_pas / area) ** 2))
    lbx = np.concatenate([np.zeros(problem.nm), -np.inf * np.ones(12 + problem.nj)])
    ubx = np.concatenate([np.ones(problem.nm), np.inf * np.ones(12 + problem.nj)])
    nlp = {"x": x, "f": ca.sqrt(quad + const), "g": ca.vertcat(ca.DM(A) @ x, ca.DM(G) @ x)}
    solver = ca.nlpsol("statics", "ipopt", nlp, {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                                                 "ipopt.tol": 1e-12})
    t0 = time.perf_counter()
    sol = solver(x0=np.r_[np.full(problem.nm, 0.1), np.zeros(12 + problem.nj)], lbx=lbx, ubx=ubx,
                 lbg=np.r_[b, glo], ubg=np.r_[b, ghi])
    xs = np.array(sol["x"]).ravel()
    return problem._report(z, xs, solver.stats()["return_status"], A, b, g, J, R, f_act, f_pas,
                           time.perf_counter() - t0)
