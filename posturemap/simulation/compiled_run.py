"""The compiled engine of :class:`~posturemap.simulation.simulator.Simulator`: runs on
:mod:`posturemap.simulation.compiled_step`'s C step.

Engines.  ``"pinocchio"``: the Python loop of the simulator, Pinocchio's ``constraintDynamics`` at
each of RK4's four stages.  ``"compiled"``: the same model, integrator and upper-limb laws, one C
call per controller period (``steps_<n>``: n upper-limb periods) -- or one per upper-limb period
when the run has external loads or step observers, which Python evaluates / notifies at every
step's start exactly as the Pinocchio engine does.  ``"auto"`` (the default) takes the compiled
engine when the run is one it implements and a C compiler is available, and the Pinocchio engine
otherwise; every result says which ran (``metrics["engine"]``).  The compiled engine implements:
RK4 with ``dt`` = the upper-limb period, an upper-limb model whose update is
:class:`~posturemap.simulation.upper_limb.UpperLimbPD`'s law times its ``force_mask`` (the class
declares ``compiled_law``), dynamics whose ``evaluate`` is
:class:`~posturemap.simulation.dynamics.ClosedChainDynamics`'.  ``tests/simulation/test_compiled_run.py``
checks both engines give the same run (CoM within 1e-9 m).
"""

from __future__ import annotations

import math
import time

import numpy as np

from ..control.base import Observation, compiled_law
from ..posture.polymap import basis_terms
from ..infra.codegen import CodegenError
from .compiled_step import LAW_DEGREE, compiled_step, law_layout
from .dynamics import ClosedChainDynamics, StepSample, _Buffered, load_active
from .run_record import failure_at, new_record
from .upper_limb import UpperLimbPD
from .walker import TorsoSupportPD


def ineligible(sim, controller) -> list[str]:
    """Why the compiled engine cannot run this simulator (empty: it can)."""
    cfg, dyn, ul = sim.config, sim.dynamics, sim.upper_limb
    why = []
    if cfg.integrator != "rk4":
        why.append(f"integrator {cfg.integrator!r} (the compiled step is RK4)")
    if abs(cfg.dt - cfg.upper_limb_period) > 1e-12:
        why.append(f"dt {cfg.dt} s differs from the upper-limb period {cfg.upper_limb_period} s")
    # the class that defines update() must declare the law (a subclass changing update() without it is not run)
    owner = next((c for c in type(ul).__mro__ if "update" in c.__dict__), None)
    if not isinstance(ul, UpperLimbPD) or not (owner is UpperLimbPD or "compiled_law" in owner.__dict__):
        why.append(f"upper-limb model {type(ul).__name__} does not declare the PD law (compiled_law)")
    if type(dyn).evaluate is not ClosedChainDynamics.evaluate:
        why.append(f"dynamics {type(dyn).__name__} override evaluate()")
    return why


def select_engine(sim, controller) -> str:
    """"compiled" or "pinocchio" for a run of ``controller`` on ``sim`` (see the module doc)."""
    cfg = sim.config
    if cfg.engine == "pinocchio":
        return "pinocchio"
    why = ineligible(sim, controller)
    if why:
        if cfg.engine == "compiled":
            raise ValueError("the compiled engine cannot run this simulation: " + "; ".join(why))
        return "pinocchio"
    ctrl_every = int(round(controller.update_period / cfg.upper_limb_period))
    cs = compiled_step(sim.dynamics, ctrl_every, _compile_flag(cfg))
    if not cs.compiled:
        if cfg.engine == "compiled":
            raise CodegenError("the compiled engine needs a C compiler (compile=False or none found)")
        return "pinocchio"
    return "compiled"


def _compile_flag(cfg) -> bool | None:
    """engine="compiled" demands a compiled step (unless compile=False says never); "auto" compiles if it can."""
    return True if cfg.engine == "compiled" and cfg.compile is None else cfg.compile


def _parameters(sim, cs) -> tuple[np.ndarray, dict]:
    cfg, dyn, ul = sim.config, sim.dynamics, sim.upper_limb
    values = {"h": cfg.dt, "baumgarte_kp": dyn.baumgarte[0], "baumgarte_kd": dyn.baumgarte[1],
              "max_isometric_force": sim.muscles.max_isometric_force,
              "ul_kp": ul.gains.KP.ravel(), "ul_a": ul.derivative.a.ravel(), "ul_b": ul.derivative.b.ravel(),
              "ul_mask": np.asarray(ul.force_mask, float).ravel(), "walker_k": 0.0, "walker_a": 0.0, "walker_b": 0.0}
    if cfg.walker is not None:
        w = TorsoSupportPD(cfg.walker, cfg.upper_limb_period)
        values.update(walker_k=w._k, walker_a=float(w.derivative.a[0]), walker_b=float(w.derivative.b[0]))
    p, where, i = np.zeros(cs.layout["np"]), {}, 0
    for name, n in cs.layout["parameters"]:
        where[name] = slice(i, i + n)
        if name != "u":
            p[where[name]] = values[name]
        i += n
    return p, where


def run_compiled(sim, controller, plan) -> dict:
    """One run on the compiled engine; the same record and sums as the simulator's Pinocchio loop."""
    cfg, dyn, ul = sim.config, sim.dynamics, sim.upper_limb
    cs = compiled_step(dyn, plan.ctrl_every, _compile_flag(cfg))
    nz, nv, nm = dyn.nz, dyn.nv, dyn.nm
    n, T, ce = plan.n_ul, plan.T, plan.ctrl_every
    o = nz + nv + nm
    p, where = _parameters(sim, cs)
    step, steps = _Buffered(cs.step), _Buffered(cs.steps)
    rng = np.random.default_rng(cfg.seed)
    controller.reset()
    com, _, sh, _ = dyn.kinematics(plan.z0)
    com0_z = com[2]
    ul.reset(plan.cps[0] - sh)
    dyn.reset_steps()
    x = np.zeros(cs.layout["nx"])
    x[:nz] = plan.z0
    x[o + 6:o + 12] = (plan.cps[0] - sh).ravel()             # the PD's reference error: no derivative kick
    if cfg.walker is not None:
        x[o + 13] = plan.pitch_cmd[0] - dyn.last_torso_pitch
    S = np.zeros((cs.layout["ns"], n + 1))
    S[:6] = plan.cps.reshape(n + 1, 6).T
    S[6] = plan.pitch_cmd
    Y = np.zeros((cs.layout["ny"], n + 1))
    U = np.zeros((nm, n + 1))
    rows = {}
    i = 0
    for name, size in cs.layout["outputs"]:
        rows[name] = slice(i, i + size)
        i += size
    # observers that only record get their samples after the run; any other one, or a load that may act,
    # makes the engine stop at every step (a load that declares when it acts only during those periods)
    inline = [o for o in dyn.observers if not getattr(o, "passive", False)]
    stepwise = bool(inline) or (bool(dyn.observers) and getattr(controller, "reads_step_log", True))
    afterwards = [] if stepwise else list(dyn.observers)
    law = None if stepwise or dyn.loads or cfg.com_noise_std > 0 or ce != cs.chunk else law_vector(controller, plan, cs)
    blocks = _Buffered(cs.blocks) if law is not None else None
    big = ce * cs.block_periods                  # UL periods per blocks call
    failure, n_valid = None, n + 1
    u = np.zeros(nm)
    started = False
    wall0 = time.perf_counter()
    k = 0
    while k <= n:
        if blocks is not None and started and k % ce == 0 and k + big <= n:
            # B controller periods in one call, the law in C (it reads the state at each period's start as
            # the Python path's controller.update does); failures are found from the outputs, as inside a period
            x_next, Yb, Ub = blocks(x, S[:, k:k + big].ravel(order="F"), p, law)
            Y[:, k:k + big] = Yb.reshape(-1, big, order="F")
            U[:, k:k + big] = np.repeat(Ub.reshape(nm, -1, order="F"), ce, axis=1)
            failure, j = _first_failure(Y, rows, k, k + big, com0_z, cfg.fall_drop, T)
            if failure:
                n_valid = j
                break
            x = x_next.copy()
            k += big
            continue
        z, v = x[:nz], x[nz:nz + nv]
        t = k * T
        if not math.isfinite(x[:nz + nv].sum()) and not np.all(np.isfinite(x[:nz + nv])):   # (cheap test first)
            failure, n_valid = failure_at(t, z, v, np.zeros(3), 0.0, np.inf), k
            break
        checked = k % ce == 0                    # a controller update: the step's start is checked here (else
        if checked:                              # from the step's outputs, below)
            per_step = stepwise or (bool(dyn.loads) and any(load_active(ld, t, (k + ce - 1) * T) for ld in dyn.loads))
            com, vcom, _, _ = dyn.kinematics(z, v)
            failure = failure_at(t, z, v, com, com0_z, cfg.fall_drop)
            if failure:
                n_valid = k
                break
            obs_com = com + rng.normal(0.0, cfg.com_noise_std, 3) if cfg.com_noise_std > 0 else com
            u = controller.update(Observation(t=t, com=obs_com, com_velocity=vcom, q=dyn.q_from_z(z)))[plan.order]
            if not started:
                x[nz + nv:o] = u            # activations start at the steady state of the first command
                started = True
            p[where["u"]] = u
        m = 1 if (per_step or n - k < ce) else ce         # a run's last partial period: step by step
        if per_step and dyn.loads:
            S[7:, k] = dyn.external_force(t, z)
        if m == ce and ce > 1:
            x_next, Yc = steps(x, S[:, k:k + m].ravel(order="F"), p)
            Y[:, k:k + m] = Yc.reshape(-1, m, order="F")
        else:
            x_next, y = step(x, S[:, k], p)
            Y[:, k] = y
        U[:, k:k + m] = u[:, None]
        # failures inside the block (its first step was checked above): non-finite state or the CoM dropped
        j0 = k + (1 if checked else 0)
        if j0 < k + m:
            failure, j = _first_failure(Y, rows, j0, k + m, com0_z, cfg.fall_drop, T)
            if failure:
                n_valid = j
                break
        if stepwise and dyn.observers and (k < n or n % plan.rec_every == 0):   # as the Pinocchio loop
            sample = StepSample(t, Y[rows["z"], k].copy(), Y[rows["v"], k].copy(), Y[rows["a"], k].copy(), u.copy(),
                                Y[rows["vdot"], k].copy())
            for obs in dyn.observers:
                obs(sample)
        if k == n:
            break
        x = x_next.copy()
        k += m
    if afterwards:
        _notify(afterwards, Y, U, rows, n_valid, plan)
    wall_loop = time.perf_counter() - wall0
    acc = _sums(sim, plan, Y, U, rows, n_valid, failure)
    acc["wall"] = wall_loop + acc.pop("wall_post")
    return acc


def _first_failure(Y, rows, j0: int, j1: int, com0_z: float, fall_drop: float, T: float) -> tuple[str | None, int]:
    """(why, step) of the first step in [j0, j1) whose outputs show a non-finite state or a fall, or (None, j1)."""
    if j1 - j0 == 1:            # one step (a run stepping one by one): a cheap test first, the full one if it fails
        z_com = Y[rows["com"].start + 2, j0]
        if math.isfinite(Y[rows["z"].start:rows["v"].stop, j0].sum()) and not com0_z - z_com > fall_drop:
            return None, j1
    zv = Y[rows["z"].start:rows["v"].stop, j0:j1]
    bad = ~np.isfinite(zv).all(axis=0) | (com0_z - Y[rows["com"].start + 2, j0:j1] > fall_drop)
    if not bad.any():
        return None, j1
    j = j0 + int(np.argmax(bad))
    return failure_at(j * T, Y[rows["z"], j], Y[rows["v"], j], Y[rows["com"], j], com0_z, fall_drop), j


def _notify(observers, Y, U, rows, n_valid: int, plan) -> None:
    """The samples a step-by-step run hands its observers (the steps before a failure; the last one when
    it is a record instant), after the run, in order."""
    n = plan.n_ul
    for k in range(min(n_valid, n + 1)):
        if k < n or n % plan.rec_every == 0:
            sample = StepSample(k * plan.T, Y[rows["z"], k].copy(), Y[rows["v"], k].copy(), Y[rows["a"], k].copy(),
                                U[:, k].copy(), Y[rows["vdot"], k].copy())
            for obs in observers:
                obs(sample)


def law_vector(controller, plan, cs) -> np.ndarray | None:
    """The controller's compiled law as the ``L`` of :func:`~posturemap.simulation.compiled_step.law_function`
    (muscles in the dynamics' order), or None when the controller has none it can be trusted with
    (:func:`~posturemap.control.base.compiled_law`) or its map's degree is above the compiled one."""
    lp = compiled_law(controller)
    if lp is None or lp["degree"] > LAW_DEGREE:
        return None
    C = np.asarray(lp["coefficients"], dtype=float)[plan.order]
    nt = len(basis_terms(LAW_DEGREE))
    if C.shape[1] != len(basis_terms(lp["degree"])) or C.shape[0] != cs.nm:
        raise ValueError(f"law coefficients of shape {C.shape} for {cs.nm} muscles and degree {lp['degree']}")
    full = np.zeros((cs.nm, nt))
    full[:, :C.shape[1]] = C                     # lower degrees are a prefix of the basis: zero-padded
    values = {"x_min": lp["domain"][0], "x_max": lp["domain"][1], "y_min": lp["domain"][2], "y_max": lp["domain"][3],
              "coefficients": full.ravel(order="F"), "minimum": np.asarray(lp["minimum"], float)[plan.order]}
    return np.concatenate([np.atleast_1d(values[name]).astype(float) for name, _ in law_layout(cs.nm)])


def _sums(sim, plan, Y, U, rows, n_valid: int, failure) -> dict:
    """The record and the run's sums (effort, tracking, force squared, drift) from the per-step outputs."""
    t0 = time.perf_counter()
    cfg, dyn = sim.config, sim.dynamics
    T, n = plan.T, plan.n_ul
    n_int = min(n_valid, n)                      # steps integrated and kept
    checked = min(n_valid + (1 if failure else 0), n + 1)
    dp = Y[rows["sole_position_error"], :checked].max(axis=0)
    dr = np.arcsin(np.minimum(1.0, Y[rows["sole_rotation_error"], :checked].max(axis=0)))
    cols = np.arange(0, n_valid, plan.rec_every)[:plan.n_rec]
    rec = new_record(plan.n_rec, dyn.nz, dyn.nq, dyn.nv, dyn.nm)
    r = len(cols)
    rec["t"][:r] = cols * T
    rec["z"][:r] = Y[rows["z"], cols].T
    rec["q"][:r] = [dyn.q_from_z(zz) for zz in rec["z"][:r]]
    rec["v"][:r] = Y[rows["v"], cols].T
    rec["com"][:r] = Y[rows["com"], cols].T
    rec["com_command"][:r] = plan.com_cmd[cols]
    rec["shoulder_positions"][:r] = Y[rows["shoulders"], cols].T.reshape(r, 2, 3)
    rec["shoulder_commands"][:r] = plan.cps[cols]
    rec["shoulder_forces"][:r] = Y[rows["shoulder_forces"], cols].T.reshape(r, 2, 3)
    rec["torso_pitch"][:r] = Y[rows["torso_pitch"], cols][0]
    rec["torso_pitch_command"][:r] = plan.pitch_cmd[cols]
    rec["torso_moments"][:r] = Y[rows["torso_moment"], cols][0]
    rec["activations"][:r] = Y[rows["a"], cols].T
    rec["excitations"][:r] = U[:, cols].T
    rec["drift_position"][:r], rec["drift_rotation"][:r] = dp[cols], dr[cols]
    rec["contact_wrenches"][:r] = Y[rows["contact_wrenches"], cols].T.reshape(r, 2, 6)
    rec["muscle_forces"][:r] = Y[rows["muscle_forces"], cols].T
    # sums over the integrated steps [t_k, t_k + T): forces held, the CoM error sampled at t_k
    tk = np.arange(n_int) * T
    forces = Y[rows["shoulder_forces"], :n_int]
    moment = Y[rows["torso_moment"], :n_int][0]
    lever = cfg.walker.lever_arm if cfg.walker is not None else 1.0
    hand = np.abs(moment) / lever
    err2 = ((Y[rows["com"], :n_int][:2] - plan.com_cmd[:n_int].T) ** 2).sum(axis=0)
    w0, w1 = cfg.effort_window
    overlap = np.minimum(tk + T, w1) - np.maximum(tk, w0)
    inside = overlap > 0
    ov = np.where(inside, overlap, 0.0)
    norms = np.sqrt((forces[:3] ** 2).sum(axis=0)) + np.sqrt((forces[3:] ** 2).sum(axis=0))
    final_eval = n_valid == n + 1 and n % plan.rec_every == 0 and len(cols) and cols[-1] == n
    return {"rec": rec, "n_rec": r, "failure": failure,
            "effort_integral": float((ov * (norms + hand)).sum()), "tracking_integral": float(T * err2.sum()),
            "force_squared_integral": float(T * (forces ** 2).sum() + T * (hand ** 2).sum()),
            "tracking_squared_window": float((ov * err2).sum()), "hand_integral": float((ov * hand).sum()),
            "window_length": float(ov.sum()), "max_dp": float(dp.max()) if checked else 0.0,
            "max_dr": float(dr.max()) if checked else 0.0, "n_evaluations": 4 * n_int + (1 if final_eval else 0),
            "wall_post": time.perf_counter() - t0}


__all__ = ["ineligible", "law_vector", "run_compiled", "select_engine"]
