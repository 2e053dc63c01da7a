"""Perturbations of seed 000 on the simulator: one-arm support, the reaching arm's load, pelvis pushes.

Seed 000's subject stood with the left arm on an instrumented handle while the
right arm slid or lifted a 1-kg jar 6 in forward or 12 in left and back, paced
by a 0.5-Hz metronome; external perturbations were force pulses < 300 ms and
< 10 % body weight.  We simulate these on :class:`posturemap.simulation.Simulator`.

One-arm support (:class:`OneArmSupport`).  The left shoulder gets seed 002's
PD upper-limb force; the right shoulder gets none from the handle (the right
arm is busy).  No stimulation holds this stance on the published passive model
(:func:`one_arm_simulator` gives the stiffness numbers), so the seed-000
protocol keeps Anderson & Pandy's limit moments plus a linear joint tone
(:data:`ONE_ARM_TONE`: posturemap 0.1's tone with hip adduction, hip rotation
and subtalar inversion at 80 N m/rad), which makes every mode stable
(``simulation.stance_stability``).  Our assumption; the seed's subject stood
steadily on one arm at her standing minima.

The reaching arm (:class:`ReachingArm`).  The arm is lumped into the trunk of
our model, so its weight is already there; what the reach adds is
  * the inertia of the moving part of the arm, m_arm = forearm + hand + half the
    upper arm = (0.016 + 0.006 + 0.028/2) M (Winter 1990 Table 4.1), moving with
    the hand: -m_arm a_hand;
  * the object: lifting carries its weight and inertia, m (g - a_hand) (weight
    taken up and set down over the first and last 15 % of the move); sliding
    pushes it against its inertia and table friction (mu = 0.3):
    -m a_hand - mu m g tanh(v / 2 cm/s) along the motion; the table carries the weight;
applied as a force at the hand's position rigidly attached to the trunk (so the
trunk also feels its moment about the shoulder), not at the shoulder.  The hand
follows minimum-jerk paths (Flash & Hogan 1985) from 10 in in front of the right
shoulder at table height (just above the waist): 6 in forward (0.5 s) or 12 in to
the left (0.7 s), "briskly"; with the jar it goes out on one beep and back on the
next; with the light accelerometer (tuning) out and straight back on each beep.
The moving arm also moves the whole-body CoM: ``truth`` CoM acceleration =
model CoM acceleration + m_arm a_hand / M (what VICON's segment model would see).

External loads enter the closed-chain dynamics through :class:`LoadedDynamics`
(a :class:`posturemap.simulation.ClosedChainDynamics` whose generalized force gets
J_p^T F of each load, held over the 5-ms upper-limb period like the shoulder
forces) -- the simulator has no external-force input yet; it also logs the exact
state and acceleration at the start of every 5-ms step for sensors and metrics.
"""

from __future__ import annotations

import bisect
import dataclasses
import math

import numpy as np
import pinocchio as pin

from ..simulation.dynamics import ClosedChainDynamics, StepLog
from ..muscles.passive import LEGACY_TONE, PassiveJoints
from ..simulation.simulator import SimulationConfig, Simulator
from ..config.subject import GRAVITY
from ..simulation.stability import muscle_stiffness, stance_stability
from ..simulation.upper_limb import UpperLimbGains, UpperLimbPD
from ..simulation.walker import WalkerSupport

INCH = 0.0254
ONE_ARM_TONE = tuple(sorted({**dict(LEGACY_TONE), "hip_adduction": 80.0, "hip_rotation": 80.0,
                             "subtalar_inversion": 80.0}.items()))
ARM_MASS_FRACTION = 0.016 + 0.006 + 0.028 / 2
G_VEC = np.array([0.0, 0.0, -GRAVITY])
TABLE_HEIGHT_FRACTION = 0.62     # of height: just above the waist (Winter's iliac crest ~ 0.60 H)
ACCELEROMETER_MASS = 0.05        # kg, the slid accelerometer of the tuning runs (our estimate)


# --- dynamics with external loads and a log ------------------------------------------------------
class LoadedDynamics(ClosedChainDynamics):
    """Closed-chain dynamics with the external-load input on (``loads``, none at first) and a log of
    (t, z, v, a, u, vdot) at the start of every step (``log``, a :class:`~posturemap.simulation.dynamics.StepLog`)."""

    def __init__(self, *args, **kwargs):
        self.step_log = StepLog()
        super().__init__(*args, loads=[], observers=[self.step_log], **kwargs)

    @property
    def log(self) -> list:
        return self.step_log.log

    def tick(self, t: float) -> None:
        """A step starts at ``t`` (:meth:`begin_step`; the simulator calls that itself)."""
        self.begin_step(t)

    def clear(self) -> None:
        self.reset_steps()

    def trajectory(self) -> dict:
        """The log as arrays: t (n), z, v, a, u, vdot."""
        return self.step_log.trajectory()


class TickingUpperLimb(UpperLimbPD):
    """Seed 002's PD arms on the ``support`` shoulders only; ticks the loaded dynamics' clock every update."""

    # update() is the PD law times the support mask; the tick only marks the dynamics' step start, which the
    # simulator's compiled engine does itself (it evaluates the loads and notifies the observers every step)
    compiled_law = True

    def __init__(self, dynamics: LoadedDynamics | None = None, support=("right", "left"), **kwargs):
        super().__init__(**kwargs)
        self.dynamics = dynamics
        self._mask = np.array([[side in support] for side in ("right", "left")], float)
        self.force_mask = np.repeat(self._mask, 3, axis=1)
        self._k = 0

    def reset(self, error0=None) -> None:
        super().reset(error0)
        self._k = 0
        if self.dynamics is not None:
            self.dynamics.clear()

    def update(self, shoulder_positions, commanded_positions) -> np.ndarray:
        force = super().update(shoulder_positions, commanded_positions) * self._mask
        self.last_force = force
        if self.dynamics is not None:
            self.dynamics.tick(self._k * self.period)
        self._k += 1
        return force


class OneArmSupport(TickingUpperLimb):
    """Seed 000's stance: the left arm on the handle, the right arm free (it reaches)."""

    def __init__(self, dynamics: LoadedDynamics | None = None, **kwargs):
        super().__init__(dynamics, support=("left",), **kwargs)


def with_loaded_dynamics(sim: Simulator, support=("right", "left")) -> Simulator:
    """A simulator like ``sim`` (same settings and arms) on :class:`LoadedDynamics`, the arms on the ``support``
    shoulders only."""
    cfg, old = sim.config, sim.upper_limb
    dyn = LoadedDynamics(sim.model, sim.muscles, cfg.passive, sim.neutral_z[6:], cfg.baumgarte_kp, compile=cfg.compile)
    return Simulator(sim.model, sim.muscles, sim.neutral_z, cfg,
                     TickingUpperLimb(None, support, gains=old.gains, n=old.n, period=old.period), dynamics=dyn)


def one_arm_simulator(setup, duration: float, passive: PassiveJoints | None = None, **config) -> Simulator:
    """A :class:`Simulator` of the seed-000 subject standing on the left arm, with :class:`LoadedDynamics`."""
    # Seed 000's one-arm stance keeps the tone ONE_ARM_TONE on Anderson & Pandy's limit moments (OUR ASSUMPTION,
    # stated in README and REPORT) because no stimulation holds it on the published body.  Stiffness at the
    # quiet posture (one_arm_stiffness): least stable mode -84.5 N m/rad at the standing minima, -90.4 with the support
    # channels at their maximum, -101.4 with all 22 channels at maximum (trunk pitch with hips and ankles, the
    # shoulders still); with a one-hand torso-pitch support (WalkerSupport(n_arms=1)) -25.3 / -29.7 / -38.2
    # (hip rotation-adduction with the trunk); with the tone +37.9.  Along that mode the simulator's muscles
    # (force-length slope and moment-arm change, no short-range stiffness) add -15 to +2 N m/rad at any
    # stimulation, the published passive moments +10 to +13, the tone +113 to +207: the seed's standing minima
    # cannot be derived from a stiffness requirement on this muscle model, since no stimulation meets it.  In the
    # simulator, without the tone the subject collapses onto the support arm within 6 s (228-300 N on it, CoM
    # 14-20 cm to the left, a hip 41-70 deg), with the one-hand support and every channel at maximum too.  A
    # one-hand torso impedance about pitch, roll and yaw (not in WalkerSupport) is stable only from
    # k_hand = 2000 N/m, above the published hand-stiffness range.
    config.setdefault("walker", None)
    cfg = SimulationConfig(duration=duration, passive=passive or PassiveJoints(model="limit_moments", tone=ONE_ARM_TONE),
                           **config)
    z = np.asarray(setup.z, dtype=float)
    dyn = LoadedDynamics(setup.model, setup.muscles, cfg.passive, z[6:], cfg.baumgarte_kp, compile=cfg.compile)
    return Simulator(setup.model, setup.muscles, z, cfg, OneArmSupport(period=cfg.upper_limb_period), dynamics=dyn)


def one_arm_stiffness(setup, pulse_widths=None, passive: PassiveJoints | None = None,
                      walker: WalkerSupport | None = None, gains: UpperLimbGains | None = None) -> dict:
    """Static stability of seed 000's one-arm stance at the quiet posture (:func:`stance_stability`'s record).

    The left shoulder's PD springs (``gains``, default seed 002's Table), none on the right (the reaching arm:
    a negligible 1e-9 N/m, the gains must be > 0); ``passive`` (default the published model); the muscles'
    stiffness (:func:`muscle_stiffness`) at the channels' activations for ``pulse_widths`` (us; default the
    standing minima); ``walker``: a torso-pitch support, none by default as in :func:`one_arm_simulator`."""
    gains = gains or UpperLimbGains.paper()
    kp = gains.KP.copy()
    kp[0] = 1e-9
    one_arm = UpperLimbGains(kp, gains.KD)
    pw = setup.table.pw_min if pulse_widths is None else np.asarray(pulse_widths, dtype=float)
    acts = setup.table.activations(pw, tuple(setup.muscles.names))
    km = muscle_stiffness(setup.model, setup.muscles, acts, setup.z)
    return stance_stability(setup.model, setup.z, gains=one_arm, passive=passive or PassiveJoints(),
                            extra_stiffness=km, walker=walker)


def for_duration(sim: Simulator, duration: float) -> Simulator:
    """``sim`` (sharing its dynamics) running for ``duration`` s, the effort integrated over all of it."""
    return sim.with_duration(duration, effort_window=(0.0, float(duration)))


# --- loads ----------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class PelvisPush:
    """Half-sine force pulse at the pelvis origin: ``amplitude`` N along ``direction`` (ground frame)."""

    onset: float
    duration: float = 0.2
    amplitude: float = 50.0
    direction: tuple = (1.0, 0.0, 0.0)
    frame: str = "pelvis"

    def active(self, t0: float, t1: float) -> bool:
        """Whether the pulse may push at some time in [t0, t1] (closed: sin(pi) is not exactly zero)."""
        return t1 >= self.onset and t0 <= self.onset + self.duration

    def force(self, t: float) -> np.ndarray:
        s = (t - self.onset) / self.duration
        if not (0.0 <= s <= 1.0):
            return np.zeros(3)
        d = np.asarray(self.direction, float)
        return self.amplitude * np.sin(np.pi * s) * d / np.linalg.norm(d)

    def generalized_force(self, t, q, dyn) -> np.ndarray:
        f = self.force(t)
        if not f.any():
            return np.zeros(dyn.nv)
        return dyn.point_jacobian(q, self.frame).T @ f        # at the frame's origin


def seed_push_limits(model) -> dict:
    """Seed 000's 'moderate' external perturbations: < 300 ms, < 10 % body weight."""
    return {"max_duration_s": 0.3, "max_amplitude_N": 0.1 * model.total_mass * GRAVITY}


def _min_jerk(s, xp=np):
    """Minimum-jerk (Flash & Hogan 1985) position, velocity and acceleration factors at phase s in [0, 1]
    (clipped); ``xp``: :data:`numpy` for arrays, :class:`_Floats` for one float (numpy is ~1 us a call)."""
    s = xp.clip(s, 0.0, 1.0)
    return (10 * s**3 - 15 * s**4 + 6 * s**5, (30 * s**2 - 60 * s**3 + 30 * s**4), (60 * s - 180 * s**2 + 120 * s**3))


class _Floats:
    """The numpy functions the hand's path formulas use, for one Python float (the simulator asks every step)."""
    sin, cos, pi, minimum = staticmethod(math.sin), staticmethod(math.cos), math.pi, staticmethod(min)

    @staticmethod
    def clip(s, lo, hi):
        return min(max(s, lo), hi)


def _move_path(s, duration: float, lift_height: float, carry_ramp: float, xp=np):
    """Factors of one move at phase ``s`` (float or array): (p, dp, ddp) of the minimum-jerk path (offset =
    start + p d, velocity dp d / T, acceleration ddp d / T^2), the lift's vertical (z, dz, ddz) (zero for a
    slide: ``lift_height`` 0) and the carrying fraction.  One formula for the simulator's float steps and the
    vectorised post-processing."""
    p, dp, ddp = _min_jerk(s, xp)
    h, T = lift_height, duration
    lift = (h * xp.sin(xp.pi * s) ** 2, h * xp.pi * xp.sin(2 * xp.pi * s) / T,
            2 * h * xp.pi**2 * xp.cos(2 * xp.pi * s) / T**2)
    carry = xp.clip(xp.minimum(s, 1 - s) / carry_ramp, 0.0, 1.0) if carry_ramp > 0 else 1.0 + 0 * s
    return p, dp / T, ddp / T**2, lift, carry


@dataclasses.dataclass(frozen=True)
class Move:
    onset: float
    duration: float
    start: tuple          # hand offset from its rest position, m (ground frame)
    end: tuple


@dataclasses.dataclass
class ReachingArm:
    """The right arm moving an object (see the module docstring); a load for :class:`LoadedDynamics`."""

    moves: tuple
    mode: str                           # "slide" or "lift"
    object_mass: float                  # kg
    arm_mass: float                     # kg, the moving part of the arm
    hand_rest: np.ndarray               # world position of the hand at rest (start of the object path)
    body_mass: float                    # kg, for the whole-body CoM correction
    friction: float = 0.3
    lift_height: float = 0.05
    carry_ramp: float = 0.15

    def __post_init__(self):
        onsets = [mv.onset for mv in self.moves]
        ends = [mv.onset + mv.duration for mv in self.moves]
        if any(mv.duration <= 0 for mv in self.moves):
            raise ValueError("every move needs a positive duration")
        if any(b < a for a, b in zip(onsets, onsets[1:])) or any(o < e for e, o in zip(ends, onsets[1:])):
            raise ValueError("the moves must follow one another (each starts when or after the one before ends)")
        self._onsets, self._ends = onsets, ends

    def _lift(self) -> float:
        return self.lift_height if self.mode == "lift" else 0.0

    def _move_at(self, t: float) -> int | None:
        """Index of the move whose closed interval holds ``t`` (the earlier where two touch), or None."""
        i = bisect.bisect_right(self._onsets, t) - 1
        if i > 0 and t <= self._ends[i - 1]:
            i -= 1
        return i if i >= 0 and t <= self._ends[i] else None

    def hand(self, t: float):
        """(offset from rest (3), velocity (3), acceleration (3), carrying fraction, moving) at time t."""
        t = float(t)
        i = self._move_at(t)
        if i is not None:
            mv = self.moves[i]
            s = (t - mv.onset) / mv.duration
            p, dp, ddp, (lz, ldz, lddz), carry = _move_path(s, mv.duration, self._lift(), self.carry_ramp, _Floats)
            a, b = mv.start, mv.end
            d = (b[0] - a[0], b[1] - a[1], b[2] - a[2])
            pos = np.array([a[0] + p * d[0], a[1] + p * d[1], a[2] + p * d[2] + lz])
            vel = np.array([dp * d[0], dp * d[1], dp * d[2] + ldz])
            acc = np.array([ddp * d[0], ddp * d[1], ddp * d[2] + lddz])
            return pos, vel, acc, float(carry), True
        done = bisect.bisect_left(self._ends, t)           # moves ended before t: at rest at the last one's end
        last = np.asarray(self.moves[done - 1].end, float) if done else np.zeros(3)
        return last, np.zeros(3), np.zeros(3), 0.0, False

    def hand_many(self, times):
        """:meth:`hand` at every time of ``times`` (n,), vectorised: offsets, velocities, accelerations (n, 3),
        carrying fractions and moving flags (n,).  Where moves overlap, the first move counts, as in :meth:`hand`."""
        t = np.asarray(times, dtype=float).ravel()
        pos, vel, acc = np.zeros((t.size, 3)), np.zeros((t.size, 3)), np.zeros((t.size, 3))
        carry, moving = np.zeros(t.size), np.zeros(t.size, bool)
        for mv in self.moves:                       # at rest: the end of the last finished move
            pos[t > mv.onset + mv.duration] = np.asarray(mv.end, float)
        for mv in self.moves:
            sel = (mv.onset <= t) & (t <= mv.onset + mv.duration) & ~moving
            if not sel.any():
                continue
            s = (t[sel] - mv.onset) / mv.duration
            p, dp, ddp, lift, c = _move_path(s, mv.duration, self._lift(), self.carry_ramp)
            a, d = np.asarray(mv.start, float), np.subtract(mv.end, mv.start)
            pos[sel] = a + p[:, None] * d
            vel[sel] = dp[:, None] * d
            acc[sel] = ddp[:, None] * d
            for col, k in zip(lift, (pos, vel, acc)):
                k[sel, 2] += col
            carry[sel], moving[sel] = c, True
        return pos, vel, acc, carry, moving

    def active(self, t0: float, t1: float) -> bool:
        """Whether the arm may push at some time in [t0, t1]: during a move (closed); at rest its force is zero."""
        return any(t1 >= mv.onset and t0 <= mv.onset + mv.duration for mv in self.moves)

    def force(self, t: float) -> np.ndarray:
        """Force on the body at the hand (ground frame, N)."""
        return self._force(*self.hand(t)[1:])

    def _force(self, vel, acc, carry, moving) -> np.ndarray:
        f = -self.arm_mass * acc
        if not moving:
            return f
        m = self.object_mass
        if self.mode == "lift":
            f = f + carry * m * (G_VEC - acc)
        else:
            speed = math.hypot(vel[0], vel[1])
            along = vel[:2] / speed if speed > 1e-9 else np.zeros(2)
            f[:2] += -m * acc[:2] - self.friction * m * GRAVITY * math.tanh(speed / 0.02) * along
        return f

    def generalized_force(self, t, q, dyn) -> np.ndarray:
        pos, *motion = self.hand(t)             # once per step (the simulator asks at every step)
        f = self._force(*motion)
        if not f.any():
            return np.zeros(dyn.nv)
        return dyn.point_jacobian(q, "torso", self.hand_rest + pos).T @ f

    def com_correction(self, t) -> np.ndarray:
        """Whole-body CoM acceleration added by the moving arm (m/s^2): m_arm a_hand / M."""
        return self.arm_mass * self.hand(t)[2] / self.body_mass

    def com_corrections(self, times) -> np.ndarray:
        """:meth:`com_correction` at every time of ``times`` (n,): (n, 3), vectorised."""
        return self.arm_mass * self.hand_many(times)[2] / self.body_mass

    def onsets(self) -> np.ndarray:
        return np.array([mv.onset for mv in self.moves])


def reaching_arm(model, z, axis: str = "ap", mode: str = "slide", n_shifts: int = 10, period: float = 2.0,
                 first_onset: float = 1.0, return_immediately: bool = False, object_mass: float = 1.0,
                 rng: np.random.Generator | None = None, jitter: float = 0.0) -> ReachingArm:
    """Seed 000's paced reaching: ``n_shifts`` moves (out, back, out, ...) on a ``period``-s metronome.

    ``return_immediately``: out and back on each beep (the accelerometer slide used for tuning);
    otherwise out on one beep and back on the next (the 1-kg jar).  ``jitter`` (fraction) varies
    each move's distance and duration, and its onset by jitter x 0.1 s (seeded ``rng``).
    """
    if axis not in ("ap", "ml") or mode not in ("slide", "lift"):
        raise ValueError(f"axis must be 'ap' or 'ml' and mode 'slide' or 'lift', got {axis!r}, {mode!r}")
    dist, dur = (6 * INCH, 0.5) if axis == "ap" else (12 * INCH, 0.7)
    direction = np.array([1.0, 0, 0]) if axis == "ap" else np.array([0, 1.0, 0])
    rng = rng or np.random.default_rng(0)
    moves, out = [], False
    for k in range(n_shifts):
        j = (lambda: 1.0 + jitter * rng.uniform(-1, 1)) if jitter > 0 else (lambda: 1.0)
        onset = first_onset + k * period + (0.1 * jitter * rng.uniform(-1, 1) if jitter > 0 else 0.0)
        d, T = dist * j(), dur * j()
        if return_immediately:
            moves += [Move(onset, T, (0, 0, 0), tuple(d * direction)), Move(onset + T, T, tuple(d * direction), (0, 0, 0))]
        else:
            a, b = (np.zeros(3), d * direction) if not out else (d * direction, np.zeros(3))
            moves.append(Move(onset, T, tuple(a), tuple(b)))
            out = not out
    pm = model.model
    data = pm.createData()
    pin.framesForwardKinematics(pm, data, model.q_from_z(z))
    sh = data.oMf[pm.getFrameId("shoulder_r")].translation
    table = TABLE_HEIGHT_FRACTION * model.subject.height          # "just above the subject's waist"
    rest = np.array([sh[0] + 10 * INCH, sh[1], table])
    mass = object_mass if not return_immediately else ACCELEROMETER_MASS
    return ReachingArm(tuple(moves), mode, mass, ARM_MASS_FRACTION * model.total_mass, rest, model.total_mass)


# --- running a trial ---------------------------------------------------------------------------------
@dataclasses.dataclass
class Trial:
    """One simulated trial, sampled every 5 ms (the start of each upper-limb period)."""

    t: np.ndarray
    z: np.ndarray
    q: np.ndarray
    v: np.ndarray
    vdot: np.ndarray
    com_acc: np.ndarray         # (n, 3) whole-body CoM acceleration, arm correction included, m/s^2
    support_force: np.ndarray   # (n, 3) left-shoulder (support) force, N
    result: object              # the SimulationResult (10-ms records)
    loads: tuple

    @property
    def support_load(self) -> np.ndarray:
        """Total UE loading of the support arm: |force| (N), seed 000's 'vector sum'."""
        return np.linalg.norm(self.support_force, axis=1)


def com_accelerations(model, q, v, vdot) -> np.ndarray:
    data = model.model.createData()
    out = np.empty((len(q), 3))
    for i, (qi, vi, ai) in enumerate(zip(q, v, vdot)):
        pin.centerOfMass(model.model, data, qi, vi, ai)
        out[i] = data.acom[0]
    return out


def run_trial(sim: Simulator, controller, loads=(), z0=None, duration: float | None = None, label: str = "") -> Trial:
    """Run ``controller`` on the one-arm simulator with external ``loads`` from posture ``z0``."""
    dyn = sim.dynamics
    if not isinstance(dyn, LoadedDynamics):
        raise TypeError("run_trial needs a simulator from one_arm_simulator()")
    if duration is not None:
        sim = for_duration(sim, duration)
    res = sim.run(controller, z0=z0, label=label, loads=loads)
    tr = dyn.trajectory()
    q = dyn.model.kin.to_pinocchio_many(tr["z"])
    acc = com_accelerations(sim.model, q, tr["v"], tr["vdot"])
    for load in loads:
        if hasattr(load, "com_corrections"):
            acc = acc + load.com_corrections(tr["t"])
        elif hasattr(load, "com_correction"):
            acc = acc + np.array([load.com_correction(t) for t in tr["t"]])
    # support force at the same 5-ms instants: the record is every 10 ms, hold the last value
    idx = np.clip(np.searchsorted(res.t, tr["t"], side="right") - 1, 0, len(res.t) - 1)
    return Trial(tr["t"], tr["z"], q, tr["v"], tr["vdot"], acc, res.shoulder_forces[idx, 1], res, tuple(loads))


def settle(sim: Simulator, controller, duration: float = 4.0) -> np.ndarray:
    """Quiet standing under ``controller``: the posture after ``duration`` s from neutral (v ~ 0)."""
    res = for_duration(sim, duration).run(controller, label="settle")
    return res.z[-1].copy()
