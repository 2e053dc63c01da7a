"""Study configuration: TOML files with typed, range-checked keys; command-line values override them.

A study file has one table per stage.  Every key is declared below with its
type, allowed range and unit; an unknown key, a wrong type or a value outside
its range is reported with the key's full name and the allowed range, before
anything runs.  Shipped defaults: ``posturemap/data/study_<subject>.toml``.
"""

from __future__ import annotations

from pathlib import Path
import copy

from .lower_bound import LowerBoundSettings
from ..infra.artifacts import input_hash, read_toml
from ..infra.errors import PosturemapError
from ..model.contact import CONTACT_MODELS
from ..muscles.statics import LOWER_LIMB_RESERVES
from ..posture.grid_points import GRID_METHODS, SWEEP_SOLVERS


# section -> key -> (type, minimum, maximum, unit, default, description)
SCHEMA = {
    "study": {
        "subject": (str, None, None, "", "audu2014", "shipped subject name or subject TOML path"),
        "results": (str, None, None, "", "results", "results folder"),
        "workers": (int, 0, 64, "processes", 0, "local worker processes (0: all cores)"),
        "scheduler": (str, None, None, "", "", "Dask scheduler address; empty for local processes"),
    },
    "grid": {
        "ap_min": (float, -0.5, 0.5, "m", 0.0, "most posterior CoM target, offset from neutral"),
        "ap_max": (float, -0.5, 0.5, "m", 0.22, "most anterior CoM target, offset from neutral"),
        "ml_min": (float, -0.5, 0.5, "m", -0.10, "rightmost CoM target (left +), offset from neutral"),
        "ml_max": (float, -0.5, 0.5, "m", 0.10, "leftmost CoM target, offset from neutral"),
        "step": (float, 0.001, 0.5, "m", 0.02, "grid spacing"),
        "method": (str, None, None, "", "continuation",
                   "continuation (warm-started sweep + global check) or multistart (n_starts at every point)"),
        "n_starts": (int, 1, 1000, "", 40, "random starts per point (multistart; the check and retries)"),
        "check_every": (int, 0, 100000, "points", 40,
                        "continuation: solve every k-th point also from n_starts random starts (0: no check)"),
        "sweep_solver": (str, None, None, "", "sqp", "continuation: sqp (sqpmethod + qrqp) or ipopt"),
        "seed": (int, 0, 2**31 - 1, "", 2014, "seed of the random starts"),
        "start_spread": (float, 0.01, 1.0, "fraction", 0.3, "start spread, fraction of half the joint range"),
        "max_violation": (float, 1e-12, 1e-2, "m or rad", 1e-4, "acceptance: largest constraint residual"),
        "min_com_height_fraction": (float, 0.5, 1.0, "fraction", 0.9, "acceptance: CoM height / neutral"),
    },
    "maps": {
        "joint_degree": (int, 1, 6, "", 2, "degree of the CoM -> joint-angle map (seed 002: 2)"),
        "activation_degree": (int, 1, 6, "", 3, "degree of the CoM -> activation map (seed 002: 3)"),
        "activation_fit": (str, None, None, "", "neutral_anchored",
                           "neutral_anchored (through the neutral statics; ours) or least_squares (seed 002 Eq. 6)"),
    },
    "statics": {
        "friction": (float, 0.05, 2.0, "", 0.8, "foot-floor friction coefficient"),
        "reserve_weight": (float, 1e-3, 1e6, "1/(N m)^2", 10.0, "reserve torque penalty"),
        "reserve_threshold": (float, 0.0, 100.0, "N m", 1.0, "largest reserve of a holdable posture"),
        "contact": (str, None, None, "", "surface",
                    "the soles' wrench cone: surface (Caron, Pham & Nakamura 2015) or legacy (posturemap <= 0.2)"),
        "lower_limb_reserves": (str, None, None, "", "least_largest",
                                "least_largest (Eq. 5 as constraints where the muscles can meet them) or penalty "
                                "(posturemap <= 0.3)"),
    },
    "gains": {
        "per_condition_evals": (int, 1, 10000, "evaluations", 150,
                                "Eq. 14 objective evaluations of the gain search per condition (3 runs each with the mirror, else 5): a budget; "
                                "the search stops earlier when its step falls below min_step_factor"),
        "joint_evals": (int, 1, 10000, "evaluations", 100, "evaluations of the joint search over the three conditions"),
        "initial_step_factor": (float, 1.01, 10.0, "", 2.0, "first poll step of the compass search, as a gain factor"),
        "min_step_factor": (float, 1.001, 5.0, "", 1.5,
                            "convergence criterion: the search has converged when its step (a gain factor) is below "
                            "this, i.e. no gain change by this factor lowers Eq. 14, and no gain is at a search bound"),
    },
    "seed000": {
        "subject": (str, None, None, "", "nataraj2012", "subject of the CoM-acceleration feedback studies"),
        "calibrate": (bool, None, None, "", True,
                      "fit the feedback channels' recruitment to seed 000's feasible acceleration set first"),
        "calibration_trials": (int, 2, 1000, "trials", 20, "pulse-train trials per channel in the first calibration pass (the refinement passes run induced_trials)"),
        "induced_trials": (int, 1, 1000, "trials", 80, "750-ms pulse-train trials per channel (seed 000: 80)"),
        "regression_reps": (int, 2, 100, "repetitions", 4, "repetitions of each reaching movement for the regression"),
        "regression_shifts": (int, 1, 100, "shifts", 6, "object shifts per regression trial"),
        "tuning_shifts": (int, 1, 100, "shifts", 10, "shifts per correction factor in the tuning sweep (seed: 10)"),
        "evaluation_trials": (int, 1, 1000, "trials", 30, "trials per movement type in the evaluation (seed: 30)"),
    },
    "trajopt": {
        "run": (bool, None, None, "", True, "run the trajectory-optimisation lower bound in reproduce"),
        "intervals": (int, 4, 400, "intervals", 40, "first collocation mesh of every 6-s ramp"),
        "endpoints": (str, None, None, "", "least-effort",
                      "postures the ramps start and end at: least-effort or posture-optimisation"),
        "targets": (str, None, None, "", "all", "shifts to solve: all, or a comma-separated list of targets"),
        "mesh_check": (bool, None, None, "", True, "halve every interval and compare (the 1 % criterion)"),
        "refine_rounds": (int, 0, 10, "rounds", 0, "adaptive mesh refinements per ramp (0: mesh check only)"),
        "mesh_threshold": (float, 1e-4, 0.5, "fraction", 0.01, "largest change of the optimum when halving"),
        "max_intervals": (int, 4, 2000, "intervals", 200, "refinement stops at this many intervals"),
        "replay": (bool, None, None, "", True, "replay the forward up-ramp in the simulator's dynamics"),
        "dynamic_map": (bool, None, None, "", True, "fit and simulate the dynamic activation map"),
        "mirror": (bool, None, None, "", True, "right-side shifts as verified mirror images of the left-side ones"),
        "com_tracking": (str, None, None, "", "ramp", "CoM within 5 mm of the ramp at every node (ramp) or only at its "
                         "ends (endpoints)"),
        "excitation_weight": (float, 0.0, 100.0, "N", 0.1, "objective weight of mean sum e^2 (mean UL effort: 1)"),
        "activation_weight": (float, 0.0, 100.0, "N", 0.0, "objective weight of mean sum a^2"),
        "acceleration_weight": (float, 0.0, 100.0, "N s^4", 1e-3, "objective weight of mean |dv/dt|^2"),
        "force_rate_weight": (float, 0.0, 100.0, "s^2/N", 1e-3, "objective weight of mean |dF/dt|^2"),
    },
}


class ConfigError(PosturemapError, ValueError):
    """A study configuration key that is unknown, mistyped or out of range."""


def defaults() -> dict:
    return {sec: {k: spec[4] for k, spec in keys.items()} for sec, keys in SCHEMA.items()}


def _check(section: str, key: str, value):
    if section not in SCHEMA:
        raise ConfigError(f"unknown section [{section}]; sections are {', '.join(SCHEMA)}")
    if key not in SCHEMA[section]:
        raise ConfigError(f"unknown key {section}.{key}; keys of [{section}] are {', '.join(SCHEMA[section])}")
    typ, lo, hi, unit, _, what = SCHEMA[section][key]
    if typ is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if not isinstance(value, typ) or (isinstance(value, bool) and typ is not bool):
        raise ConfigError(f"{section}.{key} ({what}) must be a {typ.__name__}"
                          f"{' in ' + unit if unit else ''}, got {value!r}")
    if lo is not None and not (lo <= value <= hi):
        raise ConfigError(f"{section}.{key} = {value} {unit} is outside the allowed range [{lo}, {hi}] {unit} ({what})")
    return value


def merge(base: dict, overrides: dict) -> dict:
    out = copy.deepcopy(base)
    for section, values in overrides.items():
        if not isinstance(values, dict):
            raise ConfigError(f"[{section}] must be a table of keys, got {values!r}")
        for key, value in values.items():
            out.setdefault(section, {})[key] = _check(section, key, value)
    return out


def validate(cfg: dict) -> dict:
    cfg = merge(defaults(), cfg)
    g = cfg["grid"]
    if g["ap_max"] < g["ap_min"] or g["ml_max"] < g["ml_min"]:
        raise ConfigError(f"grid ranges need min <= max: ap [{g['ap_min']}, {g['ap_max']}], "
                          f"ml [{g['ml_min']}, {g['ml_max']}]")
    for key, allowed in (("method", GRID_METHODS), ("sweep_solver", SWEEP_SOLVERS)):
        if g[key] not in allowed:
            raise ConfigError(f"grid.{key} must be one of {', '.join(allowed)}, got {g[key]!r}")
    if cfg["statics"]["lower_limb_reserves"] not in LOWER_LIMB_RESERVES:
        raise ConfigError(f"statics.lower_limb_reserves must be one of {', '.join(LOWER_LIMB_RESERVES)}, got "
                          f"{cfg['statics']['lower_limb_reserves']!r}")
    if cfg["statics"]["contact"] not in CONTACT_MODELS:
        raise ConfigError(f"statics.contact must be one of {', '.join(CONTACT_MODELS)}, got "
                          f"{cfg['statics']['contact']!r}")
    try:
        LowerBoundSettings.from_config(cfg["trajopt"])
    except ValueError as exc:
        raise ConfigError(f"[trajopt]: {exc}") from None
    return cfg


def load_config(path: str | Path | None = None, overrides: dict | None = None) -> dict:
    """Defaults <- the file (a path, or a shipped name like ``audu2014``) <- ``overrides``."""
    data = {}
    if path is not None:
        data = read_toml(path, shipped_prefix="study_", error=ConfigError, what="study",
                         unknown_name=f"no study file {path!r} and no shipped study of that name")
    cfg = validate(merge(defaults(), data))
    if overrides:
        cfg = validate(merge(cfg, overrides))
    return cfg


def config_hash(cfg: dict) -> str:
    return input_hash(cfg)
