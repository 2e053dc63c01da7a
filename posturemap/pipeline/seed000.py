"""Seed 000's stages (Nataraj et al. 2012) on our model, each cached by the hash of its inputs:

induced accelerations and the 2-SD channel selection (Table 1, ``induced.json``) → the acceleration→
stimulation QP grid and the 2-18-O network (Figure 5, ``accel_map.json``, ``ann.json``) → the
accelerometer regression (Table 2, ``regression.json``) → the correction-factor sweep (Figure 7,
``tuning.json``) → the evaluation (Figures 8-9, ``evaluation.json``); and seed 000's controller in seed
002's posture-shift protocol (``seed000_posture_shift.json``).
"""

from __future__ import annotations

from pathlib import Path
import dataclasses
import io
import json

import numpy as np

from ..control.base import PostureFollower, constant_stimulation
from ..feedback import ann as ann_mod
from ..feedback.accel_map import (AccelMapProblem, map_maxima_from_polygon, map_summary, problem_from_induced_json,
                                  solve_grid, solve_grid_in_pieces, zonotope_polygon)
from ..feedback.accelerometers import (BodyAccelerometers, IDEAL, MOVEMENT_TYPES, SensorSpec, StepwiseModel,
                                       TrueComAcceleration, fit_com_regression, regression_scores, sensor_data)
from ..feedback.ann import TrainSettings, load_ann, save_ann, train_ann
from ..feedback.calibration import CalibrationSettings, comparison, fit_recruitment
from ..feedback.combined import CombinedController, ReferenceAcceleration, free_body_omega
from ..feedback.controller import (AccelerationFeedback, DEADBAND_FRACTION, DirectionalGains, SEED_EXTERNAL_GAINS,
                                   SEED_INTERNAL_GAINS)
from ..feedback.experiments import (evaluate_controller, experiment_from_artifacts, external_perturbation_protocol,
                                    tuning_sweep)
from ..feedback.induced import (SEED_RETAINED, TrialVariability, induced_accelerations, pulse_train_trials,
                                summed_maxima)
from ..feedback.perturbations import reaching_arm, run_trial, with_loaded_dynamics
from ..feedback.setup import seed000_context
from ..infra import progress
from ..infra.executors import make_executor
from ..infra.memo import ProcessCache
from ..infra.stage_cache import cached_stage, content_digest, reusable, write_summary
from ..infra.artifacts import input_hash, read_verified_json, write_verified_bytes
from ..simulation.protocol import CONDITIONS, ProtocolContext, TARGETS, run_one, spec_from_artifacts, tracking_error
from ..simulation.simulator import Simulator
from ..simulation.upper_limb import UpperLimbGains, UpperLimbPD
from ..stimulation.channels import ChannelTable
from ..stimulation import ActivationAdapter, table_for_subject
from .folders import subject_source


SEED_DEADBAND_MAXIMA = {"front": 0.130, "back": 0.532, "left": 0.738, "right": 0.379}   # m/s^2, seed Results A


def run_tuning_stage(out_dir, n_shifts: int = 10) -> dict:
    """Figure 7 on our model: ``tuning.json``."""
    out_dir = Path(out_dir)
    key = input_hash("tuning", 5, (out_dir / "ann.json").read_text(), (out_dir / "regression.json").read_text(),
                     n_shifts)

    def run():
        return {**tuning_sweep(experiment_from_artifacts(out_dir), n_shifts=n_shifts), "n_shifts": n_shifts}
    return cached_stage(out_dir / "tuning.json", key, run)


def evaluation_task(out_dir: str, kind: str, experiment_kwargs: dict, gains: dict, n_trials: int, induced_total=None):
    """Worker task: one seed-000 protocol ("internal": the reaching evaluation, "external": the pelvis pushes)
    on a fresh experiment built from ``out_dir``'s artifacts."""
    exp = experiment_from_artifacts(out_dir, **experiment_kwargs)
    g = DirectionalGains(**gains)
    if kind == "internal":
        return evaluate_controller(exp, g, n_trials, induced_total=induced_total)
    if kind == "external":
        return external_perturbation_protocol(exp, g)
    raise ValueError(f"unknown evaluation kind {kind!r}: internal or external")


def run_evaluation_stage(out_dir, n_trials: int = 30, scheduler=None, workers=None) -> dict:
    """Figures 8-9 and the external-perturbation protocol on our model, with sensitivity variants: ``evaluation.json``.

    The six protocols (tuned, external, four variants) run in parallel on the executor, each on a fresh
    experiment with its own sensor-noise stream, so the result does not depend on the order or the workers."""
    out_dir = Path(out_dir)
    tuning = read_verified_json(out_dir / "tuning.json")
    induced = read_verified_json(out_dir / "induced.json")
    key = input_hash("evaluation", 4, tuning["key"], n_trials)

    def compute():
        gains = DirectionalGains(**tuning["gains"])
        rows = {r["channel"]: r for r in induced["channels"]}
        names = load_ann(out_dir / "ann.json").output_names
        total = [rows[n]["trials_mm_s2"]["total_mean"] for n in names]
        variants = (("seed_internal_gains", {}, SEED_INTERNAL_GAINS),
                    ("seed_absolute_deadband", {"deadband_maxima": SEED_DEADBAND_MAXIMA}, gains),
                    ("true_com_acceleration", {"true_acceleration": True}, gains),
                    ("true_body_com_acceleration", {"true_acceleration": "body"}, gains))
        # independent protocols, each on a fresh experiment (its own sensor-noise stream): in parallel
        tasks = {"tuned": ("internal", {}, gains, total), "external": ("external", {}, SEED_EXTERNAL_GAINS, None)}
        tasks.update({name: ("internal", kw, g, None) for name, kw, g in variants})
        with make_executor(scheduler, workers, label="seed-000 evaluation protocols") as ex:
            futures = {name: ex.submit(evaluation_task, str(out_dir), kind, kw, dataclasses.asdict(g), n_trials, tot)
                       for name, (kind, kw, g, tot) in tasks.items()}
            done = {name: f.result() for name, f in futures.items()}
        out = {"tuned": done["tuned"], "external": done["external"], "variants": {}}
        for name, kw, g in variants:
            ev = done[name]
            out["variants"][name] = {"gains": dataclasses.asdict(g), "mean_reduction_percent": ev["mean_reduction_percent"],
                                     "movements": {k: {"constant": v["constant"]["mean_change_N"],
                                                       "feedback": v["feedback"]["mean_change_N"],
                                                       "reduction_percent": v["reduction_percent"]}
                                                   for k, v in ev["movements"].items()}}
        return out
    return cached_stage(out_dir / "evaluation.json", key, compute)


def run_combined_evaluation_stage(out_dir, n_trials: int = 30) -> dict:
    """The combined controller (:mod:`posturemap.feedback.combined`) in seed 000's protocols -- the reaching
    (internal) perturbations with the tuned gains and the pelvis pushes with the seed's external gains, as
    ``evaluation.json`` -- beside constant stimulation and the ANN feedback: ``combined_evaluation.json``.

    Seed 000's subject has no activation map (seed 002's statics were not run for it), so the feed-forward is
    its constant (standing-minimum) stimulation -- not a posture follower -- and nothing is commanded (zero
    commanded CoM acceleration): the combined controller then adds the feedback's stimulation above the
    standing minimum to that same standing minimum, i.e. it is the ANN feedback (the runs check it: same
    movements, pushes and sensor-noise stream as ``evaluation.json``)."""
    out_dir = Path(out_dir)
    tuning = read_verified_json(out_dir / "tuning.json")
    evaluation = read_verified_json(out_dir / "evaluation.json")
    key = input_hash("combined_evaluation", 3, tuning["key"], evaluation["key"], n_trials)

    def compute():
        gains = DirectionalGains(**tuning["gains"])
        # a fresh experiment per protocol, as run_evaluation_stage: the same movements, pushes and noise streams
        exp = experiment_from_artifacts(out_dir)
        exp.feedforward = lambda: constant_stimulation(exp.setup.table, exp.setup.muscles.names)
        internal = evaluate_controller(exp, gains, n_trials)
        exp = experiment_from_artifacts(out_dir)
        exp.feedforward = lambda: constant_stimulation(exp.setup.table, exp.setup.muscles.names)
        external = external_perturbation_protocol(exp, SEED_EXTERNAL_GAINS)
        ev, ext = evaluation["tuned"], evaluation["external"]

        def four(ref: dict, comb: dict, unit: str) -> dict:
            rows = {}
            for k, v in comb.items():
                c = ref[k]["constant"]["mean_change_N"]
                rows[k] = {"baseline": c, "posture_follower": None, "ann_feedback": ref[k]["feedback"]["mean_change_N"],
                           "combined": v["feedback"]["mean_change_N"],
                           "combined_constant_rerun": v["constant"]["mean_change_N"],
                           "reduction_percent": {"ann_feedback": ref[k]["reduction_percent"],
                                                 "combined": v["reduction_percent"]}}
            mean = {c: float(np.mean([r["reduction_percent"][c] for r in rows.values()])) for c in ("ann_feedback",
                                                                                                   "combined")}
            return {unit: rows, "mean_reduction_percent": mean}
        return {"schema": "posturemap.combined_evaluation", "schema_version": 1, "n_trials": n_trials,
                "gains_internal": dataclasses.asdict(gains), "gains_external": dataclasses.asdict(SEED_EXTERNAL_GAINS),
                "measure": "mean change of support-arm loading over 1 s after each onset (N)",
                "internal": four(ev["movements"], internal["movements"], "movements"),
                "external": four(ext["directions"], external["directions"], "directions"),
                "feedforward": "constant stimulation (standing minimum): the seed-000 subject has no activation map, "
                               "so there is no posture follower for it and the follower column is empty",
                "commanded_acceleration": "zero (nothing commanded in seed 000's protocols)",
                "combined_runs": {"internal": internal, "external": external}}
    return cached_stage(out_dir / "combined_evaluation.json", key, compute)


ANN_CONDITIONS = ("ann_feedback", "ann_feedback_no_deadband")
GRID_PIECES = 2        # the posture-shift map's grid in this many serpentine pieces (fixed: the same grid on any cores)
# the combined controller (posturemap.feedback.combined): follower + the ann_feedback path on the deviation
COMBINED_CONDITION = "combined"
FEEDBACK_CONDITIONS = ANN_CONDITIONS + (COMBINED_CONDITION,)


def run_posture_shift_feedback_stage(subject_dir, gains: DirectionalGains = SEED_EXTERNAL_GAINS, train_settings=None,
                                     scheduler=None, workers=None) -> dict:
    """Seed 002's posture-shift protocol with this controller as a further condition (beside upper limbs
    alone, baseline and the posture follower): ``seed000_posture_shift.json`` in the seed-002 subject's
    folder, the runs as ``simulations/ann_feedback*_<target>.npz`` and the network as
    ``seed000_posture_shift_ann.json``.

    The seed-002 subject has no seed-000 Table 1, so the map is built as seed 000's simulation companion
    did: instantaneous induced accelerations from the equations of motion, every channel, with the standing
    minimum of each channel set to the pulse width that gives the seed-002 baseline activation (feedback
    adds stimulation on top of the baseline); the CoM acceleration is the model's (no sensors); both arms
    on the walker as in seed 002, with the upper-limb gains of the protocol stage (``protocol_summary.json``:
    the gain search's) so the efforts compare with its three conditions, which are read from there.
    ``ann_feedback`` keeps seed 000's deadband (15 % of the map's maxima); ``ann_feedback_no_deadband``
    shows what the same feedback does when it acts on every sensed acceleration.  ``combined``
    (:class:`posturemap.feedback.combined.CombinedController`): the posture follower (the same activation map)
    plus the ``ann_feedback`` path (same network, gains, deadband) on sensed minus commanded CoM acceleration,
    the commanded one the shift's path through a critically damped filter at the free-body frequency of the
    upper limbs' proportional gains (:func:`~posturemap.feedback.combined.free_body_omega`)."""
    subject_dir = Path(subject_dir)
    spec = spec_from_artifacts(subject_dir, subject_source(subject_dir))
    summary_path = subject_dir / "protocol_summary.json"
    protocol = read_verified_json(summary_path) if summary_path.exists() else None
    ul = UpperLimbGains.from_dict(protocol["gains"]) if protocol else UpperLimbGains.paper()
    key = input_hash("posture_shift", 8, GRID_PIECES, dataclasses.asdict(gains),
                     (subject_dir / "joint_angle_map.json").read_text(), (subject_dir / "activation_map.json").read_text(),
                     spec.baseline_activations, ul.to_dict(),
                     content_digest(summary_path))     # it reports the protocol's efforts beside its own
    sims = subject_dir / "simulations"

    def compute():
        ctx = ProtocolContext.get(spec)
        table0 = table_for_subject(spec.subject)
        pw_base = ActivationAdapter(table0, ctx.muscles.names)(ctx.baseline)
        table = ChannelTable(tuple(dataclasses.replace(c, pw_min_us=float(p)) for c, p in zip(table0.channels, pw_base)))
        ind = induced_accelerations(ctx.model, ctx.muscles, table, ctx.neutral.z)
        keep = [c.name for c in ind.channels if c.total > 1e-6]
        problem = AccelMapProblem.from_induced(ind, keep)
        poly = zonotope_polygon(problem)
        sims.mkdir(parents=True, exist_ok=True)
        effort, tracking, active, peak_acc, peak_dev, failed, commands = {}, {}, {}, {}, {}, [], {}
        runs = [(t, cond) for t in TARGETS for cond in FEEDBACK_CONDITIONS]
        # the grid's pieces and the 15 runs are independent tasks on the executor's workers (forked after this
        # process's protocol context is built: they inherit it); each run loads the saved network and saves its run
        with make_executor(scheduler, workers, label="seed 000 controller in the posture shifts") as ex:
            # measured on this 125,490-target grid: 22.9 -> 12.6 s in two pieces on 2 cores; one target (the join)
            # differs, by 2.6e-6, and no feasibility flips
            grid = solve_grid_in_pieces(problem, GRID_PIECES, ex)
            X, Y = grid.feasible_data()
            net = train_ann(X, Y, problem.names, train_settings or TrainSettings(), polygon=poly,
                            metadata={"directional_maxima": map_maxima_from_polygon(poly),
                                      "model_hash": ctx.model.model_hash,
                                      "note": "seed 000's controller on the seed-002 subject (simulated)"})
            save_ann(net, subject_dir / "seed000_posture_shift_ann.json")
            futures = {(t, cond): ex.submit(_posture_shift_feedback_run, str(subject_dir), cond, t,
                                            dataclasses.asdict(gains), ul.to_dict()) for t, cond in runs}
            done = {k: f.result() for k, f in futures.items()}
        for t in TARGETS:
            if protocol:
                row = {c: protocol["efforts_N"].get(c, {}).get(t) for c in CONDITIONS}
            else:
                row = {c: run_one(spec, c, t, ul.as_vector().tolist())["mean_effort_N"] for c in CONDITIONS}
            for cond in FEEDBACK_CONDITIONS:
                r = done[(t, cond)]
                if r["failed"]:
                    failed.append(f"{cond}/{t}: {r['failure']}")
                    row[cond] = None
                else:
                    row[cond] = r["mean_effort_N"]
                    tracking.setdefault(cond, {})[t] = r["tracking_rms_m"]
                active.setdefault(cond, {})[t] = r["fraction_active"]
                peak_acc.setdefault(cond, {})[t] = r["peak_acc_mm_s2"]
                if cond == COMBINED_CONDITION:
                    peak_dev[t] = r["peak_deviation_mm_s2"]
                    commands[t] = r["command"]
            effort[t] = row
        omega = free_body_omega(ul.KP, ctx.model.total_mass)
        return {"schema": "posturemap.posture_shift_feedback", "schema_version": 3,
                "conditions": list(CONDITIONS) + list(FEEDBACK_CONDITIONS), "effort_N": effort, "tracking_rms_m": tracking,
                "failed": failed, "gains": dataclasses.asdict(gains), "upper_limb_gains": ul.to_dict(),
                "upper_limb_gains_source": "protocol_summary.json" if protocol else "seed 002 (paper)",
                "protocol_key": protocol.get("key") if protocol else None,
                "channels": list(problem.names), "network": "seed000_posture_shift_ann.json",
                "map": {"n_feasible": grid.n_feasible, "n_targets": int(len(grid.targets))},
                "ann_output_error_W": net.training["output_error_W"],
                "fraction_of_updates_active": active, "peak_sensed_acceleration_mm_s2": peak_acc,
                "combined_peak_deviation_mm_s2": peak_dev,
                "deadband_mm_s2": {k: 1e3 * DEADBAND_FRACTION * v for k, v in map_maxima_from_polygon(poly).items()},
                "feedback_pw_min_us": [float(p) for p in pw_base],
                "combined_commanded_acceleration": {"omega_rad_s": omega.tolist(), "mass_kg": ctx.model.total_mass,
                                                    "rule": "free_body_omega(upper-limb K_P, body mass)",
                                                    "targets": commands},
                "note": "seed 002 protocol (30-s shifts to five targets, both arms), our model; the ANN conditions add "
                        "stimulation on top of the seed-002 baseline; ann_feedback_no_deadband is our variant; "
                        "combined adds the ann_feedback path, on sensed minus commanded CoM acceleration, on top of "
                        "the posture follower"}
    return cached_stage(subject_dir / "seed000_posture_shift.json", key, compute,
                        [subject_dir / "seed000_posture_shift_ann.json"]
                        + [sims / f"{c}_{t}.npz" for c in FEEDBACK_CONDITIONS for t in TARGETS])


_FEEDBACK_SIMULATORS = ProcessCache("seed-000 posture-shift simulators", maxsize=1)


def _posture_shift_feedback_run(subject_dir: str, cond: str, target: str, gains: dict, ul: dict) -> dict:
    """Worker entry point of :func:`run_posture_shift_feedback_stage`: one feedback condition's run of one shift
    (saved as ``simulations/<cond>_<target>.npz``) and what the stage reports of it."""
    subject_dir = Path(subject_dir)
    spec = spec_from_artifacts(subject_dir, subject_source(subject_dir))
    ctx = ProtocolContext.get(spec)
    table0 = table_for_subject(spec.subject)
    pw_base = ActivationAdapter(table0, ctx.muscles.names)(ctx.baseline)
    table = ChannelTable(tuple(dataclasses.replace(c, pw_min_us=float(p)) for c, p in zip(table0.channels, pw_base)))
    ul_gains = UpperLimbGains.from_dict(ul)
    net = load_ann(subject_dir / "seed000_posture_shift_ann.json", expected_model_hash=ctx.model.model_hash)
    sim = _FEEDBACK_SIMULATORS.get((str(subject_dir), json.dumps(ul, sort_keys=True)), lambda: with_loaded_dynamics(
        Simulator(ctx.model, ctx.muscles, ctx.neutral.z, spec.config,
                  UpperLimbPD(ul_gains, spec.n_filter, spec.config.upper_limb_period))), guards=(ctx.model,))
    deadband = 0.0 if cond == "ann_feedback_no_deadband" else DEADBAND_FRACTION
    ctrl = AccelerationFeedback(net, table, ctx.muscles.names, gains=DirectionalGains(**gains), deadband=deadband,
                                estimator=TrueComAcceleration(sim.dynamics, ctx.model), log=True)
    out = {}
    if cond == COMBINED_CONDITION:
        ref = ReferenceAcceleration.from_command(ctx.command(target), free_body_omega(ul_gains.KP, ctx.model.total_mass))
        out["command"] = ref.describe()
        ctrl = CombinedController(PostureFollower(ctx.activation_map, ctx.muscles.names), ctrl, ref, log=True)
    res = sim.run(ctrl, ctx.command(target), label=f"{cond}/{target}")
    res.save(subject_dir / "simulations" / f"{cond}_{target}.npz", dtype=np.float32)
    failed = bool(res.metrics["failed"])
    out.update({"failed": failed, "failure": res.metrics.get("failure"),
                "mean_effort_N": None if failed else res.metrics["mean_effort_N"],
                "tracking_rms_m": None if failed else tracking_error(res, spec.config.effort_window)["rms_m"],
                "fraction_active": float(np.mean([e["W"].max() > 0 for e in ctrl.log])),
                "peak_acc_mm_s2": float(1e3 * np.max(np.abs([e["acc"] for e in ctrl.log])))})
    if cond == COMBINED_CONDITION:
        out["peak_deviation_mm_s2"] = float(1e3 * np.max(np.abs([e["deviation"] for e in ctrl.log])))
    return out


def run_induced_stage(out_dir, subject: str = "nataraj2012", n_trials: int = 80, seed: int = 2012,
                  variability: TrialVariability = TrialVariability(), recruitment=None, scheduler=None,
                  workers=None) -> dict:
    """Table 1 on our model: ``induced.json`` in ``out_dir`` (cached by its inputs).

    ``recruitment``: the calibrated channels' factors (``calibration.json``); None: the subject file's shares."""
    path = Path(out_dir) / "induced.json"
    recruitment = dict(recruitment or {})
    ctx = seed000_context(subject, recruitment)
    s = ctx.setup
    key = input_hash("induced", 7, subject, s.model.model_hash, s.muscles.identity(), n_trials, seed,
                     dataclasses.asdict(variability),
                     s.model.subject.channels, sorted(recruitment.items()))
    old = reusable(path, key)
    if old is not None:
        return old
    inst = induced_accelerations(s.model, s.muscles, s.table, s.z)
    with make_executor(scheduler, workers, label="induced-acceleration channels") as ex:
        trials = pulse_train_trials(s, n_trials=n_trials, seed=seed, variability=variability, sim=ctx.sim,
                                    z_quiet=ctx.z_quiet, executor=ex, context=(subject, recruitment))
    rows = []
    for c in inst.channels:
        st = trials[c.name]["stats"]
        rows.append({"channel": c.name, "support": c.support, "surface": c.surface,
                     "pw_min_us": c.pw_min_us, "pw_max_us": c.pw_max_us,
                     "instantaneous_mm_s2": {"ap": 1e3 * c.ap, "ml": 1e3 * c.ml, "total": 1e3 * c.total},
                     "trials_mm_s2": {"ap_mean": 1e3 * st.ap_mean, "ap_sd": 1e3 * st.ap_sd, "ml_mean": 1e3 * st.ml_mean,
                                      "ml_sd": 1e3 * st.ml_sd, "total_mean": 1e3 * st.total_mean,
                                      "total_sd": 1e3 * st.total_sd},
                     "trials_unfloored_mm_s2": {k: 1e3 * getattr(trials[c.name]["unfloored_stats"], k) for k in
                                                ("ap_mean", "ap_sd", "ml_mean", "ml_sd")},
                     "time_to_peak_ms": {"mean": 1e3 * float(np.mean(trials[c.name]["time_to_peak"])),
                                         "sd": 1e3 * float(np.std(trials[c.name]["time_to_peak"], ddof=1))},
                     "retained": bool(st.retained)})
    retained = [r["channel"] for r in rows if r["retained"]]
    out = {"schema": "posturemap.induced", "schema_version": 2, "key": key, "subject": subject,
           "recruitment": recruitment,
           "map_channels": [r["channel"] for r in rows if not r["support"]],
           "map_channels_rule": "the feedback channels, i.e. every channel not used for standing support (Table 1 "
                                "'*'): seed 000, 'only 12 muscle groups were under feedback control ... the "
                                "remaining 10 were under constant stimulation'; the 2-SD rule (Table 1 bold, "
                                "'retained') is reported beside the seed's 12 as a held-out check",
           "model_hash": s.model.model_hash, "n_trials": n_trials, "seed": seed,
           "variability": dataclasses.asdict(variability),
           "protocol": "750-ms maximal pulse train from quiet standing (one-arm support, constant standing-minimum "
                       "stimulation), signed peak CoM acceleration change within 500 ms, |peak| < 50 mm/s^2 -> 0; "
                       "simulated on our model (the seed did this on a live subject)",
           "channels": rows, "retained": retained, "seed_retained": list(SEED_RETAINED),
           "support_channels_retained": [r["channel"] for r in rows if r["retained"] and r["support"]],
           "summed_maxima_trials_mm_s2": {k: 1e3 * v for k, v in summed_maxima(
               [trials[c]["stats"].ap_mean for c in retained], [trials[c]["stats"].ml_mean for c in retained]).items()},
           "summed_maxima_instantaneous_mm_s2": {k: 1e3 * v for k, v in summed_maxima(
               inst.subset(retained).ap, inst.subset(retained).ml).items()},
           "paper": {"n_retained": 12, "time_to_peak_ms": [308, 40]}}
    write_summary(path, out)
    return out


def run_accel_map_stage(out_dir, train_settings=None) -> dict:
    """Figure 5: the QP grid (``accel_map.json``, ``accel_map_grid.npz``) and the trained network (``ann.json``)."""
    out_dir = Path(out_dir)
    induced = read_verified_json(out_dir / "induced.json")
    settings = train_settings or ann_mod.TrainSettings()
    key = input_hash("accel_map", 3, induced["key"], dataclasses.asdict(settings))
    path = out_dir / "accel_map.json"
    old = reusable(path, key, [out_dir / "ann.json", out_dir / "accel_map_grid.npz"])
    if old is not None:
        return old
    p = problem_from_induced_json(induced, "trials")
    grid = solve_grid(p)
    summary = map_summary(grid)
    poly = zonotope_polygon(p)
    X, Y = grid.feasible_data()
    maxima = map_maxima_from_polygon(poly)
    net = ann_mod.train_ann(X, Y, p.names, settings, polygon=poly,
                            metadata={"model_hash": induced["model_hash"], "subject": induced["subject"],
                                      "directional_maxima": maxima, "source": "posturemap.accel_map.map_stage",
                                      "induced_key": induced["key"]})
    ann_mod.save_ann(net, out_dir / "ann.json")
    buf = io.BytesIO()
    np.savez_compressed(buf, targets=grid.targets, W=grid.W, feasible=grid.feasible, relaxed=grid.relaxed,
                        ap_axis=grid.ap_axis, ml_axis=grid.ml_axis, names=np.array(p.names))
    write_verified_bytes(out_dir / "accel_map_grid.npz", buf.getvalue())
    inst = map_summary(solve_grid(problem_from_induced_json(induced, "instantaneous")))
    out = {"schema": "posturemap.accel_map", "schema_version": 1, "key": key, "map": summary,
           "map_from_instantaneous": {k: inst[k] for k in ("n_targets", "n_feasible", "area_mm2_s4_grid",
                                                           "area_mm2_s4_exact", "directional_maxima_mm_s2_exact",
                                                           "summed_maxima_mm_s2")},
           "a_ap_mm_s2": (1e3 * p.a_ap).tolist(), "a_ml_mm_s2": (1e3 * p.a_ml).tolist(),
           "polygon_mm_s2": (1e3 * poly).tolist(), "ann": net.training | {"history": None},
           "recruitment": induced.get("recruitment") or {},
           "calibration_check": comparison({**summary["directional_maxima_mm_s2_exact"],
                                            "area_mm2_s4": summary["area_mm2_s4_exact"]}),
           "ann_file": "ann.json"}
    write_summary(path, out)
    return out


def run_calibration_stage(out_dir, trials_dir, settings: CalibrationSettings = CalibrationSettings(),
                          name: str = "calibration.json") -> dict:
    """The subject calibration (:mod:`posturemap.feedback.calibration`): recruitment factors of the feedback
    channels fitted to seed 000's feasible acceleration set from the trials in ``<trials_dir>/induced.json``
    (the uncalibrated subject's, or a previous pass's: its factors are the prior); ``name`` in ``out_dir``."""
    induced = read_verified_json(Path(trials_dir) / "induced.json")
    key = input_hash("calibration", 2, induced["key"], dataclasses.asdict(settings))
    prior = induced.get("recruitment") or None

    def compute():
        rows = {r["channel"]: r for r in induced["channels"]}
        names = [n for n, r in rows.items() if not r["support"]]
        tr = {n: rows[n]["trials_mm_s2"] for n in names}
        raw = {n: rows[n].get("trials_unfloored_mm_s2", tr[n]) for n in names}   # the floor is modelled in the fit
        out = fit_recruitment(names, [1e-3 * raw[n]["ap_mean"] for n in names],
                              [1e-3 * raw[n]["ml_mean"] for n in names], settings,
                              sd_ap=[1e-3 * raw[n]["ap_sd"] for n in names], sd_ml=[1e-3 * raw[n]["ml_sd"] for n in names],
                              prior=prior)
        out.update({"trials_induced_key": induced["key"], "n_trials": induced["n_trials"]})
        return out
    return cached_stage(Path(out_dir) / name, key, compute)


def run_regression_stage(out_dir, subject: str = "nataraj2012", n_reps: int = 4, n_shifts: int = 6, seed: int = 2012,
                     spec: SensorSpec = SensorSpec(), recruitment=None) -> dict:
    """Table 2 / Figure 6 on our model: internal-perturbation trials under constant stimulation, stepwise
    regressions from two (pelvis, torso) and three (+ wrist) sensors to the whole-body CoM acceleration,
    scored on held-out trials (the last repetition of every movement type).  ``regression.json``."""
    path = Path(out_dir) / "regression.json"
    recruitment = dict(recruitment or {})
    ctx = seed000_context(subject, recruitment)
    s = ctx.setup
    key = input_hash("regression", 5, subject, s.model.model_hash, s.muscles.identity(), n_reps, n_shifts, seed,
                     dataclasses.asdict(spec), sorted(recruitment.items()))
    old = reusable(path, key)
    if old is not None:
        return old
    rng = np.random.default_rng(seed)
    sensors = BodyAccelerometers(s.model, spec=spec)
    sensors.calibrate(s.model.q_from_z(ctx.z_quiet))
    const = constant_stimulation(s.table, s.muscles.names)
    # the VAF investigation: the same trials read by sensors without noise, blind to gravity (tilt leakage
    # removed), or both, and the truth without the reaching arm's own CoM term
    variants = {"noise_free": BodyAccelerometers(s.model, spec=IDEAL),
                "gravity_free": BodyAccelerometers(s.model, spec=spec, include_gravity=False),
                "ideal": BodyAccelerometers(s.model, spec=IDEAL, include_gravity=False)}
    for v in variants.values():
        v.calibrate(s.model.q_from_z(ctx.z_quiet))
    ideal = variants["ideal"]
    train, test, sample = [], [], None
    diag_tr, diag_te = [], []
    var_tr, var_te = {k: [] for k in variants}, {k: [] for k in variants}
    body_tr, body_te = [], []
    bar = progress.Bar("accelerometer trials", len(MOVEMENT_TYPES) * n_reps, "trial")
    for mode, axis in MOVEMENT_TYPES:
        for rep in range(n_reps):
            arm = reaching_arm(s.model, ctx.z_quiet, axis, mode, n_shifts=n_shifts, rng=rng, jitter=0.1)
            tr = run_trial(ctx.sim, const, [arm], z0=ctx.z_quiet, duration=float(arm.onsets()[-1] + 2.0))
            X, y, names = sensor_data(tr, sensors, rng, arm)
            held = rep == n_reps - 1
            (test if held else train).append((X, y))
            (diag_te if held else diag_tr).append(sensor_data(tr, ideal, None, None)[0])
            for k, v in variants.items():
                (var_te if held else var_tr)[k].append(sensor_data(tr, v, None if v.spec is IDEAL else rng, None)[0])
            idx = np.arange(0, len(tr.t), 2)      # sensor_data's 100-Hz samples
            arm_term = np.array([arm.com_correction(t)[:2] for t in tr.t[idx]])
            (body_te if held else body_tr).append(y - arm_term)
            bar.update()
            if rep == n_reps - 1 and (mode, axis) == ("slide", "ap"):
                sample = (tr.t[::2], X, y)
    bar.close()
    Xtr, ytr = np.vstack([a for a, _ in train]), np.vstack([b for _, b in train])
    Xte, yte = np.vstack([a for a, _ in test]), np.vstack([b for _, b in test])
    out = {"schema": "posturemap.regression", "schema_version": 1, "key": key, "sensor": dataclasses.asdict(spec),
           "calibration": "zeroed standing still in the quiet posture (removes gravity as the seed did)",
           "n_train_samples": int(len(Xtr)), "n_test_samples": int(len(Xte)), "rate_hz": 100.0,
           "channel_names": list(names), "models": {}, "scores": {}}
    for label, cols in (("two_sensors", slice(0, 6)), ("three_sensors", slice(0, 9))):
        models = fit_com_regression(Xtr[:, cols], ytr, names[cols])
        out["models"][label] = {k: m.to_dict() for k, m in models.items()}
        out["scores"][label] = {"test": regression_scores(models, Xte[:, cols], yte),
                                "train": regression_scores(models, Xtr[:, cols], ytr)}
    Dtr, Dte = np.vstack(diag_tr), np.vstack(diag_te)
    dm = fit_com_regression(Dtr, ytr, names[:6])
    out["diagnostic_gravity_free_two_sensors"] = {
        "what": "noise-free sensors that do not feel gravity (tilt leakage removed): how much of the error is leakage",
        "test": regression_scores(dm, Dte, yte)}
    inv = {}
    for k in variants:
        m = fit_com_regression(np.vstack(var_tr[k]), ytr, names[:6])
        inv[k] = regression_scores(m, np.vstack(var_te[k]), yte)
    ybtr, ybte = np.vstack(body_tr), np.vstack(body_te)
    m = fit_com_regression(Xtr[:, :6], ybtr, names[:6])
    inv["truth_without_reaching_arm"] = regression_scores(m, Xte[:, :6], ybte)
    m = fit_com_regression(np.vstack(var_tr["ideal"]), ybtr, names[:6])
    inv["ideal_sensors_truth_without_reaching_arm"] = regression_scores(m, np.vstack(var_te["ideal"]), ybte)
    share = {k: float(np.var(np.vstack(body_te)[:, i] - yte[:, i]) / np.var(yte[:, i])) for i, k in enumerate(("ap", "ml"))}
    out["vaf_investigation"] = {
        "what": "two-sensor (pelvis, torso) regression VAF on the held-out trials: as measured; with noise-free "
                "sensors; with sensors blind to gravity (no tilt leakage); both; and against the body's CoM "
                "acceleration without the reaching arm's own term (m_arm a_hand / M), which no trunk sensor sees",
        "measured": out["scores"]["two_sensors"]["test"], "three_sensors": out["scores"]["three_sensors"]["test"],
        **inv, "reaching_arm_term_variance_fraction": share}
    t, X, y = sample
    m2 = {k: StepwiseModel.from_dict(v) for k, v in out["models"]["two_sensors"].items()}
    out["sample_trial"] = {"t": t.tolist(), "readings": X[:, :6].tolist(), "truth": y.tolist(),
                           "estimate_two_sensors": np.column_stack([m2["ap"].predict(X[:, :6]),
                                                                    m2["ml"].predict(X[:, :6])]).tolist()}
    out["seed"] = {"vaf_percent": "> 90", "r2": "> 0.95", "third_sensor": "negligible improvement"}
    write_summary(path, out)
    return out
