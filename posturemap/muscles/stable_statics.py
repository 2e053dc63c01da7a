"""Stability-aware force sharing: the least activation that balances a posture and keeps it stiff enough.

The statics (:mod:`posturemap.muscles.statics`, seed 002 Eq. 4-5) find the least muscle stress that balances
gravity at a posture; nothing there asks the posture to be stable.  Here the same objective is minimised with
one more condition: the least eigenvalue of the body's stiffness on the closed chain's motion subspace
(:class:`~posturemap.muscles.stiffness.BodyStiffness`, the supports' springs included) is at least a margin m.

The margin's requirement (OUR DESIGN REQUIREMENT, stated before it was run; :class:`StabilityRequirement`).
The static loads the stimulated muscles do not carry must not move the posture by more than a tolerance
delta.  A static generalized force f moves the posture by dtheta = Z (Z^T K Z)^-1 Z^T f on the motion subspace
(Z: the orthonormal joint-motion basis of :mod:`posturemap.muscles.stiffness`), so |dtheta| <= |f| / lambda_min
and |dtheta| <= delta holds for every such load when lambda_min >= m = (r + d) / delta, with

* r = 1 N m: the moments the statics may leave to the arms at a posture they count as holdable (the reserve
  threshold, ``StaticsSettings.reserve_threshold``; in the simulation no joint torque supplies them, the
  body deflects until the supports' springs do);
* d = 3.98 N m: a disturbance from seed 000's reaching task (Methods B): the subject held a 1-kg jar in the
  free hand, moving it 6 in forward from 10 in in front of the shoulder; its weight at the 16-in (0.406 m)
  reach, about the trunk and hips below the shoulder, is 1 kg x 9.80665 m/s^2 x 0.406 m = 3.98 N m;
* delta = 2 deg: issue 29's expectation of the stimulated body (within 2 deg of its posture).

So m = (1 + 3.98) / (2 pi / 180) = 143 N m/rad.  The bound is conservative (the load taken along the softest
mode).  The arms' springs (seed 002's Table, the paper's gains) and the walker's torso spring enter K as the
simulation models them; the muscles have no short-range stiffness (the simulator's do not either).

Solution: the feasible set {x : lambda_min(Z^T K(x) Z) >= m} is convex, because K is affine in the unknowns
x = [activations | ground wrenches] at a fixed posture (the activations through the muscles' terms, the
wrenches through the sole multipliers of the chain's geometric stiffness) and lambda_min of an affine matrix
is concave.  A cutting-plane method (Kelley 1960, J SIAM 8:703) solves it as a sequence of convex QPs (OSQP):
at each iterate, every eigenpair (mu_i, v_i) of Z^T K Z below m + ``window`` adds the cut
v_i^T Z^T K(x) Z v_i >= m - s (valid: v^T A v >= lambda_min(A) for a unit v; its gradient in x is
v^T (dK/dx) v), and the QP is solved again, until lambda_min >= m - s - ``tol``.  The slack s >= 0 carries an
exact-penalty weight (:data:`SLACK_WEIGHT`): where the muscles cannot reach m, the solution is the stiffest
they can make the posture (s > 0 is reported).  Reserves may not buy stiffness: every joint's reserve stays
within max(threshold - 0.01 N m, its value in the unconstrained solution + 0.01 N m).
"""

from __future__ import annotations

import dataclasses
import enum
import time

import numpy as np
import osqp
import scipy.sparse as sp

from ..infra.errors import PosturemapError

DEG = np.pi / 180.0
REACH_DISTURBANCE_NM = 1.0 * 9.80665 * 16 * 0.0254   # seed 000: 1-kg jar at 10 + 6 in in front of the shoulder
# exact-penalty weight of the stiffness shortfall s, objective units per N m/rad: a 1-N m/rad shortfall costs as much
# as 100 reserves of 1 N m (10 each, StaticsSettings.reserve_weight), far above any activation cost (a fully active
# muscle at 0.3 MPa costs 0.09), so the margin is met wherever the muscles can meet it
SLACK_WEIGHT = 1e3
RESERVE_SLACK_NM = 0.01         # N m: how far a reserve may exceed its unconstrained value (numerical)


class ForceSharing(enum.StrEnum):
    """How the statics share the load among the muscles: ``stability_aware`` (the default: least stress with the
    stiffness margin) or ``unconstrained`` (seed 002's Eq. 4-5 alone: the comparison row)."""
    STABILITY_AWARE = "stability_aware"
    UNCONSTRAINED = "unconstrained"


class StabilityError(PosturemapError, RuntimeError):
    """The stability-aware force sharing failed at a posture (a QP the cutting planes built did not solve)."""


@dataclasses.dataclass(frozen=True)
class StabilityRequirement:
    """The margin's requirement (module docstring): loads ``reserve_Nm`` + ``disturbance_Nm`` move the posture by at
    most ``tolerance_deg``; ``margin`` = (r + d) / delta in N m/rad."""
    tolerance_deg: float = 2.0
    disturbance_Nm: float = REACH_DISTURBANCE_NM
    reserve_Nm: float = 1.0

    def __post_init__(self):
        if not (np.isfinite(self.tolerance_deg) and self.tolerance_deg > 0):
            raise ValueError(f"the tolerance must be > 0 deg, got {self.tolerance_deg}")
        for name in ("disturbance_Nm", "reserve_Nm"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be >= 0 N m, got {v}")

    @property
    def margin(self) -> float:
        return (self.reserve_Nm + self.disturbance_Nm) / (self.tolerance_deg * DEG)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self) | {"margin_Nm_per_rad": self.margin}


@dataclasses.dataclass(frozen=True)
class StabilityReport:
    """The stiffness of one statics solution: least eigenvalue (N m/rad) and its mode (joint components of the
    unit joint motion), whether the margin is met, the shortfall s, the cutting-plane iterations, and the
    bound on the deflection the solution's own reserves cause, |Z^T r| / lambda_min (deg; None if unstable)."""
    min_eigenvalue_Nm_per_rad: float
    mode: dict
    margin_Nm_per_rad: float
    meets_margin: bool
    shortfall_Nm_per_rad: float
    iterations: int
    reserve_deflection_bound_deg: float | None
    eigenvalues_Nm_per_rad: tuple = ()
    trunk_held_by: str = ""

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["eigenvalues_Nm_per_rad"] = list(self.eigenvalues_Nm_per_rad)
        return d


class StiffnessOfSolution:
    """K(x) = K0 + sum_j x_j D_j on the motion subspace of one posture, x the statics' solver unknowns
    (:class:`~posturemap.muscles.statics.StaticProblem`: channel or muscle activations, then the two sole wrenches
    per body weight).  Built from the posture's :class:`~posturemap.muscles.stiffness.StiffnessTerms` and the
    statics matrices: the activations enter through the muscles' terms A_i (a = S c), the wrenches through the
    sole multipliers lambda(w) balancing gravity and the joint torques they leave (all of them: muscles,
    passive moments and reserves; their sum on the joint rows is g_j - (J^T w)_j)."""

    def __init__(self, terms, problem, M):
        nm, nx, na = problem.nm, problem.nx, problem.na
        nb = terms.z.size - len(terms.joint_names)
        Z = terms.basis
        red = lambda K: Z.T @ K @ Z                                 # noqa: E731
        curv = np.stack([red(C) for C in terms.curvature])           # (12, n, n)
        P = np.linalg.pinv(terms.jacobian.T)                          # lambda = -P Q
        # Q(w) = gravity + every joint torque: on the joint rows -g_j + (g_j - (J^T W w)_j) = -(J^T W w)_j
        q0 = np.r_[terms.gravity_force[:nb], np.zeros(len(terms.joint_names))]
        Mw = np.zeros((terms.z.size, 12))
        Mw[nb:] = -M["K"][6:, nm:]                                    # -(J^T W) on the joint rows
        lam0, Lw = -P @ q0, -P @ Mw
        K0 = red(terms.gravity + terms.passive + terms.muscle_constant + terms.support)
        K0 = K0 - np.tensordot(lam0, curv, axes=1)
        Ai = np.stack([red(A) for A in terms.muscle_per_activation])  # (nm, n, n)
        D = np.zeros((nx, *K0.shape))
        D[:na] = np.tensordot(problem.S.T, Ai, axes=1)
        D[na:] = -np.tensordot(Lw.T, curv, axes=1)
        self.K0, self.D = 0.5 * (K0 + K0.T), 0.5 * (D + D.transpose(0, 2, 1))
        self.terms = terms

    def matrix(self, x) -> np.ndarray:
        return self.K0 + np.tensordot(np.asarray(x, float), self.D, axes=1)

    def eig(self, x):
        return np.linalg.eigh(self.matrix(x))

    def cut(self, v) -> tuple[np.ndarray, float]:
        """(g, c): v^T K(x) v = g . x + c."""
        return np.einsum("i,jik,k->j", v, self.D, v), float(v @ self.K0 @ v)


def _ipopt_qp(H_upper, h, A, lo, hi, x0, osqp_status: str):
    """min 1/2 x'Hx + h'x s.t. lo <= A x <= hi by IPOPT (``H_upper``: the upper triangle OSQP takes)."""
    import casadi as ca
    H = H_upper + np.triu(H_upper, 1).T
    x = ca.SX.sym("x", len(h))
    f = 0.5 * ca.dot(x, ca.DM(H) @ x) + ca.dot(ca.DM(h), x)
    solver = ca.nlpsol("stable_statics", "ipopt", {"x": x, "f": f, "g": ca.DM(A) @ x},
                       {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.tol": 1e-10,
                        "ipopt.max_iter": 3000})
    sol = solver(x0=x0, lbg=np.where(np.isfinite(lo), lo, -1e20), ubg=np.where(np.isfinite(hi), hi, 1e20))
    status = solver.stats()["return_status"]
    if status not in ("Solve_Succeeded", "Solved_To_Acceptable_Level"):
        raise StabilityError(f"a stability cutting-plane QP solved neither by OSQP ({osqp_status}) nor IPOPT ({status})")
    return np.array(sol["x"]).ravel(), f"ipopt (osqp: {osqp_status})"


def reserve_deflection_bound(terms, reserves, lam_min: float) -> float | None:
    """|Z^T r| / lambda_min in degrees: the bound on how far the reserves (N m, joint order) move the posture
    (None where lambda_min <= 0)."""
    if lam_min <= 0:
        return None                     # unstable: no bound (JSON has no infinity)
    nb = terms.z.size - len(terms.joint_names)
    f = terms.basis[nb:].T @ np.asarray(reserves, float)
    return float(np.linalg.norm(f) / lam_min / DEG)


def solve_stable(problem, z, first: dict, x0, reserve_bound, stiffness: StiffnessOfSolution,
                 requirement: StabilityRequirement, max_iter: int = 60, window: float = 5.0,
                 tol: float = 0.01) -> tuple[np.ndarray | None, dict]:
    """The cutting-plane loop of the module docstring from the unconstrained solution ``first`` (its unknowns
    ``x0``), with the lower-limb ``reserve_bound`` of that solution.  Returns (x, info); x is None when the margin
    already holds at ``x0`` (nothing to do)."""
    m = requirement.margin
    w, V = stiffness.eig(x0)
    info = {"iterations": 0, "shortfall": 0.0, "status": "margin met by the unconstrained solution"}
    if w[0] >= m - tol:
        return None, info
    M, H, h, A, lo, hi = problem._qp(z, reserve_bound)
    nx = problem.nx
    names = problem.model.joint_names
    r0 = np.array([first["reserves_Nm"][j] for j in names])
    b = np.maximum(problem.settings.reserve_threshold - RESERVE_SLACK_NM, np.abs(r0) + RESERVE_SLACK_NM)
    Rj, rj = M["Kj"] @ problem._T, M["rj"]                       # reserves tau = rj - Rj x
    # the QP in [x | s]: objective + SLACK_WEIGHT s; rows: the statics', the reserve bounds, s >= 0, the cuts
    # a small quadratic on s keeps OSQP's ADMM well posed (0.5 s^2 against SLACK_WEIGHT s: the same minimiser to
    # within 1e-3 of SLACK_WEIGHT per N m/rad)
    Hs = sp.block_diag([sp.csc_matrix(np.triu(H)), sp.csc_matrix([[1.0]])], format="csc")
    hs = np.r_[h, SLACK_WEIGHT]
    base = np.vstack([np.hstack([A, np.zeros((len(A), 1))]), np.hstack([Rj, np.zeros((len(Rj), 1))]),
                      np.r_[np.zeros(nx), 1.0][None]])
    blo = np.concatenate([lo, rj - b, [0.0]])
    bhi = np.concatenate([hi, rj + b, [np.inf]])
    cuts, clo = [], []
    x = np.asarray(x0, float)
    s = 0.0
    t0 = time.perf_counter()
    for it in range(1, max_iter + 1):
        for i in np.flatnonzero(w < m + window):
            g, c = stiffness.cut(V[:, i])
            scale = 1.0 / max(np.linalg.norm(g), 1.0)           # rows of unit size (N m/rad per unknown vary widely)
            cuts.append(scale * np.r_[g, 1.0])
            clo.append(scale * (m - c))
        Ac = np.vstack([base, np.array(cuts)])
        solver = osqp.OSQP()
        solver.setup(Hs, hs, sp.csc_matrix(Ac), np.concatenate([blo, clo]),
                     np.concatenate([bhi, np.full(len(cuts), np.inf)]), verbose=False, eps_abs=1e-9, eps_rel=1e-9,
                     max_iter=20000, polishing=True, polish_refine_iter=5)
        res = solver.solve(raise_error=False)
        status = str(res.info.status)
        xs = res.x
        if status != "solved" or xs is None or not np.all(np.isfinite(xs)):
            # ADMM stalls near active bounds at some postures (as the statics' own QP does): the same QP by IPOPT
            xs, status = _ipopt_qp(Hs.toarray(), hs, Ac, np.concatenate([blo, clo]),
                                   np.concatenate([bhi, np.full(len(cuts), np.inf)]), np.r_[x, s], status)
        x, s = xs[:nx], max(float(xs[nx]), 0.0)
        w, V = stiffness.eig(x)
        if w[0] >= m - s - tol:
            break
    info = {"iterations": it, "shortfall": float(max(m - w[0], 0.0)), "slack": s, "status": status,
            "converged": bool(w[0] >= m - s - tol), "n_cuts": len(cuts), "time": time.perf_counter() - t0}
    return x, info


__all__ = ["ForceSharing", "REACH_DISTURBANCE_NM", "SLACK_WEIGHT", "StabilityError", "StabilityReport",
           "StabilityRequirement", "StiffnessOfSolution", "reserve_deflection_bound", "solve_stable"]
