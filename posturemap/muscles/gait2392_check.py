"""Our 20 musculotendon units against OpenSim's own gait2392, scaled to our subject.

:mod:`posturemap.muscles.table` maps gait2392's paths onto our segments by hand; this module
checks the result against the original: OpenSim 4 loads gait2392 (``Thelen2003Muscle``, the
OpenSim distribution's ``Gait2392_Simbody`` model), scales it to our segment lengths with
``Model.scale``, sets the same joint angles and compares, muscle by muscle, the musculotendon
(MTU) length, the normalised fibre length and the moment arm about every joint it crosses.

Scaling.  One uniform factor per gait2392 body, ``our segment length / gait2392's``, both taken
from joint placements (ours from the Pinocchio model, gait2392's from the loaded model in its
default pose): pelvis = hip half-width (hip centre to the pelvis midline), femur = hip to knee
(tibia origin at knee angle 0), tibia = knee to ankle, talus/calcn/toes = ankle to the
metatarsophalangeal joint (ours: ankle to the ball, 80 % of the foot length from the heel on the
sole, as :mod:`posturemap.model.anthropometry` places it), torso = stature (gait2392 has no
shoulder: 1.80 m, its generic subject).  ``Model.scale`` also scales the knee's translation
splines, the patellar ``MovingPathPoint`` functions and, from the MTU length ratio in the default
pose, the optimal fibre and tendon slack lengths (what our table does too).

Joint angles.  Our joint -> gait2392 coordinate, ``q_gait2392 = sign * q_ours`` (same order of
rotations in every multi-axis joint; both sides alike because both models use anatomical signs):

=====================  ===================  ====  ==============================================
ours                   gait2392             sign  note
=====================  ===================  ====  ==============================================
hip_flexion_*          hip_flexion_*        +1    both about the mediolateral axis first
hip_adduction_*        hip_adduction_*      +1    gait2392 axis x (right), -x (left)
hip_rotation_*         hip_rotation_*       +1    internal rotation positive in both
knee_flexion_*         knee_angle_*         -1    knee_angle < 0 is flexion; the tibia translates
                                                  along splines of it (moving centre); no patella
                                                  body, no ``knee_angle_beta`` coordinate
ankle_dorsiflexion_*   ankle_angle_*        +1    both gait2392's oblique axis, through the ankle
subtalar_inversion_*   subtalar_angle_*     +1    gait2392 axis oblique, through the calcaneus
                                                  origin; ours anterior, through the ankle centre
trunk_flexion          lumbar_extension     -1
trunk_bending          lumbar_bending       -1    ours positive to the left, gait2392 to the right
(none)                 lumbar_rotation, mtp_angle_*, pelvis_*: held at 0
=====================  ===================  ====  ==============================================

gait2392's pelvis is free: its six ground-pelvis coordinates are set to 0 (lengths and moment
arms depend on joint angles only).  Moment arms are OpenSim's ``computeMomentArm`` (-dl/dq of
the gait2392 coordinate) against our ``-dl/dq`` converted with the sign above.

Normalised fibre length.  Ours has a rigid tendon; so does the compared gait2392 value: fibre
length ``sqrt((l_mt - l_ts)^2 + (l_opt sin alpha_opt)^2)`` from OpenSim's path length and its
scaled parameters, over its scaled ``l_opt``.  OpenSim's equilibrium value (Thelen2003Muscle,
compliant tendon, ``equilibrateMuscles`` at its default activation 0.05) is reported alongside.

Targets (issue 14, item 3): lengths within 10 %, moment arms within 15 % or 3 mm.

OpenSim runs in a child process (the opensim 4.6 wheel bundles a libcasadi with the casadi
wheel's soname, so the two cannot share one).  The child imports this module, so its top-level
imports stay free of casadi and Pinocchio (imported inside the functions that need them).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

GAIT2392_OSIM_ENV = "POSTUREMAP_GAIT2392_OSIM"
DEFAULT_GAIT2392_OSIM = Path("/work/shared/reference/gait2392_thelen2003muscle.osim")

LENGTH_TOLERANCE = 0.10             # relative; issue 14 item 3
MOMENT_ARM_TOLERANCE = 0.15         # relative; issue 14 item 3
MOMENT_ARM_ABS_TOLERANCE = 0.003    # m; issue 14 item 3

G_HEIGHT = 1.80          # m, gait2392's generic subject (OpenSim gait2392 documentation)
BALL_FRACTION = 0.8      # ball of the foot at 80 % of the foot length from the heel (model.anthropometry)

# our joint (side stripped) -> (gait2392 coordinate (side stripped), sign); see the module docstring
COORDINATE_MAP = {
    "hip_flexion": ("hip_flexion", 1.0), "hip_adduction": ("hip_adduction", 1.0),
    "hip_rotation": ("hip_rotation", 1.0), "knee_flexion": ("knee_angle", -1.0),
    "ankle_dorsiflexion": ("ankle_angle", 1.0), "subtalar_inversion": ("subtalar_angle", 1.0),
    "trunk_flexion": ("lumbar_extension", -1.0), "trunk_bending": ("lumbar_bending", -1.0),
}
UNMODELLED_COORDINATES = ("lumbar_rotation", "mtp_angle_r", "mtp_angle_l")   # gait2392 has them, we do not
# our segment -> gait2392 bodies that take its scale factor
SCALED_BODIES = {"pelvis": ("pelvis",), "femur": ("femur_r", "femur_l"), "tibia": ("tibia_r", "tibia_l"),
                 "foot": ("talus_r", "calcn_r", "toes_r", "talus_l", "calcn_l", "toes_l"), "torso": ("torso",)}


def gait2392_coordinate(joint: str) -> tuple[str, float]:
    """(gait2392 coordinate, sign) of one of our joints: ``q_gait2392 = sign * q_ours``."""
    for ours, (theirs, sign) in COORDINATE_MAP.items():
        if joint == ours:
            return theirs, sign
        if joint.startswith(ours + "_"):
            return f"{theirs}_{joint[len(ours) + 1:]}", sign
    raise KeyError(f"no gait2392 coordinate for joint {joint!r}")


def osim_path(path=None) -> Path:
    """The gait2392 file: ``path``, else $POSTUREMAP_GAIT2392_OSIM, else the shared reference copy."""
    return Path(path or os.environ.get(GAIT2392_OSIM_ENV) or DEFAULT_GAIT2392_OSIM)


def our_segment_lengths(model) -> dict:
    """Segment lengths of our model from its joint placements (m), keyed as SCALED_BODIES."""
    pm = model.model

    def placement(joint):
        return np.asarray(pm.jointPlacements[pm.getJointId(joint)].translation, dtype=float)

    def frame(name):
        return np.asarray(pm.frames[pm.getFrameId(name)].placement.translation, dtype=float)

    heel, toe = frame("heel_r"), frame("toe_r")          # in the foot frame (origin at the ankle)
    return {"pelvis": abs(float(placement("hip_flexion_r")[1])),
            "femur": float(np.linalg.norm(placement("knee_flexion_r"))),
            "tibia": float(np.linalg.norm(placement("ankle_dorsiflexion_r"))),
            "foot": float(np.linalg.norm(heel + BALL_FRACTION * (toe - heel))),
            "torso": float(model.subject.height)}


def crossed_joints(model, paths: dict) -> dict:
    """muscle -> our joints between its first and last path frames (tree order)."""
    pm = model.model

    def chain(frame):
        j, out = pm.frames[pm.getFrameId(frame)].parentJoint, []
        while j > 1:                       # joint 1 is the free flyer
            out.append(j)
            j = pm.parents[j]
        return out

    out = {}
    for name, pts in paths.items():
        a, b = chain(pts[0][0]), chain(pts[-1][0])
        crossed = sorted(set(a) ^ set(b))
        out[name] = tuple(pm.names[j] for j in crossed)
    return out


# --- our side (casadi, Pinocchio) -----------------------------------------------------------
def our_side(model, zs) -> dict:
    """Our lengths, rigid-tendon normalised fibre lengths and moment arms at postures ``zs`` (k, nz)."""
    from .hill import MUSCLE_NAMES, MuscleSet

    ms = MuscleSet(model, names=MUSCLE_NAMES)
    joints = crossed_joints(model, ms.paths)
    lmt, nfl, arms = [], [], {n: [] for n in ms.names}
    for z in np.atleast_2d(zs):
        state = ms.fiber_state(z)
        lmt.append(state["musculotendon_length"])
        nfl.append(state["normalized_fiber_length"])
        r = ms.moment_arms(z)
        for i, n in enumerate(ms.names):
            arms[n].append([gait2392_coordinate(j)[1] * r[i, ms.joint_names.index(j)] for j in joints[n]])
    return {"names": ms.names, "gait2392_names": ms.gait2392_names, "joints": joints,
            "coordinates": {n: tuple(gait2392_coordinate(j)[0] for j in joints[n]) for n in ms.names},
            "lmt": np.array(lmt), "nfl": np.array(nfl), "moment_arms": {n: np.array(v) for n, v in arms.items()},
            "optimal_fiber_length": ms.optimal_fiber_length, "tendon_slack_length": ms.tendon_slack_length}


def gait2392_postures(model, zs) -> list[dict]:
    """gait2392 coordinate values (all 23; unmapped ones 0) of our postures ``zs``."""
    out = []
    for z in np.atleast_2d(zs):
        q = dict.fromkeys(tuple(f"pelvis_{c}" for c in ("tilt", "list", "rotation", "tx", "ty", "tz"))
                          + UNMODELLED_COORDINATES, 0.0)
        for j, value in zip(model.joint_names, np.asarray(z)[model.kin.joint_slice]):
            coord, sign = gait2392_coordinate(j)
            q[coord] = sign * float(value)
        out.append(q)
    return out


# --- gait2392 side (OpenSim, child process) --------------------------------------------------
def import_opensim():
    """``opensim``, with its log file off: by default OpenSim writes ``opensim.log`` into the folder of each model
    it loads (a read-only shared reference folder, the user's data); its messages still reach stderr."""
    import opensim as osim
    osim.Logger.removeFileSink()
    return osim


def _opensim_peer(request_path: str, result_path: str) -> None:
    """Runs in the child process: load, scale and evaluate gait2392 (see gait2392_side)."""
    osim = import_opensim()

    req = json.loads(Path(request_path).read_text())
    model = osim.Model(req["osim"])
    state = model.initSystem()
    bodies = model.getBodySet()

    def station(body, in_body):
        v = bodies.get(body).findStationLocationInAnotherFrame(state, osim.Vec3(0, 0, 0), bodies.get(in_body))
        return np.array([v.get(0), v.get(1), v.get(2)])

    model.realizePosition(state)
    theirs = {"pelvis": abs(station("femur_r", "pelvis")[2]),
              "femur": float(np.linalg.norm(station("tibia_r", "femur_r"))),
              "tibia": float(np.linalg.norm(station("talus_r", "tibia_r"))),
              "foot": float(np.linalg.norm(station("toes_r", "talus_r"))), "torso": req["gait2392_height"]}
    factors = {seg: req["our_lengths"][seg] / theirs[seg] for seg in SCALED_BODIES}
    scale_set = osim.ScaleSet()
    for seg, names in SCALED_BODIES.items():
        for body in names:
            sc = osim.Scale()
            sc.setSegmentName(body)
            sc.setScaleFactors(osim.Vec3(factors[seg], factors[seg], factors[seg]))
            sc.setApply(True)
            scale_set.cloneAndAppend(sc)
    model.scale(state, scale_set, True)
    state = model.initSystem()
    coords, muscles = model.getCoordinateSet(), model.getMuscles()
    mus = [muscles.get(n) for n in req["muscles"]]
    out = {"gait2392_lengths": theirs, "scale_factors": factors, "lmt": [], "nfl_equilibrium": [], "activation": [],
           "active_force_length_equilibrium": [], "moment_arms": {n: [] for n in req["muscles"]},
           "unmodelled_moment_arms": {n: [] for n in req["muscles"]},
           "optimal_fiber_length": [m.getOptimalFiberLength() for m in mus],
           "tendon_slack_length": [m.getTendonSlackLength() for m in mus],
           "pennation_at_optimal": [m.getPennationAngleAtOptimalFiberLength() for m in mus],
           "kshape_active": [osim.Thelen2003Muscle.safeDownCast(m).get_KshapeActive() for m in mus]}
    for posture in req["postures"]:
        for name, value in posture.items():
            coords.get(name).setValue(state, value, False)
        model.realizePosition(state)
        out["lmt"].append([m.getLength(state) for m in mus])
        for m, name in zip(mus, req["muscles"]):
            out["moment_arms"][name].append([m.computeMomentArm(state, coords.get(c)) for c in req["coordinates"][name]])
            out["unmodelled_moment_arms"][name].append([m.computeMomentArm(state, coords.get(c))
                                                        for c in UNMODELLED_COORDINATES])
        model.equilibrateMuscles(state)
        model.realizeDynamics(state)
        out["nfl_equilibrium"].append([m.getNormalizedFiberLength(state) for m in mus])
        out["activation"].append([m.getActivation(state) for m in mus])
        out["active_force_length_equilibrium"].append([m.getActiveForceLengthMultiplier(state) for m in mus])
    Path(result_path).write_text(json.dumps(out))


def gait2392_side(our_lengths: dict, muscles, coordinates: dict, postures: list[dict], path=None,
                  python=None, timeout=600) -> dict:
    """Scaled gait2392 in OpenSim: lengths, fibre lengths, moment arms about ``coordinates[muscle]``."""
    request = {"osim": str(osim_path(path).resolve()), "our_lengths": our_lengths, "gait2392_height": G_HEIGHT,
               "muscles": list(muscles), "coordinates": {m: list(c) for m, c in coordinates.items()},
               "postures": postures}
    if not Path(request["osim"]).exists():
        raise FileNotFoundError(f"gait2392 model not found: {request['osim']} (set ${GAIT2392_OSIM_ENV})")
    root = str(Path(__file__).resolve().parents[2])
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([root] + [p for p in [os.environ.get("PYTHONPATH")] if p]))
    with tempfile.TemporaryDirectory() as tmp:
        req_path, out_path = Path(tmp) / "request.json", Path(tmp) / "result.json"
        req_path.write_text(json.dumps(request))
        code = ("import sys; from posturemap.muscles.gait2392_check import _opensim_peer; "
                "_opensim_peer(sys.argv[1], sys.argv[2])")
        proc = subprocess.run([python or sys.executable, "-c", code, str(req_path), str(out_path)], env=env,
                              capture_output=True, text=True, timeout=timeout)
        if proc.returncode != 0 or not out_path.exists():
            raise RuntimeError(f"OpenSim evaluation of gait2392 failed (exit {proc.returncode}):\n{proc.stderr[-3000:]}")
        out = json.loads(out_path.read_text())
    dicts = ("gait2392_lengths", "scale_factors", "moment_arms", "unmodelled_moment_arms")
    arrays = {k: np.asarray(v) for k, v in out.items() if k not in dicts}
    for key in ("moment_arms", "unmodelled_moment_arms"):
        arrays[key] = {n: np.asarray(v) for n, v in out[key].items()}
    return {**arrays, "gait2392_lengths": out["gait2392_lengths"], "scale_factors": out["scale_factors"]}


def opensim_available(python=None) -> tuple[bool, str]:
    """(whether ``import opensim`` works in a fresh interpreter, the last line of its error: one line, never a
    traceback, since it goes into the results)."""
    proc = subprocess.run([python or sys.executable, "-c", "import opensim"], capture_output=True, text=True)
    lines = [ln.strip() for ln in proc.stderr.splitlines() if ln.strip()]
    return proc.returncode == 0, (lines[-1][-300:] if lines else f"exit status {proc.returncode}")


# --- comparison -------------------------------------------------------------------------------
def rigid_tendon_nfl(lmt, l_opt, l_ts, alpha_opt) -> np.ndarray:
    """Normalised fibre length with a rigid tendon and constant-thickness pennation."""
    along = np.asarray(lmt) - l_ts
    return np.sqrt(along**2 + (l_opt * np.sin(alpha_opt))**2) / l_opt


def compare(model, postures: dict, path=None, python=None) -> dict:
    """Both models at ``postures`` ({label: z}); returns our side, gait2392's side and the labels."""
    labels = tuple(postures)
    zs = np.array([postures[k] for k in labels], dtype=float)
    ours = our_side(model, zs)
    coords = {g: ours["coordinates"][n] for n, g in zip(ours["names"], ours["gait2392_names"])}
    theirs = gait2392_side(our_segment_lengths(model), ours["gait2392_names"], coords, gait2392_postures(model, zs),
                           path, python)
    theirs["nfl_rigid"] = rigid_tendon_nfl(theirs["lmt"], theirs["optimal_fiber_length"],
                                           theirs["tendon_slack_length"], theirs["pennation_at_optimal"])
    return {"labels": labels, "ours": ours, "gait2392": theirs}


def _worst(err, ok, ours, theirs, labels):
    i = int(np.argmax(np.where(ok, 0.0, 1.0) * 1e6 + err))
    return {"worst_posture": labels[i], "ours": float(ours[i]), "gait2392": float(theirs[i])}


def check_rows(cmp: dict) -> list[dict]:
    """One row per (muscle, quantity): errors over all postures and pass/fail against the targets.

    Quantities: ``mtu_length``, ``normalized_fiber_length`` (rigid tendon in both) and
    ``moment_arm:<gait2392 coordinate>``.  Lengths: ``max_rel_error`` = max |ours - gait2392| /
    gait2392, pass below 10 %.  Moment arms: ``max_abs_error`` (m) and ``max_rel_error`` (over
    postures where |gait2392| >= 3 mm), pass where every posture is within 15 % or 3 mm.
    """
    ours, theirs, labels = cmp["ours"], cmp["gait2392"], cmp["labels"]
    rows = []
    for i, (name, gname) in enumerate(zip(ours["names"], ours["gait2392_names"])):
        for qty, a, b in (("mtu_length", ours["lmt"][:, i], theirs["lmt"][:, i]),
                          ("normalized_fiber_length", ours["nfl"][:, i], theirs["nfl_rigid"][:, i])):
            rel = np.abs(a - b) / np.abs(b)
            ok = rel <= LENGTH_TOLERANCE
            rows.append({"muscle": name, "gait2392_muscle": gname, "quantity": qty,
                         "max_abs_error": float(np.max(np.abs(a - b))), "max_rel_error": float(np.max(rel)),
                         "pass": bool(np.all(ok)), **_worst(rel, ok, a, b, labels)})
        for k, coord in enumerate(ours["coordinates"][name]):
            a, b = ours["moment_arms"][name][:, k], theirs["moment_arms"][gname][:, k]
            err = np.abs(a - b)
            ok = (err <= MOMENT_ARM_ABS_TOLERANCE) | (err <= MOMENT_ARM_TOLERANCE * np.abs(b))
            big = np.abs(b) >= MOMENT_ARM_ABS_TOLERANCE
            rel = float(np.max(err[big] / np.abs(b[big]))) if np.any(big) else float("nan")
            rows.append({"muscle": name, "gait2392_muscle": gname, "quantity": f"moment_arm:{coord}",
                         "max_abs_error": float(np.max(err)), "max_rel_error": rel, "pass": bool(np.all(ok)),
                         **_worst(err, ok, a, b, labels)})
    return rows


def unmodelled_rows(cmp: dict, threshold: float = 1e-4) -> list[dict]:
    """gait2392 moment arms about coordinates our model lacks (UNMODELLED_COORDINATES), where > threshold (m)."""
    rows = []
    for name, gname in zip(cmp["ours"]["names"], cmp["ours"]["gait2392_names"]):
        arms = cmp["gait2392"]["unmodelled_moment_arms"][gname]
        for k, coord in enumerate(UNMODELLED_COORDINATES):
            worst = float(np.max(np.abs(arms[:, k])))
            if worst > threshold:
                rows.append({"muscle": name, "gait2392_muscle": gname, "coordinate": coord, "max_abs_moment_arm": worst})
    return rows


def failing_quantities(rows: list[dict]) -> dict:
    """muscle -> the quantities (check_rows) it fails, empty when it passes."""
    out = {r["muscle"]: () for r in rows}
    for r in (r for r in rows if not r["pass"]):
        out[r["muscle"]] += (r["quantity"],)
    return out


# --- postures ---------------------------------------------------------------------------------
def z_from_joint_angles(model, joint_angles: dict) -> np.ndarray:
    """NLP coordinates with the base at the origin (lengths do not depend on it)."""
    z = np.zeros(model.kin.nz)
    for i, name in enumerate(model.joint_names):
        z[model.kin.joint_slice.start + i] = joint_angles[name]
    return z


def spread_grid_points(grid: dict, n: int) -> list[dict]:
    """``n`` feasible grid points spread over AP and ML (farthest-point order from the neutral CoM)."""
    pts = [p for p in grid["points"] if p["feasible"]]
    if len(pts) < n:
        raise ValueError(f"the grid has {len(pts)} feasible points, fewer than the {n} asked for")
    xy = np.array([p["com_target"][:2] for p in pts], dtype=float)
    span = np.ptp(xy, axis=0)
    span[span == 0] = 1.0
    xy = xy / span
    d = np.linalg.norm(xy - np.asarray(grid["neutral"]["com"][:2]) / span, axis=1)
    chosen = []
    for _ in range(n):
        k = int(np.argmax(d))
        chosen.append(k)
        d = np.minimum(d, np.linalg.norm(xy - xy[k], axis=1))
    return [pts[k] for k in chosen]


# --- force-length curves ----------------------------------------------------------------------
def thelen_active_force_length(lm_norm, shape: float = 0.45) -> np.ndarray:
    """Thelen 2003 active force-length ``exp(-(l - 1)^2 / gamma)`` (Thelen DG, J Biomech Eng
    2003;125:70-77, Eq. 2; gamma 0.45 there, OpenSim's Thelen2003Muscle ``KshapeActive``)."""
    x = np.asarray(lm_norm, dtype=float)
    return np.exp(-(x - 1.0) ** 2 / shape)


def force_length_rows(cmp: dict, posture: str | None = None, width_scale: float = 1.5) -> list[dict]:
    """Active force-length multipliers at one posture's (default: the first) normalised fibre lengths.

    ``degroote``: hill.py's curve; ``degroote_wide``: the same widened as OpenSim's
    DeGrooteFregly2016Muscle ``active_force_width_scale`` does (``l -> 1 + (l - 1) / width_scale``);
    ``thelen045`` / ``thelen_gait2392``: Thelen 2003 with gamma 0.45 / gait2392's KshapeActive, all
    at our (rigid-tendon) lengths; ``opensim_equilibrium``: OpenSim's Thelen2003Muscle multiplier
    at its equilibrium fibre length.
    """
    from .hill import active_force_length

    ours, theirs = cmp["ours"], cmp["gait2392"]
    i = cmp["labels"].index(posture) if posture else 0
    rows = []
    for k, (name, gname) in enumerate(zip(ours["names"], ours["gait2392_names"])):
        x = float(ours["nfl"][i, k])
        rows.append({"muscle": name, "gait2392_muscle": gname, "nfl_ours": x,
                     "nfl_gait2392_rigid": float(theirs["nfl_rigid"][i, k]),
                     "nfl_gait2392_equilibrium": float(theirs["nfl_equilibrium"][i, k]),
                     "degroote": float(active_force_length(x)),
                     "degroote_wide": float(active_force_length(1.0 + (x - 1.0) / width_scale)),
                     "thelen045": float(thelen_active_force_length(x, 0.45)),
                     "thelen_gait2392": float(thelen_active_force_length(x, theirs["kshape_active"][k])),
                     "opensim_equilibrium": float(theirs["active_force_length_equilibrium"][i, k]),
                     "kshape_active_gait2392": float(theirs["kshape_active"][k])})
    return rows
