"""Direct collocation of a posture shift: the NLP IPOPT solves, with its exact derivatives.

:class:`_ShiftNLP` transcribes a problem family (same physics, mesh and options; the boundary data
are parameters): trapezoidal defects for z and v, backward Euler (or trapezoidal) for the
activations, the dynamics and welds at every node, the CoM band, the end conditions on the closed
chain's tangent space, the trapezoid-quadrature objective.  The constraint Jacobian and the
block-diagonal Hessian of the Lagrangian are assembled from one per-node function mapped over the
nodes.  :func:`_nlp_for` keeps the few most recently used solvers.
"""

from __future__ import annotations

import dataclasses
import json
import time

import casadi as ca
import numpy as np
from scipy.sparse import coo_matrix

from ..infra.memo import ProcessCache
from .physics import FORCE_SCALE, MOMENT_SCALE, _physics_key, node_physics, posture_bounds
from .problem import PostureShiftProblem, TrajOptError

_NLP_CACHE = ProcessCache("trajopt NLPs", maxsize=3)     # solvers hold large expression graphs: keep a few


def _quadrature(t) -> np.ndarray:
    """Trapezoid weights of the nodes ``t``: sum q_k f(t_k) is the trapezoidal integral of f."""
    h = np.diff(t)
    q = np.zeros(t.size)
    q[:-1] += 0.5 * h
    q[1:] += 0.5 * h
    return q


class _ShiftNLP:
    """The collocation NLP of a problem family (same physics, mesh, options); boundary data are parameters.

    Decision vector node-major: ``vec(Y)`` with ``Y = [X; U; W]`` (one column per node), so the
    Lagrangian's Hessian is block diagonal (the objective, the path constraints and the nonlinear
    part of the trapezoidal defects are sums of per-node terms; everything else is linear).  The
    Hessian is handed to IPOPT as that block diagonal of one per-node SX Hessian, mapped over the
    nodes (``exact``), or approximated by L-BFGS (``limited-memory``).
    """

    def __init__(self, problem: PostureShiftProblem, hessian: str, ipopt_options: dict, expand: bool = False,
                 compile: bool | None = None):
        t0 = time.perf_counter()
        ph = node_physics(problem)
        self.ph = ph
        if hessian not in ("exact", "limited-memory"):
            raise TrajOptError(f"hessian must be 'exact' or 'limited-memory', got {hessian!r}")
        funs = ph.compiled(problem.weights, hessian == "exact", compile)
        self.node_jacobian, self.node_hessian = funs.jacobian, funs.hessian
        N = int(problem.n_intervals)
        self.N = N
        n1 = N + 1
        nx, nu, nw, nz, nv, nm = ph.nx, ph.nu, ph.nw, ph.nz, ph.nv, ph.nm
        ny = nx + nu + nw
        self.ny = ny
        h = problem.interval_lengths                        # (N,) s
        Y = ca.MX.sym("Y", ny, n1)
        X, U, W = Y[0:nx, :], Y[nx:nx + nu, :], Y[nx + nu:, :]
        # parameters: z_start, z_end, com reference (2 x n1), com tolerance, tangent bases at both ends
        p_z0 = ca.MX.sym("z0", nz)
        p_z1 = ca.MX.sym("z1", nz)
        p_ref = ca.MX.sym("ref", 2, n1)
        p_tol = ca.MX.sym("tol")
        p_Pz1 = ca.MX.sym("Pz1", 8, nz)
        p_Pv0 = ca.MX.sym("Pv0", 8, nv)
        p_Pv1 = ca.MX.sym("Pv1", 8, nv)
        P = ca.vertcat(p_z0, p_z1, ca.vec(p_ref), p_tol, ca.vec(p_Pz1), ca.vec(p_Pv0), ca.vec(p_Pv1))
        self.n_params = int(P.numel())
        xdot, gpath, com = funs.constraints.map(n1)(X, U, W)
        effort, e2, a2, acc2 = ph.node_objective.map(n1)(X, U, W)
        cL, cR = self.scheme_weights(problem)
        Hrow = ca.DM(np.tile(h, (nx, 1)))
        defects = X[:, 1:] - X[:, :-1] - Hrow * (ca.DM(cL) * xdot[:, :-1] + ca.DM(cR) * xdot[:, 1:])
        g, lbg, ubg, self.g_blocks = [], [], [], {}

        def add(name, expr, lo, hi):
            n = int(expr.numel())
            start = sum(int(x.numel()) for x in g)
            g.append(ca.vec(expr))
            lbg.append(np.broadcast_to(lo, (n,)).astype(float))
            ubg.append(np.broadcast_to(hi, (n,)).astype(float))
            self.g_blocks[name] = (start, start + n)

        add("defects", defects, 0.0, 0.0)
        add("dynamics_and_welds", gpath, 0.0, 0.0)
        track = problem.com_tracking == "ramp"
        if track:
            err = com[0:2, 1:N] - p_ref[:, 1:N]
            add("com_band_low", err + p_tol, 0.0, np.inf)
            add("com_band_high", err - p_tol, -np.inf, 0.0)
        n_nonlinear = len(g)
        zN, vN = X[0:nz, N], X[nz:nz + nv, N]
        add("end_posture", ca.mtimes(p_Pz1, zN - p_z1), 0.0, 0.0)
        add("end_velocity", ca.mtimes(p_Pv1, vN), 0.0, 0.0)
        if problem.rest_at_ends:
            add("start_acceleration", ca.mtimes(p_Pv0, W[0:nv, 0]), 0.0, 0.0)
            add("end_acceleration", ca.mtimes(p_Pv1, W[0:nv, N]), 0.0, 0.0)
            add("start_activation", X[nz + nv:, 0] - U[0:nm, 0], 0.0, 0.0)
            add("end_activation", X[nz + nv:, N] - U[0:nm, N], 0.0, 0.0)
        quad = _quadrature(problem.times) / problem.horizon     # trapezoid weights of a mean over the horizon
        wts = problem.weights
        self.mean_effort_expr = ca.mtimes(effort, ca.DM(quad))
        dF = ca.DM(self.rate_scales(ph)) * (U[nm:, 1:] - U[nm:, :-1])      # shoulder forces and the hand force |M|/d
        self.force_rate_expr = ca.sum2(ca.sum1(dF ** 2) / ca.DM(h).T) / problem.horizon
        J = (wts.effort * self.mean_effort_expr + wts.excitation * ca.mtimes(e2, ca.DM(quad))
             + wts.activation * ca.mtimes(a2, ca.DM(quad)) + wts.acceleration * ca.mtimes(acc2, ca.DM(quad))
             + wts.force_rate * self.force_rate_expr)
        x = ca.vec(Y)
        self.nx_total = int(x.numel())
        gg = ca.vertcat(*g)
        self.lbg = np.concatenate(lbg)
        self.ubg = np.concatenate(ubg)
        self.n_constraints = int(gg.numel())
        opts = {"print_time": False, "expand": bool(expand)}
        opts.update({f"ipopt.{k}": v for k, v in ipopt_options.items()})
        if hessian == "limited-memory":
            opts["ipopt.hessian_approximation"] = "limited-memory"
        else:
            opts["hess_lag"] = self._hessian(problem, x, P, quad, track)
        opts["jac_g"] = self._jacobian(problem, Y, x, P, gg, ca.vertcat(*g[n_nonlinear:]), track)
        # no gradient of the Lagrangian in CasADi's Nlpsol (for the parameters' multipliers, which nothing reads): it
        # would differentiate the constraints through their compiled library, which has no derivatives (the
        # Jacobian and Hessian above are their own libraries)
        opts.update({"no_nlp_grad": True, "calc_lam_p": False})
        self.solver = ca.nlpsol("posture_shift", "ipopt", {"x": x, "p": P, "f": J, "g": gg}, opts)
        self.g_fun = ca.Function("g", [x, P], [gg])
        self.f_fun = ca.Function("f", [x, P], [J])
        self.parts = ca.Function("parts", [x], [self.mean_effort_expr, ca.mtimes(e2, ca.DM(quad)),
                                                ca.mtimes(a2, ca.DM(quad)), ca.mtimes(acc2, ca.DM(quad)),
                                                self.force_rate_expr])
        self.build_time = time.perf_counter() - t0

    @staticmethod
    def rate_scales(ph) -> np.ndarray:
        """N per unit of the force controls u[nm:]: the six shoulder-force components, then the hand force
        M / d of the torso moment (the force-rate term penalises both)."""
        return np.concatenate([np.full(6, FORCE_SCALE), [MOMENT_SCALE / ph.hand_lever]])

    def scheme_weights(self, problem):
        """(cL, cR) per state row: defect = x+ - x - h (cL f + cR f+); trapezoid 1/2, 1/2, backward Euler 0, 1."""
        ph = self.ph
        cL = np.full(ph.nx, 0.5)
        cR = np.full(ph.nx, 0.5)
        if problem.activation_scheme == "backward-euler":
            cL[ph.nz + ph.nv:] = 0.0
            cR[ph.nz + ph.nv:] = 1.0
        return cL, cR

    def _jacobian(self, problem, Y, x, P, gg, g_linear, track):
        """jac_g(x, p) -> (g, dg/dx) assembled from one per-node Jacobian mapped over the nodes."""
        ph, N, ny, nx = self.ph, self.N, self.ny, self.ph.nx
        n1 = N + 1
        h = problem.interval_lengths
        Fb, Gb, Cb = self.node_jacobian.map(n1)(Y)
        Fd = ca.diagcat(*ca.horzsplit(Fb, ny))                   # (nx n1) x (ny n1)
        # sparse constants built from triplets: dense ones grow as N^2 (hundreds of MB at N = 100)
        rows = np.tile(np.arange(nx * N), 2)
        k_of_row, i_of_row = np.divmod(np.arange(nx * N), nx)
        cols = np.concatenate([k_of_row * ny + i_of_row, (k_of_row + 1) * ny + i_of_row])
        vals = np.concatenate([-np.ones(nx * N), np.ones(nx * N)])
        select = _triplet(rows, cols, vals, nx * N, ny * n1)
        cL, cR = self.scheme_weights(problem)
        hk = np.repeat(h, nx)                                  # each defect row's interval length
        diag = np.arange(nx * N)
        DL = _triplet(diag, diag, np.tile(cL, N) * hk, nx * N, nx * N)
        DR = _triplet(diag, diag, np.tile(cR, N) * hk, nx * N, nx * N)
        J_def = select - (ca.mtimes(DL, Fd[0:nx * N, :]) + ca.mtimes(DR, Fd[nx:nx * n1, :]))
        blocks = [J_def, ca.diagcat(*ca.horzsplit(Gb, ny))]
        if track:
            Cd = ca.diagcat(*ca.horzsplit(Cb, ny))[2:2 * N, :]
            blocks += [Cd, Cd]
        blocks.append(ca.jacobian(g_linear, x))
        J = ca.vertcat(*blocks)
        return ca.Function("nlp_jac_g", [x, P], [gg, J], ["x", "p"], ["g", "jac_g_x"])

    def _hessian(self, problem, x, P, quad, track):
        """hess_lag(x, p, lam_f, lam_g): upper triangle of the block-diagonal Hessian of the Lagrangian."""
        ph, N, ny = self.ph, self.N, self.ny
        n1 = N + 1
        h = problem.interval_lengths
        node_H = self.node_hessian
        lam_f = ca.MX.sym("lam_f")
        lam_g = ca.MX.sym("lam_g", self.n_constraints)
        a, b = self.g_blocks["defects"]
        lam_h = ca.reshape(lam_g[a:b], ph.nx, N) * ca.DM(np.tile(h, (ph.nx, 1)))   # h_k lam_k
        zero = ca.MX.zeros(ph.nx, 1)
        cL, cR = self.scheme_weights(problem)
        m = -(ca.DM(cR) * ca.horzcat(zero, lam_h) + ca.DM(cL) * ca.horzcat(lam_h, zero))
        a, b = self.g_blocks["dynamics_and_welds"]
        lam_path = ca.reshape(lam_g[a:b], ph.n_path, n1)
        if track:
            lo, hi = self.g_blocks["com_band_low"], self.g_blocks["com_band_high"]
            inner = ca.reshape(lam_g[lo[0]:lo[1]], 2, N - 1) + ca.reshape(lam_g[hi[0]:hi[1]], 2, N - 1)
            lam_com = ca.horzcat(ca.MX.zeros(2, 1), inner, ca.MX.zeros(2, 1))
        else:
            lam_com = ca.MX.zeros(2, n1)
        sigma = lam_f * ca.DM(quad).T
        blocks = node_H.map(n1)(ca.reshape(x, ny, n1), sigma, m, lam_path, lam_com)
        H = ca.diagcat(*ca.horzsplit(blocks, ny))
        if problem.weights.force_rate > 0:
            # the force-rate term couples neighbouring nodes; it is quadratic: a constant Hessian
            H = H + lam_f * self._force_rate_hessian(problem)
        return ca.Function("nlp_hess_l", [x, P, lam_f, lam_g], [H], ["x", "p", "lam_f", "lam_g"], ["hess_gamma_x_x"])

    def _force_rate_hessian(self, problem) -> ca.DM:
        """Upper triangle of the (constant) Hessian of w sum_k |S (u_k+1 - u_k)|^2 / (h_k T) in the decision vector
        (u the force controls, S their scales :meth:`rate_scales`)."""
        ph, N, ny = self.ph, self.N, self.ny
        s2 = self.rate_scales(ph) ** 2                             # (7,)
        c = 2.0 * problem.weights.force_rate / (problem.interval_lengths * problem.horizon)     # (N,)
        diag = np.zeros(N + 1)
        diag[:-1] += c
        diag[1:] += c
        force_rows = ph.nx + ph.nm + np.arange(7)                 # the force controls within a node's block
        a = (np.arange(N + 1)[:, None] * ny + force_rows[None, :])  # (N+1, 7) variable indices
        rows = np.concatenate([a.ravel(), a[:-1].ravel()])
        cols = np.concatenate([a.ravel(), a[1:].ravel()])
        vals = np.concatenate([(diag[:, None] * s2[None, :]).ravel(), -(c[:, None] * s2[None, :]).ravel()])
        return _triplet(rows, cols, vals, self.nx_total, self.nx_total)

    def parameters(self, problem: PostureShiftProblem) -> np.ndarray:
        ph = self.ph
        ref = problem.com_reference(problem.times).T          # 2 x n1
        Pz1 = ph.tangent_basis(problem.z_end, "z")
        Pv0 = ph.tangent_basis(problem.z_start, "v")
        Pv1 = ph.tangent_basis(problem.z_end, "v")
        for name, B in (("end posture", Pz1), ("start velocity", Pv0), ("end velocity", Pv1)):
            if B.shape[0] != 8:
                raise TrajOptError(f"the closed chain at the {name} has {B.shape[0]} degrees of freedom, expected 8")
        return np.concatenate([problem.z_start, problem.z_end, ref.ravel(order="F"), [problem.com_tolerance],
                               Pz1.ravel(order="F"), Pv0.ravel(order="F"), Pv1.ravel(order="F")])

    def bounds(self, problem: PostureShiftProblem):
        ph, N = self.ph, self.N
        m = problem.model
        n1 = N + 1
        zlo, zhi = posture_bounds(m)
        xlo = np.concatenate([zlo, np.full(ph.nv, -10.0), np.zeros(ph.nm)])
        xhi = np.concatenate([zhi, np.full(ph.nv, 10.0), np.ones(ph.nm)])
        fmax = problem.max_shoulder_force / FORCE_SCALE
        mmax = problem.max_shoulder_force * problem.hand_lever / MOMENT_SCALE if problem.walker is not None else 0.0
        ulo = np.concatenate([np.zeros(ph.nm), np.full(6, -fmax), [-mmax]])
        uhi = np.concatenate([np.ones(ph.nm), np.full(6, fmax), [mmax]])
        wlo = np.concatenate([np.full(ph.nv, -100.0), np.full(12, -np.inf)])
        whi = np.concatenate([np.full(ph.nv, 100.0), np.full(12, np.inf)])
        lo = np.tile(np.concatenate([xlo, ulo, wlo])[:, None], (1, n1))
        hi = np.tile(np.concatenate([xhi, uhi, whi])[:, None], (1, n1))
        lo[0:ph.nz, 0] = hi[0:ph.nz, 0] = problem.z_start
        lo[ph.nz:ph.nz + ph.nv, 0] = hi[ph.nz:ph.nz + ph.nv, 0] = 0.0
        return lo.ravel(order="F"), hi.ravel(order="F")

    def pack(self, X, U, W) -> np.ndarray:
        return np.vstack([np.asarray(X), np.asarray(U), np.asarray(W)]).ravel(order="F")

    def unpack(self, x):
        Y = np.asarray(x, dtype=float).reshape((self.ny, self.N + 1), order="F")
        ph = self.ph
        return Y[:ph.nx], Y[ph.nx:ph.nx + ph.nu], Y[ph.nx + ph.nu:]

    @property
    def shapes(self):
        n1 = self.N + 1
        return ((self.ph.nx, n1), (self.ph.nu, n1), (self.ph.nw, n1))


def _triplet(rows, cols, vals, n_rows, n_cols) -> ca.DM:
    """A sparse DM from (row, column, value) triplets; duplicates are summed, zeros kept out of the pattern."""
    m = coo_matrix((np.asarray(vals, dtype=float), (np.asarray(rows), np.asarray(cols))),
                   shape=(int(n_rows), int(n_cols))).tocsc()
    m.sum_duplicates()
    m.eliminate_zeros()
    m.sort_indices()
    sp = ca.Sparsity(int(n_rows), int(n_cols), m.indptr.astype(int).tolist(), m.indices.astype(int).tolist())
    return ca.DM(sp, m.data)


def _nlp_for(problem: PostureShiftProblem, hessian, ipopt_options, expand=False, compile=None) -> _ShiftNLP:
    # which derivatives the NLP gets (compiled, or interpreted while their library is being compiled) is part of
    # its identity: an NLP built on the interpreter is not reused once the library is there
    kinds = node_physics(problem).compiled(problem.weights, hessian == "exact", compile).kinds()
    key = (_physics_key(problem), int(problem.n_intervals), problem.mesh, float(problem.horizon), problem.com_tracking,
           problem.rest_at_ends, problem.activation_scheme, dataclasses.astuple(problem.weights), hessian,
           json.dumps(ipopt_options, sort_keys=True), expand, compile, kinds)
    return _NLP_CACHE.get(key, lambda: _ShiftNLP(problem, hessian, ipopt_options, expand, compile),
                          guards=(problem.model,))
