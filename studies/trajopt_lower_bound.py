"""The least upper-limb effort of seed 002's five posture shifts, beside the controllers' (trajectory optimisation).

For each shift of the protocol (5 s stabilisation, 6-s ramp, 8-s dwell, 6-s ramp back, 5 s), the
optimum is composed of static holds and two optimal ramps (posturemap.trajopt): hold the
least-effort posture at the neutral CoM, ramp (direct collocation: excitations and shoulder forces
free, CoM within 5 mm of the commanded ramp), hold the least-effort posture at the target, ramp back,
hold.  Its mean effort over 0.25-30 s (the simulator's measure) is set beside the controllers' from
the posture-shift simulations: "percent of the possible reduction achieved" =
100 (E_UL-alone - E_controller) / (E_UL-alone - E_optimal).

Also: the mesh check of every up-ramp (interval halved), the replay of the forward up-ramp in the
simulator's dynamics, and the dynamic activation map (optimal activations fitted to CoM position
and velocity) run as a fourth controller in the simulator.

Reads ``<subject>/postures.json`` (neutral posture) and, when present, ``<subject>/protocol_summary.json``
and ``<subject>/simulations/*.npz`` (controllers' efforts, gains, initial guesses).  Writes
``trajopt_lower_bound.png/.csv/.md/.json`` in ``results/``, the solutions under ``<subject>/trajopt/``
and ``<subject>/dynamic_activation_map.json``.
"""

import argparse
import dataclasses
import time
from pathlib import Path

import numpy as np

from posturemap import trajopt as to
from posturemap.activation import seed002_muscles
from posturemap.artifacts import atomic_write_csv, atomic_write_json, atomic_write_text, read_json
from posturemap.grid import load_grid
from posturemap.model import human_model
from posturemap.protocol import TARGET_LABELS, TARGETS, target_offset

from ._common import plt, savefig

CONTROLLERS = (("ul_alone", "UL alone"), ("baseline", "baseline"), ("posture_follower", "posture follower"),
               ("ann_feedback", "ANN feedback"), ("dynamic_map", "dynamic activation map"))
COLORS = {"ul_alone": "tab:red", "baseline": "tab:blue", "posture_follower": "k", "ann_feedback": "tab:purple",
          "dynamic_map": "tab:orange", "optimal": "tab:green"}


def _solve_cached(problem, path: Path, guess_fn, log):
    """Solve (or reuse the stored solution of the same problem); falls back to the quasi-static guess."""
    if path.exists():
        try:
            old = to.PostureShiftSolution.load(path)
            stored = dict(old.problem)
            stored.pop("initial_guess", None)
            if stored == _jsonable(problem.to_dict()):
                log.append(f"{path.name}: reused ({old.status})")
                return old
        except (ValueError, KeyError, TypeError):
            pass
    guess = guess_fn()
    sol = to.solve_posture_shift(problem, guess)
    source = guess["source"] if isinstance(guess, dict) else "solution"
    if not sol.converged and source != "quasi-static":
        log.append(f"{path.name}: {sol.status} from the {source} guess; retried from the quasi-static guess")
        sol = to.solve_posture_shift(problem, to.quasi_static_guess(problem))
        source = "quasi-static holds"
    log.append(f"{path.name}: {sol.status}, {sol.iterations} iterations, {sol.solve_time_s:.1f} s (guess: {source})")
    sol.problem = dict(sol.problem, initial_guess=source)
    sol.save(path)
    return sol


def _jsonable(d):
    import json
    from posturemap.artifacts import to_json
    return json.loads(to_json(d))


def _controller_efforts(subject_dir: Path) -> tuple[dict, dict, list]:
    """{condition: {target: mean effort}} from the posture-shift stage, its summary, and notes."""
    notes = []
    path = subject_dir / "protocol_summary.json"
    if not path.exists():
        notes.append(f"{path} is missing: no controller efforts (run the posture-shift stage first)")
        return {}, {}, notes
    summary = read_json(path)
    efforts = {c: dict(v) for c, v in summary.get("efforts_N", {}).items()}
    ann = [c for c in efforts if "ann" in c.lower() or "accel" in c.lower()]
    if ann:
        efforts["ann_feedback"] = efforts[ann[0]]
    else:
        notes.append("ANN feedback: no simulation of the five shifts with the ANN (acceleration) feedback "
                     f"controller among the posture-shift artifacts ({path.name} has {sorted(efforts)}); "
                     "its column is empty")
    return efforts, summary, notes


def _guess_fn(problem, sim_path: Path, t_offset: float):
    def fn():
        if sim_path.exists():
            from posturemap.simulation import SimulationResult
            return to.guess_from_simulation(problem, SimulationResult.load(sim_path), t_offset)
        return to.quasi_static_guess(problem)
    return fn


def main(results: Path, subject_dir: Path, *, intervals: int = 40, mesh_check: bool = True, replay: bool = True,
         dynamic_map: bool = True, targets=TARGETS, endpoints: str = "least-effort") -> list[Path]:
    """``endpoints``: the postures the ramps start and end at -- ``"least-effort"`` (the posture held with the
    least effort at each CoM: the optimum of the protocol) or ``"posture-optimisation"`` (seed 002's posture
    optimum, the grid's method: the postures the UL command steers to).  Outputs of the latter carry the
    suffix ``_posture-optimisation``."""
    results, subject_dir = Path(results), Path(subject_dir)
    suffix = "" if endpoints == "least-effort" else f"_{endpoints}"
    t_start = time.perf_counter()
    log: list = []
    grid = load_grid(subject_dir / "postures.json")
    model = human_model(subject_dir.name)
    muscles = seed002_muscles(model)
    neutral_z = np.asarray(grid["neutral"]["z"], dtype=float)
    efforts, summary, notes = _controller_efforts(subject_dir)
    timing = to.ProtocolTiming(**{k: summary["timing"][k] for k in ("stabilise", "ramp", "dwell", "ramp_back",
                                                                    "stabilise_end")}) if summary else to.ProtocolTiming()
    if summary:
        timing = dataclasses.replace(timing, window=tuple(summary["config"]["effort_window"]))
    offsets = ({t: np.asarray(summary["targets"][t]) for t in targets} if summary
               else {t: target_offset(t) for t in targets})
    out = subject_dir / "trajopt" / endpoints
    out.mkdir(parents=True, exist_ok=True)
    sims = subject_dir / "simulations"

    template = to.PostureShiftProblem(model, muscles, neutral_z, neutral_z, neutral_z, duration=timing.ramp,
                                      n_intervals=intervals)
    c0 = model.com(neutral_z)[:2]
    z0 = to.shift_endpoint(template, c0, neutral_z, endpoints)
    hold0 = to.solve_static_hold(template, z0, effort_smoothing=1e-2)
    per_target, samples = {}, []
    for target in targets:
        c1 = c0 + offsets[target]
        z1 = to.shift_endpoint(template, c1, neutral_z, endpoints)
        hold1 = to.solve_static_hold(template, z1, effort_smoothing=1e-2)
        up = template.with_(z_start=z0, z_end=z1, label=f"{target} up")
        down = template.with_(z_start=z1, z_end=z0, duration=timing.ramp_back, label=f"{target} back")
        sol_up = _solve_cached(up, out / f"{target}_up_N{intervals}.json",
                               _guess_fn(up, sims / f"posture_follower_{target}.npz", timing.stabilise), log)
        sol_down = _solve_cached(down, out / f"{target}_back_N{intervals}.json",
                                 _guess_fn(down, sims / f"posture_follower_{target}.npz",
                                           timing.stabilise + timing.ramp + timing.dwell), log)
        bound = to.protocol_lower_bound(sol_up, sol_down, hold0, hold1, timing)
        rec = {"target": target, "offset_m": offsets[target].tolist(), "bound": bound,
               "up": sol_up.summary(), "back": sol_down.summary(),
               "hold_start": {k: hold0[k] for k in ("status", "converged", "mean_effort_N", "z")},
               "hold_target": {k: hold1[k] for k in ("status", "converged", "mean_effort_N", "z")}}
        if mesh_check:
            fine = _solve_cached(up.with_(n_intervals=2 * intervals), out / f"{target}_up_N{2 * intervals}.json",
                                 lambda: to.guess_from_solution(up.with_(n_intervals=2 * intervals), sol_up), log)
            bound_fine = to.protocol_lower_bound(fine, sol_down, hold0, hold1, timing)

            def rel(a, b):
                return abs(a - b) / max(abs(b), 1e-12)
            rec["mesh"] = {"n_intervals": [intervals, 2 * intervals], "ramp_objective": [sol_up.objective, fine.objective],
                           "ramp_mean_effort_N": [sol_up.mean_effort_N, fine.mean_effort_N],
                           "ramp_objective_change": rel(sol_up.objective, fine.objective),
                           "ramp_effort_change": rel(sol_up.mean_effort_N, fine.mean_effort_N),
                           "protocol_effort_N": [bound["mean_effort_N"], bound_fine["mean_effort_N"]],
                           "protocol_effort_change": rel(bound["mean_effort_N"], bound_fine["mean_effort_N"]),
                           "protocol_effort_change_N": abs(bound["mean_effort_N"] - bound_fine["mean_effort_N"]),
                           "converged": [sol_up.converged, fine.converged]}
        for sol, prob in ((sol_up, up), (sol_down, down)):
            samples.append((sol.com, to.com_velocities(prob, sol), sol.activations))
        samples.append((np.array([model.com(z0), model.com(z1)]), np.zeros((2, 3)),
                        np.array([hold0["activations"], hold1["activations"]])))
        per_target[target] = rec
        rec["_solutions"] = (up, sol_up, down, sol_down)

    # replay of the forward up-ramp in the simulator's dynamics
    replay_rec = None
    if replay and "forward" in per_target:
        from posturemap.upper_limb import UpperLimbGains
        up, sol_up = per_target["forward"]["_solutions"][:2]
        gains = UpperLimbGains.from_dict(summary["gains"]) if summary else UpperLimbGains.paper()
        r = to.replay_open_loop(up, sol_up, compile=None, feedback_gains=gains)
        replay_rec = {k: r[k] for k in ("dt_s", "integrator", "dynamics", "local_max_joint_gap_rad", "local_max_com_gap_m",
                                        "local_rms_com_gap_m", "local_max_activation_gap", "local_com_gap_m")}
        replay_rec["open_loop"] = {k: r["open_loop"][k] for k in ("time_to_divergence_s", "com_gap_m")}
        replay_rec["stabilised"] = {k: r["stabilised"][k] for k in ("max_com_gap_m", "final_com_gap_m",
                                                                    "mean_extra_effort_N", "com_gap_m")}
        replay_rec["optimal_mean_effort_N"] = sol_up.mean_effort_N

    # the dynamic activation map, fitted and run as a fourth controller
    dmap_rec = None
    if dynamic_map and samples:
        dmap = to.fit_dynamic_activation_map(samples, muscles.names, degree=3)
        dmap_path = subject_dir / f"dynamic_activation_map{suffix}.json"
        atomic_write_json(dmap_path, dmap.to_dict())
        dmap_rec = {"fit": dmap.fit, "domain": dmap.domain, "file": str(dmap_path)}
        if summary:
            try:
                from posturemap.protocol import ProtocolContext, spec_from_artifacts, tracking_error
                from posturemap.upper_limb import UpperLimbGains
                ctx = ProtocolContext.get(spec_from_artifacts(subject_dir))
                sim = ctx.simulator(UpperLimbGains.from_dict(summary["gains"]))
                efforts["dynamic_map"], dmap_rec["tracking_rms_m"] = {}, {}
                for target in targets:
                    res = sim.run(to.DynamicActivationFollower(dmap), ctx.command(target), label=f"dynamic_map/{target}")
                    efforts["dynamic_map"][target] = res.metrics["mean_effort_N"]
                    dmap_rec["tracking_rms_m"][target] = tracking_error(res, timing.window)["rms_m"]
                    res.save(out / f"dynamic_map_{target}.npz")
            except (FileNotFoundError, ValueError, RuntimeError) as exc:
                notes.append(f"dynamic activation map not simulated: {exc}")
        else:
            notes.append("dynamic activation map fitted but not simulated: no posture-shift artifacts")

    # table and figure
    rows, header = [], ["target", "optimal_N", "optimal_converged"]
    for key, _ in CONTROLLERS:
        header += [f"{key}_N", f"{key}_percent_of_possible"]
    for target in targets:
        rec = per_target[target]
        e_opt = rec["bound"]["mean_effort_N"]
        row = [TARGET_LABELS[target], e_opt, rec["bound"]["converged"]]
        e_ul = efforts.get("ul_alone", {}).get(target)
        for key, _ in CONTROLLERS:
            e = efforts.get(key, {}).get(target)
            pct = (100.0 * (e_ul - e) / (e_ul - e_opt)) if (e is not None and e_ul is not None and e_ul > e_opt) else None
            row += ["" if e is None else e, "" if pct is None else pct]
        rows.append(row)
    csv = atomic_write_csv(results / f"trajopt_lower_bound{suffix}.csv", header, rows)
    png = results / f"trajopt_lower_bound{suffix}.png"
    _figure(png, per_target, efforts, targets)
    for rec in per_target.values():
        rec.pop("_solutions")
    tracking = {c: v for c, v in (summary.get("tracking_rms_m", {}) if summary else {}).items()}
    if dmap_rec and "tracking_rms_m" in dmap_rec:
        tracking["dynamic_map"] = dmap_rec["tracking_rms_m"]
    report = {"schema": "posturemap.trajopt_lower_bound", "schema_version": 1, "endpoints": endpoints,
              "tracking_rms_m": tracking, "timing": dataclasses.asdict(timing),
              "intervals": intervals, "weights": dataclasses.asdict(template.weights),
              "com_tolerance_m": template.com_tolerance, "targets": per_target, "controller_efforts_N": efforts,
              "replay_forward_up": replay_rec, "dynamic_activation_map": dmap_rec, "notes": notes, "log": log,
              "wall_time_s": time.perf_counter() - t_start}
    js = atomic_write_json(results / f"trajopt_lower_bound{suffix}.json", report)
    md = atomic_write_text(results / f"trajopt_lower_bound{suffix}.md", _markdown(report, header, rows))
    return [png, csv, md, js]


def _figure(path, per_target, efforts, targets):
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(12, 4.5))
    keys = [k for k, _ in CONTROLLERS if k in efforts] + ["optimal"]
    labels = dict(CONTROLLERS, optimal="optimal (trajopt)")
    width = 0.8 / len(keys)
    x = np.arange(len(targets))
    for i, k in enumerate(keys):
        vals = [per_target[t]["bound"]["mean_effort_N"] if k == "optimal" else efforts[k].get(t, np.nan) for t in targets]
        ax.bar(x + (i - (len(keys) - 1) / 2) * width, vals, width, color=COLORS[k], label=labels[k])
    ax.set_xticks(x, [TARGET_LABELS[t] for t in targets])
    ax.set_ylabel("mean UL effort, 0.25-30 s (N)")
    ax.set_title("Upper-limb effort: controllers and the optimum", fontsize=9)
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.08), ncol=3)
    ctrl = [k for k in keys if k not in ("ul_alone", "optimal")]
    width2 = 0.8 / max(1, len(ctrl))
    for i, k in enumerate(ctrl):
        vals = []
        for t in targets:
            e_ul, e, e_opt = efforts.get("ul_alone", {}).get(t), efforts[k].get(t), per_target[t]["bound"]["mean_effort_N"]
            vals.append(100.0 * (e_ul - e) / (e_ul - e_opt) if None not in (e_ul, e) and e_ul > e_opt else np.nan)
        ax2.bar(x + (i - (len(ctrl) - 1) / 2) * width2, vals, width2, color=COLORS[k], label=labels[k])
    ax2.axhline(100, color=COLORS["optimal"], lw=1, ls="--", label="optimum (100 %)")
    ax2.axhline(0, color="0.3", lw=0.8)
    ax2.set_xticks(x, [TARGET_LABELS[t] for t in targets])
    ax2.set_ylabel("% of the possible reduction achieved")
    ax2.set_title("100 (E_UL alone - E) / (E_UL alone - E_optimal)", fontsize=9)
    ax2.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.08), ncol=3)
    savefig(fig, path)


def _fmt(v, nd=1):
    return "-" if v in ("", None) or (isinstance(v, float) and not np.isfinite(v)) else (
        f"{v:.{nd}f}" if isinstance(v, (float, np.floating)) else str(v))


def _markdown(report, header, rows) -> str:
    lines = ["# The least upper-limb effort of the five posture shifts (trajectory optimisation)", "",
             "Mean UL effort over 0.25-30 s (N; sum over the shoulders of |force|, the simulator's measure) and the "
             "percent of the possible reduction each controller achieves, 100 (E_UL alone - E) / (E_UL alone - "
             "E_optimal).  The optimum: static holds of the end postures + optimal 6-s ramps between them "
             f"(excitations and shoulder forces free, CoM within {report['com_tolerance_m'] * 1000:.0f} mm of the "
             f"commanded ramp, {report['intervals']} intervals, direct collocation, IPOPT); end postures: "
             + ("the least-effort hold postures at the neutral and target CoM (the protocol's optimum)."
                if report["endpoints"] == "least-effort" else
                "seed 002's posture optimisation at the neutral and target CoM (the grid's method; the postures the "
                "UL command steers to).")
             + "  Every solve's status is in the second table and in the JSON.", "",
             "| shift | optimum | " + " | ".join(f"{lab} (N, % of possible)" for _, lab in CONTROLLERS) + " |",
             "|---|---|" + "---|" * len(CONTROLLERS)]
    for r in rows:
        cells = [f"{_fmt(r[3 + 2 * i])} ({_fmt(r[4 + 2 * i], 0)} %)" if r[3 + 2 * i] != "" else "missing"
                 for i in range(len(CONTROLLERS))]
        lines.append(f"| {r[0]} | {_fmt(r[1], 2)}{'' if r[2] else ' (NOT CONVERGED)'} | " + " | ".join(cells) + " |")
    lines += ["", "## The optimum, piece by piece", "",
              "| shift | hold at neutral (N) | hold at target (N) | up-ramp mean (N) | back-ramp mean (N) | up: status, "
              "iterations, s | back: status, iterations, s |", "|---|---|---|---|---|---|---|"]
    for t, rec in report["targets"].items():
        b, up, bk = rec["bound"], rec["up"], rec["back"]
        lines.append(f"| {TARGET_LABELS[t]} | {b['hold_effort_start_N']:.2f} | {b['hold_effort_target_N']:.2f} | "
                     f"{up['mean_effort_N']:.2f} | {bk['mean_effort_N']:.2f} | {up['status']}, {up['iterations']}, "
                     f"{up['solve_time_s']:.0f} | {bk['status']}, {bk['iterations']}, {bk['solve_time_s']:.0f} |")
    if any("mesh" in rec for rec in report["targets"].values()):
        lines += ["", "## Mesh check (up-ramps, interval halved)", "",
                  "| shift | ramp objective N -> 2N | change | ramp effort change | protocol effort N -> 2N (N) | change |",
                  "|---|---|---|---|---|---|"]
        for t, rec in report["targets"].items():
            m = rec.get("mesh")
            if m:
                lines.append(f"| {TARGET_LABELS[t]} | {m['ramp_objective'][0]:.4f} -> {m['ramp_objective'][1]:.4f} | "
                             f"{100 * m['ramp_objective_change']:.1f} % | {100 * m['ramp_effort_change']:.1f} % | "
                             f"{m['protocol_effort_N'][0]:.4f} -> {m['protocol_effort_N'][1]:.4f} | "
                             f"{100 * m['protocol_effort_change']:.2f} % ({1000 * m['protocol_effort_change_N']:.1f} mN) |")
        lines += ["", "The ramp optimum alone is mesh-sensitive: it uses almost no UL force until the last "
                  "intervals, then moves quickly into the target posture (the trunk at up to about 0.6 rad/s in the "
                  "forward shift) while the shoulder force rises to the hold's; the finer the mesh, the shorter this "
                  "final transient and the smaller its cost.  The protocol's effort, dominated by the holds, is what "
                  "the table reports; its change is given in N too, as the lateral optima are nearly zero."]
    rp = report.get("replay_forward_up")
    if rp:
        ol, st = rp["open_loop"], rp["stabilised"]
        lines += ["", "## Replay of the forward up-ramp in the simulator's dynamics", "",
                  f"* interval by interval from the optimal nodes (the transcription's defect): CoM gap max "
                  f"{1000 * rp['local_max_com_gap_m']:.2f} mm, RMS {1000 * rp['local_rms_com_gap_m']:.2f} mm; joint gap "
                  f"max {np.degrees(rp['local_max_joint_gap_rad']):.2f} deg; activation gap max "
                  f"{rp['local_max_activation_gap']:.3f}",
                  f"* open loop over the whole ramp: the CoM leaves the optimum by > 1 cm after "
                  f"{_fmt(ol['time_to_divergence_s'], 2)} s (standing is unstable; open-loop errors grow)",
                  f"* excitations open loop, shoulder forces = optimal + the protocol's UL PD on the deviation: CoM gap max "
                  f"{_fmt(1000 * st['max_com_gap_m'] if st['max_com_gap_m'] is not None else None, 2)} mm, the PD adds "
                  f"{st['mean_extra_effort_N']:.1f} N mean (the optimum: {rp['optimal_mean_effort_N']:.2f} N)"]
    if report.get("tracking_rms_m"):
        lines += ["", "## CoM tracking of the controllers (RMS over 0.25-30 s, mm)", "",
                  "The optimum keeps the CoM within "
                  f"{report['com_tolerance_m'] * 1000:.0f} mm (per axis) of the commanded ramp at every node; a "
                  "controller that tracks worse performs a looser task.", "",
                  "| condition | " + " | ".join(TARGET_LABELS[t] for t in report["targets"]) + " |",
                  "|---|" + "---|" * len(report["targets"])]
        for c, d in report["tracking_rms_m"].items():
            lines.append(f"| {c} | " + " | ".join(_fmt(1000 * d[t] if d.get(t) is not None else None)
                                                 for t in report["targets"]) + " |")
    dm = report.get("dynamic_activation_map")
    if dm:
        lines += ["", "## Dynamic activation map", "",
                  f"Optimal activations fitted to CoM position (cubic, seed 002's basis) and velocity (linear): "
                  f"{dm['fit']['n_samples']} samples, mean RMSE {dm['fit']['mean_rmse']:.3f}, max error "
                  f"{dm['fit']['max_abs_error']:.3f}."]
    if report["notes"]:
        lines += ["", "## Missing or incomplete", ""] + [f"* {n}" for n in report["notes"]]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--results", type=Path, default=Path("results"))
    ap.add_argument("--subject", default="audu2014")
    ap.add_argument("--intervals", type=int, default=40)
    ap.add_argument("--no-mesh-check", action="store_true")
    ap.add_argument("--no-replay", action="store_true")
    ap.add_argument("--no-dynamic-map", action="store_true")
    ap.add_argument("--endpoints", default="least-effort", choices=["least-effort", "posture-optimisation"])
    a = ap.parse_args()
    print(main(a.results, a.results / a.subject, intervals=a.intervals, mesh_check=not a.no_mesh_check,
               replay=not a.no_replay, dynamic_map=not a.no_dynamic_map, endpoints=a.endpoints))
