"""One posture shift of seed 002's protocol, simulated from objects in memory (no results folder).

The pipeline runs the protocol through :class:`~posturemap.simulation.protocol.ProtocolContext`, which
reads the maps and statics from a subject's results folder
(:func:`~posturemap.simulation.protocol.spec_from_artifacts`).  :func:`simulate_posture_shift` builds
the same run from a model, a CoM -> joint-angle map and a controller: the commanded CoM ramp
(:class:`~posturemap.simulation.protocol.ShiftCommand`), the shoulders' PD following the map's postures
(:class:`~posturemap.simulation.upper_limb.ShoulderPath`), the subject's stimulated muscles, and the
protocol's own defaults (:class:`~posturemap.simulation.protocol.ProtocolSpec`: timing, simulation
settings, derivative filter, shoulder-path knots), so a run here equals the pipeline's run of the same
inputs (``tests/simulation/test_posture_shift.py``).  :func:`baseline_stimulation` is seed 002's
baseline condition from a statics result.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .protocol import ProtocolSpec, ShiftCommand, ShiftTiming, target_offset
from .simulator import SimulationConfig, SimulationResult, Simulator
from .upper_limb import ShoulderPath, UpperLimbGains, UpperLimbPD
from ..control.base import BaselineStimulation, Controller
from ..infra.errors import PosturemapError
from ..model.standing import StandingModel
from ..muscles.activation_map import seed002_muscles
from ..posture.joint_map import ChainCloser
from ..posture.polymap import PolynomialMap
from ..posture.solver import neutral_posture

_PROTOCOL = ProtocolSpec()      # the protocol's defaults, declared once there


class NoBaselineError(PosturemapError, ValueError):
    """The statics at the neutral posture did not solve, so there is no baseline pattern."""


def baseline_stimulation(statics: dict) -> BaselineStimulation:
    """Seed 002's baseline condition: the neutral posture's static activations (0-1), held constant.

    ``statics``: what :func:`posturemap.muscles.activation_map.run_statics` returns (its ``muscles`` and
    ``neutral.activations``); activations are clipped to [0, 1] as the pipeline's baseline is."""
    names = statics["muscles"]
    neutral = statics["neutral"]
    if not neutral.get("solved"):
        raise NoBaselineError(f"the statics at the neutral posture did not solve ({neutral.get('status')}): no baseline")
    return BaselineStimulation(names, np.clip([neutral["activations"][n] for n in names], 0.0, 1.0))


def shift_command(model: StandingModel, joint_map: PolynomialMap, target: str = "forward", *,
                  amplitude: float = _PROTOCOL.amplitude, diagonal: str = _PROTOCOL.diagonal,
                  timing: ShiftTiming = _PROTOCOL.timing, neutral_z=None) -> ShiftCommand:
    """The commanded CoM (linear ramps of ``timing``) and shoulder path of a shift ``amplitude`` m toward
    ``target`` ("forward", "left", "right", "left_diagonal", "right_diagonal") from the neutral CoM."""
    z0 = neutral_posture(model).z if neutral_z is None else np.asarray(neutral_z, dtype=float)
    c0 = model.com(z0)[:2]
    offset = target_offset(target, amplitude, diagonal)
    path = ShoulderPath(model, joint_map, c0, c0 + offset, z0, _PROTOCOL.shoulder_knots, ChainCloser(model))
    return ShiftCommand(c0, offset, timing, path, target)


def simulate_posture_shift(model: StandingModel, joint_map: PolynomialMap, controller: Controller,
                           target: str = "forward", *, gains: UpperLimbGains | None = None,
                           amplitude: float = _PROTOCOL.amplitude, diagonal: str = _PROTOCOL.diagonal,
                           timing: ShiftTiming = _PROTOCOL.timing, config: SimulationConfig | None = None,
                           muscles=None) -> SimulationResult:
    """Simulate ``controller`` through one posture shift; the result's ``metrics`` hold the mean upper-limb
    effort (``mean_effort_N``, Eq. 15's measure over the effort window), tracking and whether it fell.

    ``gains``: the shoulders' PD gains (default seed 002's Table, :meth:`UpperLimbGains.paper`).
    ``config``: simulation settings (default the protocol's: 5-ms RK4, a fall ends the run flagged);
    its duration is set to ``timing``'s and its effort window is cut at that duration.
    ``muscles``: default the muscles the subject's channels drive (:func:`seed002_muscles`), the set the
    activation map is fitted for.
    """
    muscles = seed002_muscles(model) if muscles is None else muscles
    config = _PROTOCOL.config if config is None else config
    window = (config.effort_window[0], min(config.effort_window[1], timing.duration))
    config = dataclasses.replace(config, duration=timing.duration, effort_window=window)
    neutral = neutral_posture(model)
    pd = UpperLimbPD(gains or UpperLimbGains.paper(), _PROTOCOL.n_filter, config.upper_limb_period)
    sim = Simulator(model, muscles, neutral.z, config, pd)
    command = shift_command(model, joint_map, target, amplitude=amplitude, diagonal=diagonal, timing=timing,
                            neutral_z=neutral.z)
    return sim.run(controller, command, label=f"{controller.name}/{target}")


__all__ = ["NoBaselineError", "baseline_stimulation", "shift_command", "simulate_posture_shift"]
