"""What one simulation run needs and keeps, shared by the simulator's two engines
(:mod:`posturemap.simulation.simulator`'s Pinocchio loop and :mod:`posturemap.simulation.compiled_run`)."""

from __future__ import annotations

import dataclasses

import numpy as np


@dataclasses.dataclass
class RunPlan:
    """What both engines need for one run: the muscle order, step counts and the precomputed commands."""
    order: list                 # controller output index of each simulated muscle
    ctrl_every: int             # upper-limb periods per controller update
    rec_every: int              # upper-limb periods per recorded sample
    n_ul: int                   # upper-limb periods in the run
    n_rec: int                  # samples recorded at most
    T: float                    # upper-limb period, s
    command: object
    z0: np.ndarray
    com_cmd: np.ndarray         # (n_ul + 1, 2) commanded CoM at every update, m
    cps: np.ndarray             # (n_ul + 1, 2, 3) commanded shoulders, m
    pitch_cmd: np.ndarray       # (n_ul + 1,) commanded torso pitch, rad


def new_record(n_rec: int, nz: int, nq: int, nv: int, nm: int) -> dict:
    """Zeroed arrays of every recorded series (see :class:`SimulationResult`)."""
    rec = {"t": np.zeros(n_rec), "z": np.zeros((n_rec, nz)), "q": np.zeros((n_rec, nq)),
           "v": np.zeros((n_rec, nv)), "com": np.zeros((n_rec, 3)), "com_command": np.zeros((n_rec, 2)),
           "activations": np.zeros((n_rec, nm)), "excitations": np.zeros((n_rec, nm)),
           "muscle_forces": np.zeros((n_rec, nm)), "drift_position": np.zeros(n_rec),
           "drift_rotation": np.zeros(n_rec), "contact_wrenches": np.zeros((n_rec, 2, 6))}
    for key in ("shoulder_positions", "shoulder_commands", "shoulder_forces"):
        rec[key] = np.zeros((n_rec, 2, 3))
    for key in ("torso_pitch", "torso_pitch_command", "torso_moments"):
        rec[key] = np.zeros(n_rec)
    return rec


def failure_at(t: float, z, v, com, com0_z: float, fall_drop: float) -> str | None:
    """Why the run cannot go on at time t (non-finite state, the CoM dropped ``fall_drop`` m), or None."""
    if not (np.all(np.isfinite(z)) and np.all(np.isfinite(v))):
        return f"non-finite state at t = {t:.3f} s"
    if com0_z - com[2] > fall_drop:
        return f"the body fell: CoM {100 * (com0_z - com[2]):.0f} cm below its start at t = {t:.3f} s"
    return None


