"""Static activations over the posture grid and the CoM -> activation map (seed 002, Eq. 4-6).

For every feasible grid posture, :class:`posturemap.statics.StaticProblem`
finds the activations of the seed-002 muscles that hold it (force sharing,
OSQP).  A cubic surface per muscle over the CoM targets is the activation
map that the posture follower evaluates (basis [1, x, y, x^2, y^2, xy, x^3,
y^3, x^2 y, x y^2], seed 002 Eq. 6; outputs clipped to [0, 1] when
evaluated, as a fitted cubic can leave that range).  The baseline pattern is
the static solution at the neutral posture, held constant.

Muscles and channels.  :func:`seed002_muscles` is the set the subject's stimulation channels drive
(for seed 002's subject: the seed's 16 plus soleus, lateral gastrocnemius and the peronei, co-activated
by the medial-gastrocnemius and tibialis-anterior channels plus a soleus channel: see
``subject_audu2014.toml``); :func:`seed002_coupling` their shares, which :func:`run_statics` passes to
the force sharing (``channels=``) so that co-activated muscles move together as one channel drives them.
Since least squares is linear, the fitted per-muscle maps of co-activated muscles keep the shares'
proportions.

Postures whose statics did not solve are left out of the fit and listed;
postures the muscles can hold only with reserve torques above the threshold
are kept in the fit (their activations are the muscles' best effort, mostly
saturated) and flagged in the artifact and in the map's metadata.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from ..model.standing import StandingModel
from .hill import MUSCLE_NAMES, SEED002_STIMULATED, MuscleSet
from ..posture.polymap import PolynomialMap, fit_polynomial_map
from .passive import PassiveJoints
from .statics import UPPER_LIMB_CARRIED, StaticProblem, StaticsSettings

ACTIVATION_MAP = "activation_map"
STATICS_SCHEMA = "posturemap.statics"


@dataclasses.dataclass(frozen=True)
class ChannelCoupling:
    """Which muscles each channel drives and with what share (the statics' view of a channel table;
    :class:`posturemap.stimulation.channels.ChannelTable` validates the same entries and fits too)."""
    channels: tuple           # ((channel name, ((muscle, share), ...)), ...)

    @classmethod
    def from_entries(cls, entries) -> "ChannelCoupling":
        out = []
        for e in entries:
            m = e["muscles"]
            m = {m: 1.0} if isinstance(m, str) else m
            out.append((str(e["name"]), tuple(sorted((k, float(v)) for k, v in m.items()))))
        return cls(tuple(out))

    @property
    def names(self) -> tuple:
        return tuple(n for n, _ in self.channels)

    def muscle_names(self) -> tuple:
        return tuple(sorted({m for _, ms in self.channels for m, _ in ms}))

    def activation_matrix(self, muscle_names) -> np.ndarray:
        """S (n_muscles x n_channels): muscle activation = min(1, S @ channel activation)."""
        names = list(muscle_names)
        S = np.zeros((len(names), len(self.channels)))
        for j, (_, ms) in enumerate(self.channels):
            for m, share in ms:
                if m in names:
                    S[names.index(m), j] = share
        return S

    def as_dict(self) -> dict:
        return {n: dict(ms) for n, ms in self.channels}


def seed002_coupling(model: StandingModel) -> ChannelCoupling | None:
    """The subject's channels as muscle shares (None when the subject has no channel table)."""
    entries = model.subject.channels if model.subject is not None else ()
    return ChannelCoupling.from_entries(entries) if entries else None


def seed002_muscles(model: StandingModel) -> MuscleSet:
    """The muscles the subject's channels drive (MUSCLE_NAMES order), with the subject's strength scale;
    SEED002_STIMULATED when the subject has no channel table."""
    scale = model.subject.strength_scale if model.subject is not None else 1.0
    coupling = seed002_coupling(model)
    driven = set(coupling.muscle_names()) if coupling is not None else set(SEED002_STIMULATED)
    unknown = sorted(driven - set(MUSCLE_NAMES))
    if unknown:
        raise ValueError(f"the channels drive muscles {unknown} that are not in MUSCLE_NAMES")
    return MuscleSet(model, strength_scale=scale, names=tuple(n for n in MUSCLE_NAMES if n in driven))


def baseline_activations(model: StandingModel, muscles: MuscleSet, neutral_z,
                         settings: StaticsSettings = StaticsSettings(), passive: PassiveJoints = PassiveJoints(),
                         channels=None, support=None) -> dict:
    """Static solution at the neutral posture: the constant baseline pattern (``support``: as
    :class:`StaticProblem`'s)."""
    res = StaticProblem(model, muscles, settings, passive, channels=channels, support=support).solve(
        np.asarray(neutral_z))
    if not res["solved"]:
        raise RuntimeError(f"statics at the neutral posture did not solve: {res['status']}")
    return res


def reserve_summary(points, joint_names, threshold: float) -> dict:
    """Per joint: postures needing a reserve above ``threshold`` and the largest |reserve|; holdable counts
    strict (no joint) and by the lower limbs (no joint but the trunk's, which the upper limbs carry)."""
    solved = [p for p in points if p["solved"]]
    n = len(points)

    def joint_row(j):
        vals = [abs(p["reserves_Nm"][j]) for p in solved]
        return {"n_above_threshold": sum(v > threshold for v in vals), "max_abs_Nm": max(vals, default=float("nan"))}

    strict = sum(p["holdable"] for p in points)
    lower = sum(p.get("holdable_lower_limb", p["holdable"]) for p in points)
    return {"threshold_Nm": threshold,
            "muscle_joints": {j: joint_row(j) for j in joint_names if j not in UPPER_LIMB_CARRIED},
            "carried_by_upper_limbs": {j: joint_row(j) for j in joint_names if j in UPPER_LIMB_CARRIED},
            "n_holdable_strict": strict, "n_holdable_lower_limb": lower,
            "holdable_fraction_strict": strict / n if n else float("nan"),
            "holdable_fraction_lower_limb": lower / n if n else float("nan")}


def run_statics(grid: dict, model: StandingModel, muscles: MuscleSet,
                settings: StaticsSettings = StaticsSettings(), passive: PassiveJoints = PassiveJoints(),
                channels=None, support=None) -> dict:
    """Force sharing at every feasible grid posture and at neutral, with the body's passive moments.

    ``channels`` (e.g. :func:`seed002_coupling`): solve for channel activations, co-activated muscles
    moving together (:class:`StaticProblem`); None: every muscle on its own.  ``support``: z -> the supports'
    stiffness (nz x nz) for the stability-aware force sharing (:class:`StaticProblem`)."""
    problem = StaticProblem(model, muscles, settings, passive, channels=channels, support=support)
    t0 = time.perf_counter()
    points = []
    for p in grid["points"]:
        if not p["feasible"]:
            continue
        res = problem.solve(np.array(p["z"]))
        points.append({"index": p["index"], "com_target": p["com_target"], **res})
    elapsed = time.perf_counter() - t0
    neutral = {"com_target": [float(c) for c in grid["neutral"]["com"][:2]], **problem.solve(np.array(grid["neutral"]["z"]))}
    return {
        "schema": STATICS_SCHEMA, "schema_version": 1, "grid_key": grid["key"], "model_hash": model.model_hash,
        "muscles": list(muscles.names), "strength_scale": muscles.strength_scale if hasattr(muscles, "strength_scale")
        else None, "settings": dict(vars(settings)) if not hasattr(settings, "__dataclass_fields__")
        else {k: getattr(settings, k) for k in settings.__dataclass_fields__},
        "passive": {"settings": dataclasses.asdict(passive), "sources": passive.sources(model.joint_names)},
        "channels": None if channels is None else {n: {m: v for m, v in zip(muscles.names, col) if v} for n, col
                                                     in zip(problem.channel_names, problem.S.T.tolist())},
        "neutral": neutral, "points": points,
        "summary": {"n_postures": len(points), "n_solved": sum(p["solved"] for p in points),
                    "n_holdable": sum(p["holdable"] for p in points),
                    "reserves": reserve_summary(points, model.joint_names, settings.reserve_threshold),
                    "max_equilibrium_residual": max((p["equilibrium_residual"] for p in points if p["solved"]),
                                                    default=np.nan),
                    "max_reserve_Nm": max((p["max_reserve_Nm"] for p in points if p["solved"]), default=np.nan),
                    **stability_summary(points, neutral, settings), "time_s": elapsed},
    }


def stability_summary(points, neutral: dict, settings: StaticsSettings) -> dict:
    """Counts of the statics' stiffness (:mod:`posturemap.muscles.stable_statics`): ``n_stable`` -- the least
    eigenvalue meets the requirement's margin; ``n_positive_stiffness`` -- it is > 0 (statically stable at all);
    ``n_holdable_stable`` -- stable and held with reserves <= the threshold at every joint, the trunk's included;
    and the neutral posture's least eigenvalue (N m/rad)."""
    solved = [p for p in points if p["solved"] and "stiffness" in p]
    lam = [p["stiffness"]["min_eigenvalue_Nm_per_rad"] for p in solved]
    return {"force_sharing": settings.force_sharing, "stability_requirement": settings.stability.to_dict(),
            "n_stable": sum(p["meets_stability_margin"] for p in solved),
            "n_positive_stiffness": sum(p["stable"] for p in solved),
            "n_holdable_stable": sum(p["meets_stability_margin"] and p["holdable"] for p in solved),
            "n_holdable_positive_stiffness": sum(p["stable"] and p["holdable"] for p in solved),
            "n_trunk_held_by_muscles": sum(p["stiffness"]["trunk_held_by"] == "muscles" for p in solved),
            "min_eigenvalue_range_Nm_per_rad": [min(lam, default=np.nan), max(lam, default=np.nan)],
            "neutral_min_eigenvalue_Nm_per_rad": neutral.get("stiffness", {}).get("min_eigenvalue_Nm_per_rad"),
            "neutral_mode": neutral.get("stiffness", {}).get("mode")}


MAP_FITS = ("neutral_anchored", "least_squares")


def mirror_name(name: str) -> str:
    """The muscle on the other side: ``*_r`` <-> ``*_l`` (the name itself for an unpaired one)."""
    if name.endswith("_r"):
        return name[:-2] + "_l"
    if name.endswith("_l"):
        return name[:-2] + "_r"
    return name


def mirror_average(x, y, a, names, tol: float = 1e-9) -> tuple[np.ndarray | None, dict]:
    """(a averaged with its mirror image, record) -- or (None, record saying why not).

    The mirror image of the activations ``a`` (n, m) at CoM targets (x, y) is, at (x, -y), the other side's
    muscle's activation: a_m(x, -y) := a_mirror(m)(x, y).  A mirror-symmetric body's force sharing has a
    mirror-symmetric solution; averaging each posture's activations with its partner's mirrored ones removes
    what solving each QP only to a tolerance leaves (measured on the seed-002 subject: up to 1.3e-3, median
    1e-8), so that the map -- and the posture follower -- is mirror-symmetric to rounding.  Needs every target's
    partner (within ``tol`` m) and every muscle's partner among ``names``."""
    names = list(names)
    idx = {n: i for i, n in enumerate(names)}
    if any(mirror_name(n) not in idx for n in names):
        return None, {"used": False, "why": "a muscle has no mirror partner among the map's outputs"}
    perm = [idx[mirror_name(n)] for n in names]
    partner = []
    for xi, yi in zip(x, y):
        d = np.hypot(x - xi, y + yi)
        j = int(np.argmin(d))
        if d[j] > tol:
            return None, {"used": False, "why": f"the CoM target ({xi:.4f}, {yi:.4f}) m has no mirror partner"}
        partner.append(j)
    mirrored = a[partner][:, perm]
    return 0.5 * (a + mirrored), {"used": True, "max_asymmetry": float(np.max(np.abs(a - mirrored))),
                                  "median_asymmetry": float(np.median(np.abs(a - mirrored)))}


def fit_activation_map(statics: dict, degree: int = 3, fit: str = "neutral_anchored",
                       mirror: bool = True) -> PolynomialMap:
    """The cubic CoM -> activation map over the solved grid postures (seed 002 Eq. 6).

    ``mirror`` (default; OUR DESIGN CHOICE): on a mirror-symmetric grid (every solved target's mirror image
    about y = 0 solved too) the data are averaged with their mirror image first (:func:`mirror_average`), so
    the follower of a symmetric body is symmetric; the largest change is recorded in the metadata.  The
    neutral anchor is averaged with its own mirror image alike.

    ``fit="least_squares"`` is the seed's fit as written (ordinary least squares, lsqcurvefit).
    ``fit="neutral_anchored"`` (default; OUR DESIGN CHOICE, not the seed's) constrains the surface to pass
    exactly through the neutral posture's static activations, so that at neutral the posture follower
    delivers the baseline pattern (the seed's two controllers agree there by definition).  Why: channels
    that saturate at 1 over part of the grid bend a plain cubic away from neutral (measured on the committed
    statics: tibialis anterior and peroneus tertius 0.24 below their neutral activation, which left the
    follower's steady effort at neutral four times the baseline's); the anchor costs < 1 % of the fit's RMS.
    """
    if fit not in MAP_FITS:
        raise ValueError(f"unknown activation-map fit {fit!r}; fits: {', '.join(MAP_FITS)}")
    pts = [p for p in statics["points"] if p["solved"]]
    if not pts:
        raise ValueError("no solved static posture to fit an activation map to")
    names = statics["muscles"]
    x = np.array([p["com_target"][0] for p in pts])
    y = np.array([p["com_target"][1] for p in pts])
    a = np.array([[p["activations"][n] for n in names] for p in pts])
    symmetry = {"used": False, "why": "mirror=False"}
    if mirror:
        averaged, symmetry = mirror_average(x, y, a, names)
        if averaged is not None:
            a = averaged
    flagged = [p["index"] for p in pts if not p["holdable"]]
    anchor = None
    if fit == "neutral_anchored":
        neutral = statics["neutral"]
        if not neutral.get("solved") or "com_target" not in neutral:
            raise ValueError("a neutral-anchored activation map needs the solved neutral statics with its CoM "
                             "(rerun the statics stage)")
        a0 = np.array([[neutral["activations"][n] for n in names]])
        if symmetry["used"]:     # its own partner: the neutral CoM lies on y = 0 (to rounding)
            a0 = 0.5 * (a0 + a0[:, [names.index(mirror_name(n)) for n in names]])
        anchor = (neutral["com_target"][0], neutral["com_target"][1], a0[0].tolist())
    return fit_polynomial_map(x, y, a, degree, names, "1 (activation)", kind=ACTIVATION_MAP, anchor=anchor, metadata={
        "fit": fit, "anchor_com": None if anchor is None else [anchor[0], anchor[1]], "mirror_average": symmetry,
        "model_hash": statics["model_hash"], "grid_key": statics["grid_key"], "n_points": len(pts),
        "clip": [0.0, 1.0], "postures_needing_reserves": flagged,
        "left_out_unsolved": [p["index"] for p in statics["points"] if not p["solved"]],
        "created_with": "posturemap.activation.fit_activation_map"})


