"""posturemap: design and test stimulation controllers for standing with functional neuromuscular stimulation.

A subject's standing model, the postures that put its centre of mass (CoM) where a controller wants it, the
muscle activations that hold them, controllers built from them, and closed-chain forward simulations that
measure how much the arms still have to do.  It reproduces Audu et al. 2014 (seed 002: CoM -> posture and
CoM -> activation maps, the posture follower) and Nataraj et al. 2012 (seed 000: CoM-acceleration feedback).

The names below do the job in memory, without the pipeline's results folder (``posturemap reproduce`` and
the other commands write that).  Units are SI; the ground frame has x anterior, y left, z up, its origin on
the floor between the heels.

Model and postures
    :func:`human_model` (a shipped subject name or a subject TOML file), :func:`neutral_posture`,
    :class:`PostureSolver` (the posture closest to neutral with the CoM at a target, both feet flat),
    :func:`solve_grid` over a :class:`GridSpec` of CoM targets (solved as :class:`GridSettings` say),
    :func:`fit_joint_angle_map` (Eq. 3).
Muscles and statics
    :func:`stimulated_muscles` (the muscles the subject's channels drive) and :func:`channel_coupling`
    (each channel's muscle shares), :class:`StaticProblem` (force sharing at one posture, Eq. 4-5),
    :func:`run_statics` over a grid, :func:`fit_activation_map` (Eq. 6).
Controllers
    :class:`NoStimulation` (upper limbs alone), :func:`baseline_stimulation` (the neutral statics, held),
    :class:`PostureFollower` (the activation map at the measured CoM), :class:`AccelerationFeedback`
    (seed 000's ANN feedback); any subclass of :class:`Controller`.
Simulation
    :func:`simulate_posture_shift` (one 30-s shift of seed 002's protocol, model + joint-angle map +
    controller), :class:`UpperLimbGains` (the shoulders' PD).
Export
    :class:`PostureFollowerExport` (a follower with the subject's channel table, :func:`table_for_subject`),
    :func:`save_export` (checksummed JSON), :func:`write_c` (dependency-free C99 with the safety layer).

Quick start (the README's; ``tests/test_quickstart.py`` runs it and checks this copy)::

    import posturemap as pm

    model = pm.human_model("audu2014")                                 # seed 002's subject
    grid = pm.solve_grid("audu2014", pm.GridSpec(ap_max=0.12, ml_min=-0.06, ml_max=0.06, step=0.03))
    joint_map = pm.fit_joint_angle_map(grid)                           # CoM -> 14 joint angles (Eq. 3)
    statics = pm.run_statics(grid, model, pm.stimulated_muscles(model), channels=pm.channel_coupling(model))
    follower = pm.PostureFollower(pm.fit_activation_map(statics))      # CoM -> activations (Eq. 4-6)
    for controller in (pm.NoStimulation(follower.muscle_names), pm.baseline_stimulation(statics), follower):
        run = pm.simulate_posture_shift(model, joint_map, controller, "forward")   # 30 s, 10 cm forward
        print(f"{controller.name:17s} mean upper-limb effort {run.metrics['mean_effort_N']:5.1f} N")

``__version__`` is the package's version (``pyproject.toml`` reads it from here).  Importing the
package is cheap: each name is imported from its subpackage when first used.  The
subpackages are layers (``tests/test_layers.py``): infra, config, model, posture, muscles, stimulation,
control, simulation, feedback, trajopt, export, pipeline, studies, cli, each importing only those before it.
"""

from __future__ import annotations

import importlib
import os as _os


def _pin_blas_kernels() -> None:
    # OpenBLAS picks its kernels by CPU (DYNAMIC_ARCH) and they round matrix products differently in the last
    # bit (the same map maximum: 1.691520912674239 m/s^2 with Haswell's kernels, ...2425 with SkylakeX's), which
    # the stages downstream carry into their results. Every x86-64 CPU with AVX2 and FMA runs Haswell's set;
    # it must be chosen before numpy loads OpenBLAS, and a choice of the user's is kept (docs/reproducibility.md).
    if "OPENBLAS_CORETYPE" in _os.environ:
        return
    try:
        with open("/proc/cpuinfo") as fh:
            flags = next((line.split(":", 1)[1].split() for line in fh if line.startswith("flags")), [])
    except OSError:
        return
    if "avx2" in flags and "fma" in flags:
        _os.environ["OPENBLAS_CORETYPE"] = "Haswell"


_pin_blas_kernels()

__version__ = "0.1.0"

# name -> (module, attribute): the front door's names and where each is defined
_EXPORTS = {
    "human_model": ("posturemap.model.standing", "human_model"),
    "neutral_posture": ("posturemap.posture.solver", "neutral_posture"),
    "PostureSolver": ("posturemap.posture.solver", "PostureSolver"),
    "GridSpec": ("posturemap.posture.grid_points", "GridSpec"),
    "GridSettings": ("posturemap.posture.grid_points", "GridSettings"),
    "solve_grid": ("posturemap.posture.in_memory", "solve_grid"),
    "fit_joint_angle_map": ("posturemap.posture.joint_map", "fit_joint_angle_map"),
    "stimulated_muscles": ("posturemap.muscles.activation_map", "seed002_muscles"),
    "channel_coupling": ("posturemap.muscles.activation_map", "seed002_coupling"),
    "StaticProblem": ("posturemap.muscles.statics", "StaticProblem"),
    "run_statics": ("posturemap.muscles.activation_map", "run_statics"),
    "fit_activation_map": ("posturemap.muscles.activation_map", "fit_activation_map"),
    "Controller": ("posturemap.control.base", "Controller"),
    "NoStimulation": ("posturemap.control.base", "NoStimulation"),
    "PostureFollower": ("posturemap.control.base", "PostureFollower"),
    "baseline_stimulation": ("posturemap.simulation.posture_shift", "baseline_stimulation"),
    "AccelerationFeedback": ("posturemap.feedback.controller", "AccelerationFeedback"),
    "UpperLimbGains": ("posturemap.simulation.upper_limb", "UpperLimbGains"),
    "simulate_posture_shift": ("posturemap.simulation.posture_shift", "simulate_posture_shift"),
    "table_for_subject": ("posturemap.stimulation.adapters", "table_for_subject"),
    "PostureFollowerExport": ("posturemap.export.format", "PostureFollowerExport"),
    "save_export": ("posturemap.export.format", "save_export"),
    "write_c": ("posturemap.export.build", "write_c"),
}

__all__ = ["__version__", *_EXPORTS]


def __getattr__(name: str):
    """Import a front-door name from its subpackage on first use (``import posturemap`` stays cheap)."""
    try:
        module, attribute = _EXPORTS[name]
    except KeyError:
        raise AttributeError(f"module 'posturemap' has no attribute {name!r}") from None
    value = getattr(importlib.import_module(module), attribute)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS))
