"""Static inverse dynamics with muscle force sharing (seed 002, Eq. 4-5), as a QP solved by OSQP.

At a posture q (zero velocity and acceleration) the closed chain is in
equilibrium when, in all generalized coordinates (floating base included),

    g(q) = J_R(q)^T w_R + J_L(q)^T w_L + [0; R(q)^T F(a)] + [0; tau_passive(q)] + [0; tau_reserve]

with g Pinocchio's generalized gravity, J the sole-frame Jacobians (LOCAL),
w the ground wrenches under each sole in its own frame (force, moment), R the
muscle moment arms (-dl/dq) and F(a) = a * F_active(q) + F_passive(q) the
rigid-tendon Hill force at zero fibre velocity, tau_passive the passive joint moments of
:mod:`posturemap.muscles.passive` -- the same the simulator applies, so the activations found here hold
the simulated body still.  Unknowns: activations a in [0, 1], both wrenches, and a reserve torque at
every joint.

Physically possible wrenches: the contact wrench cone of the rectangular sole
(:func:`posturemap.model.contact.sole_wrench_cone`; Caron, Pham & Nakamura 2015): the sums of
what the sole's four corners can transmit, each inside the friction pyramid |fx|, |fy| <= mu fz /
sqrt 2 inscribed in the cone of coefficient mu -- normal force >= 0, the centre of pressure inside
the sole, the tangential force inside the pyramid and the yaw (free) moment within bounds that
depend on both.  ``StaticsSettings(contact="legacy")`` restores posturemap <= 0.2's rows (the free
moment within mu (half_width / 3) fz, a radius no source gave), for comparison.

Objective (Eq. 4): the seed minimises sqrt(sum (F_i / A_i)^2).  The square
root is monotonic, so minimising its argument, sum (F_i/A_i)^2, has the same
minimiser, and that argument is a convex quadratic in a: a QP.  Reserve
torques carry a heavy quadratic penalty and the wrenches a tiny one (to make
the minimiser unique: with two feet on the ground the split of load between
them is otherwise not determined).  ``solve_statics_ipopt`` solves the
square root of the same objective with IPOPT as an independent check.

Co-activation (``channels``).  An implanted channel drives several muscles at once: muscle i gets
``sum_j S_ij c_j`` (capped at 1) from channel activations c in [0, 1], S the channel table's shares
(:meth:`posturemap.stimulation.channels.ChannelTable.activation_matrix`).  With a channel table the
unknowns are the channel activations (variable change a = S c, exact for the linear model above);
the cap enters as S c <= 1 on muscles with shares summing above 1 (the optimum then never needs it
clipped).  Muscles of the set that no channel drives get a = 0 (passive force only).

Reserves and holdability.  A posture is *holdable* (strict) when no joint needs a reserve above
``reserve_threshold``; *holdable by the lower limbs* when none of the muscle-driven lower-limb joints
(hip, knee, ankle, subtalar) does.  The trunk joints (``UPPER_LIMB_CARRIED``) are reported apart: no
trunk flexor is stimulated in these systems, and in walker-supported standing the arms hold the trunk.

Eq. 5 as constraints (``lower_limb_reserves = "least_largest"``, the default).  The seed imposes Eq. 5,
T_j = T_j^d, as equality constraints: no reserves at all.  Where the muscles cannot meet them the penalty
above keeps the QP solvable, but it weighs every reserve alike, so it may load a leg joint to spare the
trunk (which the arms carry).  So where the penalty leaves a lower-limb reserve above the threshold, the
posture is solved again with every lower-limb reserve bounded, |tau_j| <= b: b = threshold - margin when
some activations hold the legs (the LP of :meth:`StaticProblem.least_largest_reserve`), else the least
largest reserve t* plus the margin (Eq. 5 relaxed as little as it can be, uniformly).  The margin
(:data:`RESERVE_BOUND_MARGIN`, 0.01 N m) is numerical.  No weight is added; where the penalty already
holds the posture nothing changes.  ``"penalty"`` restores the penalty alone (posturemap <= 0.3).
"""

from __future__ import annotations

import dataclasses
import time

import casadi as ca
import numpy as np
import osqp
import pinocchio as pin
import scipy.sparse as sp

from ..config.subject import GRAVITY
from ..model.contact import CONTACT_MODELS, sole_wrench_cone
from ..model.standing import StandingModel
from .passive import PassiveJoints
from .stable_statics import (ForceSharing, StabilityError, StabilityReport, StabilityRequirement,
                             StiffnessOfSolution, reserve_deflection_bound, solve_stable)
from .stiffness import BodyStiffness


STRESS_UNIT = 1e6  # Pa: stresses enter the objective in MPa so all terms are of order one
# joints whose reserves the upper limbs carry through the walker (no stimulated trunk flexor)
UPPER_LIMB_CARRIED = ("trunk_flexion", "trunk_bending")
LOWER_LIMB_RESERVES = ("least_largest", "penalty")
# N m: the bound on the lower-limb reserves keeps this much inside the threshold, or this much above the least
# largest reserve where that exceeds it (a numerical margin, so that OSQP's feasible set is never a single point)
RESERVE_BOUND_MARGIN = 0.01


def coupling_matrix(channels, muscle_names) -> tuple[np.ndarray, tuple]:
    """(S, channel names): shares of the channels that drive at least one of ``muscle_names``."""
    S = np.asarray(channels.activation_matrix(tuple(muscle_names)), dtype=float)
    keep = np.any(S > 0, axis=0)
    return S[:, keep], tuple(n for n, k in zip(channels.names, keep) if k)


@dataclasses.dataclass(frozen=True)
class StaticsSettings:
    friction: float = 0.8                  # shoe on floor
    # Reserve penalty per (N m)^2 against muscle stress in MPa^2: one fully active muscle at 0.3 MPa
    # costs 0.09, a 1-N m reserve costs 10 (over 100 times more), so reserves appear only where
    # the muscles cannot do the job.  Much heavier weights gain nothing in the activations but make
    # the QP so ill-conditioned (cond > 1e14) that OSQP stops far from the optimum.
    reserve_weight: float = 10.0
    wrench_weight: float = 1e-4            # per (wrench / body weight)^2: only breaks the tie between the feet
    reserve_threshold: float = 1.0         # N m: a posture whose reserves exceed this is one the muscles cannot hold
    eps: float = 1e-9
    contact: str = "surface"               # the sole's wrench cone (posturemap.model.contact): "surface" or "legacy"
    # How the lower-limb reserves enter (module docstring, "Eq. 5 as constraints"): "least_largest" bounds them
    # where the penalty alone leaves one above the threshold; "penalty" is posturemap <= 0.3 (the penalty only)
    lower_limb_reserves: str = "least_largest"
    # Stability-aware force sharing (posturemap.muscles.stable_statics): the least stress with the least
    # eigenvalue of the body's stiffness >= the margin of the requirement below (the default), or "unconstrained"
    # (Eq. 4-5 alone, the comparison row).  Requirement: the moments left to the arms (up to reserve_threshold)
    # and the disturbance move the posture by at most the tolerance (StabilityRequirement, its sources)
    force_sharing: ForceSharing = ForceSharing.STABILITY_AWARE
    stability_tolerance_deg: float = StabilityRequirement.tolerance_deg
    stability_disturbance_Nm: float = StabilityRequirement.disturbance_Nm

    @property
    def stability(self) -> StabilityRequirement:
        return StabilityRequirement(self.stability_tolerance_deg, self.stability_disturbance_Nm,
                                    self.reserve_threshold)

    def __post_init__(self):
        try:
            object.__setattr__(self, "force_sharing", ForceSharing(self.force_sharing))
        except ValueError:
            raise ValueError(f"unknown force_sharing {self.force_sharing!r}; choose one of "
                             f"{', '.join(f.value for f in ForceSharing)}") from None
        self.stability                       # validates the requirement's numbers
        if not (0 < self.friction <= 2):
            raise ValueError(f"friction coefficient must be in (0, 2], got {self.friction}")
        if self.contact not in CONTACT_MODELS:
            raise ValueError(f"unknown contact model {self.contact!r}; models: {', '.join(CONTACT_MODELS)}")
        if self.lower_limb_reserves not in LOWER_LIMB_RESERVES:
            raise ValueError(f"unknown lower_limb_reserves {self.lower_limb_reserves!r}; "
                             f"choose one of {', '.join(LOWER_LIMB_RESERVES)}")


class StaticProblem:
    """The force-sharing QP of one model and muscle set, assembled for each posture.

    Variables y = [a (nm) | w_R / W (6) | w_L / W (6)] (wrenches per body
    weight W, so every variable is of order one).  The reserve torques are
    not variables: the joint rows of the equilibrium give them,
    tau_r = g_j - J_j^T w - R^T F(a), and their heavy penalty enters the
    objective as w_r |tau_r|^2.  Only the six floating-base rows (which
    neither muscles nor reserves can act on: the whole body's equilibrium on
    its feet) remain as equality constraints.  This elimination keeps the QP
    small and well conditioned for OSQP (the formulation with reserves as
    variables and 20 equality rows needed thousands of ADMM iterations).

    With ``channels`` (a channel table: ``names`` and ``activation_matrix(muscle_names)``, e.g.
    :class:`posturemap.muscles.activation_map.ChannelCoupling` or the stimulator's ChannelTable) the
    solver's unknowns are x = [c | w_R / W | w_L / W], c the activations of the channels that drive any
    of the muscles, and y = T x with T = diag(S, I); results report both a and c.
    """

    def __init__(self, model: StandingModel, muscles, settings: StaticsSettings = StaticsSettings(),
                 passive: PassiveJoints = PassiveJoints(), theta_ref=None, channels=None, support=None):
        # ``support``: z -> the supports' stiffness (nz x nz, N m/rad; the simulation layer's
        # posturemap.simulation.stability.support_matrix), part of the body's stiffness; None: no support
        # ``theta_ref``: the joint angles the passive tone (our assumption, off by default) acts about: the
        # simulator's neutral posture; needed only when ``passive`` has a tone
        if passive.tone and theta_ref is None:
            raise ValueError("a passive model with a joint tone needs theta_ref (the neutral joint angles)")
        self.model, self.muscles, self.settings, self.passive = model, muscles, settings, passive
        self.theta_ref = None if theta_ref is None else np.asarray(theta_ref, dtype=float)
        self.support = support
        self.body = BodyStiffness(model, muscles, passive)
        self.nm = len(muscles.names)
        self.nj = len(model.joint_names)
        self.nv = model.model.nv
        self.ny = self.nm + 12
        self.weight = model.total_mass * GRAVITY
        self._data = model.model.createData()
        self._G, self._glo, self._ghi = self._inequalities()
        # ``channels``: a ChannelTable; then the unknowns are channel activations x = [c | w], y = T x
        self.channels = channels
        if channels is None:
            self.S, self.channel_names = np.eye(self.nm), ()
        else:
            self.S, self.channel_names = coupling_matrix(channels, muscles.names)
            if self.S.shape[1] == 0:
                raise ValueError(f"no channel of the table drives any of the muscles {muscles.names}")
        self.na = self.S.shape[1]
        self.nx = self.na + 12
        self._T = np.zeros((self.ny, self.nx))
        self._T[:self.nm, :self.na] = self.S
        self._T[self.nm:, self.na:] = np.eye(12)
        capped = self.S.sum(axis=1) > 1 + 1e-12
        self._cap = self._T[:self.nm][capped]         # rows S c <= 1 where shares could exceed full activation

    def _matrices(self, z):
        """Quadratic objective 1/2 y'Hy + h'y + const, base equality, and the reserve map."""
        m, mus, s = self.model, self.muscles, self.settings
        q = m.q_from_z(z)
        data = self._data
        g = pin.computeGeneralizedGravity(m.model, data, q).copy()
        pin.computeJointJacobians(m.model, data, q)
        pin.updateFramePlacements(m.model, data)
        J = [pin.getFrameJacobian(m.model, data, m.model.getFrameId(f), pin.ReferenceFrame.LOCAL).copy()
             for f in m.stance.sole_frames]
        R = mus.moment_arms(z)                        # (nm, nj) m
        f_act, f_pas = mus.force_components(z)        # N
        nm, W = self.nm, self.weight
        # generalized force of everything but the reserves: K y + k0  (nv rows, N or N m)
        K = np.zeros((self.nv, self.ny))
        K[6:, :nm] = (R * f_act[:, None]).T
        K[:, nm:nm + 6] = J[0].T * W
        K[:, nm + 6:] = J[1].T * W
        theta = np.asarray(z, dtype=float)[6:]
        tau_pas = self.passive.moments(m.joint_names, theta, None, self.theta_ref if self.theta_ref is not None else theta)
        k0 = np.concatenate([np.zeros(6), R.T @ f_pas + tau_pas])
        # reserves: tau_r = (g - K y - k0) on the joint rows
        Kj, rj = K[6:], (g - k0)[6:]
        area = mus.pcsa * STRESS_UNIT
        Ds = np.zeros((nm, self.ny))
        Ds[:, :nm] = np.diag(f_act / area)
        ds = f_pas / area
        H = 2 * (Ds.T @ Ds + s.reserve_weight * Kj.T @ Kj)
        H[nm:, nm:] += 2 * s.wrench_weight * np.eye(12)
        h = 2 * (Ds.T @ ds - s.reserve_weight * Kj.T @ rj)
        const = float(ds @ ds + s.reserve_weight * rj @ rj)
        Aeq, beq = K[:6] / W, (g - k0)[:6] / W
        return dict(H=H, h=h, const=const, Aeq=Aeq, beq=beq, K=K, k0=k0, g=g, Kj=Kj, rj=rj, R=R,
                    f_act=f_act, f_pas=f_pas, tau_passive=tau_pas)

    def _inequalities(self):
        """Rows G y >= 0: each sole's wrench inside its contact wrench cone (the rows act on w / W alike)."""
        s, nm = self.settings, self.nm
        cone = sole_wrench_cone(self.model.stance.sole_rect, s.friction, s.contact)
        G = np.zeros((2 * len(cone), self.ny))
        for k in range(2):
            G[k * len(cone):(k + 1) * len(cone), nm + 6 * k:nm + 6 * k + 6] = cone
        return G, np.zeros(len(G)), np.full(len(G), np.inf)

    def _qp(self, z, reserve_bound=None):
        """The QP in the solver's unknowns x (y = T x): objective, and constraints lo <= A x <= hi.

        Rows of A: the 6 base equalities, the contact inequalities, the cap rows S c <= 1, with
        ``reserve_bound`` (N m) the rows |tau_j| <= reserve_bound on the lower-limb joints, then the
        box 0 <= x_a <= 1 on the (muscle or channel) activations (last: ``solve_statics_ipopt`` makes it bounds)."""
        M = self._matrices(z)
        T = self._T
        H, h = T.T @ M["H"] @ T, T.T @ M["h"]
        box = np.eye(self.nx)[:self.na]
        ncap = len(self._cap)
        legs = np.array([j not in UPPER_LIMB_CARRIED for j in self.model.joint_names])
        if reserve_bound is None:
            R, rlo, rhi = np.zeros((0, self.nx)), np.zeros(0), np.zeros(0)
        else:                                      # tau = rj - Kj T x within +-b  <=>  rj - b <= Kj T x <= rj + b
            R, rj = (M["Kj"] @ T)[legs], M["rj"][legs]
            rlo, rhi = rj - reserve_bound, rj + reserve_bound
        A = np.vstack([M["Aeq"] @ T, self._G @ T, self._cap, R, box])
        lo = np.concatenate([M["beq"], self._glo, np.full(ncap, -np.inf), rlo, np.zeros(self.na)])
        hi = np.concatenate([M["beq"], self._ghi, np.ones(ncap), rhi, np.ones(self.na)])
        return M, H, h, A, lo, hi

    def solve(self, z) -> dict:
        """Force sharing at posture ``z`` (:meth:`solve_unconstrained`), then -- with ``force_sharing =
        "stability_aware"``, the default -- the least stress that also keeps the body's stiffness above the
        requirement's margin (:func:`posturemap.muscles.stable_statics.solve_stable`), with the same lower-limb
        reserve bound.  Every result carries ``stiffness`` (:class:`StabilityReport` as a dict)."""
        z = np.asarray(z, dtype=float)
        out = self.solve_unconstrained(z)
        x0 = out["_x"]
        if not out["solved"]:
            out.pop("_x")
            return out
        s = self.settings
        M = self._matrices(z)
        support = None if self.support is None else self.support(z)
        stiff = StiffnessOfSolution(self.body.terms(z, support), self, M)
        x, info = x0, {"iterations": 0}
        if s.force_sharing == ForceSharing.STABILITY_AWARE:
            try:
                x1, info = solve_stable(self, z, out, x0, out["reserve_bound_Nm"], stiff, s.stability)
            except StabilityError as exc:       # reported, never silent: the unconstrained solution stands
                x1, info = None, {"iterations": 0, "failed": str(exc)}
            new = None if x1 is None else self._stable_report(z, x1, x0, out, info, stiff, M)
            if new is not None and new["solved"]:
                out, x = new, x1
            elif new is not None:
                info = {"iterations": 0, "failed": f"the stable solution did not check: {new['status']}"}
        out.pop("_x", None)
        if "failed" in info:
            out["stability_failure"] = info["failed"]
        return self._with_stiffness(out, x, stiff, int(info["iterations"]))

    def _stable_report(self, z, x1, x0, first, info, stiff, M) -> dict:
        """The report of the stability-aware unknowns ``x1``, the unconstrained solution ``first`` beside."""
        t0 = time.perf_counter()
        new = self._report(z, self._T @ x1, "solved", M, info.get("time", 0.0), x=x1)
        last = "osqp" if info["status"] == "solved" else info["status"]      # an IPOPT fallback says so
        new["solver"] = f"{last} (stability cutting planes, {info['n_cuts']} cuts, {info['iterations']} QPs)"
        new.update({k: first[k] for k in ("reserve_bound_Nm", "least_largest_reserve_Nm", "penalty_solution")
                    if k in first})
        new["unconstrained_solution"] = {"activations": first["activations"], "stress_norm_Pa": first["stress_norm_Pa"],
                                         "max_reserve_Nm": first["max_reserve_Nm"],
                                         "min_eigenvalue_Nm_per_rad": float(stiff.eig(x0)[0][0])}
        new["time"] += first["time"] + time.perf_counter() - t0
        new.pop("_x", None)
        return new

    def _with_stiffness(self, out: dict, x, stiff, iterations: int) -> dict:
        """``out`` with its ``stiffness`` (:class:`StabilityReport`), ``stable`` and ``meets_stability_margin``."""
        s, req = self.settings, self.settings.stability
        xc = np.asarray(x, float).copy()
        xc[:self.na] = np.clip(xc[:self.na], 0.0, 1.0)       # the reported (clipped) activations' stiffness
        w, V = stiff.eig(xc)
        mode = stiff.terms.basis[self.nv - self.nj:] @ V[:, 0]
        mode = mode * np.sign(mode[int(np.argmax(np.abs(mode)))])
        reserves = [out["reserves_Nm"][j] for j in self.model.joint_names]
        trunk = max((abs(out["reserves_Nm"][j]) for j in UPPER_LIMB_CARRIED if j in out["reserves_Nm"]), default=0.0)
        report = StabilityReport(
            min_eigenvalue_Nm_per_rad=float(w[0]), mode={j: float(v) for j, v in zip(self.model.joint_names, mode)},
            margin_Nm_per_rad=req.margin, meets_margin=bool(w[0] >= req.margin - 0.01),
            shortfall_Nm_per_rad=float(max(req.margin - w[0], 0.0)), iterations=iterations,
            reserve_deflection_bound_deg=reserve_deflection_bound(stiff.terms, reserves, float(w[0])),
            eigenvalues_Nm_per_rad=tuple(float(v) for v in w),
            trunk_held_by="muscles" if trunk <= s.reserve_threshold else f"arms ({trunk:.2f} N m)")
        out["stiffness"] = report.to_dict()
        out["stable"] = bool(w[0] > 0)
        out["meets_stability_margin"] = report.meets_margin
        return out

    def solve_unconstrained(self, z) -> dict:
        """Force sharing at posture ``z``.  With ``lower_limb_reserves = "least_largest"`` (the default), a
        posture where the penalty leaves a lower-limb reserve above the threshold is solved again with every
        lower-limb reserve bounded by b = max(threshold - margin, t* + margin), t* the least largest reserve any
        activations allow (:meth:`least_largest_reserve`): Eq. 5 as constraints, as far as the muscles can meet
        them.  Where the penalty alone holds the posture the bound is not needed (and would not bind)."""
        out = self._solve(z)
        s = self.settings
        out["reserve_bound_Nm"] = None
        if s.lower_limb_reserves == "penalty" or not out["solved"] or out["holdable_lower_limb"]:
            return out
        lp = self.least_largest_reserve(z)
        if not lp["solved"]:
            raise RuntimeError(f"the least-largest-reserve LP failed at a posture the QP solved: {lp['status']}")
        bound = max(s.reserve_threshold - RESERVE_BOUND_MARGIN, lp["bound_Nm"] + RESERVE_BOUND_MARGIN)
        bounded = self._solve(z, bound)
        bounded["reserve_bound_Nm"] = bound
        bounded["least_largest_reserve_Nm"] = lp["bound_Nm"]
        bounded["penalty_solution"] = {"max_reserve_Nm": out["max_reserve_Nm"],
                                       "max_lower_limb_reserve_Nm": max(abs(v) for j, v in out["reserves_Nm"].items()
                                                                        if j not in UPPER_LIMB_CARRIED),
                                       "needs_reserve": out["needs_reserve"]}
        return bounded

    def _solve(self, z, reserve_bound=None) -> dict:
        t0 = time.perf_counter()
        M, H, h, A, lo, hi = self._qp(z, reserve_bound)
        solver = osqp.OSQP()
        solver.setup(sp.csc_matrix(np.triu(H)), h, sp.csc_matrix(A), lo, hi, verbose=False,
                     eps_abs=self.settings.eps, eps_rel=self.settings.eps, max_iter=50000, polishing=True,
                     polish_refine_iter=5)
        res = solver.solve(raise_error=False)
        status = str(res.info.status)
        x = res.x if res.x is not None and np.all(np.isfinite(res.x)) else np.full(self.nx, np.nan)
        y = self._T @ x
        out = self._report(z, y, status, M, time.perf_counter() - t0,
                           polished=int(getattr(res.info, "status_polish", 0)) == 1, iterations=int(res.info.iter),
                           x=x)
        out["solver"] = "osqp"
        if status != "solved":
            # ADMM can stall at 1e-9 near active bounds; the same problem by IPOPT (Eq. 4's square root),
            # reported as such -- never a silent substitute
            ref = solve_statics_ipopt(self, z, reserve_bound, keep_unknowns=True)
            ref["solver"] = f"ipopt (osqp: {status})"
            if ref["solved"]:
                return ref
        return out

    def least_largest_reserve(self, z, joints=None) -> dict:
        """The least possible largest |reserve| over ``joints`` (default: every joint but the trunk's,
        :data:`UPPER_LIMB_CARRIED`) at posture ``z``, whatever the activations and ground wrenches the QP allows
        (its equilibrium rows, wrench cones, caps and activation bounds), the other joints' reserves free: a linear
        programme (SciPy's HiGHS).  It says how far a posture the QP flags is from holdable: the QP weighs every
        reserve alike, so it may load a leg joint to spare the trunk.  ``bound_Nm`` <= ``reserve_threshold``: some
        activation pattern holds the posture with the lower limbs."""
        from scipy.optimize import linprog
        names = self.model.joint_names
        joints = tuple(j for j in names if j not in UPPER_LIMB_CARRIED) if joints is None else tuple(joints)
        unknown = sorted(set(joints) - set(names))
        if unknown or not joints:
            raise ValueError(f"unknown or no joints {unknown or joints}; the model's: {', '.join(names)}")
        M, _, _, A, lo, hi = self._qp(np.asarray(z, dtype=float))
        rows = np.array([j in joints for j in names])
        Kj, rj = (M["Kj"] @ self._T)[rows], M["rj"][rows]          # reserves tau = rj - Kj x on those rows
        nx, ones = self.nx, np.ones((int(rows.sum()), 1))
        eq = np.isclose(lo, hi)
        up, down = np.isfinite(hi) & ~eq, np.isfinite(lo) & ~eq

        def pad(B):                                                # rows without t (the bound variable)
            return np.hstack([B, np.zeros((len(B), 1))])
        r = linprog(np.r_[np.zeros(nx), 1.0],
                    A_ub=np.vstack([np.hstack([-Kj, -ones]), np.hstack([Kj, -ones]), pad(A[up]), pad(-A[down])]),
                    b_ub=np.concatenate([-rj, rj, hi[up], -lo[down]]), A_eq=pad(A[eq]), b_eq=lo[eq],
                    bounds=[(None, None)] * nx + [(0, None)], method="highs")
        if not r.success:
            return {"solved": False, "status": str(r.message), "bound_Nm": None, "joints": list(joints)}
        x = r.x[:nx]
        tau = rj - Kj @ x
        return {"solved": True, "status": str(r.message), "bound_Nm": float(r.x[-1]), "joints": list(joints),
                "reserves_Nm": dict(zip(joints, tau.tolist())),
                "holdable": bool(r.x[-1] <= self.settings.reserve_threshold)}

    def _report(self, z, y, status, M, elapsed, polished=False, iterations=-1, x=None) -> dict:
        nm, W = self.nm, self.weight
        raw = y[:nm]
        # ADMM meets the box 0 <= a <= 1 only to its tolerance (1e-7 at times): the reported activations are
        # clipped, and the reserves and forces are those of the clipped activations, so that the posture is
        # an exact equilibrium of the body the simulator integrates with these activations (tests/test_one_body.py)
        y = np.concatenate([np.clip(raw, 0.0, 1.0), y[nm:]]) if np.all(np.isfinite(y)) else y
        a = y[:nm]
        wrenches = y[nm:] * W
        reserves = M["rj"] - M["Kj"] @ y
        forces = a * M["f_act"] + M["f_pas"]
        total = M["K"] @ y + M["k0"] + np.concatenate([np.zeros(6), reserves])
        residual = float(np.max(np.abs(total - M["g"])))
        G_viol = float(np.max(self._glo - self._G @ y)) if np.all(np.isfinite(y)) else np.inf
        cops = []
        for w in (wrenches[:6], wrenches[6:]):
            fz = w[2]
            cops.append([float(-w[4] / fz), float(w[3] / fz)] if fz > 1e-9 else [np.nan, np.nan])
        at_bounds = [n for n, v in zip(self.muscles.names, a) if v < 1e-4 or v > 1 - 1e-4]
        needs = {n: float(r) for n, r in zip(self.model.joint_names, reserves)
                 if abs(r) > self.settings.reserve_threshold}
        solved = (status in ("solved", "Solve_Succeeded") and residual <= 1e-6 and G_viol <= 1e-6
                  and bool(np.all((raw >= -1e-6) & (raw <= 1 + 1e-6))))
        lower_limb = {j: r for j, r in needs.items() if j not in UPPER_LIMB_CARRIED}
        channel = {} if x is None or not self.channel_names else dict(zip(self.channel_names,
                                                                          np.clip(x[:self.na], 0, 1).tolist()))
        stress = float(np.sqrt(np.sum((forces / self.muscles.pcsa) ** 2))) if solved else np.nan
        return {
            "status": status, "solved": bool(solved), "polished": polished, "iterations": iterations,
            "activations": dict(zip(self.muscles.names, np.clip(a, 0, 1).tolist())),
            "muscle_forces_N": dict(zip(self.muscles.names, forces.tolist())),
            "stress_norm_Pa": stress,
            "wrench_right": wrenches[:6].tolist(), "wrench_left": wrenches[6:].tolist(),
            "wrench_frame": "sole frame (LOCAL): force N then moment N m about the sole origin",
            "cop_right_m": cops[0], "cop_left_m": cops[1],
            "reserves_Nm": dict(zip(self.model.joint_names, reserves.tolist())),
            "passive_moments_Nm": dict(zip(self.model.joint_names, M["tau_passive"].tolist())),
            "max_reserve_Nm": float(np.max(np.abs(reserves))), "needs_reserve": needs,
            "holdable": bool(solved and not needs), "holdable_lower_limb": bool(solved and not lower_limb),
            "channel_activations": channel, "equilibrium_residual": residual, "_x": x,
            "contact_violation": G_viol, "activations_at_bounds": at_bounds, "time": elapsed,
        }


def solve_statics_ipopt(problem: StaticProblem, z, reserve_bound=None, keep_unknowns: bool = False) -> dict:
    """The same problem solved with IPOPT on the square root of the objective (Eq. 4), as a check
    (``reserve_bound``: the lower-limb reserves bounded, as :meth:`StaticProblem.solve` may ask)."""
    M, H, h, A, lo, hi = problem._qp(z, reserve_bound)
    na = problem.na
    rows = A.shape[0] - na                  # everything but the box, which becomes bounds on x
    y = ca.SX.sym("x", problem.nx)
    quad = 0.5 * ca.dot(y, ca.DM(H) @ y) + ca.dot(ca.DM(h), y) + M["const"]
    g = ca.DM(A[:rows]) @ y
    lbg, ubg = lo[:rows], hi[:rows]
    lbx = np.r_[np.zeros(na), np.full(12, -np.inf)]
    ubx = np.r_[np.ones(na), np.full(12, np.inf)]
    solver = ca.nlpsol("statics", "ipopt", {"x": y, "f": ca.sqrt(quad), "g": g},
                       {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.tol": 1e-10,
                        "ipopt.max_iter": 3000, "ipopt.mu_strategy": "adaptive"})
    # start with each foot carrying half the body weight under its sole origin
    y0 = np.r_[np.full(na, 0.1), [0, 0, 0.5, 0, 0, 0] * 2]
    t0 = time.perf_counter()
    sol = solver(x0=y0, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
    xs = np.array(sol["x"]).ravel()
    out = problem._report(z, problem._T @ xs, solver.stats()["return_status"], M, time.perf_counter() - t0, x=xs)
    if not keep_unknowns:          # the solver's unknowns, which StaticProblem.solve needs
        out.pop("_x")
    return out
