"""The upper-limb (UL) model of seed 002 (Audu et al. 2014, Eq. 7-13): a PD "arm" at each shoulder.

The user's arms on a walker are represented by a force at each shoulder, in
three directions, from a proportional-derivative law on the error between the
shoulder's commanded and instantaneous positions, updated every
``period`` = 5 ms (seed 002: "Delta t ... set at 0.005 s").

Sign.  Seed 002 writes the error as e = IPS - CPS (Eq. 11), i.e. the force the
user exerts *on the walker*.  The force on the *body* is its reaction; we use
the usual control error ``e = CPS - IPS`` so that ``F = P + D`` is the force
applied to the shoulder, pulling it towards its command.

Filtered derivative (Eq. 12-13).  The seed prints
``D(t_k) = T_D/(T_D + N dt) [D(t_{k-1}) - K_P N e]``, which has lost the
difference of the error.  The standard form (Astrom & Hagglund, *Advanced PID
Control*, ISA 2006, Sec. 3.5 and 13.3; Visioli, *Practical PID Control*,
Springer 2006, Sec. 1.4 -- the seed's ref. 28) is the derivative filtered by a
first-order lag of time constant T_D/N,

    (T_D/N) dD/dt + D = K_P T_D de/dt,      T_D = K_D / K_P,

discretised by backward differences (stable for every T_D > 0, unlike the
forward difference, which needs T_D > N dt/2 -- and with the seed's gains
T_D = 109/3170 = 34 ms < N dt/2 = 25-40 ms it would not be):

    (T_D/N)(D_k - D_{k-1})/dt + D_k = K_P T_D (e_k - e_{k-1})/dt
    => D_k = T_D/(T_D + N dt) * [D_{k-1} + K_P N (e_k - e_{k-1})].

(Astrom & Hagglund's version acts on the measurement y = -e, hence the seed's
minus sign.)  Its step response is ``D_k = K_P N E a^k`` with
``a = T_D/(T_D + N dt)`` (the backward-Euler image of K_P N E exp(-N t/T_D));
its ramp response tends to exactly ``K_D * slope``.  The seed says N lies
between 8 and 16; we use **N = 10** (Astrom & Hagglund's usual value, the
middle of the range).

Gains.  The seed's Table gives them in its own axes: x fore-aft, y
inferior-superior, z medial-lateral.  Ours are x anterior, y left, z up, so
Table y -> our z and Table z -> our y (:data:`PAPER_TABLE`,
:meth:`UpperLimbGains.paper`).

Commanded shoulder positions.  The seed says the commanded positions were
those of erect nominal standing -- which cannot make the CoM follow a shift.
We read the UL command as following the commanded CoM through the
CoM -> posture map: at each commanded CoM c the joint-angle map (Eq. 3) gives
14 angles, :class:`posturemap.maps.ChainCloser` places the floating base so
both soles sit on the floor, and the shoulder frames of that posture are the
command.  Along a straight-line shift this depends only on the path
parameter s in [0, 1], so :class:`ShoulderPath` precomputes it at a few
points of s and interpolates (cubic in s; exact at the knots); it is anchored
so that s = 0 gives exactly the shoulders of the model's neutral posture (the
map's own neutral differs by its fit error, < 1 mm).
"""

from __future__ import annotations

import dataclasses

from scipy.interpolate import CubicSpline
import numpy as np
import pinocchio as pin

from ..model.standing import StandingModel
from ..posture.joint_map import ChainCloser
from ..posture.polymap import PolynomialMap


N_FILTER = 10                 # derivative filter constant N (seed 002: 8 <= N <= 16)
UL_UPDATE_PERIOD = 0.005      # s: the upper-limb PD's update period (seed 002); not the controllers' (control.base)
SIDES = ("right", "left")
AXES = ("x anterior", "y left", "z up")

# Seed 002, Table, as printed (its axes: x fore-aft, y inferior-superior, z medial-lateral)
PAPER_TABLE = {
    "right": {"P": {"x": 3.17e3, "y": 5.02e3, "z": 1.33e3}, "D": {"x": 1.09e2, "y": 1.09e2, "z": 1.09e2}},
    "left": {"P": {"x": 3.17e3, "y": 5.03e3, "z": 1.33e3}, "D": {"x": 1.09e2, "y": 1.09e2, "z": 1.09e2}},
}
PAPER_AXIS_TO_OURS = {"x": 0, "z": 1, "y": 2}   # Table axis -> our column (x anterior, y left, z up)


@dataclasses.dataclass(frozen=True)
class UpperLimbGains:
    """P (N/m) and D (N s/m) gains, rows (right, left), columns (x anterior, y left, z up)."""
    kp: tuple
    kd: tuple

    def __post_init__(self):
        kp, kd = np.asarray(self.kp, dtype=float), np.asarray(self.kd, dtype=float)
        if kp.shape != (2, 3) or kd.shape != (2, 3):
            raise ValueError(f"gains must be 2 x 3 (right/left x 3 axes), got kp {kp.shape}, kd {kd.shape}")
        if not (np.all(np.isfinite(kp)) and np.all(np.isfinite(kd))):
            raise ValueError("gains must be finite")
        if np.any(kp <= 0):
            raise ValueError(f"proportional gains must be > 0 N/m (T_D = K_D/K_P), got {kp.tolist()}")
        if np.any(kd < 0):
            raise ValueError(f"derivative gains must be >= 0 N s/m, got {kd.tolist()}")
        object.__setattr__(self, "kp", tuple(map(tuple, kp.tolist())))
        object.__setattr__(self, "kd", tuple(map(tuple, kd.tolist())))

    @classmethod
    def paper(cls) -> "UpperLimbGains":
        """Seed 002's Table mapped to our axes."""
        kp, kd = np.zeros((2, 3)), np.zeros((2, 3))
        for i, side in enumerate(SIDES):
            for axis, col in PAPER_AXIS_TO_OURS.items():
                kp[i, col] = PAPER_TABLE[side]["P"][axis]
                kd[i, col] = PAPER_TABLE[side]["D"][axis]
        return cls(kp, kd)

    @property
    def KP(self) -> np.ndarray:
        return np.array(self.kp)

    @property
    def KD(self) -> np.ndarray:
        return np.array(self.kd)

    def as_vector(self) -> np.ndarray:
        """[kp right xyz, kp left xyz, kd right xyz, kd left xyz] (12)."""
        return np.concatenate([self.KP.ravel(), self.KD.ravel()])

    @classmethod
    def from_vector(cls, x) -> "UpperLimbGains":
        x = np.asarray(x, dtype=float).ravel()
        if x.size != 12:
            raise ValueError(f"need 12 gains (6 P, 6 D), got {x.size}")
        return cls(x[:6].reshape(2, 3), x[6:].reshape(2, 3))

    def to_dict(self) -> dict:
        return {"axes": list(AXES), "sides": list(SIDES), "kp_N_per_m": [list(r) for r in self.kp],
                "kd_Ns_per_m": [list(r) for r in self.kd]}

    @classmethod
    def from_dict(cls, d: dict) -> "UpperLimbGains":
        try:
            return cls(d["kp_N_per_m"], d["kd_Ns_per_m"])
        except KeyError as exc:
            raise ValueError(f"gain record lacks {exc}") from None

    def paper_table_rows(self) -> list[dict]:
        """Rows (shoulder, gain type, Table axis, value) in the seed's own axis names."""
        rows = []
        for i, side in enumerate(SIDES):
            for gtype, arr, unit in (("P", self.KP, "N/m"), ("D", self.KD, "N s/m")):
                for axis in ("x", "y", "z"):
                    col = PAPER_AXIS_TO_OURS[axis]
                    rows.append({"shoulder": side, "gain": gtype, "unit": unit, "table_axis": axis,
                                 "our_axis": AXES[col], "value": float(arr[i, col]),
                                 "paper": PAPER_TABLE[side][gtype][axis]})
        return rows


def filter_coefficients(kp, kd, n: float = N_FILTER, dt: float = UL_UPDATE_PERIOD) -> tuple[np.ndarray, np.ndarray]:
    """(a, b) of ``D_k = a D_{k-1} + b (e_k - e_{k-1})``: a = T_D/(T_D+N dt), b = K_P N a."""
    kp, kd = np.asarray(kp, dtype=float), np.asarray(kd, dtype=float)
    if not (np.isfinite(n) and n > 0) or not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"N and dt must be positive, got N={n}, dt={dt}")
    if np.any(kp <= 0) or np.any(kd < 0):
        raise ValueError("need K_P > 0 and K_D >= 0")
    td = kd / kp
    a = td / (td + n * dt)
    return a, kp * n * a


class FilteredDerivative:
    """The backward-difference filtered derivative of Eq. 12 (element-wise over arrays of gains)."""
    def __init__(self, kp, kd, n: float = N_FILTER, dt: float = UL_UPDATE_PERIOD):
        self.a, self.b = filter_coefficients(kp, kd, n, dt)
        self.n, self.dt = float(n), float(dt)
        self.value = np.zeros_like(self.a)
        self._e_prev = None

    def reset(self, e0=None) -> None:
        """Zero output; the first error seen (or ``e0``) is the reference (no derivative kick)."""
        self.value = np.zeros_like(self.a)
        self._e_prev = None if e0 is None else np.array(e0, dtype=float)

    def update(self, e) -> np.ndarray:
        e = np.asarray(e, dtype=float)
        if self._e_prev is None:
            self._e_prev = e.copy()
        self.value = self.a * self.value + self.b * (e - self._e_prev)
        self._e_prev = e.copy()
        return self.value


class UpperLimbPD:
    """Shoulder forces from the PD law, one update per call (the caller holds them for ``period``).

    ``force_mask`` (2 x 3, ones here) multiplies the forces of a subclass that supports only some shoulders;
    ``compiled_law`` declares that :meth:`update` is this law times the mask, which the simulator's compiled
    engine (:mod:`posturemap.simulation.compiled_run`) evaluates in C instead of calling :meth:`update`; a
    subclass that changes the law must not declare it."""

    compiled_law = True
    def __init__(self, gains: UpperLimbGains | None = None, n: float = N_FILTER, period: float = UL_UPDATE_PERIOD):
        self.gains = gains or UpperLimbGains.paper()
        if not (8 <= n <= 16):
            raise ValueError(f"seed 002 puts the filter constant N between 8 and 16, got {n}")
        self.n, self.period = float(n), float(period)
        self.derivative = FilteredDerivative(self.gains.KP, self.gains.KD, n, period)
        self._kp = self.gains.KP
        self.force_mask = np.ones((2, 3))
        self.last_error = np.zeros((2, 3))
        self.last_force = np.zeros((2, 3))

    def reset(self, error0=None) -> None:
        self.derivative.reset(error0)
        self.last_error = np.zeros((2, 3)) if error0 is None else np.array(error0, dtype=float)
        self.last_force = np.zeros((2, 3))

    def update(self, shoulder_positions, commanded_positions) -> np.ndarray:
        """Forces (2 x 3, N, ground frame) on the (right, left) shoulders."""
        ips = np.asarray(shoulder_positions, dtype=float)
        cps = np.asarray(commanded_positions, dtype=float)
        if ips.shape != (2, 3) or cps.shape != (2, 3):
            raise ValueError(f"shoulder positions must be 2 x 3 (right, left), got {ips.shape} and {cps.shape}")
        if not (np.all(np.isfinite(ips)) and np.all(np.isfinite(cps))):
            raise ValueError("shoulder positions contain NaN or inf")
        e = cps - ips
        force = self._kp * e + self.derivative.update(e)
        self.last_error, self.last_force = e, force
        return force


# --- commanded shoulder positions ------------------------------------------------------------

def map_posture(model: StandingModel, joint_map: PolynomialMap, com_xy, closer: ChainCloser, base0) -> np.ndarray:
    """The map's posture z at a CoM (joint angles from the map, base placed to close the chain)."""
    d = joint_map.domain
    x = float(np.clip(com_xy[0], d["x_min"], d["x_max"]))
    y = float(np.clip(com_xy[1], d["y_min"], d["y_max"]))
    q = joint_map.evaluate(x, y)
    names = list(joint_map.output_names)
    if set(names) != set(model.joint_names):
        raise ValueError(f"joint map outputs {names} are not the model's joints {model.joint_names}")
    q = np.array([q[names.index(n)] for n in model.joint_names])
    z, info = closer.close(q, base0)
    if info["closure_position_m"] > 5e-3:
        raise RuntimeError(f"the map's posture at CoM {x:.3f}, {y:.3f} cannot be closed on the floor "
                           f"(residual {info['closure_position_m'] * 1000:.1f} mm)")
    return z


def shoulder_positions(model: StandingModel, z) -> np.ndarray:
    frames = model.stance.shoulder_frames
    if len(frames) != 2:
        raise ValueError(f"model {model.name} names no (right, left) shoulder frames")
    return np.array([model.frame_placement(z, f).translation for f in frames])


def torso_frame(model: StandingModel) -> str:
    """The torso body's frame: the BODY frame of the joint that carries the shoulder frames
    (the trunk_bending joint's child body of the posturemap human)."""
    pm = model.model
    frames = model.stance.shoulder_frames
    if len(frames) != 2:
        raise ValueError(f"model {model.name} names no (right, left) shoulder frames")
    joint = pm.frames[pm.getFrameId(frames[0])].parentJoint
    for f in pm.frames:
        if f.parentJoint == joint and f.type == pin.FrameType.BODY:
            return f.name
    raise ValueError(f"model {model.name} has no body frame on joint {pm.names[joint]!r} (the shoulders' body)")


def torso_pitch(model: StandingModel, z) -> float:
    """The torso's pitch in the world (rad, about y left; positive = forward lean): the angle of its z axis
    from the vertical in the sagittal plane, atan2(R[0, 2], R[2, 2])."""
    R = model.frame_placement(z, torso_frame(model)).rotation
    return float(np.arctan2(R[0, 2], R[2, 2]))


class ShoulderPath:
    """Commanded shoulder positions (and torso pitch) along a straight CoM path c(s) = c0 + s (c1 - c0), s in [0, 1].

    The torso pitch of the commanded posture (:func:`torso_pitch`) is the command of the walker's
    torso support (:mod:`posturemap.simulation.walker`), anchored like the shoulders: s = 0 gives the
    neutral posture's pitch.
    """
    def __init__(self, model: StandingModel, joint_map: PolynomialMap, com_start, com_end, neutral_z,
                 n_knots: int = 9, closer: ChainCloser | None = None):
        if n_knots < 2:
            raise ValueError("need at least 2 knots")
        self.com_start = np.asarray(com_start, dtype=float)[:2]
        self.com_end = np.asarray(com_end, dtype=float)[:2]
        closer = closer or ChainCloser(model)
        base0 = np.asarray(neutral_z, dtype=float)[:6]
        self.s_knots = np.linspace(0.0, 1.0, n_knots)
        self.postures = []
        pts = []
        for s in self.s_knots:
            z = map_posture(model, joint_map, self.com_start + s * (self.com_end - self.com_start), closer, base0)
            base0 = z[:6]
            self.postures.append(z)
            pts.append(shoulder_positions(model, z))
        pts = np.array(pts)                                   # (n, 2, 3)
        offset = shoulder_positions(model, neutral_z) - pts[0]
        self.knots = pts + offset[None]                       # anchored: s = 0 is the neutral posture's shoulders
        self._spline = CubicSpline(self.s_knots, self.knots.reshape(n_knots, 6), axis=0) if n_knots > 2 else None
        pitch = np.array([torso_pitch(model, z) for z in self.postures])
        self.pitch_knots = pitch + (torso_pitch(model, neutral_z) - pitch[0])
        self._pitch_spline = CubicSpline(self.s_knots, self.pitch_knots) if n_knots > 2 else None

    def __call__(self, s) -> np.ndarray:
        s = float(np.clip(s, 0.0, 1.0))
        if self._spline is None:
            return (self.knots[0] + s * (self.knots[1] - self.knots[0]))
        return np.asarray(self._spline(s)).reshape(2, 3)

    def batch(self, s) -> np.ndarray:
        """Commanded shoulder positions (n, 2, 3) at an array of path parameters (clipped to [0, 1])."""
        s = np.asarray(s, dtype=float)
        if self._spline is None:
            return np.array([self(x) for x in s])
        return np.asarray(self._spline(np.clip(s, 0, 1))).reshape(-1, 2, 3)

    def torso_pitch(self, s) -> np.ndarray:
        """Commanded torso pitch (rad) at path parameter(s) s (clipped to [0, 1]; cubic in s like the shoulders)."""
        s = np.clip(np.asarray(s, dtype=float), 0.0, 1.0)
        if self._pitch_spline is None:
            return self.pitch_knots[0] + s * (self.pitch_knots[1] - self.pitch_knots[0])
        return np.asarray(self._pitch_spline(s))

    def joint_angles(self, s) -> np.ndarray:
        """Map joint angles at path parameter s (linear between knots; for plots)."""
        z = np.array(self.postures)
        return np.array([np.interp(s, self.s_knots, z[:, 6 + j]) for j in range(z.shape[1] - 6)])
