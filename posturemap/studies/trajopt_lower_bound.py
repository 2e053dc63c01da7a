"""The least upper-limb effort of seed 002's five posture shifts, beside the controllers' (trajectory optimisation).

Draws what the lower-bound stage (:mod:`posturemap.pipeline.lower_bound`, ``posturemap trajopt``) computed: for each
shift the optimum (static holds + optimal ramps, mesh refined until halving changes it < 1 %) beside upper
limbs alone, baseline, posture follower, ANN acceleration feedback (seed 000's controller, with and without
its deadband) and the dynamic activation map, as mean UL effort and as "percent of the possible reduction
achieved" = 100 (E_UL alone - E) / (E_UL alone - E_optimal); the mesh refinement, the replay of the forward
up-ramp in the simulator's dynamics and the CoM tracking of every condition.

Reads ``<subject>/lower_bound[_<endpoints>].json``; writes
``comparisons/trajopt_lower_bound[_<endpoints>].png/.csv/.md`` (it compares the controllers of both seeds).
"""

from pathlib import Path

import numpy as np

from posturemap.infra.artifacts import atomic_write_csv, atomic_write_text
from posturemap.simulation.protocol import TARGET_LABELS

from ._common import comparison_path, plt, read_stage, run_as_script, savefig, write_comparison, write_figure_caption

CONTROLLERS = (("ul_alone", "UL alone"), ("baseline", "baseline"), ("posture_follower", "posture follower"),
               ("ann_feedback", "ANN feedback"), ("ann_feedback_no_deadband", "ANN feedback, no deadband"),
               ("dynamic_map", "dynamic activation map"), ("combined", "combined (follower + feedback)"))
COLORS = {"ul_alone": "tab:red", "baseline": "tab:blue", "posture_follower": "k", "ann_feedback": "tab:purple",
          "ann_feedback_no_deadband": "plum", "dynamic_map": "tab:orange", "combined": "tab:cyan",
          "optimal": "tab:green"}


def main(results: Path, subject_dir: Path, endpoints: str = "least-effort") -> list[Path]:
    results, subject_dir = Path(results), Path(subject_dir)
    suffix = "" if endpoints == "least-effort" else f"_{endpoints}"
    rep = read_stage(subject_dir / f"lower_bound{suffix}.json", "trajectory-optimisation (posturemap trajopt)")
    targets = list(rep["targets"])
    efforts, pct = rep["controller_efforts_N"], rep["percent_of_possible"]
    header = ["target", "optimal_N", "optimal_converged", "protocol_mesh_check_passed"]
    for key, _ in CONTROLLERS:
        header += [f"{key}_N", f"{key}_percent_of_possible"]
    rows = []
    for t in targets:
        rec = rep["targets"][t]
        pm = rec.get("protocol_mesh_check")
        row = [TARGET_LABELS[t], rec["bound"]["mean_effort_N"], rec["bound"]["converged"], pm["passed"] if pm else ""]
        for key, _ in CONTROLLERS:
            e, p = efforts.get(key, {}).get(t), pct.get(key, {}).get(t)
            row += ["" if e is None else e, "" if p is None else p]
        rows.append(row)
    csv = atomic_write_csv(comparison_path(results, f"trajopt_lower_bound{suffix}.csv"), header, rows)
    png = comparison_path(results, f"trajopt_lower_bound{suffix}.png")
    _figure(png, rep, targets)
    cap = write_figure_caption(png, "Least upper-limb effort of the five posture shifts (trajectory "
                               f"optimisation, {endpoints} end postures) beside every controller, and the percent of the "
                               "possible reduction each achieves")
    md = atomic_write_text(comparison_path(results, f"trajopt_lower_bound{suffix}.md"), _markdown(rep, rows, endpoints))
    written = [png, csv, md, cap]
    if endpoints == "least-effort":
        written.append(write_comparison(results, "trajopt_lower_bound", _comparison_rows(rep)))
    return written


def _comparison_rows(rep) -> list[dict]:
    pct = rep["percent_of_possible"]

    def span(c):
        v = [x for x in pct.get(c, {}).values() if x is not None]
        return f"{min(v):.0f} to {max(v):.0f} %" if v else "not computed"
    opt = [r["bound"]["mean_effort_N"] for r in rep["targets"].values()]
    return [
        {"seed": "002", "item": "least UL effort of a posture shift (any stimulation; trajectory optimisation)",
         "paper": "not computed (maps from static information only)",
         "ours": f"{min(opt):.2f}-{max(opt):.2f} N over the {len(opt)} shifts",
         "note": "our extension; holds + optimal ramps, mesh refined"},
        {"seed": "002", "item": "posture follower: percent of the possible UL-effort reduction",
         "paper": "not computed", "ours": span("posture_follower"), "note": "100 (E_UL - E) / (E_UL - E_opt)"},
        {"seed": "000", "item": "ANN acceleration feedback in seed 002's posture shifts: percent of the possible",
         "paper": "not tested (perturbation rejection only)", "ours": span("ann_feedback"),
         "note": "seed 000's controller and deadband, the protocol's UL gains"},
    ]


def _figure(path, rep, targets):
    efforts, pct = rep["controller_efforts_N"], rep["percent_of_possible"]
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(13, 4.8))
    keys = [k for k, _ in CONTROLLERS if efforts.get(k)] + ["optimal"]
    labels = dict(CONTROLLERS, optimal="optimal (trajopt)")
    width = 0.85 / len(keys)
    x = np.arange(len(targets))
    for i, k in enumerate(keys):
        vals = [rep["targets"][t]["bound"]["mean_effort_N"] if k == "optimal" else efforts[k].get(t, np.nan)
                for t in targets]
        ax.bar(x + (i - (len(keys) - 1) / 2) * width, vals, width, color=COLORS[k], label=labels[k])
    ax.set_xticks(x, [TARGET_LABELS[t] for t in targets])
    ax.set_ylabel("mean UL effort, 0.25-30 s (N)")
    ax.set_title("Upper-limb effort: controllers and the optimum", fontsize=9)
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.08), ncol=4)
    ctrl = [k for k in keys if k not in ("ul_alone", "optimal")]
    width2 = 0.85 / max(1, len(ctrl))
    for i, k in enumerate(ctrl):
        vals = [np.nan if pct.get(k, {}).get(t) is None else pct[k][t] for t in targets]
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


def _markdown(rep, rows, endpoints) -> str:
    s = rep["settings"]
    lines = ["# The least upper-limb effort of the five posture shifts (trajectory optimisation)", "",
             "Mean UL effort over 0.25-30 s (N; sum over the shoulders of |force|, the simulator's measure) and the "
             "percent of the possible reduction each controller achieves, 100 (E_UL alone - E) / (E_UL alone - "
             "E_optimal).  The optimum: static holds of the end postures + optimal 6-s ramps between them "
             f"(excitations and shoulder forces free, CoM within {rep['com_tolerance_m'] * 1000:.0f} mm of the "
             f"commanded ramp, direct collocation on {s['intervals']} intervals"
             + (f", refined adaptively (up to {s['refine_rounds']} rounds)" if s["refine_rounds"] else "")
             + ", IPOPT; the mesh check below); end postures: "
             + ("the least-effort hold postures at the neutral and target CoM (the protocol's optimum)."
                if endpoints == "least-effort" else
                "seed 002's posture optimisation at the neutral and target CoM (the grid's method; the postures the "
                "UL command steers to).")
             + "  The controllers: the protocol stage's runs, with the gain search's UL gains; the ANN feedback is "
               "seed 000's controller (its map and network built for this subject, simulated) in the same protocol.",
             "", "| shift | optimum | " + " | ".join(f"{lab} (N, % of possible)" for _, lab in CONTROLLERS) + " |",
             "|---|---|" + "---|" * len(CONTROLLERS)]
    for r in rows:
        cells = [f"{_fmt(r[4 + 2 * i])} ({_fmt(r[5 + 2 * i], 0)} %)" if r[4 + 2 * i] != "" else "missing"
                 for i in range(len(CONTROLLERS))]
        flags = ("" if r[2] else " (NOT CONVERGED)") + ("" if r[3] in (True, "") else " (mesh check: see below)")
        lines.append(f"| {r[0]} | {_fmt(r[1], 2)}{flags} | " + " | ".join(cells) + " |")
    lines += ["", "## The optimum, piece by piece", "",
              "| shift | hold at neutral (N) | hold at target (N) | up-ramp mean (N) | back-ramp mean (N) | up: status, "
              "iterations, s, intervals | back: status, iterations, s, intervals |", "|---|---|---|---|---|---|---|"]
    for t, rec in rep["targets"].items():
        b, up, bk = rec["bound"], rec["up"], rec["back"]
        if rec.get("mirror_of"):
            how = [f"mirror image of {TARGET_LABELS[rec['mirror_of']]} ({r['status']}; constraints within "
                   f"{r['max_constraint_violation']:.0e}), {r['n_intervals']}" for r in (up, bk)]
        else:
            how = [f"{r['status']}, {r['iterations']}, {r['solve_time_s']:.0f}, {r['n_intervals']}" for r in (up, bk)]
        lines.append(f"| {TARGET_LABELS[t]} | {b['hold_effort_start_N']:.2f} | {b['hold_effort_target_N']:.2f} | "
                     f"{up['mean_effort_N']:.2f} | {bk['mean_effort_N']:.2f} | {how[0]} | {how[1]} |")
    if any(rec["mesh"] for rec in rep["targets"].values()):
        refine = s["refine_rounds"] > 0
        lines += ["", "## Mesh check" + (" and refinement" if refine else ""), "",
                  "The protocol's optimum (the number above) with every ramp's intervals halved; passed: both solves "
                  f"converged and it changed by < {100 * s['mesh_threshold']:.0f} %.", "",
                  "| shift | protocol optimum, mesh -> halved (N) | change | result | largest effect on a percent of "
                  "the possible (points) |", "|---|---|---|---|---|"]
        for t, rec in rep["targets"].items():
            pm = rec.get("protocol_mesh_check")
            if pm:
                lines.append(f"| {TARGET_LABELS[t]} | {pm['mean_effort_N'][0]:.4f} -> {pm['mean_effort_N'][1]:.4f} | "
                             f"{100 * pm['relative_change']:.2f} % ({1000 * pm['change_N']:.2f} mN) | "
                             f"{'passed' if pm['passed'] else 'NOT PASSED'} | "
                             f"{max(pm.get('percent_of_possible_change_pp', {}).values(), default=float('nan')):.3f} |")
        lines += ["", "Each ramp alone (objective = mean UL effort + the excitation and regularisation terms)"
                  + (": each round solves the ramp on its mesh and on the halved mesh; the intervals where the halving "
                     "moved the objective most (those carrying 80 % of the change) are cut for the next round." if refine
                     else "; refinement rounds: 0 (`posturemap trajopt --refine-rounds N` refines adaptively)."), "",
                  "| ramp | rounds: intervals (objective change, effort change) | smallest interval (ms) | result | "
                  "check solve (iterations, s) |", "|---|---|---|---|---|"]
        for t, rec in rep["targets"].items():
            for name, m in rec["mesh"].items():
                steps = "; ".join(f"{r['n_intervals'][0]} ({100 * r['relative_change_objective']:.1f} %, "
                                  f"{100 * r['relative_change_effort']:.1f} %)" for r in m["rounds"])
                last = m["rounds"][-1]
                lines.append(f"| {TARGET_LABELS[t]} {name} | {steps} | {1e3 * last['smallest_interval_s']:.0f} | "
                             f"{'passed' if m['passed'] else 'not passed' + ('' if s['refine_rounds'] == 0 else ': ' + m['stopped'])}"
                             f"{' (mirror of ' + TARGET_LABELS[m['mirror_of']] + ')' if m.get('mirror_of') else ''} | "
                             f"{last['solve_time_s'][1]:.0f} s |")
        lines += ["", "A ramp alone is mesh-sensitive: its optimum uses almost no UL force until the last intervals, "
                  "then moves quickly into the target posture while the shoulder force rises to the hold's; the finer "
                  "the mesh, the shorter this final transient and the smaller its cost (docs/methods/trajectory-optimisation.md: the refinement "
                  "experiment).  The protocol's optimum, "
                  "dominated by the holds, is what the table reports."]
    rp = rep.get("replay_forward_up")
    if rp:
        ol, st = rp["open_loop"], rp["stabilised"]
        lines += ["", f"## Replay of the forward up-ramp ({rp['n_intervals']} intervals) in the simulator's dynamics", "",
                  f"* interval by interval from the optimal nodes (the transcription's defect): CoM gap max "
                  f"{1000 * rp['local_max_com_gap_m']:.2f} mm, RMS {1000 * rp['local_rms_com_gap_m']:.2f} mm; joint gap "
                  f"max {np.degrees(rp['local_max_joint_gap_rad']):.2f} deg; activation gap max "
                  f"{rp['local_max_activation_gap']:.3f}",
                  f"* open loop over the whole ramp: the CoM leaves the optimum by > 1 cm after "
                  f"{_fmt(ol['time_to_divergence_s'], 2)} s (standing is unstable; open-loop errors grow)",
                  f"* excitations open loop, shoulder forces = optimal + the protocol's UL PD on the deviation: CoM gap max "
                  f"{_fmt(1000 * st['max_com_gap_m'] if st['max_com_gap_m'] is not None else None, 2)} mm, the PD adds "
                  f"{st['mean_extra_effort_N']:.1f} N mean (the optimum: {rp['optimal_mean_effort_N']:.2f} N)"]
    if rep.get("tracking_rms_m"):
        lines += ["", "## CoM tracking of the controllers (RMS over 0.25-30 s, mm)", "",
                  f"The optimum keeps the CoM within {rep['com_tolerance_m'] * 1000:.0f} mm (per axis) of the commanded "
                  "ramp at every node; a controller that tracks worse performs a looser task.", "",
                  "| condition | " + " | ".join(TARGET_LABELS[t] for t in rep["targets"]) + " |",
                  "|---|" + "---|" * len(rep["targets"])]
        for c, d in rep["tracking_rms_m"].items():
            lines.append(f"| {c} | " + " | ".join(_fmt(1000 * d[t] if d.get(t) is not None else None)
                                                 for t in rep["targets"]) + " |")
    dm = rep.get("dynamic_activation_map")
    if dm:
        lines += ["", "## Dynamic activation map", "",
                  f"Optimal activations fitted to CoM position (cubic, seed 002's basis) and velocity (linear): "
                  f"{dm['fit']['n_samples']} samples, mean RMSE {dm['fit']['mean_rmse']:.3f}, max error "
                  f"{dm['fit']['max_abs_error']:.3f}."]
    if rep["notes"]:
        lines += ["", "## Missing or incomplete", ""] + [f"* {n}" for n in rep["notes"]]
    lines += ["", f"Stage wall time {rep['wall_time_s']:.0f} s (solves reused from earlier runs count ~0 s)."]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    run_as_script(main, __doc__, "audu2014")
