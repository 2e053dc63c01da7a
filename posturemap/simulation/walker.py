"""The walker's torso-pitch support: the moment the hands on a walker transmit to the torso.

Why.  Seed 002's upper limbs are two 3-D forces at the shoulders (:mod:`posturemap.simulation.upper_limb`).
Both shoulders lie on one medial-lateral line, so those forces cannot apply a pitch moment to the
torso; with the published passive joint moments (:mod:`posturemap.muscles.passive`) and no
stimulated trunk extensor, the closed chain has an unstable trunk-pitch / hip / ankle mode
(:func:`posturemap.simulation.stability.stance_stability`: about -105 N m/rad at neutral) that the
shoulder forces cannot reach, and the body folds into a C-posture.  A person standing with FES holds
a walker: the hands grip its handles in front of the body and the arms, through the shoulder
girdle, resist a pitch of the trunk relative to the walker.

Model.  A torso-pitch impedance about the world medial-lateral axis y, acting on the torso body
(:func:`~posturemap.simulation.upper_limb.torso_frame`):

    M = K (phi_cmd - phi) + D_k,   D_k = a D_{k-1} + b (e_k - e_{k-1}),   e = phi_cmd - phi

with phi the torso's pitch in the world (:func:`~posturemap.simulation.upper_limb.torso_pitch`;
x anterior, y left, z up; positive = forward lean) and phi_cmd the commanded posture's (the same
commanded posture :class:`~posturemap.simulation.upper_limb.ShoulderPath` computes from the CoM
command through the joint-angle map).  The derivative is the seed's filtered backward difference
(:class:`~posturemap.simulation.upper_limb.FilteredDerivative`, Eq. 12, N = 10, the upper limbs'
5-ms period); the moment is held between updates like the shoulder forces.  It enters the dynamics
as the generalized force J_w^T [0, M, 0] (J_w: the torso's angular Jacobian, world-aligned).

Numbers (:class:`WalkerSupport`).  K = n_arms k_hand d^2.  A torso pitch d_phi about the shoulders
with the hands held on the handles rotates each arm, relative to the trunk, about the shoulder: the
hand moves relative to the trunk by d d_phi perpendicular to the shoulder-hand line (d = the
shoulder-to-handle distance), and the arm resists with its endpoint stiffness in that direction,
k_hand, at the lever d -- i.e. the shoulder's flexion-extension stiffness k_hand d^2.

* k_hand = 500 N/m.  Hand endpoint stiffness of the human arm holding a posture: a few hundred N/m
  along the minor axis (roughly perpendicular to the shoulder-hand line; the major axis points along
  it) in Mussa-Ivaldi, Hogan & Bizzi 1985 (J Neurosci 5:2732-2743), growing several-fold with the
  voluntary hand force (Perreault, Kirsch & Crago 2001, Exp Brain Res 141:312-323).  A walker user
  leans on the handles (tens of N per hand), so we take 500 N/m, the middle of the "several hundred
  to ~1000 N/m" these studies span.  Our reading of the ranges, not a value from one table.
* d = 0.55 m, OUR ASSUMPTION: the shoulder-to-handle distance with the handles at the wrist-crease
  height of the standing subject (the usual walker fitting; shoulder 0.818 H and wrist 0.485 H in
  Winter's anthropometry: 0.57 m apart for H = 1.72 m), about 0.25 m in front of the shoulders, the
  elbows slightly flexed.
* n_arms = 2.
* damping: hand viscosity = 0.05 s x stiffness (the proportional arm damping B = 0.05 K of Selen,
  Franklin & Wolpert 2009, J Neurosci 29:12606, Table 1; OUR CHOICE of source for the ratio; the
  seed's shoulder PD has T_D = 109/3170 = 0.034 s).

So K = 2 x 500 x 0.55^2 = 302.5 N m/rad and D = 15.1 N m s/rad.  At neutral, stance stability needs
about 225 N m/rad of torso-pitch stiffness (with the seed's shoulder springs, the published passive
moments and the muscles' force-length stiffness under baseline stimulation).

Effort.  Holding the moment M takes hand forces whose couple about the shoulders is M: |M| / d in
total over the hands.  Seed 002's effort (Eq. 15, the sum over the shoulders of |F|) counts it as a
third term (:func:`posturemap.simulation.simulator.effort_series`, :func:`posturemap.simulation.protocol.mean_effort`).
"""

from __future__ import annotations

import dataclasses

import casadi as ca
import numpy as np

from ..model.standing import StandingModel
from .upper_limb import N_FILTER, UL_UPDATE_PERIOD, FilteredDerivative, torso_frame


@dataclasses.dataclass(frozen=True)
class WalkerSupport:
    """The hands-on-a-walker torso-pitch impedance (see the module docstring for every number's source)."""

    n_arms: int = 2                  # both hands on the walker's handles
    hand_stiffness: float = 500.0    # N/m, endpoint stiffness perpendicular to the shoulder-hand line
                                     # (Mussa-Ivaldi et al. 1985; Perreault et al. 2001: several hundred to ~1000 N/m)
    lever_arm: float = 0.55          # m, shoulder-to-handle distance (OUR ASSUMPTION: handles at wrist-crease height)
    damping_time: float = 0.05       # s, hand viscosity / stiffness (Selen et al. 2009's B = 0.05 K)
    n_filter: float = N_FILTER       # the seed's derivative filter constant (Eq. 12)

    def __post_init__(self):
        if isinstance(self.n_arms, bool) or not isinstance(self.n_arms, (int, np.integer)) or self.n_arms < 1:
            raise ValueError(f"n_arms must be a whole number >= 1, got {self.n_arms!r}")
        for name in ("hand_stiffness", "lever_arm"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be > 0, got {v!r}")
        if not (np.isfinite(self.damping_time) and self.damping_time >= 0):
            raise ValueError(f"damping_time must be >= 0 s, got {self.damping_time!r}")
        if not (8 <= self.n_filter <= 16):
            raise ValueError(f"seed 002 puts the filter constant N between 8 and 16, got {self.n_filter}")

    @property
    def stiffness(self) -> float:
        """K = n_arms k_hand d^2, N m/rad."""
        return float(self.n_arms * self.hand_stiffness * self.lever_arm ** 2)

    @property
    def damping(self) -> float:
        """D = damping_time K, N m s/rad."""
        return float(self.damping_time * self.stiffness)

    def hand_force(self, moment):
        """Total hand force (N) the torso moment needs: |M| / d."""
        return np.abs(np.asarray(moment, dtype=float)) / self.lever_arm

    def to_dict(self) -> dict:
        return dataclasses.asdict(self) | {"stiffness_Nm_per_rad": self.stiffness, "damping_Nms_per_rad": self.damping}


class TorsoSupportPD:
    """The torso moment (N m about world y) from :class:`WalkerSupport`, one update per call (held for ``period``)."""

    def __init__(self, support: WalkerSupport, period: float = UL_UPDATE_PERIOD):
        self.support, self.period = support, float(period)
        self._k = support.stiffness
        self.derivative = FilteredDerivative(np.array([support.stiffness]), np.array([support.damping]),
                                             support.n_filter, period)
        self.last_error = 0.0
        self.last_moment = 0.0

    def reset(self, error0: float | None = None) -> None:
        self.derivative.reset(None if error0 is None else np.array([error0], dtype=float))
        self.last_error = 0.0 if error0 is None else float(error0)
        self.last_moment = 0.0

    def update(self, pitch: float, commanded_pitch: float) -> float:
        """The moment on the torso (N m, about world y; > 0 pitches it forward) at pitch ``pitch`` (rad)."""
        e = float(commanded_pitch) - float(pitch)
        if not np.isfinite(e):
            raise ValueError("torso pitch or its command is NaN or inf")
        m = self._k * e + float(self.derivative.update(np.array([e]))[0])
        self.last_error, self.last_moment = e, m
        return m


# --- kinematics of the torso pitch (CasADi, functions of model.kin.z) --------------------------------

def torso_pitch_expr(model: StandingModel):
    """The torso pitch atan2(R[0, 2], R[2, 2]) as a CasADi expression of ``model.kin.z``."""
    _, R = model.kin.frame_expr(torso_frame(model))
    return ca.atan2(R[0, 2], R[2, 2])


def torso_angular_y_row(model: StandingModel):
    """d(omega_y)/d(zdot) (1 x nz, CasADi, of ``model.kin.z``): the torso's world angular velocity about y
    per coordinate rate, omega_y = (R_dot R^T)[0, 2] = sum_k R[2, k] dR[0, k]/dt."""
    z = model.kin.z
    _, R = model.kin.frame_expr(torso_frame(model))
    return R[2, :] @ ca.jacobian(R[0, :].T, z)


def torso_pitch_gradient(model: StandingModel, z) -> np.ndarray:
    """d(phi)/dz (nz,) at posture z."""
    phi = torso_pitch_expr(model)
    fun = ca.Function("torso_pitch_gradient", [model.kin.z], [ca.gradient(phi, model.kin.z)])
    return np.asarray(fun(np.asarray(z, dtype=float))).ravel()


def support_stiffness(model: StandingModel, z, support: WalkerSupport) -> np.ndarray:
    """The support's stiffness in z (nz x nz, N m/rad, symmetric part) about posture z, as the simulator applies
    it: the generalized force K (phi_cmd - phi(z)) w(z)^T (w = :func:`torso_angular_y_row`, the moment's map)
    changes by -K w^T g dz at phi = phi_cmd (g = d(phi)/dz), a stiffness K w^T g whose symmetric part is
    K (w^T g + g^T w) / 2 -- K g g^T where the torso's angular velocity about y is the pitch rate (no roll or
    yaw), for :func:`~posturemap.simulation.stability.stance_stability` and the statics."""
    g = torso_pitch_gradient(model, z)
    w = np.asarray(ca.Function("torso_angular_y_row", [model.kin.z], [torso_angular_y_row(model)])(
        np.asarray(z, dtype=float))).ravel()
    return 0.5 * support.stiffness * (np.outer(w, g) + np.outer(g, w))


__all__ = ["WalkerSupport", "TorsoSupportPD", "support_stiffness", "torso_angular_y_row", "torso_pitch_expr",
           "torso_pitch_gradient"]
