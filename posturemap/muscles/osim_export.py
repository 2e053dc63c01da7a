"""Write the posturemap human with its muscles as an OpenSim 4 model (.osim).

The file is written as XML directly, so exporting needs no OpenSim install;
tests/test_osim_export.py loads it with the ``opensim`` package and checks
lengths, moment arms and curves against :mod:`posturemap.muscles`.

What the model holds:

* one OpenSim body per posturemap segment with mass (pelvis, torso, femur,
  tibia, foot of each side), with Pinocchio's masses, centres of mass and
  inertias; the massless intermediate links of the URDF (hip flexion and
  adduction links, lumbar, talus) are folded into multi-axis CustomJoints, so
  each CustomJoint reproduces a chain of Pinocchio revolute joints (body-fixed
  rotation sequence, same axes, same signs);
* the free base as a CustomJoint ground -> pelvis with coordinates
  ``pelvis_tx, pelvis_ty, pelvis_tz`` and ``pelvis_roll, pelvis_pitch,
  pelvis_yaw`` equal to ``z[0:6]`` (rotation Rz(yaw) Ry(pitch) Rx(roll));
  its parent frame is turned -90 deg about x so that our z-up world appears
  y-up in the OpenSim GUI, with gravity along OpenSim's -y;
* joint coordinates named as ``model.joint_names``, ranges from the URDF;
* the muscles as ``DeGrooteFregly2016Muscle`` with ``ignore_tendon_compliance``
  true, fibre damping 0, activation smoothing 10 (as
  :func:`posturemap.muscles.activation_rate`), and the same path points and
  parameters as the :class:`~posturemap.muscles.MuscleSet`.

No display geometry, wrapping surfaces or foot constraints are written.
"""

from __future__ import annotations

from pathlib import Path
import json
import math
import subprocess
import sys
import tempfile
import xml.etree.ElementTree as ET

from scipy.spatial.transform import Rotation
import numpy as np
import pinocchio as pin

from .hill import ACTIVATION_SMOOTHING, ACTIVE_FORCE_WIDTH_SCALE, MuscleSet, TAU_ACTIVATION, TAU_DEACTIVATION
from ..config.subject import GRAVITY  # m/s^2: the one constant the Pinocchio model uses too (model.standing)
from ..model.symbolic import joint_axis


BASE_COORDINATES = ("pelvis_tx", "pelvis_ty", "pelvis_tz", "pelvis_roll", "pelvis_pitch", "pelvis_yaw")


def _num(v: float) -> str:
    return repr(float(v))


def _vec(values) -> str:
    return " ".join(_num(v) for v in values)


def _sub(parent, tag, text=None, **attrs):
    el = ET.SubElement(parent, tag, {k: str(v) for k, v in attrs.items()})
    if text is not None:
        el.text = text
    return el


def _body_link(model: pin.Model, joint_id: int) -> str:
    for f in model.frames:
        if (f.type == pin.FrameType.BODY and f.parentJoint == joint_id
                and model.frames[f.parentFrame].type == pin.FrameType.JOINT):
            return f.name
    raise ValueError(f"joint {model.names[joint_id]} has no body link")


def _joint_groups(model: pin.Model):
    """Chains of one-axis joints joined by massless links at coincident origins -> one CustomJoint each."""
    children = {j: [k for k in range(2, model.njoints) if model.parents[k] == j] for j in range(model.njoints)}

    def passes_through(j):
        if model.inertias[j].mass != 0.0 or len(children[j]) != 1:
            return False
        nxt = model.jointPlacements[children[j][0]]
        return np.allclose(nxt.translation, 0.0) and np.allclose(nxt.rotation, np.eye(3))

    groups = []
    for j in range(2, model.njoints):
        if passes_through(model.parents[j]) and model.parents[j] != 1:
            continue
        chain = [j]
        while passes_through(chain[-1]):
            chain.append(children[chain[-1]][0])
        if len(chain) > 3:
            raise NotImplementedError(f"joint chain {[model.names[k] for k in chain]} has more than 3 rotations")
        groups.append(chain)
    return groups


def _independent_axes(axes):
    """Complete 1-2 rotation axes with orthogonal constant axes (OpenSim needs three independent ones)."""
    out = [np.asarray(a, dtype=float) / np.linalg.norm(a) for a in axes]
    for candidate in np.eye(3):
        if len(out) == 3:
            break
        trial = out + [candidate]
        if np.linalg.matrix_rank(np.array(trial), tol=1e-9) == len(trial):
            out.append(candidate)
    return out


def _offset_frame(parent_el, name, socket_parent, translation, rotation):

    f = _sub(parent_el, "PhysicalOffsetFrame", name=name)
    _sub(f, "socket_parent", socket_parent)
    _sub(f, "translation", _vec(translation))
    # OpenSim's orientation: frame-fixed x-y-z sequence
    _sub(f, "orientation", _vec(Rotation.from_matrix(rotation).as_euler("XYZ")))


def _coordinate(parent_el, name, lo, hi):
    c = _sub(parent_el, "Coordinate", name=name)
    _sub(c, "default_value", "0")
    _sub(c, "default_speed_value", "0")
    _sub(c, "range", _vec((lo, hi)))
    _sub(c, "clamped", "false")
    _sub(c, "locked", "false")


def _transform_axis(st_el, name, coordinate, axis):
    ta = _sub(st_el, "TransformAxis", name=name)
    _sub(ta, "coordinates", coordinate or "")
    _sub(ta, "axis", _vec(axis))
    if coordinate:
        lf = _sub(ta, "LinearFunction", name="function")
        _sub(lf, "coefficients", "1 0")
    else:
        cf = _sub(ta, "Constant", name="function")
        _sub(cf, "value", "0")


def _custom_joint(parent_el, name, parent_path, child_path, placement, rotations, translations):
    """rotations / translations: lists of (coordinate name or None, axis, (lo, hi))."""
    j = _sub(parent_el, "CustomJoint", name=name)
    pname, cname = parent_path.rsplit("/", 1)[-1] + "_offset", child_path.rsplit("/", 1)[-1] + "_offset"
    _sub(j, "socket_parent_frame", pname)
    _sub(j, "socket_child_frame", cname)
    coords = _sub(j, "coordinates")
    for coord, _, rng in list(translations) + list(rotations):
        if coord:
            _coordinate(coords, coord, *rng)
    frames = _sub(j, "frames")
    _offset_frame(frames, pname, parent_path, placement.translation, placement.rotation)
    _offset_frame(frames, cname, child_path, np.zeros(3), np.eye(3))
    st = _sub(j, "SpatialTransform")
    named = [(c, a) for c, a, _ in rotations]
    axes = _independent_axes([a for _, a in named])
    for k in range(3):
        _transform_axis(st, f"rotation{k + 1}", named[k][0] if k < len(named) else None, axes[k])
    tr = {tuple(np.round(a, 12)): c for c, a, _ in translations}
    for k, axis in enumerate(np.eye(3)):
        _transform_axis(st, f"translation{k + 1}", tr.get(tuple(axis)), axis)


def _inertia_text(inertia: pin.Inertia) -> str:
    I = inertia.inertia
    return _vec((I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]))


def build_osim_xml(model, muscles: MuscleSet) -> str:
    """The .osim document (OpenSim 4 XML) as text."""
    pm = model.model
    groups = _joint_groups(pm)
    body_of_joint = {1: _body_link(pm, 1)}
    for chain in groups:
        link = _body_link(pm, chain[-1])
        for j in chain:
            body_of_joint[j] = link
        for j in chain[:-1]:
            if pm.inertias[j].mass != 0.0:
                raise ValueError(f"joint {pm.names[j]} carries mass but would be folded into {link}")

    doc = ET.Element("OpenSimDocument", Version="40000")
    m = _sub(doc, "Model", name=pm.name or "posturemap")
    subj = model.subject
    _sub(m, "credits", "Generated by posturemap.osim_export from the posturemap standing model "
                       f"{pm.name} ({model.source}); muscle paths and parameters mapped from OpenSim gait2392 "
                       "(Delp et al. 1990; Anderson & Pandy 1999, 2001)."
                       + (f" Subject {subj.name}: {subj.height} m, {subj.mass:.2f} kg." if subj else ""))
    _sub(m, "publications", "Audu ML et al., J Rehabil Res Dev 2014;51(3):481-96. De Groote F et al., "
                            "Ann Biomed Eng 2016;44:2922-36.")
    _sub(m, "length_units", "meters")
    _sub(m, "force_units", "N")
    _sub(m, "gravity", _vec((0.0, -GRAVITY, 0.0)))
    _sub(m, "Ground", name="ground")

    bodyset = _sub(m, "BodySet", name="bodyset")
    objs = _sub(bodyset, "objects")
    for j in [1] + [c[-1] for c in groups]:
        inertia = pm.inertias[j]
        b = _sub(objs, "Body", name=body_of_joint[j])
        _sub(b, "mass", _num(inertia.mass))
        _sub(b, "mass_center", _vec(inertia.lever))
        _sub(b, "inertia", _inertia_text(inertia))
    _sub(bodyset, "groups")

    jointset = _sub(m, "JointSet", name="jointset")
    jobjs = _sub(jointset, "objects")
    big = 10.0
    to_opensim_up = pin.SE3(pin.utils.rotate("x", -math.pi / 2), np.zeros(3))
    _custom_joint(jobjs, "ground_pelvis", "/ground", f"/bodyset/{body_of_joint[1]}", to_opensim_up,
                  rotations=[("pelvis_yaw", np.array([0.0, 0, 1]), (-math.pi, math.pi)),
                             ("pelvis_pitch", np.array([0.0, 1, 0]), (-math.pi / 2, math.pi / 2)),
                             ("pelvis_roll", np.array([1.0, 0, 0]), (-math.pi, math.pi))],
                  translations=[(c, ax, (-big, big)) for c, ax in zip(BASE_COORDINATES[:3], np.eye(3))])
    for chain in groups:
        rotations = []
        for j in chain:
            kind, axis = joint_axis(pm.joints[j])
            if kind != "revolute":
                raise NotImplementedError(f"joint {pm.names[j]} is {kind}; only revolute joints are exported")
            k = j - 2
            rotations.append((pm.names[j], axis, (model.joint_lower[k], model.joint_upper[k])))
        parent = body_of_joint[pm.parents[chain[0]]]
        _custom_joint(jobjs, body_of_joint[chain[-1]] + "_joint", f"/bodyset/{parent}",
                      f"/bodyset/{body_of_joint[chain[-1]]}", pm.jointPlacements[chain[0]], rotations, [])
    _sub(jointset, "groups")

    forceset = _sub(m, "ForceSet", name="forceset")
    fobjs = _sub(forceset, "objects")
    for i, name in enumerate(muscles.names):
        mu = _sub(fobjs, "DeGrooteFregly2016Muscle", name=name)
        _sub(mu, "min_control", "0")
        _sub(mu, "max_control", "1")
        gp = _sub(mu, "GeometryPath", name="path")
        pps = _sub(gp, "PathPointSet")
        ppo = _sub(pps, "objects")
        for k, (frame, point) in enumerate(muscles.paths[name]):
            fr = pm.frames[pm.getFrameId(frame)]
            body = body_of_joint.get(fr.parentJoint)
            if body is None or _body_link(pm, fr.parentJoint) != body:
                raise ValueError(f"path point of {name} on frame {frame} has no OpenSim body")
            local = fr.placement.act(np.asarray(point))   # frame -> joint (= body) frame
            pp = _sub(ppo, "PathPoint", name=f"{name}-P{k + 1}")
            _sub(pp, "socket_parent_frame", f"/bodyset/{body}")
            _sub(pp, "location", _vec(local))
        _sub(pps, "groups")
        for tag, value in (("max_isometric_force", muscles.max_isometric_force[i]),
                           ("optimal_fiber_length", muscles.optimal_fiber_length[i]),
                           ("tendon_slack_length", muscles.tendon_slack_length[i]),
                           ("pennation_angle_at_optimal", muscles.pennation_at_optimal[i]),
                           ("max_contraction_velocity", muscles.max_contraction_velocity),
                           ("activation_time_constant", TAU_ACTIVATION),
                           ("deactivation_time_constant", TAU_DEACTIVATION),
                           ("activation_dynamics_smoothing", ACTIVATION_SMOOTHING),
                           ("default_activation", 0.01), ("active_force_width_scale", ACTIVE_FORCE_WIDTH_SCALE),
                           ("fiber_damping", 0.0), ("passive_fiber_strain_at_one_norm_force", 0.6)):
            _sub(mu, tag, _num(value))
        _sub(mu, "ignore_tendon_compliance", "true")
        _sub(mu, "ignore_passive_fiber_force", "false")
    _sub(forceset, "groups")

    ET.indent(doc, space="\t")
    return '<?xml version="1.0" encoding="UTF-8" ?>\n' + ET.tostring(doc, encoding="unicode") + "\n"


def export_osim(model, muscles: MuscleSet, path) -> Path:
    """Write ``model`` with ``muscles`` to ``path`` (.osim); returns the path."""
    if muscles.model is not model:
        raise ValueError("the MuscleSet was built for a different model")
    path = Path(path)
    path.write_text(build_osim_xml(model, muscles))
    return path


# --- evaluating an exported model in OpenSim -------------------------------------------------------
# The opensim 4.6 wheel ships its own libcasadi with the same soname as the casadi wheel's, so
# the two cannot live in one process (whichever loads second fails with undefined symbols).
# OpenSim therefore runs in a child Python process that never imports casadi (nor posturemap).
_PEER = r'''
import json, sys
import opensim as osim
osim.Logger.removeFileSink()          # no opensim.log beside the model (see gait2392_check.import_opensim)
req = json.load(open(sys.argv[1]))
model = osim.Model(req["osim"])
state = model.initSystem()
coords, muscles, names = model.getCoordinateSet(), model.getMuscles(), req["muscles"]
keys = ("lengths", "moment_arms", "normalized_fiber_length", "pennation_angle", "normalized_fiber_velocity",
        "tendon_force", "activation_rate")
out = {k: [] for k in keys}
for z, zdot, act, exc in zip(req["z"], req["zdot"], req["activation"], req["excitation"]):
    for n, q, u in zip(req["coordinates"], z, zdot):
        c = coords.get(n)
        c.setValue(state, q, False)
        c.setSpeedValue(state, u)
    for n, a in zip(names, act):
        muscles.get(n).setActivation(state, a)
    model.realizePosition(state)
    out["lengths"].append([muscles.get(n).getLength(state) for n in names])
    out["moment_arms"].append([[muscles.get(n).computeMomentArm(state, coords.get(j)) for j in req["joints"]]
                               for n in names])
    controls = osim.Vector(model.getNumControls(), 0.0)
    for n, e in zip(names, exc):
        muscles.get(n).addInControls(osim.Vector(1, e), controls)
    model.setControls(state, controls)
    model.realizeAcceleration(state)
    for key, getter in (("normalized_fiber_length", "getNormalizedFiberLength"), ("pennation_angle", "getPennationAngle"),
                        ("normalized_fiber_velocity", "getNormalizedFiberVelocity"), ("tendon_force", "getTendonForce")):
        out[key].append([getattr(muscles.get(n), getter)(state) for n in names])
    out["activation_rate"].append([muscles.get(n).getStateVariableDerivativeValue(state, "activation") for n in names])
dgf = osim.DeGrooteFregly2016Muscle.safeDownCast(muscles.get(names[0]))
out["active_force_length"] = [dgf.calcActiveForceLengthMultiplier(x) for x in req["curve_lengths"]]
out["passive_force_length"] = [dgf.calcPassiveForceMultiplier(x) for x in req["curve_lengths"]]
out["force_velocity"] = [dgf.calcForceVelocityMultiplier(v) for v in req["curve_velocities"]]
out["splines"] = {}
for name, (x, y, at) in req.get("splines", {}).items():
    s = osim.SimmSpline()
    for a, b in zip(x, y):
        s.addPoint(a, b)
    out["splines"][name] = [s.calcValue(osim.Vector(1, t)) for t in at]
out["total_mass"] = model.getTotalMass(state)
out["coordinates"] = [coords.get(i).getName() for i in range(coords.getSize())]
out["muscles"] = [muscles.get(i).getName() for i in range(muscles.getSize())]
json.dump(out, open(sys.argv[2], "w"))
'''


def opensim_evaluate(osim_path, coordinates, joints, muscle_names, z, zdot, activation, excitation,
                     curve_lengths=(), curve_velocities=(), splines=None, python=None, timeout=600) -> dict:
    """Evaluate an exported model with OpenSim in a child process.

    ``z``, ``zdot``: (k, n_coordinates) values and speeds of ``coordinates`` (OpenSim names);
    ``activation``, ``excitation``: (k, n_muscles).  Returns arrays: ``lengths`` (k, n),
    ``moment_arms`` (k, n, n_joints) from ``computeMomentArm`` about ``joints``,
    ``normalized_fiber_length``, ``pennation_angle``, ``normalized_fiber_velocity``,
    ``tendon_force``, ``activation_rate`` (k, n); the DeGrooteFregly2016 curves at
    ``curve_lengths`` / ``curve_velocities``; SimmSpline values for ``splines``
    ({name: (x, y, at)}); ``total_mass``, ``coordinates``, ``muscles``.
    """

    request = {"osim": str(Path(osim_path).resolve()), "coordinates": list(coordinates), "joints": list(joints),
               "muscles": list(muscle_names), "z": np.asarray(z, float).tolist(),
               "zdot": np.asarray(zdot, float).tolist(), "activation": np.asarray(activation, float).tolist(),
               "excitation": np.asarray(excitation, float).tolist(),
               "curve_lengths": [float(x) for x in curve_lengths], "curve_velocities": [float(v) for v in curve_velocities],
               "splines": {k: [list(map(float, x)), list(map(float, y)), list(map(float, at))]
                           for k, (x, y, at) in (splines or {}).items()}}
    with tempfile.TemporaryDirectory() as tmp:
        req_path, out_path = Path(tmp) / "request.json", Path(tmp) / "result.json"
        req_path.write_text(json.dumps(request))
        proc = subprocess.run([python or sys.executable, "-c", _PEER, str(req_path), str(out_path)],
                              capture_output=True, text=True, timeout=timeout)
        if proc.returncode != 0 or not out_path.exists():
            raise RuntimeError(f"OpenSim evaluation failed (exit {proc.returncode}):\n{proc.stderr[-3000:]}")
        out = json.loads(out_path.read_text())
    return {k: (v if k in ("splines", "coordinates", "muscles", "total_mass") else np.asarray(v)) for k, v in out.items()}
