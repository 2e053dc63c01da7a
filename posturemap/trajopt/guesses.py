"""Initial guesses of a posture shift: quasi-static holds, a simulation of the same shift, a coarser solution.

Each is a dict of node-major arrays ``X``, ``U``, ``W`` (the NLP's states, controls and algebraic
variables) and its ``source``; forces the guess does not give come from least squares on the dynamics.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..config.subject import GRAVITY
from ..posture.solver import PostureSolver
from .physics import FORCE_SCALE, MOMENT_SCALE, model_dynamics, node_physics
from .problem import PostureShiftProblem, TrajOptError
from .solution import PostureShiftSolution
from .static_hold import static_hold_solver


def _finite_difference_velocity(problem, Z, t):
    dyn = model_dynamics(problem.model)
    zdot = np.gradient(Z, t, axis=0)
    return np.array([np.array(dyn.velocity_map(z)) @ zd for z, zd in zip(Z, zdot)])


def _forces_least_squares(problem, ph, Z, V, A, ACT):
    """Sole wrenches, shoulder forces and the torso moment (with a walker) that best close the dynamics with
    the given motion and activations."""
    n1 = Z.shape[0]
    U = np.zeros((ph.nu, n1))
    W = np.zeros((ph.nw, n1))
    W[:ph.nv] = A.T
    x_sym = ca.SX.sym("x", ph.nx)
    u_sym = ca.SX.sym("u", ph.nu)
    w_sym = ca.SX.sym("w", ph.nw)
    g = ph.node(x_sym, u_sym, w_sym)[1][:ph.nv]
    n_f = 7 if problem.walker is not None else 6           # without a walker the torso moment stays zero
    y = ca.vertcat(w_sym[ph.nv:], u_sym[ph.nm:ph.nm + n_f])
    lin = ca.Function("lin", [x_sym, u_sym, w_sym], [g, ca.jacobian(g, y)])
    for k in range(n1):
        x = np.concatenate([Z[k], V[k], ACT[k]])
        u = np.concatenate([ACT[k], np.zeros(7)])
        w = np.concatenate([A[k], np.zeros(12)])
        g0, G = (np.array(r) for r in lin(x, u, w))
        # minimise |G y + g0|^2 + small |y|^2 (upper-limb forces weighted more than the ground's wrenches)
        reg = np.concatenate([np.full(12, 1e-8), np.full(n_f, 1e-6)])
        y_k = np.linalg.solve(G.T @ G + np.diag(reg), -G.T @ g0.ravel())
        W[ph.nv:, k] = y_k[:12]
        U[ph.nm:ph.nm + n_f, k] = y_k[12:]
    U[:ph.nm] = ACT.T
    return U, W


def quasi_static_guess(problem: PostureShiftProblem, postures: str = "least-effort") -> dict:
    """A guess of the optimal shift: a sequence of static holds along the CoM reference.

    Node postures: ``"least-effort"`` -- the posture that holds the node's CoM with the least effort
    (:func:`solve_static_hold` with a CoM target, warm-started from the previous node), or
    ``"posture-optimisation"`` -- seed 002's posture optimum (Eq. 1-2) at the node's CoM; the first
    and last nodes are the problem's postures.  Activations, excitations, shoulder forces and sole
    wrenches: the static hold of each node posture; velocities and accelerations: finite differences.
    """
    if postures not in ("least-effort", "posture-optimisation"):
        raise TrajOptError(f"postures must be 'least-effort' or 'posture-optimisation', got {postures!r}")
    t = problem.times
    n1 = t.size
    ph = node_physics(problem)
    hold = static_hold_solver(problem)
    refs = problem.com_reference(t)
    Z = np.zeros((n1, ph.nz))
    Z[0], Z[-1] = problem.z_start, problem.z_end
    if postures == "posture-optimisation":
        solver = PostureSolver(problem.model)
    zprev = problem.z_start
    for k in range(1, n1 - 1):
        if postures == "posture-optimisation":
            sol = solver.solve(refs[k], zprev)
            ok, zk = sol.success, sol.z
        else:
            s = (t[k] - t[0]) / (t[-1] - t[0])
            start = (1 - s) * problem.z_start + s * problem.z_end if k == 1 else zprev
            r = hold.solve(start, refs[k])
            ok, zk = r["converged"], np.asarray(r["z"])
        Z[k] = zk if ok else zprev
        zprev = Z[k]
    V = _finite_difference_velocity(problem, Z, t)
    V[0] = V[-1] = 0.0
    A = np.gradient(V, t, axis=0)
    U = np.zeros((ph.nu, n1))
    W = np.zeros((ph.nw, n1))
    W[:ph.nv] = A.T
    ACT = np.zeros((n1, ph.nm))
    for k in range(n1):
        r = hold.solve(Z[k])
        y = r["y"]
        ACT[k] = np.clip(y[:ph.nm], 0.0, 1.0)
        U[:ph.nm, k] = ACT[k]
        U[ph.nm:, k] = y[ph.nm:ph.nm + 7]
        W[ph.nv:, k] = y[ph.nm + 7:ph.nm + 19]
    return {"X": np.vstack([Z.T, V.T, ACT.T]), "U": U, "W": W, "source": f"quasi-static holds ({postures} postures)"}


def guess_from_simulation(problem: PostureShiftProblem, result, t_offset: float = 0.0) -> dict:
    """A guess from a simulation (:class:`posturemap.simulation.simulator.SimulationResult`) of the same shift.

    The run's samples at ``t_offset + problem.times`` (e.g. the start of the ramp in the protocol)
    give z, v, activations, excitations, shoulder forces and the walker's torso moment; the ends are
    replaced by the problem's postures at rest; sole wrenches come from least squares on the dynamics.
    """
    t = problem.times
    ts = np.asarray(result.t, dtype=float)
    if ts[0] > t_offset + 1e-9 or ts[-1] < t_offset + problem.horizon - 1e-9:
        raise TrajOptError(f"the simulation covers {ts[0]:.2f}-{ts[-1]:.2f} s, not the shift's "
                           f"{t_offset:.2f}-{t_offset + problem.horizon:.2f} s")
    tt = t_offset + t

    def at(arr):
        arr = np.asarray(arr, dtype=float).reshape(len(ts), -1)
        return np.stack([np.interp(tt, ts, arr[:, j]) for j in range(arr.shape[1])], axis=-1)

    ph = node_physics(problem)
    Z = at(result.z)
    Z[0], Z[-1] = problem.z_start, problem.z_end
    V = at(result.v)
    V[0] = V[-1] = 0.0
    A = np.gradient(V, t, axis=0)
    ACT = np.clip(at(result.activations), 0.0, 1.0)
    U, W = _forces_least_squares(problem, ph, Z, V, A, ACT)
    U[:ph.nm] = np.clip(at(result.excitations), 0.0, 1.0).T
    U[ph.i_force] = (at(result.shoulder_forces) / FORCE_SCALE).T
    moments = getattr(result, "torso_moments", None)          # None: a run without the walker's record
    U[ph.i_moment] = 0.0 if moments is None or problem.walker is None else at(moments)[:, 0] / MOMENT_SCALE
    return {"X": np.vstack([Z.T, V.T, ACT.T]), "U": U, "W": W, "source": "simulation"}


def guess_from_solution(problem: PostureShiftProblem, solution: PostureShiftSolution) -> dict:
    """A solution (e.g. on a coarser mesh) on the problem's nodes: the states of the trapezoidal rows (z, v, and the
    activations under the trapezoidal scheme) on the transcription's own interpolant -- the quadratic whose slope
    runs linearly from f_k to f_k+1, f the node's state derivative -- everything else linear between nodes.

    Why: between two nodes the trapezoidal defects are those of that quadratic, so the guess already satisfies the
    halved mesh's defects to O(h^3); linear states miss each midpoint by h (f_k - f_k+1) / 8.  Measured on the
    lower bound's mesh checks (40 -> 80 intervals, warm-started): 575 -> 375 IPOPT iterations over the six ramps
    (left back 145 -> 55, left diagonal back 106 -> 27, the left diagonal up 74 -> 85), the same optima to 2e-5."""
    if abs(solution.t[-1] - problem.horizon) > 1e-9:
        raise TrajOptError(f"the solution lasts {solution.t[-1]} s, the problem {problem.horizon} s")
    ph = node_physics(problem)

    def nodes_at(times):
        s = solution.interpolate(times)
        X = np.vstack([s["z"].T, s["v"].T, s["activations"].T])
        U = np.vstack([s["excitations"].T, (s["shoulder_forces"].reshape(-1, 6) / FORCE_SCALE).T,
                       s["torso_moments"][None, :] / MOMENT_SCALE])
        lam = solution.sole_wrenches.reshape(len(solution.t), 12) / (problem.model.total_mass * GRAVITY)
        lam_i = np.stack([np.interp(times, solution.t, lam[:, j]) for j in range(12)], axis=-1)
        return X, U, np.vstack([s["vdot"].T, lam_i.T])

    t = np.asarray(problem.times, dtype=float)
    X, U, W = nodes_at(t)                                       # linear between the solution's nodes
    ts = np.asarray(solution.t, dtype=float)
    Xs, Us, Ws = nodes_at(ts)
    F = np.array(ph.node.map(ts.size)(Xs, Us, Ws)[0])            # state derivatives at the solution's nodes
    k = np.clip(np.searchsorted(ts, t, side="right") - 1, 0, ts.size - 2)
    h = ts[k + 1] - ts[k]
    tau = np.clip(t - ts[k], 0.0, h)
    rows = ph.nz + ph.nv + (ph.nm if problem.activation_scheme != "backward-euler" else 0)
    # the quadratic as the linear interpolant plus its bulge: both agree at the nodes, the bulge is
    # (f_k - f_k+1) tau (h - tau) / (2 h), h (f_k - f_k+1) / 8 at a midpoint
    X[:rows] += (F[:rows, k] - F[:rows, k + 1]) * (tau * (h - tau) / (2 * h))
    return {"X": X, "U": U, "W": W, "source": "solution"}


def guess_from_reversed(problem: PostureShiftProblem, solution: PostureShiftSolution, tol: float = 1e-4) -> dict:
    """The time reversal of a solution of the opposite ramp (``solution`` goes from the problem's end posture
    to its start, over the same duration), interpolated onto the problem's nodes: postures and activations
    reversed, velocities negated, accelerations, forces and wrenches reversed.

    Why: a ramp back from the target retraces the way out, so the reversed optimum of the way out is a
    guess that already satisfies the endpoints and nearly the dynamics (muscle activation and damping are
    not time-reversible: not exactly).  Measured on the left shift's ramp back (40 intervals): IPOPT takes
    161 iterations from it against 625 from the posture follower's simulation.
    """
    if abs(solution.t[-1] - problem.horizon) > 1e-9:
        raise TrajOptError(f"the solution lasts {solution.t[-1]} s, the problem {problem.horizon} s")
    gap = max(float(np.max(np.abs(solution.z[0] - problem.z_end))), float(np.max(np.abs(solution.z[-1] - problem.z_start))))
    if gap > tol:
        raise TrajOptError(f"the solution does not run from the problem's end posture to its start (off by {gap:.1e})")
    tr = problem.horizon - problem.times
    s = solution.interpolate(tr)
    X = np.vstack([s["z"].T, -s["v"].T, s["activations"].T])
    U = np.vstack([s["excitations"].T, (s["shoulder_forces"].reshape(-1, 6) / FORCE_SCALE).T,
                   s["torso_moments"][None, :] / MOMENT_SCALE])
    lam = solution.sole_wrenches.reshape(len(solution.t), 12) / (problem.model.total_mass * GRAVITY)
    lam_i = np.stack([np.interp(tr, solution.t, lam[:, j]) for j in range(12)], axis=-1)
    W = np.vstack([s["vdot"].T, lam_i.T])
    return {"X": X, "U": U, "W": W, "source": "reversed opposite ramp"}
