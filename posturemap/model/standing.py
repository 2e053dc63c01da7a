"""A two-footed standing model: Pinocchio model + contact frames + neutral stance.

Both feet are held by 6-D placement constraints on their sole frames against
targets on the floor (``z = 0``, soles flat), with the pelvis floating: no
foot is privileged, so a CoM target and its mirror image give mirror-image
postures.  Works for the generated posturemap human (:func:`human_model`) and
for any URDF with two sole frames described by a small TOML file
(:func:`load_robot`).

Ground frame: x anterior, y left, z up; origin on the floor midway between the
heels (human) or between the sole frames (other robots).
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import logging
import os
import sys
import tempfile
import tomllib
from xml.etree import ElementTree
from functools import cached_property
from pathlib import Path

import numpy as np
import pinocchio as pin

from .anthropometry import anthropometry
from ..config.subject import GRAVITY, Subject, load_subject
from .symbolic import KinematicsFunctions
from .urdf_builder import GENERATOR_VERSION, build_urdf
from .urdf_transform import UrdfEditError, add_fixed_frames, rotate_link_axes
from ..infra.artifacts import PathNameError, check_path_component
from ..infra.errors import PosturemapError

log = logging.getLogger("posturemap")

BILATERAL_JOINTS = ("hip_flexion", "hip_adduction", "hip_rotation", "knee_flexion", "ankle_dorsiflexion",
                    "subtalar_inversion")
HUMAN_JOINTS = ("trunk_flexion", "trunk_bending") + tuple(
    f"{j}_{s}" for s in ("r", "l") for j in BILATERAL_JOINTS)


class ModelError(PosturemapError, ValueError):
    """A model that cannot be used as a two-footed standing model."""


def example_robot_data_dir() -> Path:
    """The ``robots`` folder that the example-robot-data wheel ships (it has no Python module)."""
    for entry in sys.path:
        candidate = Path(entry) / "cmeel.prefix" / "share" / "example-robot-data" / "robots"
        if candidate.is_dir():
            return candidate
    raise ModelError("example-robot-data is not installed (pip install example-robot-data)")


@dataclasses.dataclass(frozen=True)
class StanceConfig:
    """How a URDF stands: its sole frames and the rectangle of each sole.

    ``sole_rect`` = (x_back, x_front, half_width) of the sole in its own frame, m.
    ``mirror_pairs`` lists (right joint, left joint) pairs and ``mirror_negate``
    the joints whose sign flips under a left/right mirror; both empty when the
    model's joint conventions are unknown.
    """

    name: str
    sole_frames: tuple            # (right, left)
    sole_rect: tuple
    shoulder_frames: tuple = ()
    reference_posture: tuple = ()   # ((joint name, rad), ...) used as the neutral's reference
    mirror_pairs: tuple = ()
    mirror_negate: tuple = ()
    stance_half_width: float | None = None   # if None: keep the reference posture's foot placement
    sole_x: float = 0.0                       # sole frame x in the ground frame (heel at 0 for the human)
    # joints the neutral posture holds at their reference value (the human: hips and knees straight, so that with
    # the oblique subtalar axis the ankles, not a tilt of the whole body, keep the soles flat)
    neutral_held: tuple = ()


class StandingModel:
    """A standing body: Pinocchio model with a floating base, two sole frames and its stance.

    Build one with :func:`human_model` (a shipped subject name or a subject TOML file) or
    :func:`robot_model`.  A configuration is ``z`` = base position (m) + roll-pitch-yaw (rad) + the joint
    angles (rad, ``joint_names`` order, within ``joint_lower``/``joint_upper``); :meth:`com` gives its CoM
    (m, ground frame: x anterior, y left, z up, origin on the floor between the heels).  ``total_mass``
    is in kg; ``model_hash`` ties every artifact computed on it to this model.
    """

    def __init__(self, model: pin.Model, urdf_text: str, stance: StanceConfig, subject: Subject | None = None,
                 source: str = ""):
        # one gravity constant for the whole project (standard gravity, config.subject.GRAVITY), not
        # Pinocchio's default 9.81 m/s^2: the statics, the simulator, the stiffness model and the .osim
        # export all use this model's field
        model.gravity.linear = np.array([0.0, 0.0, -GRAVITY])
        self.model = model
        self.data = model.createData()
        self.urdf_text = urdf_text
        self.stance = stance
        self.subject = subject
        self.source = source
        if model.joints[1].shortname() != "JointModelFreeFlyer":
            raise ModelError("the model must be loaded with a free-flyer root joint")
        for frame in stance.sole_frames + stance.shoulder_frames:
            if not model.existFrame(frame):
                raise ModelError(f"frame {frame!r} named in the stance configuration is not in the URDF")
        self.kin = KinematicsFunctions(model)
        self.joint_names = tuple(model.names[j] for j in range(2, model.njoints))
        lo = np.array(model.lowerPositionLimit[7:], dtype=float)
        hi = np.array(model.upperPositionLimit[7:], dtype=float)
        # joints without limits in the URDF get a full turn, never an infinite bound
        self.joint_lower = np.where(np.isfinite(lo) & (lo > -1e10), lo, -np.pi)
        self.joint_upper = np.where(np.isfinite(hi) & (hi < 1e10), hi, np.pi)
        self.total_mass = self.kin.total_mass
        self.check_sole_frames()

    def __repr__(self) -> str:
        who = f"subject {self.subject.name!r}, {self.subject.height:.2f} m" if self.subject else f"from {self.source!r}"
        return (f"StandingModel({self.name!r}: {who}, {self.total_mass:.1f} kg, {len(self.joint_names)} joints, "
                f"hash {self.model_hash})")

    # --- identity ---------------------------------------------------------------------------
    @cached_property
    def model_hash(self) -> str:
        return model_hash_of(self.urdf_text, self.stance)

    @property
    def name(self) -> str:
        return self.stance.name

    # --- stance -----------------------------------------------------------------------------
    def reference_placements(self) -> dict:
        """Frame placements at the reference posture with the base at the origin, unrotated."""
        z = np.zeros(self.kin.nz)
        z[6:] = self.reference_joints
        pin.framesForwardKinematics(self.model, self.data, self.q_from_z(z))
        return {f.name: self.data.oMf[i].copy() for i, f in enumerate(self.model.frames)}

    def check_sole_frames(self) -> None:
        """Refuse sole frames the standing formulation cannot use, with the reason: the same frame twice,
        two soles at one point of the floor, a sole whose z axis is not vertical, or a CoM that is not
        above the soles, all at the reference posture (a URDF drawn Y-up shows the last two, or puts both
        soles at one floor point: give ``base_rotation_rpy`` in the robot TOML)."""
        right, left = self.stance.sole_frames
        hint = ("posturemap's axes are x anterior, y left, z up; for a URDF drawn otherwise (e.g. Y-up) give "
                "base_rotation_rpy in the robot TOML (see models/robots/human_description.toml)")
        if right == left:
            raise ModelError(f"{self.name}: both sole frames are {right!r}; name a right and a left sole")
        M = self.reference_placements()
        gap = float(np.linalg.norm(M[right].translation[:2] - M[left].translation[:2]))
        if gap < MIN_SOLE_SEPARATION:
            raise ModelError(f"{self.name}: the sole frames {right!r} and {left!r} are {1000 * gap:.1f} mm apart on "
                             f"the floor at the reference posture (< {1000 * MIN_SOLE_SEPARATION:.0f} mm; vertically "
                             f"{1000 * abs(M[right].translation[2] - M[left].translation[2]):.0f} mm): both sole "
                             f"targets would fall on one point. {hint}")
        for frame in (right, left):
            tilt = float(np.degrees(np.arccos(np.clip(M[frame].rotation[2, 2], -1.0, 1.0))))
            if tilt > MAX_SOLE_TILT_DEG:
                raise ModelError(f"{self.name}: sole frame {frame!r} has its z axis {tilt:.0f} deg from vertical at "
                                 f"the reference posture (allowed {MAX_SOLE_TILT_DEG:.0f} deg): the soles would be "
                                 f"put flat by laying the body down. {hint}")
        h = reference_com_height(self)
        if h < MIN_COM_HEIGHT_M:
            raise ModelError(f"{self.name}: at the reference posture the CoM is {100 * h:.1f} cm above the soles "
                             f"(< {100 * MIN_COM_HEIGHT_M:.0f} cm): the body does not stand on them. {hint}")

    @cached_property
    def reference_joints(self) -> np.ndarray:
        ref = np.zeros(len(self.joint_names))
        known = dict(self.stance.reference_posture)
        for name, value in known.items():
            if name not in self.joint_names:
                raise ModelError(f"reference posture names joint {name!r}, which the model does not have")
            ref[self.joint_names.index(name)] = value
        return np.clip(ref, self.joint_lower, self.joint_upper)

    @cached_property
    def sole_targets(self) -> tuple:
        """Placement (SE3) of the right and left sole frames on the floor in the neutral stance."""
        if self.stance.stance_half_width is not None:
            w = self.stance.stance_half_width
            return (pin.SE3(np.eye(3), np.array([self.stance.sole_x, -w, 0.0])),
                    pin.SE3(np.eye(3), np.array([self.stance.sole_x, w, 0.0])))
        # Other robots: put the reference posture's soles flat on the floor, keep their yaw,
        # and centre the ground frame between them.
        q = pin.neutral(self.model)
        q[7:] = self.reference_joints
        pin.framesForwardKinematics(self.model, self.data, q)
        targets = []
        for frame in self.stance.sole_frames:
            M = self.data.oMf[self.model.getFrameId(frame)]
            yaw = np.arctan2(M.rotation[1, 0], M.rotation[0, 0])
            targets.append(pin.SE3(pin.rpy.rpyToMatrix(0, 0, yaw), np.array([M.translation[0], M.translation[1], 0.0])))
        mid = 0.5 * (targets[0].translation + targets[1].translation)
        return tuple(pin.SE3(t.rotation, t.translation - mid) for t in targets)

    def sole_polygons(self) -> list[np.ndarray]:
        """Corners (4 x 2, ground-frame x, y) of each sole at its neutral placement."""
        xb, xf, hw = self.stance.sole_rect
        corners = np.array([[xb, -hw, 0], [xf, -hw, 0], [xf, hw, 0], [xb, hw, 0]])
        return [np.array([T.act(c)[:2] for c in corners]) for T in self.sole_targets]

    def base_of_support(self) -> np.ndarray:
        """Convex hull (counter-clockwise, k x 2) of both soles: the static base of support."""
        from scipy.spatial import ConvexHull
        pts = np.vstack(self.sole_polygons())
        hull = ConvexHull(pts)
        return pts[hull.vertices]

    def distance_inside_support(self, point_xy) -> float:
        """Signed distance of a point to the base-of-support edge: > 0 inside, < 0 outside (m)."""
        poly = self.base_of_support()
        p = np.asarray(point_xy, dtype=float)
        d = np.inf
        for a, b in zip(poly, np.roll(poly, -1, axis=0)):
            edge = b - a
            normal = np.array([edge[1], -edge[0]]) / np.linalg.norm(edge)   # outward for CCW
            d = min(d, -float(normal @ (p - a)))
        return d

    # --- mirror -----------------------------------------------------------------------------
    @property
    def has_mirror(self) -> bool:
        return bool(self.stance.mirror_pairs)

    def mirror_z(self, z) -> np.ndarray:
        """Left/right mirror image of NLP coordinates z (y -> -y)."""
        if not self.has_mirror:
            raise ModelError(f"model {self.name} has no mirror map in its stance configuration")
        z = np.asarray(z, dtype=float)
        out = z.copy()
        out[1] = -z[1]          # base y
        out[3] = -z[3]          # roll
        out[5] = -z[5]          # yaw
        idx = {n: 6 + i for i, n in enumerate(self.joint_names)}
        for right, left in self.stance.mirror_pairs:
            out[idx[right]], out[idx[left]] = z[idx[left]], z[idx[right]]
        for name in self.stance.mirror_negate:
            out[idx[name]] = -z[idx[name]]
        return out

    # --- numeric helpers (Pinocchio) ---------------------------------------------------------
    def q_from_z(self, z) -> np.ndarray:
        return self.kin.to_pinocchio(z)

    def com(self, z) -> np.ndarray:
        return pin.centerOfMass(self.model, self.data, self.q_from_z(z)).copy()

    def frame_placement(self, z, frame: str) -> pin.SE3:
        pin.framesForwardKinematics(self.model, self.data, self.q_from_z(z))
        return self.data.oMf[self.model.getFrameId(frame)].copy()

    def sole_residuals(self, z) -> dict:
        """Closed-chain residuals of each sole: position error (m) and rotation error (rad)."""
        out = {}
        for side, frame, target in zip(("right", "left"), self.stance.sole_frames, self.sole_targets):
            M = self.frame_placement(z, frame)
            out[side] = {"position": float(np.linalg.norm(M.translation - target.translation)),
                         "rotation": float(np.linalg.norm(pin.log3(target.rotation.T @ M.rotation)))}
        return out


# --- checks ------------------------------------------------------------------------------------

MIN_SOLE_SEPARATION = 0.02      # m between the two sole frames at the reference posture
MAX_SOLE_TILT_DEG = 20.0        # sole z axis from vertical at the reference posture
MIN_COM_HEIGHT_FRACTION = 0.9   # neutral CoM height / CoM height at the reference posture
MIN_COM_HEIGHT_M = 0.2          # neutral CoM height above the floor, absolute
MAX_NEUTRAL_DEVIATION = np.radians(25.0)   # neutral joint angle from its reference value
LIMIT_MARGIN = np.radians(0.5)  # a neutral joint this close to a limit its reference is not at is "on the limit"


def reference_com_height(model: StandingModel) -> float:
    """CoM height above the soles' mean height at the reference posture (base unrotated)."""
    z = np.zeros(model.kin.nz)
    z[6:] = model.reference_joints
    M = model.reference_placements()
    soles = np.mean([M[f].translation[2] for f in model.stance.sole_frames])
    return float(model.com(z)[2] - soles)


def check_neutral(model: StandingModel, z, com) -> dict:
    """Refuse a neutral posture that is not an erect stance of the model, with the reason: a CoM far below
    its height at the reference posture, a joint far from its reference value (e.g. a knee bent to make
    unequal legs reach the floor), or a joint pushed onto a limit its reference is not at.  Returns the
    quantities checked."""
    z = np.asarray(z, dtype=float)
    q, ref = z[6:], model.reference_joints
    h_ref, h = reference_com_height(model), float(np.asarray(com, dtype=float)[2])
    if h < max(MIN_COM_HEIGHT_M, MIN_COM_HEIGHT_FRACTION * h_ref):
        raise ModelError(f"{model.name}: the neutral posture's CoM is {100 * h:.1f} cm above the floor, against "
                         f"{100 * h_ref:.1f} cm at the reference posture (need >= {MIN_COM_HEIGHT_FRACTION:.0%} and "
                         f">= {100 * MIN_COM_HEIGHT_M:.0f} cm): the model does not stand erect on both soles")
    dev = np.abs(q - ref)
    worst = int(np.argmax(dev)) if dev.size else None
    if worst is not None and dev[worst] > MAX_NEUTRAL_DEVIATION:
        raise ModelError(f"{model.name}: the neutral posture moves joint {model.joint_names[worst]!r} "
                         f"{np.degrees(dev[worst]):.1f} deg from its reference value (allowed "
                         f"{np.degrees(MAX_NEUTRAL_DEVIATION):.0f} deg) to put both soles flat on the floor: the "
                         "legs or soles do not fit the stance (unequal legs? wrong sole frames?)")
    lo, hi = model.joint_lower, model.joint_upper
    on = ((q - lo < LIMIT_MARGIN) & (ref - lo >= LIMIT_MARGIN)) | ((hi - q < LIMIT_MARGIN) & (hi - ref >= LIMIT_MARGIN))
    if np.any(on):
        names = [model.joint_names[i] for i in np.nonzero(on)[0]]
        raise ModelError(f"{model.name}: the neutral posture holds joint(s) {names} on their limits: the soles can "
                         "only reach the floor at the end of their range")
    return {"com_height_m": h, "reference_com_height_m": h_ref,
            "max_joint_deviation_deg": float(np.degrees(dev.max())) if dev.size else 0.0,
            "max_deviation_joint": model.joint_names[worst] if worst is not None else None}


def model_hash_of(urdf_text: str, stance: StanceConfig) -> str:
    """The model's identity: a hash of its URDF text and stance (what every artifact records)."""
    payload = json.dumps({"urdf": urdf_text, "stance": dataclasses.asdict(stance), "gravity_m_s2": GRAVITY},
                         sort_keys=True)
    return hashlib.sha256(payload.encode()).hexdigest()[:16]


def human_model_hash(subject: Subject | str) -> str:
    """:attr:`StandingModel.model_hash` of :func:`human_model` without building the Pinocchio model."""
    if not isinstance(subject, Subject):
        subject = load_subject(subject)
    return model_hash_of(build_urdf(subject), human_stance(subject))


# --- constructors ------------------------------------------------------------------------------

def human_stance(subject: Subject) -> StanceConfig:
    a = anthropometry(subject)
    pairs = tuple((f"{j}_r", f"{j}_l") for j in BILATERAL_JOINTS)
    return StanceConfig(
        name=subject.name, sole_frames=("sole_r", "sole_l"),
        sole_rect=(-a.heel_to_ankle, a.foot_length - a.heel_to_ankle, a.foot_width / 2),
        shoulder_frames=("shoulder_r", "shoulder_l"), mirror_pairs=pairs, mirror_negate=("trunk_bending",),
        stance_half_width=a.stance_half_width, sole_x=a.heel_to_ankle,
        neutral_held=tuple(f"{j}_{s}" for j in ("hip_flexion", "knee_flexion") for s in "rl"))


def human_model(subject: Subject | str = "audu2014") -> StandingModel:
    """The generated 14-DOF standing model of a subject (a Subject, a shipped name or a TOML path)."""
    if not isinstance(subject, Subject):
        subject = load_subject(subject)
    text = build_urdf(subject)
    model = pin.buildModelFromXML(text, pin.JointModelFreeFlyer())
    model.name = f"posturemap_{subject.name}"
    sm = StandingModel(model, text, human_stance(subject), subject, source=f"posturemap.urdf_builder v{GENERATOR_VERSION}")
    if sm.joint_names and set(sm.joint_names) != set(HUMAN_JOINTS):
        raise ModelError(f"generated model has joints {sm.joint_names}, expected {HUMAN_JOINTS}")
    return sm


_ROBOT_KEYS = {"name", "urdf", "sole_frames", "sole_rect", "shoulder_frames", "reference_posture",
               "base_rotation_rpy", "sole_offset"}


def _float_list(cfg, key, n, path):
    value = cfg[key]
    if (not isinstance(value, list) or len(value) != n
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v) for v in value)):
        raise ModelError(f"'{key}' in {path} must be a list of {n} finite numbers, got {value!r}")
    return [float(v) for v in value]


class _Captured:
    text = ""


@contextlib.contextmanager
def _captured_stderr():
    """Capture what C++ code writes on file descriptor 2 (one line of ours replaces it); ``.text`` after."""
    captured = _Captured()
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), 2)
        try:
            yield captured
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            captured.text = " ".join(tmp.read().decode("utf-8", "replace").split())


def _check_urdf_xml(text: str, urdf_path) -> None:
    """Refuse a URDF that is not XML with a <robot> root, in one line (before the C++ parser sees it)."""
    try:
        root = ElementTree.fromstring(text)
    except ElementTree.ParseError as exc:
        raise ModelError(f"cannot load URDF {urdf_path}: not valid XML ({exc})") from exc
    if root.tag != "robot":
        raise ModelError(f"cannot load URDF {urdf_path}: its root element is <{root.tag}>, not <robot>")


def load_robot(path: str | Path) -> StandingModel:
    """Any two-footed URDF described by a TOML file with a [robot] table.

    ``urdf`` may start with ``example-robot-data:`` to name a file under the
    wheel's ``robots`` folder; otherwise it is relative to the TOML file.
    Optional keys fit a URDF drawn in other conventions:

    * ``base_rotation_rpy = [roll, pitch, yaw]`` (rad): the rotation from the URDF's axes to
      posturemap's (x anterior, y left, z up), applied to the base and every link frame
      (:func:`posturemap.model.urdf_transform.rotate_link_axes`); ``[1.5707963267948966, 0, 0]`` turns
      a Y-up URDF whose z axis points to the right into posturemap's axes.
    * ``sole_offset = [x, y, z]`` (m, in the sole frames' axes after the rotation): the contact point
      below each named sole frame, when the URDF's foot frame sits at the ankle; the contact frames are
      then new frames ``<sole frame>_contact`` fixed to the named links.

    The sole frames are checked (:meth:`StandingModel.check_sole_frames`) and the model is refused with
    the reason when they cannot be used.
    """
    path = Path(path)
    try:
        cfg = tomllib.loads(path.read_text(encoding="utf-8"))["robot"]
    except (OSError, KeyError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ModelError(f"cannot read robot configuration {path}: {exc!r}") from exc
    if not isinstance(cfg, dict):
        raise ModelError(f"robot configuration {path}: 'robot' must be a table, got {cfg!r}")
    unknown = set(cfg) - _ROBOT_KEYS
    if unknown:
        raise ModelError(f"unknown key(s) {sorted(unknown)} in {path}; allowed: {sorted(_ROBOT_KEYS)}")
    for key in ("name", "urdf", "sole_frames", "sole_rect"):
        if key not in cfg:
            raise ModelError(f"robot configuration {path} lacks the key '{key}'")
    try:
        check_path_component(cfg["name"], f"robot 'name' in {path}")        # it names the URDF written
    except PathNameError as exc:
        raise ModelError(str(exc)) from exc
    if not isinstance(cfg["urdf"], str) or not cfg["urdf"]:
        raise ModelError(f"'urdf' in {path} must be a file name (a string), got {cfg['urdf']!r}")
    for key, n in (("sole_frames", 2), ("shoulder_frames", None)):
        frames = cfg.get(key, [])
        if not isinstance(frames, list) or not all(isinstance(f, str) and f for f in frames) or (
                n is not None and len(frames) != n):
            count = "exactly two frame names (right, left)" if n else "frame names"
            raise ModelError(f"'{key}' in {path} must list {count}, got {frames!r}")
    ref = cfg.get("reference_posture", {})
    if not isinstance(ref, dict) or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                            and np.isfinite(v) for v in ref.values()):
        raise ModelError(f"'reference_posture' in {path} must be a table of joint name = angle (rad), got {ref!r}")
    urdf = cfg["urdf"]
    if urdf.startswith("example-robot-data:"):
        root = example_robot_data_dir()
        urdf_path = root / urdf.split(":", 1)[1]
    else:
        urdf_path = (path.parent / urdf).resolve()
    sole_frames = tuple(cfg["sole_frames"])
    try:
        text = urdf_path.read_text()
        if "base_rotation_rpy" in cfg:
            text = rotate_link_axes(text, _float_list(cfg, "base_rotation_rpy", 3, path))
        if "sole_offset" in cfg:
            offset = _float_list(cfg, "sole_offset", 3, path)
            text = add_fixed_frames(text, {f"{f}_contact": (f, offset) for f in sole_frames})
            sole_frames = tuple(f"{f}_contact" for f in sole_frames)
        _check_urdf_xml(text, urdf_path)
        with _captured_stderr() as noise:           # urdfdom prints its complaints on fd 2
            try:
                model = pin.buildModelFromXML(text, pin.JointModelFreeFlyer())
            except Exception as exc:
                raise ModelError(f"cannot load URDF {urdf_path}: {exc}") from exc
        if noise.text:
            log.debug("URDF parser messages for %s: %s", urdf_path, noise.text)
    except ModelError:
        raise
    except UnicodeDecodeError as exc:
        raise ModelError(f"URDF {urdf_path} is not a text (UTF-8) file: {exc}") from exc
    except UrdfEditError as exc:
        raise ModelError(f"{path}: {exc}") from exc
    except Exception as exc:  # Pinocchio raises ValueError/RuntimeError for malformed URDF
        raise ModelError(f"cannot load URDF {urdf_path}: {exc}") from exc
    stance = StanceConfig(
        name=cfg["name"], sole_frames=sole_frames, sole_rect=tuple(_float_list(cfg, "sole_rect", 3, path)),
        shoulder_frames=tuple(cfg.get("shoulder_frames", ())),
        reference_posture=tuple(sorted(cfg.get("reference_posture", {}).items())))
    return StandingModel(model, text, stance, None, source=str(urdf_path))
