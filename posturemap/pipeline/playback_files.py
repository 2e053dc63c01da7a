"""The files a run is played from, read into :class:`~posturemap.model.playback.RunFrames`.

* a simulation result (``.npz``, :class:`~posturemap.simulation.simulator.SimulationResult`): seed 002's
  posture shifts (``<subject>/simulations/<condition>_<target>.npz``) and seed 000's feedback runs of the same
  shifts (``<subject>/simulations/ann_feedback*_<target>.npz``, the same format);
* a trajectory-optimisation solution (``.json``, :class:`~posturemap.trajopt.solution.PostureShiftSolution`,
  ``<subject>/trajopt/...``): sampled at its mesh nodes, the shoulders placed by the model at each node.

Each file says which model it was made on (its model hash); a file of another model is refused, naming both.
"""

from __future__ import annotations

import dataclasses
import enum
import json
from pathlib import Path

import numpy as np

from ..infra.artifacts import require_model
from ..infra.errors import PosturemapError
from ..model.playback import RunFrames
from ..model.standing import StandingModel
from ..posture.polymap import PolynomialMap
from ..simulation.protocol import CONDITION_LABELS
from ..simulation.simulator import SimulationResult
from ..simulation.upper_limb import shoulder_positions
from ..trajopt.solution import PostureShiftSolution


class RunKind(enum.StrEnum):
    SIMULATION = "simulation"          # a SimulationResult .npz
    TRAJOPT = "trajopt"                # a PostureShiftSolution .json


class RunFileError(PosturemapError, ValueError):
    """A file that is not a run posturemap can play."""


@dataclasses.dataclass(frozen=True)
class PlayedRun:
    """A run read from ``source``: its frames and what the plots need beside them."""
    source: Path
    kind: RunKind
    frames: RunFrames
    joint_names: tuple                 # the names of z[6:], rad
    model_hash: str


def run_kind(path) -> RunKind:
    """The kind of run file ``path`` holds, by its suffix (``.npz``: simulation, ``.json``: trajopt)."""
    suffix = Path(path).suffix.lower()
    if suffix == ".npz":
        return RunKind.SIMULATION
    if suffix == ".json":
        return RunKind.TRAJOPT
    raise RunFileError(f"{path}: not a run file (a simulation result .npz or a trajectory-optimisation "
                       "solution .json)")


def _title(path: Path, label: str, controller: str) -> str:
    cond, _, target = label.partition("/")
    cond = CONDITION_LABELS.get(cond, cond.replace("_", " "))
    if target:
        return f"{cond}, {target.replace('_', ' ')} shift"
    return controller or path.stem


def load_run(path, model: StandingModel) -> PlayedRun:
    """Read the run in ``path`` (see the module docstring) as frames of ``model``; refused when made on another model."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such run file")
    kind = run_kind(path)
    if kind is RunKind.SIMULATION:
        res = SimulationResult.load(path)
        require_model(path, res.meta.get("model_hash"), model.model_hash, "simulation result")
        ok = np.all(np.isfinite(res.z), axis=1)          # a run that failed stops with non-finite samples
        n = int(np.argmin(ok)) if not ok.all() else len(ok)
        n = max(n, 1)
        frames = RunFrames(
            title=_title(path, res.meta.get("label", ""), res.meta.get("controller", "")), t=res.t[:n], z=res.z[:n],
            com=res.com[:n], com_command=res.com_command[:n], shoulder_positions=res.shoulder_positions[:n],
            shoulder_forces=res.shoulder_forces[:n], activations=res.activations[:n],
            muscle_names=tuple(res.meta.get("muscle_names", ())), effort=res.effort[:n])
        joints = tuple(res.meta.get("joint_names", model.joint_names))
        return PlayedRun(path, kind, frames, joints, model.model_hash)
    try:
        sol = PostureShiftSolution.load(path)
    except (KeyError, json.JSONDecodeError) as exc:
        raise RunFileError(f"{path}: not a trajectory-optimisation solution ({exc})") from exc
    require_model(path, sol.problem.get("model_hash"), model.model_hash, "trajectory-optimisation solution")
    frames = RunFrames(
        title=f"least-effort solution, {sol.problem.get('label', path.stem)}", t=sol.t, z=sol.z, com=sol.com,
        com_command=sol.com_reference, shoulder_positions=np.array([shoulder_positions(model, z) for z in sol.z]),
        shoulder_forces=sol.shoulder_forces, activations=sol.activations, muscle_names=tuple(sol.muscle_names),
        effort=sol.effort)
    return PlayedRun(path, kind, frames, tuple(model.joint_names), model.model_hash)


def commanded_joint_angles(joint_map: PolynomialMap, com_command) -> np.ndarray:
    """The joint-angle map's angles (rad) at each commanded CoM (n, 2) m, the CoM clipped to the map's domain
    (as the shoulder path of :class:`~posturemap.simulation.upper_limb.ShoulderPath` does not leave it)."""
    d = joint_map.domain
    c = np.clip(np.asarray(com_command, dtype=float), [d["x_min"], d["y_min"]], [d["x_max"], d["y_max"]])
    return np.atleast_2d(joint_map.evaluate(c[:, 0], c[:, 1]))


__all__ = ["PlayedRun", "RunFileError", "RunKind", "commanded_joint_angles", "load_run", "run_kind"]
