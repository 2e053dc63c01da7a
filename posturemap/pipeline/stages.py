"""The stages as functions of their inputs, writing their artifacts under one results folder.

    model -> postures (grid) -> joint-angle map (+ checks) -> statics -> activation map

Each stage reads only what the stages before it wrote, and each artifact is
written atomically.  The grid stage caches per point (see
:mod:`posturemap.grid`) and the statics stage by the hash of its inputs, so a
rerun with the same inputs reuses everything.  A stage configuration comes
from a validated study configuration (:mod:`posturemap.config`).
"""

from __future__ import annotations

from pathlib import Path
import contextlib
import dataclasses
import functools
import logging
import time

import numpy as np

from .seed000 import (run_combined_evaluation_stage, run_evaluation_stage, run_induced_stage,
                      run_accel_map_stage, run_posture_shift_feedback_stage, run_regression_stage, run_tuning_stage)
from .seed000_calibration import run_calibration_passes
from ..export import AccelFeedbackExport, CombinedExport, PostureFollowerExport, save_export, write_c, write_combined_c
from ..feedback.accel_map import map_maxima_from_polygon
from ..feedback.ann import load_ann
from ..infra.artifacts import (atomic_write_csv, atomic_write_json, atomic_write_text, input_hash, read_verified_json,
                               write_verified_json)
from ..infra.stage_cache import reusable, write_summary
from ..model.standing import StandingModel, check_neutral, human_model_hash
from ..muscles.passive import PassiveJoints
from ..muscles.activation_map import fit_activation_map, run_statics, seed002_coupling, seed002_muscles
from ..muscles.stable_statics import ForceSharing
from ..muscles.statics import StaticsSettings
from ..posture.grid import GridSettings, GridSpec, ModelSpec, feasible_arrays, run_grid
from ..posture.joint_map import (JOINT_ANGLE_MAP, between_grid_targets, check_map_postures, degree_comparison,
                                 fit_joint_angle_map, fit_table)
from ..posture.polymap import load_map, save_map, save_map_csv
from ..posture.solver import AcceptanceRule, neutral_posture
from .folders import locked, stage_dir, subject_dir, subject_source
from ..simulation.gain_search import GainSearchSettings
from .seed002 import run_gain_search_stage, run_protocol_stage
from ..simulation.protocol import spec_from_artifacts
from ..simulation.simulator import SimulationConfig
from ..simulation.stability import support_matrix
from ..simulation.upper_limb import UpperLimbGains
from ..stimulation import Stimulator, table_for_subject
from ..stimulation.channels import ChannelTable

log = logging.getLogger("posturemap")


@dataclasses.dataclass(frozen=True)
class PostureStageConfig:
    spec: ModelSpec = ModelSpec("human", "audu2014")
    grid: GridSpec = GridSpec()
    settings: GridSettings = GridSettings()
    map_degree: int = 2
    activation_degree: int = 3
    activation_fit: str = "neutral_anchored"
    compare_degrees: tuple = (1, 2, 3, 4)
    statics: StaticsSettings = StaticsSettings()

    @classmethod
    def from_config(cls, cfg: dict, robot: str | None = None) -> "PostureStageConfig":
        g, m, s = cfg["grid"], cfg["maps"], cfg["statics"]
        spec = ModelSpec("robot", robot) if robot else ModelSpec("human", cfg["study"]["subject"])
        return cls(spec=spec, grid=GridSpec(g["ap_min"], g["ap_max"], g["ml_min"], g["ml_max"], g["step"]),
                   settings=GridSettings(n_starts=g["n_starts"], seed=g["seed"], start_spread=g["start_spread"],
                                         acceptance=AcceptanceRule(g["max_violation"], g["min_com_height_fraction"]),
                                         method=g["method"], sweep_solver=g["sweep_solver"],
                                         check_every=g["check_every"]),
                   map_degree=m["joint_degree"], activation_degree=m["activation_degree"],
                   activation_fit=m.get("activation_fit", "neutral_anchored"),
                   statics=StaticsSettings(friction=s["friction"], reserve_weight=s["reserve_weight"],
                                           reserve_threshold=s["reserve_threshold"],
                                           contact=s.get("contact", "surface"),
                                           lower_limb_reserves=s.get("lower_limb_reserves", "least_largest"),
                                           force_sharing=s.get("force_sharing", StaticsSettings.force_sharing),
                                           stability_tolerance_deg=s.get("stability_tolerance_deg",
                                                                         StaticsSettings.stability_tolerance_deg),
                                           stability_disturbance_Nm=s.get("stability_disturbance_Nm",
                                                                          StaticsSettings.stability_disturbance_Nm)))


def run_model_stage(spec: ModelSpec, out: Path):
    """Build the model, check that its neutral posture is an erect stance (refused with the reason otherwise:
    :func:`posturemap.model.standing.check_neutral`) and write ``model/<name>.urdf`` and ``model/model.json``."""
    model = spec.build()
    neutral = neutral_posture(model)
    checks = check_neutral(model, neutral.z, neutral.com)
    atomic_write_text(out / "model" / f"{model.name}.urdf", model.urdf_text)
    write_verified_json(out / "model" / "model.json", {
        "name": model.name, "hash": model.model_hash, "spec": dataclasses.asdict(spec), "total_mass_kg": model.total_mass,
        "joint_names": list(model.joint_names), "joint_lower_rad": model.joint_lower, "joint_upper_rad": model.joint_upper,
        "sole_frames": list(model.stance.sole_frames), "base_of_support": model.base_of_support(),
        "neutral": {"z": neutral.z, "com": neutral.com, **checks},
        "axes": "x anterior, y left, z up (ground frame origin on the floor between the heels)"})
    return model


def _check_summary(rows):
    if not rows:
        return {"n": 0}
    return {"n": len(rows), "max_com_error_mm": 1000 * max(r["com_error_m"] for r in rows),
            "mean_com_error_mm": 1000 * float(np.mean([r["com_error_m"] for r in rows])),
            "max_closure_position_mm": 1000 * max(r["closure_position_m"] for r in rows),
            "max_closure_rotation_deg": float(np.degrees(max(r["closure_rotation_rad"] for r in rows)))}


def run_fit_stage(grid: dict, model, out: Path, degree: int = 2, compare_degrees=(1, 2, 3, 4)) -> dict:
    """Joint-angle map, its export, fit table, map-posture checks and the degree comparison (cached)."""
    key = input_hash(grid["key"], degree, list(compare_degrees))
    path = out / "map_check.json"
    old = reusable(path, key, [out / "joint_angle_map.json"])   # verified: a damaged map is refitted
    if old is not None:
        return old
    pmap = fit_joint_angle_map(grid, degree)
    save_map(pmap, out / "joint_angle_map.json")
    save_map_csv(pmap, out / "joint_angle_map.csv")
    table = fit_table(pmap, model)
    atomic_write_csv(out / "joint_angle_fit.csv", list(table[0].keys()), [list(r.values()) for r in table])
    x, y, _ = feasible_arrays(grid)
    base0 = np.array(grid["neutral"]["z"][:6])
    on_grid = check_map_postures(pmap, model, np.c_[x, y], base0)
    between = check_map_postures(pmap, model, between_grid_targets(grid, model), base0)
    comparison = degree_comparison(grid, model, compare_degrees)
    atomic_write_csv(out / "map_degree_comparison.csv", list(comparison[0].keys()),
                     [list(r.values()) for r in comparison])
    check = {"key": key, "map": JOINT_ANGLE_MAP, "degree": degree, "on_grid": _check_summary(on_grid),
             "between_grid": _check_summary(between), "degree_comparison": comparison,
             "points_on_grid": on_grid, "points_between_grid": between}
    write_summary(path, check)
    return check


def run_posture_stages(cfg: PostureStageConfig, results: str | Path, *, scheduler=None, workers=None,
                       progress=False, upto: str = "statics") -> dict:
    """Model, grid, joint-angle map and (human models) statics + activation map; a summary with timings.

    ``upto`` stops after "model", "grid", "fit" or "statics".  Holds the subject folder's lock.
    """
    out = stage_dir(results, cfg.spec)
    with locked(out):
        return _posture_stages(cfg, out, scheduler, workers, progress, upto)


def _posture_stages(cfg: PostureStageConfig, out: Path, scheduler, workers, progress, upto) -> dict:
    timings = {}
    t = time.perf_counter()
    model = run_model_stage(cfg.spec, out)
    timings["model"] = time.perf_counter() - t
    result = {"out": str(out), "model_hash": model.model_hash, "timings_s": timings}
    if upto == "model":
        return result
    t = time.perf_counter()
    grid = run_grid(cfg.spec, out, cfg.grid, cfg.settings, scheduler=scheduler, workers=workers, progress=progress)
    timings["grid"] = time.perf_counter() - t
    result["grid_summary"] = grid["summary"]
    if upto == "grid":
        return result
    t = time.perf_counter()
    check = run_fit_stage(grid, model, out, cfg.map_degree, cfg.compare_degrees)
    timings["maps"] = time.perf_counter() - t
    result["map_check"] = {"on_grid": check["on_grid"], "between_grid": check["between_grid"]}
    if upto != "fit" and cfg.spec.kind == "human":
        t = time.perf_counter()
        statics = run_activation_stage(grid, model, out, cfg.activation_degree, cfg.statics,
                                       fit=cfg.activation_fit)
        timings["statics_and_activation_map"] = time.perf_counter() - t
        result["statics_summary"] = statics["summary"]
    atomic_write_json(out / "stage_summary.json", result)
    return result


def run_export_stage(out: Path, subject) -> list[Path]:
    """The posture follower (activation map -> channel pulse widths) as a versioned JSON file and C; with the
    seed-000 controller's posture-shift network (``seed000_posture_shift{,_ann}.json``) also the combined
    controller (:mod:`posturemap.export.combined`).

    Reads ``<out>/activation_map.json``, refused unless it was fitted for ``subject``'s model (the message
    names both model hashes); writes ``<out>/export/posture_follower.json``, ``pm_follower.{h,c}``, its
    safety layer ``pm_follower_safety.{h,c}`` and a test harness (and ``combined.json``, ``pm_combined*``).
    """
    with locked(out):
        pmap = load_map(Path(out) / "activation_map.json", expected_kind="activation_map",
                        expected_model_hash=human_model_hash(subject))
        written = _export_follower(pmap, Path(out), subject)
        if (Path(out) / "seed000_posture_shift_ann.json").exists():
            written += _export_combined(pmap, Path(out), subject)
        return written


def _export_combined(pmap, out: Path, subject) -> list[Path]:
    """The posture follower + the posture-shift stage's acceleration feedback (its network, gains and standing
    minimum at the seed-002 baseline) as ``export/combined.json`` and ``pm_combined*`` C."""
    shift = read_verified_json(out / "seed000_posture_shift.json")
    if "feedback_pw_min_us" not in shift:             # written before the combined condition existed
        log.warning("combined export skipped: %s predates the combined condition (rerun the seed-000 stages)",
                    out / "seed000_posture_shift.json")
        return []
    net = load_ann(out / "seed000_posture_shift_ann.json", expected_model_hash=human_model_hash(subject))
    table = table_for_subject(subject)
    fb_table = ChannelTable(tuple(dataclasses.replace(c, pw_min_us=float(p))
                                  for c, p in zip(table.channels, shift["feedback_pw_min_us"])))
    maxima = net.metadata.get("directional_maxima") or map_maxima_from_polygon(net.polygon)
    export = CombinedExport(PostureFollowerExport.from_map(pmap, table),
                            AccelFeedbackExport.from_ann(net, fb_table, gains=shift["gains"], dmax=maxima),
                            metadata={"commanded_acceleration": shift["combined_commanded_acceleration"]["rule"],
                                      "omega_rad_s": shift["combined_commanded_acceleration"]["omega_rad_s"],
                                      "from": "seed000_posture_shift.json (condition 'combined')"})
    folder = out / "export"
    folder.mkdir(parents=True, exist_ok=True)
    save_export(export, folder / "combined.json")
    return [folder / "combined.json"] + [Path(p) for p in write_combined_c(export, folder, "pm_combined",
                                                                           stimulator=Stimulator(table))]


def _export_follower(pmap, out: Path, subject) -> list[Path]:
    table = table_for_subject(subject)
    export = PostureFollowerExport.from_map(pmap, table)
    folder = Path(out) / "export"
    folder.mkdir(parents=True, exist_ok=True)
    save_export(export, folder / "posture_follower.json")
    written = [folder / "posture_follower.json"]
    # the C safety layer (clip, rate limit, baseline on bad or missing input, watchdog) goes with it
    written += [Path(p) for p in write_c(export, folder, "pm_follower", stimulator=Stimulator(table))]
    return written


def run_shift_stages(cfg: dict, out: Path, *, scheduler=None, workers=None, progress=None) -> dict:
    """Seed 002's dynamic stages: the upper-limb gain search (Eq. 14), then the 15 posture-shift runs.

    Reads the joint-angle map, activation map and statics of ``out``; writes ``gains.json``,
    ``simulations/*.npz`` and ``protocol_summary.json`` (each cached by its inputs).  Holds ``out``'s lock.
    """
    with locked(out):
        return _shift_stages(cfg, Path(out), scheduler, workers, progress)


def _shift_stages(cfg: dict, out: Path, scheduler, workers, progress) -> dict:
    g = cfg["gains"]
    settings = GainSearchSettings(max_evaluations_per_condition=g["per_condition_evals"],
                                  max_evaluations_joint=g["joint_evals"], step=float(np.log(g["initial_step_factor"])),
                                  min_step=float(np.log(g["min_step_factor"])))
    timings = {}
    t = time.perf_counter()
    spec = spec_from_artifacts(out, subject_source(out))
    gains = run_gain_search_stage(out, settings, spec=spec, scheduler=scheduler, workers=workers, progress=progress)
    timings["gain_search"] = time.perf_counter() - t
    t = time.perf_counter()
    summary = run_protocol_stage(out, UpperLimbGains.from_dict(gains["final_gains"]),
                                 gains_source="gain search (Eq. 14), gains.json", spec=spec, scheduler=scheduler,
                                 workers=workers)
    timings["posture_shifts"] = time.perf_counter() - t
    return {"timings_s": timings, "gains_converged": gains.get("converged"), "protocol_wall_time_s":
            summary.get("wall_time_s")}


def run_seed000_stages(cfg: dict, results: Path, seed002_dir: Path | None = None, upto: str | None = None) -> dict:
    """Seed 000 on our model of its subject: induced accelerations, the acceleration-stimulation map and
    ANN, the accelerometer regression, the gain tuning and the evaluation; with the seed-002 subject's
    artifacts also the posture-shift protocol with this controller as a further condition.

    Writes ``<results>/<subject>/seed000/{induced,accel_map,ann,regression,tuning,evaluation}.json``
    (each cached by its inputs) and ``<seed002_dir>/seed000_posture_shift.json``; ``upto`` stops after the
    named step ("induced", "accel_map_and_ann", "regression", "tuning", "evaluation").
    """
    c = cfg["seed000"]
    folder = subject_dir(results, c["subject"])
    with locked(folder), (locked(seed002_dir) if seed002_dir is not None else contextlib.nullcontext()):
        return _seed000_stages(c, folder / "seed000", seed002_dir, upto)


def _seed000_stages(c: dict, out: Path, seed002_dir, upto) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    timings = {}
    def recruitment():
        return read_verified_json(out / "calibration.json")["recruitment"] if c["calibrate"] else None

    # the calibration, run to its check (posturemap.pipeline.seed000_calibration): its last pass's trials are
    # the induced stage's, which then reuses them
    steps = ([("calibration", lambda: run_calibration_passes(out, c["subject"], c["calibration_trials"],
                                                             c["induced_trials"]))] if c["calibrate"] else [])
    steps += [("induced", lambda: run_induced_stage(out, subject=c["subject"], n_trials=c["induced_trials"],
                                                    recruitment=recruitment())),
             ("accel_map_and_ann", lambda: run_accel_map_stage(out)),
             ("regression", lambda: run_regression_stage(out, subject=c["subject"], n_reps=c["regression_reps"],
                                                     n_shifts=c["regression_shifts"], recruitment=recruitment())),
             ("tuning", lambda: run_tuning_stage(out, n_shifts=c["tuning_shifts"])),
             ("evaluation", lambda: run_evaluation_stage(out, n_trials=c["evaluation_trials"])),
             ("combined_evaluation", lambda: run_combined_evaluation_stage(out, n_trials=c["evaluation_trials"]))]
    if seed002_dir is not None and (Path(seed002_dir) / "activation_map.json").exists():
        steps.append(("seed002_posture_shift", lambda: run_posture_shift_feedback_stage(Path(seed002_dir))))
    for name, run in steps:
        t = time.perf_counter()
        run()
        timings[name] = time.perf_counter() - t
        if name == upto:
            break
    return {"out": str(out), "timings_s": timings}


def run_accel_export_stage(seed000_dir: Path, subject: str) -> list[Path]:
    """The tuned acceleration-feedback controller (estimate -> deadband -> gains -> ANN -> pulse widths)
    as a versioned JSON file and C with its safety layer.

    Reads ``<seed000_dir>/{ann,tuning}.json`` (the network refused unless trained for ``subject``'s model);
    writes ``<seed000_dir>/export/accel_feedback.json``, ``pm_accfb.{h,c}``, ``pm_accfb_safety.{h,c}`` and a harness.
    """
    seed000_dir = Path(seed000_dir)
    with locked(seed000_dir.parent):
        return _export_accel(seed000_dir, subject)


def _export_accel(seed000_dir: Path, subject: str) -> list[Path]:
    net = load_ann(seed000_dir / "ann.json", expected_model_hash=human_model_hash(subject))
    gains = read_verified_json(seed000_dir / "tuning.json")["gains"]
    maxima = net.metadata.get("directional_maxima") or map_maxima_from_polygon(net.polygon)
    table = table_for_subject(subject)
    export = AccelFeedbackExport.from_ann(net, table, gains=gains, dmax=maxima,
                                          metadata={"gains_from": "tuning.json (Figure 7 sweep)"})
    folder = seed000_dir / "export"
    folder.mkdir(parents=True, exist_ok=True)
    save_export(export, folder / "accel_feedback.json")
    return [folder / "accel_feedback.json"] + [Path(p) for p in write_c(export, folder, "pm_accfb",
                                                                          stimulator=Stimulator(table))]


def _support(model, gains, walker, z):
    """The supports' stiffness at posture z (the statics' ``support``; a module function so it pickles)."""
    return support_matrix(model, z, gains, walker)[0]


def run_activation_stage(grid: dict, model: StandingModel, out: Path, degree: int = 3,
                         settings: StaticsSettings = StaticsSettings(), passive: PassiveJoints = PassiveJoints(),
                         fit: str = "neutral_anchored") -> dict:
    """Statics at every grid posture + activation map; cached by the inputs' hash.

    ``passive``: the body's passive joint moments -- the simulator's default, so that the activation
    map holds the simulated body (``tests/test_one_body.py``)."""
    muscles = seed002_muscles(model)
    coupling = seed002_coupling(model)        # the channels: co-activated muscles share one activation
    # the supports in the body's stiffness: the arms' springs with seed 002's published gains (its Table: the gain
    # search comes after the statics and depends on them) and the simulator's walker
    gains, walker = UpperLimbGains.paper(), SimulationConfig().walker
    support = functools.partial(_support, model, gains, walker)
    key = input_hash(grid["key"], model.model_hash, muscles.identity(), float(muscles.strength_scale),
                     coupling.channels if coupling is not None else None,
                     {k: getattr(settings, k) for k in settings.__dataclass_fields__}, degree,
                     dataclasses.asdict(passive), fit, "mirror-averaged map", gains.to_dict(),
                     None if walker is None else walker.to_dict(), "stiffness model 1")
    path = Path(out) / "statics.json"
    old = reusable(path, key, [Path(out) / "activation_map.json"])
    if old is not None:
        return old
    statics = run_statics(grid, model, muscles, settings, passive, channels=coupling, support=support)
    statics["key"] = key
    statics["supports_in_stiffness"] = {"upper_limb_gains": gains.to_dict(), "gains_source": "seed 002 Table (paper)",
                                        "walker": None if walker is None else walker.to_dict()}
    # the comparison rows run the unconstrained force sharing (seed 002's Eq. 4-5 alone): the stability-aware
    # default against it, and the contact and reserve rows against it
    plain = dataclasses.replace(settings, force_sharing=ForceSharing.UNCONSTRAINED)
    if settings.force_sharing != ForceSharing.UNCONSTRAINED:
        un = run_statics(grid, model, muscles, plain, passive, channels=coupling, support=support)
        statics["force_sharing_comparison"] = {"unconstrained": {
            **{k: un["summary"][k] for k in ("n_holdable", "n_stable", "n_positive_stiffness", "n_holdable_stable",
                                             "n_holdable_positive_stiffness", "neutral_min_eigenvalue_Nm_per_rad",
                                             "neutral_mode", "min_eigenvalue_range_Nm_per_rad")},
            "n_holdable_strict": un["summary"]["reserves"]["n_holdable_strict"],
            "n_holdable_lower_limb": un["summary"]["reserves"]["n_holdable_lower_limb"],
            "neutral_activations": un["neutral"]["activations"],
            "points": [{"index": p["index"], "com_target": p["com_target"], "activations": p["activations"],
                        "stiffness": p.get("stiffness"), "holdable": p["holdable"]} for p in un["points"]]}}
    if settings.contact != "legacy":   # side by side: the contact model it replaced (posturemap.model.contact)
        old_contact = run_statics(grid, model, muscles, dataclasses.replace(plain, contact="legacy"), passive,
                                  channels=coupling, support=support)["summary"]
        statics["contact_comparison"] = {"force_sharing": "unconstrained", "legacy": {"n_holdable_strict": old_contact["reserves"]["n_holdable_strict"],
                                                    "n_holdable_lower_limb": old_contact["reserves"]["n_holdable_lower_limb"],
                                                    "reserves": old_contact["reserves"]}}
    if settings.lower_limb_reserves != "penalty":   # side by side: the reserves as a penalty only (posturemap <= 0.3)
        pen = run_statics(grid, model, muscles, dataclasses.replace(plain, lower_limb_reserves="penalty"), passive,
                          channels=coupling, support=support)["summary"]["reserves"]
        statics["reserves_comparison"] = {"penalty": {k: pen[k] for k in ("n_holdable_strict", "n_holdable_lower_limb")},
                                          "force_sharing": "unconstrained"}
    pmap = fit_activation_map(statics, degree, fit)
    save_map(pmap, Path(out) / "activation_map.json")
    save_map_csv(pmap, Path(out) / "activation_map.csv")
    rows = [[p["com_target"][0], p["com_target"][1], p["solved"], p["holdable"], p["max_reserve_Nm"],
             p["equilibrium_residual"], p.get("stiffness", {}).get("min_eigenvalue_Nm_per_rad")]
            + [p["activations"][n] for n in muscles.names] for p in statics["points"]]
    atomic_write_csv(Path(out) / "statics.csv", ["com_x_m", "com_y_m", "solved", "holdable", "max_reserve_Nm",
                                                 "equilibrium_residual", "min_eigenvalue_Nm_per_rad"]
                     + list(muscles.names), rows)
    write_summary(path, statics)
    return statics
