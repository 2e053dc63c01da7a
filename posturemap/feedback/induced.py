"""Centre-of-mass accelerations induced by each stimulation channel (seed 000, Methods D Step 1).

Seed 000 (Nataraj et al. 2012) measured these on a live subject: from quiet
standing, one channel's pulse width was raised from its standing minimum to its
maximum for a 750-ms pulse train and the peak AP and ML CoM acceleration within
500 ms was recorded (80 trials per channel).  Its simulation companion (ref. 12)
computed the *instantaneous* effect from the equations of motion instead, which
is what :func:`induced_accelerations` does on our model; :func:`pulse_train_trials` simulates the
seed's live pulse-train trials on the one-arm-supported simulator (:mod:`posturemap.perturbations`),
and :func:`induced_stage` puts both side by side with the seed's 2-SD selection rule (Table 1).

Instantaneous induced acceleration.  At the quiet-standing posture q with
v = 0, channel j's maximal change of stimulation changes the muscle
activations from a_min (every channel at its standing-minimum pulse width,
through the channel table's recruitment curves and muscle shares) to a_j
(channel j at its maximum, the others at their minimum).  At v = 0 the Hill
forces (rigid tendon, force-velocity = 1) change by the active part only, so the
generalised force changes by

    dtau_j = muscles.generalized_forces(a_j, z) - muscles.generalized_forces(a_min, z).

The closed-chain forward dynamics (both soles held by 6-D rigid contacts,
Pinocchio's ``constraintDynamics``) are affine in tau at fixed (q, v), so the
acceleration change is dvdot_j = vdot(tau_min + dtau_j) - vdot(tau_min), and
the CoM acceleration change is J_com dvdot_j (the drift term dJ_com v is zero
at v = 0 and cancels in the difference anyway).  With both feet held the body
keeps 8 degrees of freedom (pelvis 6 + trunk 2, the two legs closing the
chain), so the CoM can still accelerate horizontally; with straight knees the
vertical CoM acceleration is (nearly) zero to first order, which is the seed's
assumption that the inferior-superior component is negligible.

Axes: x anterior (AP, + forward), y left (ML, + left), SI units (m/s^2).
"""

from __future__ import annotations

import dataclasses
import functools

from scipy.signal import butter, sosfiltfilt
import numpy as np
import pinocchio as pin

from ..control.base import constant_stimulation
from ..infra import progress
from .perturbations import PelvisPush, one_arm_simulator, run_trial, settle
from .setup import StandingSetup, seed000_context
from ..control.base import Controller
from ..model.standing import StandingModel
from ..stimulation.channels import ChannelTable


SEED_RETAINED = ("RGS", "LGS", "RTA", "LTA", "RME", "LME", "RESs", "LESs", "RRF", "LRF", "RAD", "LAD")


class RigidStanceDynamics:
    """Instantaneous forward dynamics of the standing model with both soles held by 6-D rigid contacts.

    Not the simulator's :class:`posturemap.simulation.dynamics.ClosedChainDynamics` (which integrates
    muscles, passive moments and shoulder forces over time): this evaluates vdot for a given
    generalized force at one state, which is all the induced-acceleration analysis needs.

    The contact targets are the soles' neutral floor placements (``model.sole_targets``).
    ``baumgarte`` = (Kp, Kd) of Pinocchio's corrector: zero by default, which is
    right for an instantaneous evaluation at a posture that satisfies the contacts.
    """

    def __init__(self, model: StandingModel, baumgarte=(0.0, 0.0), mu: float = 1e-12, max_iter: int = 10):
        self.model = model
        pm = model.model
        self.data = pm.createData()
        self.contact_models = pin.StdVec_RigidConstraintModel()
        for frame, target in zip(model.stance.sole_frames, model.sole_targets):
            fr = pm.frames[pm.getFrameId(frame)]
            cm = pin.RigidConstraintModel(pin.ContactType.CONTACT_6D, pm, fr.parentJoint, fr.placement, 0, target,
                                          pin.ReferenceFrame.LOCAL)
            cm.name = frame
            if any(baumgarte):
                cm.setBaumgarteCorrectorParameters(pin.BaumgarteCorrectorParameters(*map(float, baumgarte)))
            self.contact_models.append(cm)
        self.contact_datas = pin.StdVec_RigidConstraintData()
        for cm in self.contact_models:
            self.contact_datas.append(cm.createData())
        pin.initConstraintDynamics(pm, self.data, self.contact_models, self.contact_datas)
        self.settings = pin.ProximalSettings(1e-12, mu, max_iter)

    def acceleration(self, q, v, tau) -> np.ndarray:
        """vdot (nv,) of the closed chain under generalised force ``tau`` (gravity included)."""
        pm = self.model.model
        return pin.constraintDynamics(pm, self.data, np.asarray(q, float), np.asarray(v, float),
                                      np.asarray(tau, float), self.contact_models, self.contact_datas,
                                      self.settings).copy()

    def contact_forces(self) -> list[np.ndarray]:
        """Contact wrenches (LOCAL sole frame, force then moment) of the last :meth:`acceleration` call."""
        return [np.array(cd.contact_force.vector) for cd in self.contact_datas]

    def com_jacobian(self, q) -> np.ndarray:
        return pin.jacobianCenterOfMass(self.model.model, self.data, np.asarray(q, float)).copy()


@dataclasses.dataclass(frozen=True)
class ChannelInduced:
    """Instantaneous CoM acceleration change of one channel's maximal stimulation change, m/s^2."""
    name: str
    ap: float
    ml: float
    vertical: float
    support: bool            # used for standing support (standing-minimum pulse width > 0), Table 1 '*'
    surface: bool            # surface stimulation, Table 1 '**'
    pw_min_us: float
    pw_max_us: float

    @property
    def total(self) -> float:
        return float(np.hypot(self.ap, self.ml))


@dataclasses.dataclass(frozen=True)
class InducedAccelerations:
    channels: tuple           # of ChannelInduced, in channel-table order
    com: np.ndarray           # quiet-standing CoM, m
    method: str = "instantaneous, equations of motion (closed chain, v = 0)"

    @property
    def names(self) -> tuple:
        return tuple(c.name for c in self.channels)

    @property
    def ap(self) -> np.ndarray:
        return np.array([c.ap for c in self.channels])

    @property
    def ml(self) -> np.ndarray:
        return np.array([c.ml for c in self.channels])

    @property
    def total(self) -> np.ndarray:
        return np.hypot(self.ap, self.ml)

    def subset(self, names) -> "InducedAccelerations":
        by = {c.name: c for c in self.channels}
        missing = [n for n in names if n not in by]
        if missing:
            raise KeyError(f"no induced acceleration for channel(s) {missing}; have {self.names}")
        return dataclasses.replace(self, channels=tuple(by[n] for n in names))

    def rows(self) -> list[list]:
        """CSV rows: name, AP, ML, total (mm/s^2), support, surface."""
        return [[c.name, 1e3 * c.ap, 1e3 * c.ml, 1e3 * c.total, c.support, c.surface] for c in self.channels]


def standing_activations(table: ChannelTable, muscle_names, pulse_widths=None) -> np.ndarray:
    """Muscle activations with every channel at its standing minimum (or at ``pulse_widths``)."""
    pw = table.pw_min if pulse_widths is None else np.asarray(pulse_widths, float)
    return table.activations(pw, tuple(muscle_names))


def channel_activations(table: ChannelTable, muscle_names, channel: str) -> np.ndarray:
    """Activations with ``channel`` at its maximum pulse width and the others at their minimum."""
    pw = table.pw_min.copy()
    pw[table.names.index(channel)] = table[channel].pw_max_us
    return table.activations(pw, tuple(muscle_names))


def induced_accelerations(model: StandingModel, muscles, table: ChannelTable, z, channels=None,
                          dynamics: RigidStanceDynamics | None = None) -> InducedAccelerations:
    """Instantaneous CoM acceleration change of each channel (seed 000's Table 1, from the equations of motion).

    ``z``: NLP coordinates of the quiet-standing posture (``neutral_posture(model).z``);
    ``muscles``: a :class:`posturemap.muscles.MuscleSet`; ``channels``: names (default: all).
    """
    dyn = dynamics or RigidStanceDynamics(model)
    z = np.asarray(z, float)
    q = model.q_from_z(z)
    v = np.zeros(model.model.nv)
    a_min = standing_activations(table, muscles.names)
    tau_min = muscles.generalized_forces(a_min, z)
    vdot_min = dyn.acceleration(q, v, tau_min)
    Jc = dyn.com_jacobian(q)
    out = []
    for name in (channels or table.names):
        a_j = channel_activations(table, muscles.names, name)
        dtau = muscles.generalized_forces(a_j, z) - tau_min
        dacc = Jc @ (dyn.acceleration(q, v, tau_min + dtau) - vdot_min)
        ch = table[name]
        out.append(ChannelInduced(name=name, ap=float(dacc[0]), ml=float(dacc[1]), vertical=float(dacc[2]),
                                  support=ch.is_support, surface=ch.kind == "surface",
                                  pw_min_us=ch.pw_min_us, pw_max_us=ch.pw_max_us))
    return InducedAccelerations(tuple(out), model.com(z))


# --- statistics over trials and the seed's selection rule -----------------------------------------
@dataclasses.dataclass(frozen=True)
class ChannelTrialStats:
    """Peak induced CoM accelerations of one channel over repeated trials (m/s^2)."""
    name: str
    ap_mean: float
    ap_sd: float
    ml_mean: float
    ml_sd: float
    total_mean: float
    total_sd: float
    n_trials: int
    support: bool = False
    surface: bool = False

    @property
    def retained(self) -> bool:
        return retain(self.total_mean, self.total_sd)


def retain(total_mean, total_sd, factor: float = 2.0):
    """Seed 000's rule: keep a channel for the map when its mean total acceleration exceeds twice its SD."""
    return np.asarray(total_mean) > factor * np.asarray(total_sd)


def trial_stats(name: str, peaks_ap, peaks_ml, support=False, surface=False) -> ChannelTrialStats:
    """Mean +- SD (sample, ddof 1) of per-trial signed peak AP and ML accelerations and of their total."""
    ap = np.asarray(peaks_ap, float)
    ml = np.asarray(peaks_ml, float)
    if ap.shape != ml.shape or ap.ndim != 1 or ap.size < 2:
        raise ValueError(f"need matching 1-D arrays of >= 2 trial peaks, got {ap.shape} and {ml.shape}")
    tot = np.hypot(ap, ml)
    return ChannelTrialStats(name, float(ap.mean()), float(ap.std(ddof=1)), float(ml.mean()), float(ml.std(ddof=1)),
                             float(tot.mean()), float(tot.std(ddof=1)), int(ap.size), bool(support), bool(surface))


def summed_maxima(ap, ml) -> dict:
    """The seed's per-direction maxima: sum of the channels' induced accelerations in each direction (m/s^2)."""
    ap = np.asarray(ap, float)
    ml = np.asarray(ml, float)
    return {"front": float(ap[ap > 0].sum()), "back": float(-ap[ap < 0].sum()),
            "left": float(ml[ml > 0].sum()), "right": float(-ml[ml < 0].sum())}


PEAK_WINDOW = 0.5        # s: the seed's window after pulse-train onset
PULSE_TRAIN = 0.75       # s: the seed's pulse-train duration
PEAK_FLOOR = 0.05        # m/s^2: "acceleration values < 50 mm/s^2 are set to zero" (seed 000, Figure 4 note)


def trial_peak(t, acc, onset: float, window: float = PEAK_WINDOW, floor: float = PEAK_FLOOR) -> np.ndarray:
    """Signed peak change of each acceleration component within ``window`` after ``onset``.

    ``acc`` (T, k) sampled at times ``t``; the change is taken from the last sample
    before onset; a peak whose magnitude is below ``floor`` counts as 0.
    """
    t = np.asarray(t, float)
    acc = np.asarray(acc, float).reshape(len(t), -1)
    before = np.nonzero(t < onset)[0]
    ref = acc[before[-1]] if before.size else acc[0]
    sel = (t >= onset) & (t <= onset + window + 1e-12)
    if not sel.any():
        raise ValueError(f"no samples within [{onset}, {onset + window}] s")
    d = acc[sel] - ref
    k = np.argmax(np.abs(d), axis=0)
    peak = d[k, np.arange(d.shape[1])]
    return np.where(np.abs(peak) < floor, 0.0, peak)


# --- simulated pulse-train trials (seed 000's live procedure, on our simulator) --------------------
class PulseTrain(Controller):
    """Every channel at its standing minimum, one channel at its maximum during the pulse train."""
    name = "pulse train"
    reads_step_log = False

    def __init__(self, table: ChannelTable, muscle_names, channel: str, onset: float, duration: float = PULSE_TRAIN):
        super().__init__(muscle_names)
        self.table, self.channel, self.onset, self.duration = table, channel, float(onset), float(duration)
        self._j = table.names.index(channel)

    def compute(self, obs):
        pw = self.table.pw_min.copy()
        if self.onset - 1e-9 <= obs.t < self.onset + self.duration - 1e-9:
            pw[self._j] = self.table[self.channel].pw_max_us
        return self.table.activations(pw, self.muscle_names)


@dataclasses.dataclass(frozen=True)
class TrialVariability:
    """Seeded trial-to-trial variability of the simulated pulse-train trials.

    ``sway_force_N``: SD of a random horizontal half-sine push (200 ms) at the pelvis shortly
    before onset, so each trial starts from a slightly different sway state; ``onset_jitter_s``:
    uniform jitter of the onset; ``noise_mm_s2``: white noise on the measured CoM acceleration at
    100 Hz, then smoothed by a zero-phase 4th-order Butterworth low-pass at ``lowpass_hz`` (the seed
    double-differentiated VICON markers and smoothed them with low-pass digital filters, its
    ref. 22; the numbers are our assumption).
    """

    sway_force_N: float = 3.0
    onset_jitter_s: float = 0.05
    noise_mm_s2: float = 20.0
    lowpass_hz: float = 10.0

    @classmethod
    def none(cls) -> "TrialVariability":
        return cls(0.0, 0.0, 0.0, 0.0)

    def measure(self, acc, rate_hz: float, rng) -> np.ndarray:
        """The 'VICON' CoM acceleration: truth + noise, low-pass filtered (zero phase)."""
        acc = np.array(acc, float)
        if self.noise_mm_s2 > 0:
            acc += rng.normal(0, 1e-3 * self.noise_mm_s2, acc.shape)
        if self.lowpass_hz > 0:
            acc = sosfiltfilt(_lowpass(self.lowpass_hz, rate_hz).copy(), acc, axis=0)    # (SciPy writes to it)
        return acc


@functools.lru_cache(maxsize=8)
def _lowpass(cutoff_hz: float, rate_hz: float) -> np.ndarray:
    """The 4th-order Butterworth low-pass (second-order sections) of :meth:`TrialVariability.measure`, designed
    once per (cutoff, rate): every trial filters with it (the design cost ~ the trial's own post-processing)."""
    return butter(4, cutoff_hz, fs=rate_hz, output="sos")


def channel_trials(setup: StandingSetup, sim, z_quiet, channel: str, n_trials: int, rng,
                   variability: TrialVariability = TrialVariability(), onset: float = 0.8,
                   floor: float = PEAK_FLOOR) -> dict:
    """One channel's ``n_trials`` 750-ms maximal pulse trains from quiet standing (``z_quiet``): the signed
    peak AP and ML CoM acceleration change within 500 ms of onset (|peak| < ``floor`` -> 0, and unfloored),
    their statistics and the times to peak."""
    names = setup.muscles.names
    peaks, raw, t_peak = [], [], []
    for _ in range(n_trials):
        t_on = onset + variability.onset_jitter_s * rng.uniform(-1, 1)
        loads = []
        if variability.sway_force_N > 0:
            ang = rng.uniform(0, 2 * np.pi)
            loads.append(PelvisPush(onset=max(0.05, t_on - 0.6), duration=0.2,
                                    amplitude=abs(rng.normal(0, variability.sway_force_N)),
                                    direction=(np.cos(ang), np.sin(ang), 0.0)))
        tr = run_trial(sim, PulseTrain(setup.table, names, channel, t_on), loads, z0=z_quiet,
                       duration=t_on + PEAK_WINDOW + 0.3)
        keep = slice(None, None, 2)                         # 100-Hz samples
        t = tr.t[keep]
        acc = variability.measure(tr.com_acc[keep, :2], 100.0, rng)
        peaks.append(trial_peak(t, acc, t_on, floor=floor))
        raw.append(trial_peak(t, acc, t_on, floor=0.0))     # before the floor: the calibration models it
        sel = (t >= t_on) & (t <= t_on + PEAK_WINDOW)
        ref = acc[np.nonzero(t < t_on)[0][-1]]
        t_peak.append(float(t[sel][np.argmax(np.linalg.norm(acc[sel] - ref, axis=1))] - t_on))
    peaks, raw = np.array(peaks), np.array(raw)
    c = setup.table[channel]
    kind = {"support": c.is_support, "surface": c.kind == "surface"}
    return {"peaks": peaks, "time_to_peak": np.array(t_peak), "stats": trial_stats(channel, peaks[:, 0], peaks[:, 1], **kind),
            "unfloored_stats": trial_stats(channel, raw[:, 0], raw[:, 1], **kind)}


def channel_rng(seed: int, index: int) -> np.random.Generator:
    """The trials of the ``index``-th channel draw from their own stream, so that running the channels in
    any order or in parallel gives the same trials."""
    return np.random.default_rng([int(seed), int(index)])


def _context_channel_trials(subject, recruitment, channel, index, n_trials, seed, variability, onset, floor):
    """Worker task: one channel's trials on the process's cached seed-000 context."""
    ctx = seed000_context(subject, recruitment)
    return channel_trials(ctx.setup, ctx.sim, ctx.z_quiet, channel, n_trials, channel_rng(seed, index),
                          variability, onset, floor)


def pulse_train_trials(setup: StandingSetup, channels=None, n_trials: int = 20, seed: int = 2012,
                       variability: TrialVariability = TrialVariability(), sim=None, z_quiet=None,
                       onset: float = 0.8, floor: float = PEAK_FLOOR, executor=None, context=None) -> dict:
    """Seed 000's Step 1 on the simulator: per channel, ``n_trials`` 750-ms maximal pulse trains from quiet
    standing (one-arm support, constant standing-minimum stimulation otherwise); the signed peak AP and ML
    CoM acceleration change within 500 ms of onset (|peak| < 50 mm/s^2 -> 0).  Returns per-channel peaks
    (m/s^2), statistics and the times to peak.

    ``executor`` with ``context`` = (subject, recruitment) of :func:`posturemap.feedback.setup.seed000_context`:
    the channels run as parallel tasks, each worker on its own cached context (the same trials as inline:
    every channel has its own random stream, :func:`channel_rng`)."""
    channels = list(channels or setup.table.names)
    index = {ch: setup.table.names.index(ch) for ch in channels}
    if executor is not None:
        if context is None:
            raise ValueError("parallel pulse-train trials need context=(subject, recruitment) to rebuild the "
                             "simulator in every worker")
        subject, recruitment = context
        futures = {ch: executor.submit(_context_channel_trials, subject, tuple(sorted(dict(recruitment).items())), ch,
                                       index[ch], n_trials, seed, variability, onset, floor) for ch in channels}
        return {ch: f.result() for ch, f in futures.items()}
    names = setup.muscles.names
    sim = sim or one_arm_simulator(setup, 2.0)
    z_quiet = settle(sim, constant_stimulation(setup.table, names)) if z_quiet is None else z_quiet
    out = {}
    bar = progress.Bar("induced accelerations", len(channels), "channel")
    for ch in channels:
        out[ch] = channel_trials(setup, sim, z_quiet, ch, n_trials, channel_rng(seed, index[ch]), variability,
                                 onset, floor)
        bar.update()
    bar.close()
    return out
