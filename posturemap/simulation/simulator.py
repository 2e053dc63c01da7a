"""Forward simulation of the standing model under a controller, the upper-limb PD and external loads.

:class:`Simulator` runs a :class:`posturemap.control.base.Controller` (muscle excitations, zero-order
hold at its update period, 20 Hz) against a command (commanded CoM and shoulder positions), with
the upper-limb PD of :mod:`posturemap.simulation.upper_limb` (shoulder forces, zero-order hold,
200 Hz) and the walker's torso-pitch support of :mod:`posturemap.simulation.walker` (a moment on the
torso, same period; ``SimulationConfig.walker``, None for none) on the closed-chain dynamics of
:mod:`posturemap.simulation.dynamics` (muscles, passive joints of :mod:`posturemap.muscles.passive`,
gravity, both feet on the floor).  The result (:class:`SimulationResult`) holds the time series,
the metrics (seed 002's upper-limb effort and the squared-force integral of the gain search, both with
the walker's hand-force term |M| / d; CoM tracking, constraint drift, timing) and the metadata; it saves to and loads from ``.npz``.

Integrator.  Classical RK4 in (z, v, a) at ``dt`` = 5 ms (one step per upper-limb update; inputs
held constant within a step, so the scheme keeps its order), or semi-implicit Euler
(``integrator="euler"``).  Integrating the roll-pitch-yaw coordinates instead of the quaternion
keeps RK4's order on the floating base (rpy is singular only at 90 deg pitch, far from standing).
Explicit Euler is not offered: with the stiff constraint stabilisation it diverges (environment
facts).

Engines (``SimulationConfig.engine``).  ``"compiled"``: the whole step in C
(:mod:`~posturemap.simulation.compiled_run`, :mod:`~posturemap.simulation.compiled_step`), one call per
controller period; ``"pinocchio"``: this module's Python loop over Pinocchio's ``constraintDynamics``
(any integrator and step); ``"auto"`` (default): the compiled engine where it applies and a C compiler
exists, else the Pinocchio engine.  Both integrate the same body the same way (tested to 1e-9 m of CoM);
``metrics["engine"]`` says which ran.

Seams.  External loads and step observers (:class:`~posturemap.simulation.dynamics.ExternalLoad`,
:class:`~posturemap.simulation.dynamics.StepLog`) are given to the constructor (``loads=``,
``observers=``) or to one :meth:`Simulator.run`; :meth:`Simulator.copy` and
:meth:`Simulator.with_duration` give a simulator with another upper-limb model or configuration
that shares the compiled dynamics; ``Simulator(..., dynamics=...)`` runs on dynamics built elsewhere.

Determinism: no randomness except the optional observation noise, drawn from a generator seeded
by ``SimulationConfig.seed``.
"""

from __future__ import annotations

import dataclasses
import io
import json
import time
from pathlib import Path

import numpy as np

from ..control.base import Controller, Observation
from ..infra.artifacts import ArtifactError, load_verified_npz, to_json, write_verified_bytes
from ..model.standing import StandingModel
from .dynamics import ClosedChainDynamics
from ..muscles.passive import PassiveJoints
from .upper_limb import UpperLimbPD, shoulder_positions, torso_pitch
from .walker import TorsoSupportPD, WalkerSupport
from .compiled_run import run_compiled, select_engine
from .run_record import RunPlan, failure_at, new_record

SCHEMA = "posturemap.simulation"
SCHEMA_VERSION = 2          # 2: + torso_pitch, torso_pitch_command, torso_moments (version 1 still loads)


ENGINES = ("auto", "compiled", "pinocchio")


class SimulationError(RuntimeError):
    """The simulation cannot continue (non-finite state, the body fell, ...)."""


# --- commands --------------------------------------------------------------------------------

class HoldCommand:
    """Constant command: the CoM and shoulders where they are in a given posture (standing still)."""

    def __init__(self, model: StandingModel, z):
        self.z = np.asarray(z, dtype=float)
        self._com = model.com(self.z)[:2]
        self._sh = shoulder_positions(model, self.z)
        self._pitch = torso_pitch(model, self.z)

    def com(self, t) -> np.ndarray:
        return self._com.copy()

    def shoulders(self, t) -> np.ndarray:
        return self._sh.copy()

    def torso_pitches(self, times) -> np.ndarray:
        """Commanded torso pitch (rad) at each time: the posture's."""
        return np.full(np.shape(times), self._pitch)

    def describe(self) -> dict:
        return {"kind": "hold", "com_xy": self._com.tolist(), "torso_pitch_rad": self._pitch}


# --- configuration and result ------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class SimulationConfig:
    duration: float = 30.0
    dt: float = 0.005                      # integrator step, s (divides the upper-limb period)
    integrator: str = "rk4"                # "rk4" or "euler" (semi-implicit)
    upper_limb_period: float = 0.005       # s (seed 002)
    record_period: float = 0.01            # s (a multiple of the upper-limb period)
    effort_window: tuple = (0.25, 30.0)    # s: seed 002 integrates the UL effort over 0.25 <= t <= 30 s
    baumgarte_kp: float = 2500.0           # 1/s^2; Kd = 2 sqrt(Kp)
    passive: PassiveJoints = PassiveJoints()
    walker: WalkerSupport | None = WalkerSupport()   # the hands-on-walker torso support; None: shoulders only
    com_noise_std: float = 0.0             # m, Gaussian noise on the controller's CoM observation
    seed: int = 0
    fall_drop: float = 0.25                # m: the run fails when the CoM drops this far below its start
    on_failure: str = "raise"              # "raise" or "stop" (return the truncated run, flagged)
    compile: bool | None = None            # None: compile if a C compiler is available
    engine: str = "auto"                   # "compiled" (the whole step in C), "pinocchio", "auto" (see Simulator)

    def __post_init__(self):
        if not (self.duration > 0 and np.isfinite(self.duration)):
            raise ValueError(f"duration must be > 0 s, got {self.duration}")
        for name in ("dt", "upper_limb_period", "record_period"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be > 0 s, got {v}")
        if self.integrator not in ("rk4", "euler"):
            raise ValueError(f"integrator must be 'rk4' or 'euler' (semi-implicit), got {self.integrator!r}")
        for a, b, what in ((self.upper_limb_period, self.dt, "upper_limb_period / dt"),
                           (self.record_period, self.upper_limb_period, "record_period / upper_limb_period")):
            r = a / b
            if abs(r - round(r)) > 1e-9 or round(r) < 1:
                raise ValueError(f"{what} must be a whole number, got {r:g}")
        w = tuple(float(x) for x in self.effort_window)
        if len(w) != 2 or not (0 <= w[0] < w[1]):
            raise ValueError(f"effort_window must be (start, end) with 0 <= start < end, got {self.effort_window}")
        object.__setattr__(self, "effort_window", w)
        if self.on_failure not in ("raise", "stop"):
            raise ValueError(f"on_failure must be 'raise' or 'stop', got {self.on_failure!r}")
        if not (self.com_noise_std >= 0):
            raise ValueError(f"com_noise_std must be >= 0 m, got {self.com_noise_std}")
        if self.engine not in ENGINES:
            raise ValueError(f"engine must be one of {ENGINES}, got {self.engine!r}")
        if self.walker is not None and not isinstance(self.walker, WalkerSupport):
            raise ValueError(f"walker must be a WalkerSupport or None, got {type(self.walker).__name__}")

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["passive"] = dataclasses.asdict(self.passive)
        d["walker"] = None if self.walker is None else self.walker.to_dict()
        return d


_ARRAYS = ("t", "z", "q", "v", "com", "com_command", "shoulder_positions", "shoulder_commands", "shoulder_forces",
           "activations", "excitations", "drift_position", "drift_rotation", "contact_wrenches", "muscle_forces",
           "torso_pitch", "torso_pitch_command", "torso_moments")
_ADDED_IN_2 = ("torso_pitch", "torso_pitch_command", "torso_moments")


@dataclasses.dataclass
class SimulationResult:
    """Time series of one run (sampled every ``record_period``) with its metrics and metadata."""

    t: np.ndarray                     # (n,) s
    z: np.ndarray                     # (n, nz) NLP coordinates
    q: np.ndarray                     # (n, nq) Pinocchio configuration
    v: np.ndarray                     # (n, nv)
    com: np.ndarray                   # (n, 3) m
    com_command: np.ndarray           # (n, 2) m
    shoulder_positions: np.ndarray    # (n, 2, 3) m (right, left)
    shoulder_commands: np.ndarray     # (n, 2, 3) m
    shoulder_forces: np.ndarray       # (n, 2, 3) N on the body, ground frame
    activations: np.ndarray           # (n, nm)
    excitations: np.ndarray           # (n, nm)
    drift_position: np.ndarray        # (n,) m, worse sole
    drift_rotation: np.ndarray        # (n,) rad
    contact_wrenches: np.ndarray      # (n, 2, 6) sole frames
    muscle_forces: np.ndarray         # (n, nm) N
    torso_pitch: np.ndarray           # (n,) rad, the torso's pitch in the world (NaN in version-1 files)
    torso_pitch_command: np.ndarray   # (n,) rad (NaN in version-1 files)
    torso_moments: np.ndarray         # (n,) N m on the torso about world y from the walker (zeros without one)
    metrics: dict
    meta: dict

    @property
    def walker_lever_arm(self) -> float | None:
        """The walker's shoulder-to-handle distance d (m) of the run, None without a walker."""
        w = self.meta.get("walker") or (self.meta.get("config") or {}).get("walker")
        return None if not w else float(w["lever_arm"])

    @property
    def effort(self) -> np.ndarray:
        """Upper-limb effort time series (N): sum over the shoulders of |force| + the walker's hand force |M| / d."""
        return effort_series(self.shoulder_forces, self.torso_moments, self.walker_lever_arm)

    def save(self, path, dtype=np.float64) -> Path:
        """Atomic compressed .npz with a checksum sidecar (``<path>.sha256``); ``dtype=np.float32`` halves
        the file (times stay float64)."""
        buf = io.BytesIO()
        arrays = {k: np.asarray(getattr(self, k), dtype=np.float64 if k == "t" else dtype) for k in _ARRAYS}
        header = {"schema": SCHEMA, "schema_version": SCHEMA_VERSION, "metrics": self.metrics, "meta": self.meta}
        np.savez_compressed(buf, header=np.array(to_json(header)), **arrays)
        return write_verified_bytes(path, buf.getvalue())

    @classmethod
    def load(cls, path) -> "SimulationResult":
        """Read a result written by :meth:`save`, verified against its sidecar; a missing, truncated or
        damaged file raises :class:`~posturemap.infra.artifacts.ArtifactError` (a ``ValueError``) naming it."""
        f = load_verified_npz(path)
        try:
            header = json.loads(str(f["header"]))
            version = header.get("schema_version")
            keys = _ARRAYS if version == SCHEMA_VERSION else tuple(k for k in _ARRAYS if k not in _ADDED_IN_2)
            arrays = {k: np.asarray(f[k], dtype=np.float64) for k in keys}
        except (KeyError, ValueError) as exc:
            raise ArtifactError(f"cannot read simulation result {path}: {exc}") from exc
        if header.get("schema") != SCHEMA or version not in (1, SCHEMA_VERSION):
            raise ArtifactError(f"{path} is not a simulation result of schema version 1 or {SCHEMA_VERSION}")
        if version == 1:              # no walker: no torso moment, the torso pitch was not recorded
            n = arrays["t"].size
            arrays.update(torso_pitch=np.full(n, np.nan), torso_pitch_command=np.full(n, np.nan),
                          torso_moments=np.zeros(n))
        return cls(**arrays, metrics=header["metrics"], meta=header["meta"])


def effort_series(shoulder_forces, torso_moments=None, lever_arm: float | None = None) -> np.ndarray:
    """Upper-limb effort, N: the sum over both shoulders of the Euclidean norm of the 3-D shoulder force
    (seed 002's Eq. 15) + the walker's hand force |M| / d for torso moments M (N m) at the lever d (m)."""
    f = np.asarray(shoulder_forces, dtype=float)
    e = np.linalg.norm(f, axis=-1).sum(axis=-1)
    if torso_moments is not None:
        m = np.asarray(torso_moments, dtype=float)
        if m.shape != e.shape:
            raise ValueError(f"torso moments {m.shape} do not match the shoulder forces' samples {e.shape}")
        if np.any(m != 0):
            if lever_arm is None or not (np.isfinite(lever_arm) and lever_arm > 0):
                raise ValueError(f"torso moments need the walker's lever arm (> 0 m), got {lever_arm!r}")
            e = e + np.abs(m) / float(lever_arm)
    return e


# --- the simulator ---------------------------------------------------------------------------

# SimulationConfig fields that define the dynamics: a copy sharing the dynamics cannot change them
_DYNAMICS_FIELDS = ("passive", "baumgarte_kp", "compile")


class Simulator:
    """One model + muscle set + upper-limb model; runs controllers against commands.

    ``run(controller, command)``: the closed-chain dynamics (SI: s, m, rad, N) for ``config.duration`` s in
    ``config.dt``-s steps, excitations 0-1 held between controller updates, the shoulders' PD forces following
    the commanded CoM; a :class:`SimulationResult` (time, postures, CoM, forces, effort in N, metrics).
    ``dynamics``: a :class:`~posturemap.simulation.dynamics.ClosedChainDynamics` to run on (it must
    be of this model, muscle set, passive joints about ``neutral_z`` and Baumgarte gains); default a
    new one, with the external ``loads`` and step ``observers`` given here.
    """

    def __init__(self, model: StandingModel, muscles, neutral_z, config: SimulationConfig = SimulationConfig(),
                 upper_limb: UpperLimbPD | None = None, *, dynamics: ClosedChainDynamics | None = None,
                 loads=None, observers=()):
        self.model, self.muscles, self.config = model, muscles, config
        self.neutral_z = np.asarray(neutral_z, dtype=float)
        if self.neutral_z.shape != (model.kin.nz,):
            raise ValueError(f"neutral_z must have {model.kin.nz} entries, got {self.neutral_z.shape}")
        self.upper_limb = upper_limb or UpperLimbPD(period=config.upper_limb_period)
        if abs(self.upper_limb.period - config.upper_limb_period) > 1e-12:
            raise ValueError(f"the upper-limb model updates every {self.upper_limb.period} s but the config "
                             f"says {config.upper_limb_period} s")
        if dynamics is None:
            dynamics = ClosedChainDynamics(model, muscles, config.passive, self.neutral_z[6:], config.baumgarte_kp,
                                           compile=config.compile, loads=loads, observers=observers)
        else:
            if loads is not None or observers:
                raise ValueError("give the loads and observers to the dynamics passed in (or to run())")
            self._check_dynamics(dynamics)
        self.dynamics = dynamics

    def __repr__(self) -> str:
        c = self.config
        return (f"Simulator({self.model.name!r}, {len(self.muscles.names)} muscles, {c.duration:g} s at dt {c.dt:g} s "
                f"({c.integrator}))")

    def _check_dynamics(self, dyn: ClosedChainDynamics) -> None:
        kp = float(self.config.baumgarte_kp)
        if dyn.model is not self.model or dyn.muscles is not self.muscles:
            raise ValueError("the dynamics belong to another model or muscle set")
        if dyn.passive != self.config.passive or not np.array_equal(dyn.theta_ref, self.neutral_z[6:]):
            raise ValueError("the dynamics have other passive joints (or another reference posture) than the config")
        if dyn.baumgarte != (kp, float(2 * np.sqrt(kp))):
            raise ValueError(f"the dynamics' Baumgarte gains {dyn.baumgarte} are not the config's (Kp {kp}, Kd 2 sqrt(Kp))")

    def copy(self, *, upper_limb: UpperLimbPD | None = None, **config_changes) -> "Simulator":
        """A simulator sharing this one's dynamics (compiled functions, loads, observers), with another
        upper-limb model and/or :class:`SimulationConfig` fields changed (``duration``, ``dt``, ``seed``, ...).

        The fields that define the dynamics (``passive``, ``baumgarte_kp``, ``compile``) cannot change:
        build a new :class:`Simulator`.  ``upper_limb`` defaults to this simulator's, shared (it is reset
        when a run starts): copies sharing state must not run concurrently.
        """
        fixed = [k for k in _DYNAMICS_FIELDS if k in config_changes and config_changes[k] != getattr(self.config, k)]
        if fixed:
            raise ValueError(f"{fixed} define the dynamics: build a new Simulator to change them")
        cfg = dataclasses.replace(self.config, **config_changes) if config_changes else self.config
        return Simulator(self.model, self.muscles, self.neutral_z, cfg,
                         self.upper_limb if upper_limb is None else upper_limb, dynamics=self.dynamics)

    def with_duration(self, duration: float, effort_window=None) -> "Simulator":
        """:meth:`copy` running for ``duration`` s (and, when given, with another effort window)."""
        changes = {"duration": float(duration)}
        if effort_window is not None:
            changes["effort_window"] = tuple(effort_window)
        return self.copy(**changes)

    def run(self, controller: Controller, command=None, z0=None, *, label: str = "", loads=None,
            observers=()) -> SimulationResult:
        """Run ``controller`` against ``command`` (default: hold the neutral posture) from posture ``z0``.

        ``loads``: external loads for this run only, instead of the dynamics' own (see
        :class:`~posturemap.simulation.dynamics.ClosedChainDynamics`); ``observers``: step observers
        added for this run only.  Both are restored when the run ends.
        """
        dyn = self.dynamics
        saved = dyn.loads, dyn.observers
        if loads is not None:
            dyn.loads = list(loads)
        if observers:
            dyn.observers = [*dyn.observers, *observers]
        try:
            return self._run(controller, command, z0, label)
        finally:
            dyn.loads, dyn.observers = saved

    def engine_for(self, controller: Controller) -> str:
        """The engine a run of ``controller`` uses: "compiled" or "pinocchio" (see :mod:`~posturemap.simulation.compiled_run`)."""
        return select_engine(self, controller)

    def _run(self, controller: Controller, command, z0, label: str) -> SimulationResult:
        plan = self._plan(controller, command, z0)
        engine = select_engine(self, controller)
        acc = run_compiled(self, controller, plan) if engine == "compiled" else self._loop(controller, plan)
        return self._finish(controller, plan, acc, engine, label)

    def _plan(self, controller: Controller, command, z0) -> RunPlan:
        cfg, dyn = self.config, self.dynamics
        names = tuple(self.muscles.names)
        if set(controller.muscle_names) != set(names):
            raise ValueError(f"controller {controller.name!r} drives {controller.muscle_names}, the simulation "
                             f"has muscles {names}")
        order = [controller.muscle_names.index(n) for n in names]
        period = controller.update_period
        ctrl_every = period / cfg.upper_limb_period
        if abs(ctrl_every - round(ctrl_every)) > 1e-9 or round(ctrl_every) < 1:
            raise ValueError(f"controller period {period} s is not a multiple of the upper-limb period "
                             f"{cfg.upper_limb_period} s")
        ctrl_every = int(round(ctrl_every))
        rec_every = int(round(cfg.record_period / cfg.upper_limb_period))
        n_ul = int(round(cfg.duration / cfg.upper_limb_period))
        n_rec = n_ul // rec_every + 1
        T = cfg.upper_limb_period
        command = command or HoldCommand(self.model, self.neutral_z)
        z = (self.neutral_z if z0 is None else np.asarray(z0, dtype=float)).copy()
        if z.shape != (dyn.nz,) or not np.all(np.isfinite(z)):
            raise ValueError(f"initial posture must be {dyn.nz} finite numbers")
        # commands at every upper-limb update, precomputed
        times = np.arange(n_ul + 1) * T
        if hasattr(command, "batch"):
            com_cmd_all, cps_all = command.batch(times)
        else:
            com_cmd_all = np.array([command.com(t) for t in times])
            cps_all = np.array([command.shoulders(t) for t in times])
        com_cmd_all = np.asarray(com_cmd_all, dtype=float).reshape(n_ul + 1, 2)
        cps_all = np.asarray(cps_all, dtype=float).reshape(n_ul + 1, 2, 3)
        if hasattr(command, "torso_pitches"):
            pitch_cmd_all = np.asarray(command.torso_pitches(times), dtype=float).reshape(n_ul + 1)
        else:                                    # a command without one: hold the neutral posture's torso pitch
            pitch_cmd_all = np.full(n_ul + 1, torso_pitch(self.model, self.neutral_z))
        if not (np.all(np.isfinite(com_cmd_all)) and np.all(np.isfinite(cps_all)) and np.all(np.isfinite(pitch_cmd_all))):
            raise ValueError("the command contains NaN or inf")
        return RunPlan(order=order, ctrl_every=ctrl_every, rec_every=rec_every, n_ul=n_ul, n_rec=n_rec, T=T,
                       command=command, z0=z, com_cmd=com_cmd_all, cps=cps_all, pitch_cmd=pitch_cmd_all)

    def _loop(self, controller: Controller, plan: RunPlan) -> dict:
        """The Pinocchio engine: Python steps, ``constraintDynamics`` at every stage of the integrator."""
        cfg, dyn, ul = self.config, self.dynamics, self.upper_limb
        order, ctrl_every, rec_every, n_ul, n_rec, T = (plan.order, plan.ctrl_every, plan.rec_every, plan.n_ul,
                                                        plan.n_rec, plan.T)
        com_cmd_all, cps_all, pitch_cmd_all = plan.com_cmd, plan.cps, plan.pitch_cmd
        n_sub = int(round(cfg.upper_limb_period / cfg.dt))
        h = cfg.dt
        z = plan.z0.copy()
        v = np.zeros(dyn.nv)
        rng = np.random.default_rng(cfg.seed)
        controller.reset()
        rec = new_record(n_rec, dyn.nz, dyn.nq, dyn.nv, dyn.nm)
        walker = TorsoSupportPD(cfg.walker, cfg.upper_limb_period) if cfg.walker is not None else None
        lever = cfg.walker.lever_arm if cfg.walker is not None else 1.0

        w0, w1 = cfg.effort_window
        effort_int = track_int = force_sq_int = track_sq_window = hand_int = 0.0
        window_len = 0.0
        max_dp = max_dr = 0.0
        failure = None
        com, _, sh, _ = dyn.kinematics(z)
        com0_z = com[2]
        ul.reset(cps_all[0] - sh)
        if walker is not None:
            walker.reset(pitch_cmd_all[0] - dyn.last_torso_pitch)
        dyn.reset_steps()
        u = np.zeros(dyn.nm)
        a = None
        forces = np.zeros((2, 3))
        moment = 0.0
        wall0 = time.perf_counter()
        n_rec_done = 0
        for k in range(n_ul + 1):
            t = k * T
            com, vcom, sh, (dp, dr) = dyn.kinematics(z, v)
            if dp > max_dp:
                max_dp = dp
            if dr > max_dr:
                max_dr = dr
            failure = failure_at(t, z, v, com, com0_z, cfg.fall_drop)
            if failure:
                break
            record = k % rec_every == 0 and n_rec_done < n_rec
            q = dyn.q_from_z(z) if (record or k % ctrl_every == 0) else None
            if k % ctrl_every == 0:
                obs_com = com + rng.normal(0.0, cfg.com_noise_std, 3) if cfg.com_noise_std > 0 else com
                u = controller.update(Observation(t=t, com=obs_com, com_velocity=vcom, q=q))[order]
                if a is None:
                    a = u.copy()          # activations start at the steady state of the first command
            cps = cps_all[k]
            c_cmd = com_cmd_all[k]
            forces = ul.update(sh, cps)
            pitch = dyn.last_torso_pitch
            if walker is not None:
                moment = walker.update(pitch, pitch_cmd_all[k])
            dyn.begin_step(t)           # loads evaluated, observers notified at the step's first evaluation
            if record:
                i = n_rec_done
                rec["t"][i] = t
                rec["z"][i], rec["q"][i], rec["v"][i] = z, q, v
                rec["com"][i], rec["com_command"][i] = com, c_cmd
                rec["shoulder_positions"][i], rec["shoulder_commands"][i] = sh, cps
                rec["shoulder_forces"][i] = forces
                rec["torso_pitch"][i], rec["torso_pitch_command"][i] = pitch, pitch_cmd_all[k]
                rec["torso_moments"][i] = moment
                rec["activations"][i], rec["excitations"][i] = a, u
                rec["drift_position"][i], rec["drift_rotation"][i] = dp, dr
                n_rec_done += 1
            if k == n_ul:
                if record:
                    dyn.evaluate(z, v, a, u, forces, moment)
                    self._record_dyn(rec, n_rec_done - 1)
                break
            # metrics over [t, t + T): forces are held, the CoM error is sampled at t
            err2 = float((com[0] - c_cmd[0]) ** 2 + (com[1] - c_cmd[1]) ** 2)
            track_int += T * err2
            force_sq_int += T * float(np.sum(forces * forces))
            overlap = min(t + T, w1) - max(t, w0)
            hand = abs(moment) / lever          # the walker's hand force (zero without one)
            force_sq_int += T * hand * hand
            if overlap > 0:
                effort_int += overlap * (float(np.sqrt((forces * forces).sum(axis=1)).sum()) + hand)
                hand_int += overlap * hand
                track_sq_window += overlap * err2
                window_len += overlap
            # integrate over the upper-limb period
            for j in range(n_sub):
                if cfg.integrator == "rk4":
                    k1 = dyn.evaluate(z, v, a, u, forces, moment)
                    if record and j == 0:
                        self._record_dyn(rec, n_rec_done - 1)
                    k2 = dyn.evaluate(z + 0.5 * h * k1[0], v + 0.5 * h * k1[1], a + 0.5 * h * k1[2], u, forces, moment)
                    k3 = dyn.evaluate(z + 0.5 * h * k2[0], v + 0.5 * h * k2[1], a + 0.5 * h * k2[2], u, forces, moment)
                    k4 = dyn.evaluate(z + h * k3[0], v + h * k3[1], a + h * k3[2], u, forces, moment)
                    z = z + (h / 6) * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
                    v = v + (h / 6) * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
                    a = a + (h / 6) * (k1[2] + 2 * k2[2] + 2 * k3[2] + k4[2])
                else:
                    _, vd, ad = dyn.evaluate(z, v, a, u, forces, moment)
                    if record and j == 0:
                        self._record_dyn(rec, n_rec_done - 1)
                    v = v + h * vd
                    a = a + h * ad
                    z = z + h * dyn.zdot_from_v(z, v)
                np.clip(a, 0.0, 1.0, out=a)
        wall = time.perf_counter() - wall0
        n_evals = dyn.n_evals
        dyn.n_evals = 0
        return {"rec": rec, "n_rec": n_rec_done, "failure": failure, "effort_integral": effort_int,
                "tracking_integral": track_int, "force_squared_integral": force_sq_int,
                "tracking_squared_window": track_sq_window, "hand_integral": hand_int, "window_length": window_len,
                "max_dp": max_dp, "max_dr": max_dr, "wall": wall, "n_evaluations": n_evals}

    def _finish(self, controller: Controller, plan: RunPlan, acc: dict, engine: str, label: str) -> SimulationResult:
        cfg, dyn = self.config, self.dynamics
        failure = acc["failure"]
        if failure and cfg.on_failure == "raise":
            raise SimulationError(f"{label or controller.name}: {failure}")
        n = acc["n_rec"]
        arrays = {k: acc["rec"][k][:n] for k in _ARRAYS}
        sim_time = float(arrays["t"][-1]) if n else 0.0
        window_len, wall = acc["window_length"], acc["wall"]
        w0, w1 = cfg.effort_window
        metrics = {
            "failed": failure is not None, "failure": failure, "simulated_time_s": sim_time,
            "effort_window_s": [w0, w1], "effort_integral_Ns": acc["effort_integral"],
            "mean_effort_N": acc["effort_integral"] / window_len if window_len > 0 else None,
            "mean_walker_hand_force_N": acc["hand_integral"] / window_len if window_len > 0 else None,
            "tracking_rms_m": float(np.sqrt(acc["tracking_squared_window"] / window_len)) if window_len > 0 else None,
            "tracking_integral_m2s": acc["tracking_integral"], "force_squared_integral_N2s": acc["force_squared_integral"],
            "max_drift_position_m": acc["max_dp"], "max_drift_rotation_rad": acc["max_dr"],
            "wall_time_s": wall, "real_time_factor": sim_time / wall if wall > 0 else None,
            "n_evaluations": acc["n_evaluations"], "compiled": dyn.compiled if engine == "pinocchio" else True,
            "engine": engine,
        }
        names = tuple(self.muscles.names)
        meta = {
            "label": label, "model": self.model.name, "model_hash": self.model.model_hash,
            "joint_names": list(self.model.joint_names), "muscle_names": list(names),
            "controller": controller.name,
            "command": plan.command.describe() if hasattr(plan.command, "describe") else {},
            "upper_limb": {"gains": self.upper_limb.gains.to_dict(), "N": self.upper_limb.n,
                           "period_s": self.upper_limb.period},
            "walker": None if cfg.walker is None else cfg.walker.to_dict(),
            "config": cfg.to_dict(), "neutral_z": self.neutral_z.tolist(),
            "effort_definition": "sum over both shoulders of the Euclidean norm of the 3-D shoulder force"
                                 " + the walker's hand force |torso moment| / lever arm",
        }
        return SimulationResult(**arrays, metrics=metrics, meta=meta)

    def _record_dyn(self, rec, i):
        if i < 0:
            return
        rec["contact_wrenches"][i] = self.dynamics.contact_wrenches()
        rec["muscle_forces"][i] = self.dynamics.last_muscle_forces


__all__ = ["SCHEMA", "SCHEMA_VERSION", "HoldCommand", "SimulationConfig", "SimulationError", "SimulationResult",
           "Simulator", "effort_series"]
