"""OpenSim's own numbers for an ``.osim`` file, to hold :mod:`posturemap.muscles.osim_import` to them.

:func:`opensim_reference` runs OpenSim 4 in a child process (the opensim wheel's bundled libcasadi clashes
with the casadi wheel's: :mod:`posturemap.muscles.gait2392_check`), optionally scales the model first with
OpenSim's own ``Model.scale`` (non-uniform factors per body, written back with ``printToXML``), and returns
the bodies' inertial parameters, the muscles' parameters, and at each of the given postures the whole-body
CoM (``calcMassCenterPosition``), every muscle's path length (``getLength``) and its moment arms
(``computeMomentArm``) about the given coordinates.  :func:`agreement` compares the reader with it.
"""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from .osim_import import OsimModel, read_osim


def _peer(request_path: str, out_path: str) -> None:
    """The child process: OpenSim evaluates the request (see :func:`opensim_reference`)."""
    import opensim as osim

    req = json.loads(Path(request_path).read_text())
    model = osim.Model(req["osim"])
    state = model.initSystem()
    if req.get("scale"):
        scales = osim.ScaleSet()
        for body, factors in req["scale"].items():
            sc = osim.Scale()
            sc.setSegmentName(body)
            sc.setScaleFactors(osim.Vec3(*factors))
            sc.setApply(True)
            scales.cloneAndAppend(sc)
        model.scale(state, scales, True)          # preserve the mass distribution (OpenSim's Scale tool default)
        model.printToXML(req["scaled"])
        model = osim.Model(req["scaled"])
        state = model.initSystem()
    coords = model.getCoordinateSet()
    out = {"total_mass": model.getTotalMass(state), "bodies": {}, "muscles": {}, "com": [], "lengths": [],
           "moment_arms": []}
    for b in model.getBodySet():
        inertia = b.getInertia()
        out["bodies"][b.getName()] = {"mass": b.getMass(), "mass_center": [b.getMassCenter().get(i) for i in range(3)],
                                      "inertia": [inertia.getMoments().get(i) for i in range(3)]
                                      + [inertia.getProducts().get(i) for i in range(3)]}
    muscles = list(model.getMuscles())
    for mu in muscles:
        out["muscles"][mu.getName()] = [mu.getMaxIsometricForce(), mu.getOptimalFiberLength(),
                                        mu.getTendonSlackLength(), mu.getPennationAngleAtOptimalFiberLength()]
    for q in req["postures"]:
        for c in coords:
            c.setValue(state, float(q.get(c.getName(), c.getDefaultValue())), False)
        model.realizePosition(state)
        p = model.calcMassCenterPosition(state)
        out["com"].append([p.get(i) for i in range(3)])
        out["lengths"].append({mu.getName(): mu.getLength(state) for mu in muscles})
        out["moment_arms"].append({mu.getName(): {c: mu.computeMomentArm(state, coords.get(c))
                                                  for c in req["arm_coordinates"]} for mu in muscles})
    Path(out_path).write_text(json.dumps(out))


def opensim_reference(osim_path, postures, arm_coordinates, *, scale: dict | None = None, scaled_path=None,
                      python=None, timeout: float = 600) -> dict:
    """OpenSim's numbers for ``osim_path`` (see the module docstring); ``scale``: body -> (sx, sy, sz), the scaled
    model written to ``scaled_path``."""
    request = {"osim": str(osim_path), "postures": postures, "arm_coordinates": list(arm_coordinates),
               "scale": scale or {}, "scaled": str(scaled_path) if scaled_path else ""}
    root = str(Path(__file__).resolve().parents[2])
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([root] + [p for p in [os.environ.get("PYTHONPATH")] if p]))
    with tempfile.TemporaryDirectory() as tmp:
        req_path, out_path = Path(tmp) / "request.json", Path(tmp) / "result.json"
        req_path.write_text(json.dumps(request))
        code = "import sys; from posturemap.muscles.osim_reference import _peer; _peer(sys.argv[1], sys.argv[2])"
        proc = subprocess.run([python or sys.executable, "-c", code, str(req_path), str(out_path)], env=env,
                              capture_output=True, text=True, timeout=timeout)
        if proc.returncode != 0 or not out_path.exists():
            raise RuntimeError(f"OpenSim evaluation of {osim_path} failed (exit {proc.returncode}):\n"
                               f"{proc.stderr[-3000:]}")
        return json.loads(out_path.read_text())


def random_postures(model: OsimModel, n: int = 10, seed: int = 0, fraction: float = 0.6) -> list[dict]:
    """``n`` postures: the defaults, then every unlocked non-pelvis coordinate drawn uniformly within
    ``fraction`` of its range about the range's middle (the pelvis' six coordinates at 0: lengths, arms and
    the CoM relative to the pelvis do not depend on them)."""
    rng = np.random.default_rng(seed)
    out = [{name: 0.0 if name.startswith("pelvis") else c.default for name, c in model.coordinates.items()}]
    for _ in range(n - 1):
        q = {}
        for name, c in model.coordinates.items():
            mid, half = 0.5 * (c.range[0] + c.range[1]), 0.5 * fraction * (c.range[1] - c.range[0])
            q[name] = 0.0 if name.startswith("pelvis") or c.locked else float(rng.uniform(mid - half, mid + half))
        out.append(q)
    return out


@dataclasses.dataclass(frozen=True)
class Agreement:
    """The reader against OpenSim: the largest differences over the postures and muscles, SI units."""
    postures: int
    muscles: int
    com_m: float
    length_m: float
    moment_arm_m: float
    worst_length: str                  # muscle
    worst_moment_arm: str              # muscle / coordinate
    mass_kg: float
    mass_center_m: float               # of any body, in its frame
    inertia_kg_m2: float
    muscle_parameters: float           # relative, of any of the four parameters


def agreement(model: OsimModel, ref: dict, postures, arm_coordinates) -> Agreement:
    """Compare ``model`` (read from the file OpenSim evaluated) with :func:`opensim_reference`'s ``ref``."""
    com = max(float(np.linalg.norm(model.center_of_mass(q) - c)) for q, c in zip(postures, ref["com"]))
    dl, da = (0.0, ""), (0.0, "")
    for q, lengths, arms in zip(postures, ref["lengths"], ref["moment_arms"]):
        X = model.body_placements(q)
        for name, ln in lengths.items():
            dl = max(dl, (abs(model.muscle_length(name, q, X) - ln), name))
        ours = model.moment_arms(q, arm_coordinates)
        for name, by in arms.items():
            for c, a in by.items():
                da = max(da, (abs(ours[name][c] - a), f"{name} / {c}"))
    bodies = ref["bodies"]
    params = max(float(np.max(np.abs(np.array([m.max_isometric_force, m.optimal_fiber_length, m.tendon_slack_length,
                                               m.pennation_angle_at_optimal]) - v) / np.maximum(np.abs(v), 1e-12)))
                 for name, v in ref["muscles"].items() for m in [model.muscles[name]])
    return Agreement(
        postures=len(postures), muscles=len(ref["muscles"]), com_m=com, length_m=dl[0], moment_arm_m=da[0],
        worst_length=dl[1], worst_moment_arm=da[1],
        mass_kg=max(abs(model.bodies[n].mass - b["mass"]) for n, b in bodies.items()),
        mass_center_m=max(float(np.abs(model.bodies[n].mass_center - b["mass_center"]).max()) for n, b in bodies.items()),
        inertia_kg_m2=max(float(np.abs(model.bodies[n].inertia - b["inertia"]).max()) for n, b in bodies.items()),
        muscle_parameters=params)


def check_file(osim_path, *, scale: dict | None = None, scaled_path=None, n_postures: int = 10, seed: int = 0,
               arm_coordinates=("hip_flexion_r", "hip_adduction_r", "knee_angle_r", "ankle_angle_r",
                                "subtalar_angle_r", "lumbar_extension", "lumbar_bending")) -> Agreement:
    """Read ``osim_path`` (or its copy scaled by OpenSim, ``scale`` into ``scaled_path``) and compare it with
    OpenSim at ``n_postures`` postures."""
    source = read_osim(osim_path)
    postures = random_postures(source, n_postures, seed)
    ref = opensim_reference(osim_path, postures, arm_coordinates, scale=scale, scaled_path=scaled_path)
    model = read_osim(scaled_path) if scale else source
    return agreement(model, ref, postures, arm_coordinates)


__all__ = ["Agreement", "agreement", "check_file", "opensim_reference", "random_postures"]
