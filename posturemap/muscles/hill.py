"""Hill-type musculotendon units on the posturemap human (De Groote et al. 2016 curves).

Muscles (``MUSCLE_NAMES``, 28): the 16 of seed 002 (Audu et al. 2014: medial
gastrocnemius, tibialis anterior, vastus lateralis, semimembranosus, adductor
magnus, gluteus medius, gluteus maximus, erector spinae, both sides;
``SEED002_MUSCLES``), rectus femoris and adductor longus (seed 000's surface
channels), then soleus, lateral gastrocnemius, peroneus longus and peroneus
tertius (both sides), which seed 002's channels co-activate
(``SEED002_STIMULATED``; see ``subject_audu2014.toml``).  ``MuscleSet``'s
default is the first 20 (``DEFAULT_MUSCLES``), the set of before.  Paths and
parameters come from OpenSim's gait2392, mapped onto our segments: see
:mod:`posturemap.muscles.table`.

Strength of paralysed muscle (the rule).  ``max_isometric_force`` is
gait2392's able-bodied F0 times one ``strength_scale`` for every muscle (the
subject file's).  Electrically stimulated paralysed muscle produces a fraction
of able-bodied strength (disuse atrophy, incomplete recruitment by the
electrodes).  Seed 002 (Methods) says only that its model's maximal forces
were "scaled to reflect the actual forces expected to be available in
subjects with SCI", citing Nataraj et al. 2012 (J Appl Biomech 28:85-92) and
Kobetic et al. 1994 (IEEE Trans Rehabil Eng 2:11-17); it gives neither the
fraction nor a per-muscle rule.  The rule we use for seed 002's subject is the
one the same group's models state: "stimulated MIF [maximum isometric force]
for individuals with SCI is typically assumed to be approximately 50% of the
values exhibited by able-bodied muscles" ("Estimating total maximum isometric
force output of trunk and hip muscles after spinal cord injury", Case
Western / Cleveland FES Center, abstract; the same study identifies higher
values in 33 of 44 muscle groups, so 0.5 is if anything conservative):
``strength_scale = 0.5`` in ``subject_audu2014.toml``, uniform over muscles.
Seed 000's subject keeps 0.3 until its per-channel calibration replaces it.
The scale was not tuned to make postures holdable: the holdable fraction at
0.3, 0.5 and 1.0 is reported (``results/comparisons/sensitivity.md``).  The
scale is an argument so studies can vary it (:meth:`MuscleSet.for_subject`
takes the subject's).  ``pcsa`` (used by seed 002's force-sharing objective) comes from
the unscaled F0 and a specific tension of 61 N/cm^2.

Curves: De Groote F, Kinney AL, Rao AV, Fregly BJ, Ann Biomed Eng
2016;44:2922-36, in the exact form of OpenSim's ``DeGrooteFregly2016Muscle``
(so that the two can be cross-checked, tests/test_osim_export.py): active
force-length (sum of three Gaussian-like terms, widened by OpenSim's
``active_force_width_scale`` = 1.5 to follow the Thelen 2003 curve of the
gait2392 parameters: see ``ACTIVE_FORCE_WIDTH_SCALE``), passive force-length
(exponential, offset so it is zero at a normalised length of 0.2, hence 0.018
at 1.0), force-velocity (log/asinh form, maximum contraction velocity 10
optimal lengths per second).

Tendon: rigid by default.  Standing is slow and quasi-static, so tendon
stretch changes fibre length little, while an elastic tendon would add a stiff
fibre-length state per muscle to every simulation and optimisation.  With a
rigid tendon the fibre length follows from the path length:
``l_fibre_along_tendon = l_mt - l_slack`` and constant-thickness pennation
(``l_opt sin(alpha_opt)`` constant).  A path shorter than the tendon slack
length (only far from standing: semimembranosus with the knee flexed beyond
about 70 deg and the hip extended, gluteus medius in extreme abduction) is
slack and carries no force; there OpenSim's DeGrooteFregly2016Muscle with a
rigid tendon returns a small negative (pushing) force instead, its only
difference from this module.

Moment arms are the geometric derivative ``r = -dl/dq`` of the CasADi path
length (automatic differentiation), so ``r * F`` is the joint torque of a
tension ``F``; with the model's conventions a plantarflexor has a negative
moment arm about ``ankle_dorsiflexion_*`` and a knee extensor a negative one
about ``knee_flexion_*``.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from . import table as mt
from ..infra.artifacts import input_hash
from ..model.anthropometry import anthropometry

_KEYS = ("medgas", "tibant", "vaslat", "semimem", "addmag", "glmed", "glmax", "ercspn", "recfem", "addlong")
# ankle muscles co-activated by the seed-002 channels (appended: the order of the first 20 names is used elsewhere)
_ANKLE_KEYS = ("soleus", "latgas", "perlong", "pertert")
# The 20 muscles of before (seed 002's 16 + seed 000's surface rectus femoris and adductor longus): MuscleSet's
# default, so that seed 000's setup keeps its muscles
DEFAULT_MUSCLES: tuple[str, ...] = tuple(f"{k}_{s}" for s in ("r", "l") for k in _KEYS)
MUSCLE_NAMES: tuple[str, ...] = DEFAULT_MUSCLES + tuple(f"{k}_{s}" for s in ("r", "l") for k in _ANKLE_KEYS)
# the seed's own 16 (Audu et al. 2014; Gartman et al. 2008's optimal set), kept for reference
SEED002_MUSCLES: tuple[str, ...] = tuple(f"{k}_{s}" for s in ("r", "l") for k in _KEYS[:8])
# the muscles seed 002's channels drive (subject_audu2014.toml): the 16 plus the co-activated ankle muscles
SEED002_STIMULATED: tuple[str, ...] = SEED002_MUSCLES + MUSCLE_NAMES[20:]
# Seed 002's labels (left side prefixed with "L"), for reports
SEED002_LABELS = {f"{k}_{s}": ("" if s == "r" else "L") + lab for s in ("r", "l") for k, lab in zip(
    _KEYS[:8], ("MEDGAS", "TIBANT", "VASLAT", "SEMIMEM", "AMAG1", "GMED1", "GMAX1", "ESPINAE"))}

MAX_CONTRACTION_VELOCITY = 10.0   # optimal fibre lengths per second (DeGrooteFregly2016Muscle default)
TAU_ACTIVATION = 0.015            # s, De Groote et al. 2016
TAU_DEACTIVATION = 0.060          # s
ACTIVATION_SMOOTHING = 10.0       # tanh steepness b; see activation_rate
# Width of the active force-length curve (OpenSim DeGrooteFregly2016Muscle ``active_force_width_scale``:
# l -> 1 + (l - 1) / width).  1.5 makes De Groote's curve follow the Thelen 2003 curve exp(-(l-1)^2/0.5) that
# gait2392's parameters were built with (its KshapeActive = 0.5 for all 92 muscles) within 0.027 below
# 1.1 l_opt.  Needed because gait2392 puts vastus lateralis and gluteus maximus at 0.51-0.52 l_opt in upright
# stance (checked in OpenSim on gait2392 itself: posturemap.muscles.gait2392_check), where the unscaled
# curve gives 7 % of F0 and gait2392's own Thelen muscles ~62 %.
ACTIVE_FORCE_WIDTH_SCALE = 1.5

# De Groote et al. 2016 constants, as in OpenSim's DeGrooteFregly2016Muscle
_B = ((0.8150671134243542, 1.055033428970575, 0.162384573599574, 0.063303448465465),
      (0.433004984392647, 0.716775413397760, -0.029947116970696, 0.200356847296188),
      (0.1, 1.0, 0.353553390593274, 0.0))
_KPE, _E0, _MIN_NORM_FIBER_LENGTH = 4.0, 0.6, 0.2
_D1, _D2, _D3, _D4 = -0.3211346127989808, -8.149, -0.374, 0.8825327733249912


# --- curves (one implementation for numpy and CasADi) -------------------------------------------
def _fl(x, m):
    x = 1.0 + (x - 1.0) / ACTIVE_FORCE_WIDTH_SCALE        # OpenSim's active_force_width_scale
    return sum(b1 * m.exp(-0.5 * (x - b2) ** 2 / (b3 + b4 * x) ** 2) for b1, b2, b3, b4 in _B)


def _fpe(x, m):
    offset = np.exp(_KPE * (_MIN_NORM_FIBER_LENGTH - 1.0) / _E0)
    return (m.exp(_KPE * (x - 1.0) / _E0) - offset) / (np.exp(_KPE) - offset)


def _fv(v, m):
    t = _D2 * v + _D3
    return _D1 * m.log(t + m.sqrt(t * t + 1.0)) + _D4


def _finite_array(x, name) -> np.ndarray:
    try:
        arr = np.asarray(x, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be numeric, got {x!r}") from exc
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or infinite values: {arr}")
    return arr


def active_force_length(lm_norm) -> np.ndarray:
    """Active force-length multiplier at normalised fibre length(s) (1 at 1.0)."""
    return _fl(_finite_array(lm_norm, "normalised fibre length"), np)


def passive_force_length(lm_norm) -> np.ndarray:
    """Passive force-length multiplier (OpenSim's offset form: 0 at 0.2, 0.018 at 1.0, 1 at 1.6)."""
    return _fpe(_finite_array(lm_norm, "normalised fibre length"), np)


def force_velocity(vm_norm) -> np.ndarray:
    """Force-velocity multiplier at normalised fibre velocity (velocity / (10 l_opt/s); < 0 shortening)."""
    return _fv(_finite_array(vm_norm, "normalised fibre velocity"), np)


def activation_rate(excitation, activation, tau_act: float = TAU_ACTIVATION, tau_deact: float = TAU_DEACTIVATION,
                    smoothing: float = ACTIVATION_SMOOTHING) -> np.ndarray:
    """da/dt of De Groote et al. 2016's first-order excitation-activation dynamics, 1/s.

    ``da/dt = [f / (tau_act (0.5 + 1.5 a)) + (1 - f)(0.5 + 1.5 a) / tau_deact] (e - a)`` with
    ``f = 0.5 + 0.5 tanh(b (e - a))``.  The effective time constant is thus
    ``tau_act (0.5 + 1.5 a)`` when rising and ``tau_deact / (0.5 + 1.5 a)`` when
    falling (the activation-dependent time constants of Raasch et al. 1997, which De
    Groote et al. 2016 use with tau_act 15 ms, tau_deact 60 ms).  ``smoothing`` b = 10
    makes the switch sharp; OpenSim's ``activation_dynamics_smoothing`` defaults to 0.1,
    which nearly averages the two time constants, so the .osim export sets it to 10.
    """
    e = _finite_array(excitation, "excitation")
    a = _finite_array(activation, "activation")
    if e.shape != a.shape:
        raise ValueError(f"excitation shape {e.shape} differs from activation shape {a.shape}")
    for name, value in (("tau_act", tau_act), ("tau_deact", tau_deact), ("smoothing", smoothing)):
        if not (np.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be a positive number, got {value!r}")
    factor = 0.5 + 1.5 * a
    f = 0.5 * np.tanh(smoothing * (e - a))
    return ((f + 0.5) / (tau_act * factor) + (0.5 - f) * factor / tau_deact) * (e - a)


# --- muscle set ---------------------------------------------------------------------------------
class MuscleSet:
    """Musculotendon units on a :func:`posturemap.model.human_model` standing model.

    Arrays are in ``names`` order; joint columns in ``model.joint_names`` order.
    ``z`` are the model's NLP coordinates (base xyz, base rpy, joint angles);
    ``zdot`` their rates.  Path lengths do not depend on the base, so only the
    joint part of ``zdot`` matters and Pinocchio's ``v`` (same size, same joint
    rows) can be passed instead.
    """

    def __init__(self, model, strength_scale: float = 1.0, names=DEFAULT_MUSCLES):
        if model.subject is None:
            raise ValueError(f"muscles need the posturemap human model (human_model()); {model.name!r} has no subject")
        names = tuple(names)
        unknown = [n for n in names if n not in MUSCLE_NAMES]
        if unknown or not names or len(set(names)) != len(names):
            raise ValueError(f"muscle names must be distinct members of MUSCLE_NAMES {MUSCLE_NAMES}; got {names}")
        if (isinstance(strength_scale, bool) or not isinstance(strength_scale, (int, float, np.floating))
                or not (np.isfinite(strength_scale) and strength_scale > 0)):
            raise ValueError(f"strength_scale must be a positive number, got {strength_scale!r}")
        for frame in ("pelvis", "torso", "femur_r", "tibia_r", "foot_r", "femur_l", "tibia_l", "foot_l"):
            if not model.model.existFrame(frame):
                raise ValueError(f"model {model.name!r} has no frame {frame!r}; muscles need the posturemap human")
        self.model = model
        self.names = names
        self.strength_scale = float(strength_scale)
        self.n = len(names)
        self.joint_names = model.joint_names
        self.nz = model.kin.nz
        self._joints = model.kin.joint_slice
        anthro = anthropometry(model.subject)
        right = mt.right_side_geometry(anthro)
        self.paths = {}
        for name in names:
            key, side = name[:-2], name[-1]
            pts = right[key] if side == "r" else tuple(mt.mirror(f, p) for f, p in right[key])
            self.paths[name] = tuple((f, np.asarray(p, dtype=float)) for f, p in pts)
        self.gait2392_names = tuple(mt.GAIT2392_PARAMETERS[n[:-2]][0][:-2] + n[-2:] for n in names)

        kin = model.kin
        lengths = []
        for name in names:
            pts = [kin.point_expr(f, p) for f, p in self.paths[name]]
            lengths.append(sum(ca.norm_2(b - a) for a, b in zip(pts[:-1], pts[1:])))
        # A path length is invariant under rigid motions of the whole body, so it is evaluated with the
        # floating base at the origin: the same lengths (to rounding) from an expression about half the
        # size, which is what the simulator's compiled step evaluates four times per 5-ms step.
        l_expr = ca.vertcat(*lengths)
        if kin.n_base:
            zj = kin.z[kin.joint_slice]
            l_expr = ca.substitute(l_expr, kin.z, ca.vertcat(ca.DM.zeros(kin.n_base), zj))
        self._length_expr = l_expr
        self.length_function = ca.Function("musculotendon_lengths", [kin.z], [l_expr], ["z"], ["lmt"])
        self.length_jacobian_function = ca.Function("musculotendon_length_jacobian", [kin.z],
                                                    [ca.jacobian(l_expr, kin.z)], ["z"], ["dlmt_dz"])
        self._length_and_jacobian = ca.Function("lmt_and_jacobian", [kin.z], [l_expr, ca.jacobian(l_expr, kin.z)])

        f0, lopt, lts, penn = (np.array([mt.GAIT2392_PARAMETERS[n[:-2]][i] for n in names]) for i in range(1, 5))
        ratio = self.lengths(np.zeros(self.nz)) / np.array([mt.gait2392_default_length(n[:-2]) for n in names])
        self.unscaled_max_isometric_force = f0
        self.max_isometric_force = f0 * self.strength_scale
        self.optimal_fiber_length = lopt * ratio
        self.tendon_slack_length = lts * ratio
        self.pennation_at_optimal = penn
        self.pcsa = f0 / mt.SPECIFIC_TENSION
        self.max_contraction_velocity = MAX_CONTRACTION_VELOCITY
        self._fiber_width = self.optimal_fiber_length * np.sin(penn)

    def identity(self) -> str:
        """Hash of everything that sets the muscles' forces: names, parameters, strength, path points and
        curves -- the cache key of every stage computed with them (a changed path or curve invalidates it)."""
        paths = [[f, np.round(p, 12).tolist()] for n in self.names for f, p in self.paths[n]]
        return input_hash("musclesets", 1, list(self.names), self.max_isometric_force.tolist(),
                          self.optimal_fiber_length.tolist(), self.tendon_slack_length.tolist(),
                          self.pennation_at_optimal.tolist(), paths, ACTIVE_FORCE_WIDTH_SCALE,
                          MAX_CONTRACTION_VELOCITY, TAU_ACTIVATION, TAU_DEACTIVATION, ACTIVATION_SMOOTHING)

    @classmethod
    def for_subject(cls, model, names=DEFAULT_MUSCLES) -> "MuscleSet":
        """The muscle set with the model's subject's ``strength_scale``."""
        return cls(model, model.subject.strength_scale if model.subject else 1.0, names)

    # --- validation --------------------------------------------------------------------------
    def _vector(self, x, size, name) -> np.ndarray:
        arr = _finite_array(x, name)
        if arr.shape != (size,):
            raise ValueError(f"{name} must have shape ({size},), got {arr.shape}")
        return arr

    def _activation(self, activation) -> np.ndarray:
        a = self._vector(activation, self.n, "activation")
        if np.any(a < -1e-6) or np.any(a > 1 + 1e-6):
            raise ValueError(f"activation must lie in [0, 1], got {a}")
        return a

    # --- kinematics --------------------------------------------------------------------------
    def lengths(self, z) -> np.ndarray:
        """Musculotendon lengths, m."""
        return np.asarray(self.length_function(self._vector(z, self.nz, "z"))).ravel()

    def length_jacobian(self, z) -> np.ndarray:
        """dl/dz, (n_muscles, nz)."""
        return np.asarray(self.length_jacobian_function(self._vector(z, self.nz, "z")))

    def moment_arms(self, z) -> np.ndarray:
        """-dl/dq, (n_muscles, n_joints), m."""
        return -self.length_jacobian(z)[:, self._joints]

    def fiber_state(self, z, zdot=None) -> dict:
        """Fibre kinematics with a rigid tendon.

        Keys: ``musculotendon_length`` (m), ``fiber_length`` (m), ``normalized_fiber_length``,
        ``pennation_angle`` (rad, ``asin(l_opt sin(alpha_opt) / l_fibre)``), ``cos_pennation``
        (fibre length along the tendon / fibre length, negative when slack),
        ``musculotendon_velocity`` (m/s), ``fiber_velocity`` (m/s), ``normalized_fiber_velocity``
        (fibre velocity / (10 l_opt/s)), ``slack`` (path shorter than the tendon slack length);
        the velocities are zero when ``zdot`` is None.  All as OpenSim's DeGrooteFregly2016Muscle
        computes them with ``ignore_tendon_compliance``.
        """
        return self._fiber_state(z, zdot)[0]

    def _fiber_state(self, z, zdot):
        z = self._vector(z, self.nz, "z")
        lmt, jac = (np.asarray(v) for v in self._length_and_jacobian(z))
        lmt = lmt.ravel()
        along = lmt - self.tendon_slack_length
        lm = np.sqrt(along**2 + self._fiber_width**2)
        cos_alpha = along / lm
        vmt = np.zeros(self.n) if zdot is None else jac @ self._vector(zdot, self.nz, "zdot")
        vm = vmt * cos_alpha
        state = {"musculotendon_length": lmt, "fiber_length": lm, "normalized_fiber_length": lm / self.optimal_fiber_length,
                 "pennation_angle": np.arcsin(self._fiber_width / lm), "cos_pennation": cos_alpha,
                 "slack": along <= 0.0,
                 "musculotendon_velocity": vmt, "fiber_velocity": vm,
                 "normalized_fiber_velocity": vm / (self.max_contraction_velocity * self.optimal_fiber_length)}
        return state, jac

    # --- forces ------------------------------------------------------------------------------
    def force_components(self, z) -> tuple[np.ndarray, np.ndarray]:
        """(active force per unit activation at zero velocity, passive force) along the path, N."""
        s = self.fiber_state(z)
        x = s["normalized_fiber_length"]
        transmit = np.maximum(s["cos_pennation"], 0.0)
        return self.max_isometric_force * _fl(x, np) * transmit, self.max_isometric_force * _fpe(x, np) * transmit

    def _forces(self, activation, z, zdot):
        a = self._activation(activation)
        s, jac = self._fiber_state(z, zdot)
        x = s["normalized_fiber_length"]
        fv = _fv(s["normalized_fiber_velocity"], np) if zdot is not None else 1.0
        transmit = np.maximum(s["cos_pennation"], 0.0)
        return self.max_isometric_force * (a * _fl(x, np) * fv + _fpe(x, np)) * transmit, jac

    def forces(self, activation, z, zdot=None) -> np.ndarray:
        """Musculotendon (= tendon) force along the path, N; force-velocity applied when zdot is given."""
        return self._forces(activation, z, zdot)[0]

    def generalized_forces(self, activation, z, zdot=None) -> np.ndarray:
        """Generalised force in Pinocchio's tangent space (nv,): zero base rows, r^T F on joint rows.

        Exact for a free-floating base: path lengths are invariant under rigid motions of the
        whole body, so muscle tensions do no work on the base coordinates.
        """
        force, jac = self._forces(activation, z, zdot)
        tau = np.zeros(self.model.model.nv)
        tau[6:6 + len(self.joint_names)] = -jac[:, self._joints].T @ force
        return tau

    def force_expr(self, activation, zdot, max_isometric_force=None):
        """(musculotendon forces, dl/dz) as CasADi expressions of ``model.kin.z`` (SX), the activation and the
        coordinate rates ``zdot`` (nz); ``max_isometric_force`` (N, nm; default this set's) may be symbolic.

        The one formula of the forces that :meth:`force_function`, the simulator's compiled step and the
        trajectory optimisation evaluate (the numpy :meth:`forces` mirrors it term by term)."""
        dm = ca.DM
        z = self.model.kin.z
        lmt = self._length_expr
        jac = ca.jacobian(lmt, z)
        cos_alpha, x = self._fiber_expr(lmt)
        vm = ca.mtimes(jac, zdot) * cos_alpha
        v = vm / dm(self.max_contraction_velocity * self.optimal_fiber_length)
        f0 = dm(self.max_isometric_force) if max_isometric_force is None else max_isometric_force
        f = f0 * (activation * _fl(x, ca) * _fv(v, ca) + _fpe(x, ca)) * ca.fmax(cos_alpha, 0)
        return f, jac

    def _fiber_expr(self, lmt):
        """(cos of the pennation angle, normalised fibre length) at musculotendon lengths ``lmt`` (CasADi):
        the rigid-tendon fibre geometry :meth:`force_expr` and :meth:`isometric_slope_function` share."""
        along = lmt - ca.DM(self.tendon_slack_length)
        lm = ca.sqrt(along**2 + ca.DM(self._fiber_width**2))
        return along / lm, lm / ca.DM(self.optimal_fiber_length)

    def isometric_slope_function(self) -> ca.Function:
        """CasADi Function lmt (m) -> (active force per unit activation, passive force, their slopes d/d lmt):
        N, N, N/m, N/m -- the zero-velocity forces of :meth:`force_expr` as functions of each musculotendon
        length (rigid tendon: the force-length curves through the pennation geometry), for the muscles'
        stiffness (:mod:`posturemap.muscles.stiffness`)."""
        lmt = ca.SX.sym("lmt", self.n)
        cos_alpha, x = self._fiber_expr(lmt)
        transmit = ca.fmax(cos_alpha, 0)
        f0 = ca.DM(self.max_isometric_force)
        f_act, f_pas = f0 * _fl(x, ca) * transmit, f0 * _fpe(x, ca) * transmit
        ones = ca.DM.ones(self.n)      # each force depends on its own length only: the Jacobians are diagonal
        return ca.Function("isometric_slopes", [lmt], [f_act, f_pas, ca.jtimes(f_act, lmt, ones),
                                                       ca.jtimes(f_pas, lmt, ones)],
                           ["lmt"], ["f_act", "f_pas", "k_act", "k_pas"])

    def length_hessian_function(self) -> ca.Function:
        """CasADi Function z -> the Hessians of the musculotendon lengths, d^2 l_i / dz^2 (nz x nz*n, m per rad^2:
        muscle i's block is columns i*nz to (i+1)*nz) -- minus the moment arms' change with posture, dr/dq."""
        z = self.model.kin.z
        return ca.Function("musculotendon_length_hessians", [z],
                           [ca.horzcat(*[ca.hessian(self._length_expr[i], z)[0] for i in range(self.n)])], ["z"],
                           ["d2lmt_dz2"])

    def force_function(self) -> ca.Function:
        """CasADi Function (activation, z, zdot) -> musculotendon forces, for NLPs."""
        a = ca.SX.sym("a", self.n)
        zdot = ca.SX.sym("zdot", self.nz)
        f, _ = self.force_expr(a, zdot)
        return ca.Function("muscle_forces", [a, self.model.kin.z, zdot], [f], ["activation", "z", "zdot"], ["force"])
