"""Seed 002, Figures 6-10: forward simulations of the five posture shifts under the three conditions.

Reads the 15 simulations of the posture-shift stage (``<subject>/simulations/*.npz``,
``protocol_summary.json``; run by posturemap.pipeline.run_shift_stages with the gains of the gain
search) and the joint-angle map, and writes into ``<study>/figures/``:

* ``fig6_com_paths.png/.csv``       CoM paths in the transverse plane, actual vs commanded
* ``fig7_com_histories.png/.csv``   AP and ML CoM histories, forward/left/left-diagonal, posture follower
* ``fig8_joint_angles.png/.csv``    joint-angle histories of the forward shift vs the map's angles
* ``fig9_effort.png/.csv``          upper-limb effort histories
* ``fig10_percent_difference.png/.csv``  Eq. 15 for every pair of conditions
* ``posture_shift.html``            meshcat animation of the forward shift with the posture follower

and ``<study>/tables/posture_shifts.md`` (our percent reductions beside the paper's, the differences explained).
"""

from functools import partial
from pathlib import Path

from posturemap.infra.artifacts import atomic_write_csv, atomic_write_text, read_json
from posturemap.model.standing import human_model
from posturemap.model.viewer import write_static_html
from posturemap.posture.polymap import load_map
from posturemap.pipeline.folders import subject_source
from posturemap.simulation.protocol import (CONDITIONS, CONDITION_LABELS, EQ15_MEAN_LABELS, PAIRS, TARGETS,
                                           TARGET_LABELS, Eq15Mean, ShiftTiming, steady_effort)
from posturemap.simulation.simulator import SimulationResult
import numpy as np

from ._common import (figure_path, plt, pretty_joint, run_as_script, savefig, table_path, write_comparison,
                      write_figure_caption)
from posturemap.simulation.shift_phases import compare_phases

from ._shift_explanations import _facts, _why


COLORS = {"ul_alone": "tab:red", "baseline": "tab:blue", "posture_follower": "k"}


# seed 002's published numbers (Audu et al. 2014, Results and Figure 10), quoted once for every table
PAPER = {"follower_vs_ul": "-50 %", "follower_vs_baseline": "-34 %", "baseline_vs_ul": "-32 %",
         "steady_ul_alone": "90-100 N", "steady_stimulated": "40-50 N"}


# drawn with meshcat (ZMQ): runs in the reproducing process, not a forked worker (pipeline.reproduce)
IN_PROCESS = True

def load_runs(subject_dir: Path) -> dict:
    folder = subject_dir / "simulations"
    return {(c, t): SimulationResult.load(folder / f"{c}_{t}.npz") for c in CONDITIONS for t in TARGETS}


def main(results: Path, subject_dir: Path) -> list[Path]:
    results, subject_dir = Path(results), Path(subject_dir)
    path = subject_dir / "protocol_summary.json"
    if not path.exists():
        raise FileNotFoundError(f"{path} is missing: run the posture-shift stage first (posturemap reproduce)")
    summary = read_json(path)
    runs = load_runs(subject_dir)
    study, out = subject_dir.name, partial(figure_path, results, subject_dir.name)   # out(name): a figure's path
    written = []
    written += fig6(out, runs)
    written += fig7(out, runs)
    written += fig8(out, runs, subject_dir)
    written += fig9(out, runs)
    written += fig10(out, summary)
    written.append(table(table_path(results, study, "posture_shifts.md"), summary, runs, subject_dir))
    written.append(animation(out, subject_dir, runs[("posture_follower", "forward")]))
    cmp_rows = [{**r, "item": f"Figs. 6-10: {r['item']}"} for r in _comparison_rows(summary, runs)]
    written.append(write_comparison(results, "fig6_10_posture_shifts", cmp_rows))
    written += [write_figure_caption(out(png), cap) for png, cap in CAPTIONS.items()]
    return written


CAPTIONS = {
    "fig6_com_paths.png": "Seed 002, Figure 6: actual (solid) and commanded (dashed) CoM paths of the five shifts, "
                          "(a) UL effort alone, (b) baseline stimulation, (c) posture follower (ours).",
    "fig7_com_histories.png": "Seed 002, Figure 7: AP (top) and ML (bottom) CoM histories of the forward, left and "
                              "left-diagonal shifts with the posture follower (bold), commanded dashed (ours).",
    "fig8_joint_angles.png": "Seed 002, Figure 8: joint angles in the forward shift under the three conditions beside "
                             "the CoM-joint angle map's commanded angles (ours; right side and trunk).",
    "fig9_effort.png": "Seed 002, Figure 9: upper-limb effort histories of the five shifts, UL alone, baseline "
                       "stimulation and posture follower (ours).",
    "fig10_percent_difference.png": "Seed 002, Figure 10: percent difference in mean UL effort (Eq. 15, 0.25-30 s; "
                                    "> 0 = less effort) for every pair of conditions and shift, then both means over the shifts: the mean of "
                                    "the per-shift percentages (as the paper's) and the percentage of the mean efforts (ours).",
}


def _lr_note(f) -> str:
    """The left shift's mean effort per phase, follower against baseline (the phases it wins and loses)."""
    B, F = f["baseline"]["left_phases"], f["posture_follower"]["left_phases"]
    cmp = compare_phases(B, F)
    d = cmp["difference_N"]
    return ("left shift (the right one is its mirror image), follower minus baseline per phase: "
            + ", ".join(f"{p} {d[p]:+.0f} N" for p in d) + " (posture_shifts.md)")


# the short names of the two means of Eq. 15 over the shifts, for tables
MEAN_SHORT = {Eq15Mean.OF_PERCENTAGES: "mean of the per-shift %", Eq15Mean.OF_EFFORTS: "% of the mean efforts"}


def _both_means(pd, ref, other) -> str:
    """Both means of Eq. 15 over the shifts of ``other`` against ``ref``, labelled (``pd``: changes, keyed by
    (reference, other, target))."""
    return "; ".join(f"{pd[(ref, other, str(k))]:+.0f} % ({MEAN_SHORT[k]})" for k in Eq15Mean)


def _comparison_rows(summary, runs) -> list[dict]:
    """Every number seed 002 publishes about Figures 6-10, beside ours (reductions as changes: -50 % = half)."""
    pd = {(r["reference"], r["other"], r["target"]): -r["percent_difference"] for r in summary["percent_differences"]}

    def ch(ref, other, targets):                  # our change in mean effort, other vs ref, per shift
        return ", ".join(f"{TARGET_LABELS[t]} {pd[(ref, other, t)]:+.0f} %" for t in targets)

    steady = {c: float(np.mean([steady_effort(runs[(c, t)], 2.0, 5.0) for t in TARGETS])) for c in CONDITIONS}
    fw_diag, lr = ("forward", "left_diagonal", "right_diagonal"), ("left", "right")
    vs_ul = [pd[("ul_alone", c, t)] for c in ("baseline", "posture_follower") for t in TARGETS]
    eff = summary["efforts_N"]
    asym = max(abs(eff[c][a] - eff[c][b]) for c in CONDITIONS for a, b in (("left", "right"),
                                                                          ("left_diagonal", "right_diagonal")))
    over = {c: _overshoot_cm(runs[(c, "left_diagonal")]) for c in CONDITIONS}
    trk = summary["tracking_rms_m"]
    fwd = runs[("posture_follower", "forward")]
    names = fwd.meta["joint_names"]
    span = {n: float(np.ptp(np.degrees(fwd.z[:, 6 + j]))) for j, n in enumerate(names)}
    top = sorted(span, key=span.get, reverse=True)[:3]
    tm = summary["timing"]
    f = _facts(runs, ShiftTiming(**summary["timing"]))
    why_base = (f"without stimulation our knees flex to {f['ul_alone']['knee_deg_at_5s']:.0f} deg within 5 s (the published "
                "passive knee moment flexes a straight knee; nothing extends it) and the arms carry the body; the "
                "baseline holds the knees straight (posture_shifts.md)")
    why_fw = (f"forward dwell: follower {f['posture_follower']['fwd_dwell_effort_N']:.0f} N with knees at "
              f"{f['posture_follower']['fwd_dwell_knee_deg']:.1f} deg, baseline {f['baseline']['fwd_dwell_effort_N']:.0f} N "
              f"at {f['baseline']['fwd_dwell_knee_deg']:.1f} deg (posture_shifts.md)")
    return [
        {"seed": "002", "item": "change in mean UL effort, posture follower vs UL alone (mean of 5 shifts)",
         "paper": PAPER["follower_vs_ul"], "ours": _both_means(pd, 'ul_alone', 'posture_follower'), "note": why_fw},
        {"seed": "002", "item": "change in mean UL effort, posture follower vs baseline (mean of 5 shifts)",
         "paper": PAPER["follower_vs_baseline"], "ours": _both_means(pd, 'baseline', 'posture_follower'), "note": why_fw},
        {"seed": "002", "item": "change in mean UL effort, baseline vs UL alone (mean of 5 shifts)",
         "paper": PAPER["baseline_vs_ul"], "ours": _both_means(pd, 'ul_alone', 'baseline'), "note": why_base},
        {"seed": "002", "item": "both controllers vs UL alone (abstract; Discussion: 'more than half')",
         "paper": "beyond -50 % (more than halved)",
         "ours": f"mean of 5 shifts: baseline {_both_means(pd, 'ul_alone', 'baseline')}, follower "
         f"{_both_means(pd, 'ul_alone', 'posture_follower')}; steady at neutral: baseline "
         f"{100 * (steady['baseline'] / steady['ul_alone'] - 1):+.0f} %, follower "
         f"{100 * (steady['posture_follower'] / steady['ul_alone'] - 1):+.0f} %", "note": why_base},
        {"seed": "002", "item": "steady UL effort at neutral (2-5 s), UL alone", "paper": PAPER["steady_ul_alone"],
         "ours": f"{steady['ul_alone']:.1f} N", "note": why_base},
        {"seed": "002", "item": "steady UL effort at neutral (2-5 s), with stimulation", "paper": PAPER["steady_stimulated"],
         "ours": f"baseline {steady['baseline']:.1f} N, follower {steady['posture_follower']:.1f} N",
         "note": f"of which the walker's hand force (torso support) {f['baseline']['hand_force_N']:.1f} N baseline"},
        {"seed": "002", "item": "posture follower vs baseline, forward and diagonal shifts", "paper": "about -34 %",
         "ours": ch("baseline", "posture_follower", fw_diag), "note": why_fw},
        {"seed": "002", "item": "posture follower vs baseline, left and right shifts", "paper": "about -8 %",
         "ours": ch("baseline", "posture_follower", lr),
         "note": _lr_note(f)},
        {"seed": "002", "item": "baseline vs UL alone, forward and diagonal shifts", "paper": "about -20 %",
         "ours": ch("ul_alone", "baseline", fw_diag), "note": why_base},
        {"seed": "002", "item": "both controllers vs UL alone, left and right shifts (controllers equal)",
         "paper": "up to about -50 %", "ours": "baseline " + ch("ul_alone", "baseline", lr) + "; follower "
         + ch("ul_alone", "posture_follower", lr), "note": why_base},
        {"seed": "002", "item": "posture follower vs UL alone, each shift (Discussion)", "paper": "beyond -50 % in all five",
         "ours": ch("ul_alone", "posture_follower", TARGETS), "note": why_fw},
        {"seed": "002", "item": "baseline vs UL alone, range over shifts (Discussion)", "paper": "-20 to -45 %",
         "ours": f"{min(pd[('ul_alone', 'baseline', t)] for t in TARGETS):+.0f} to "
                 f"{max(pd[('ul_alone', 'baseline', t)] for t in TARGETS):+.0f} %", "note": why_base},
        {"seed": "002", "item": "feed-forward control vs UL alone, range over shifts and controllers (Discussion)",
         "paper": "-20 to -50 %", "ours": f"{min(vs_ul):+.0f} to {max(vs_ul):+.0f} %", "note": why_fw},
        {"seed": "002", "item": "left/right asymmetry of mean effort (Figs. 9-10)", "paper": "not exactly symmetric",
         "ours": f"mirror images: largest left-right difference {asym:.1g} N",
         "note": "both our feet are constrained alike; the paper fixed only the right foot fully"},
        {"seed": "002", "item": "CoM tracking (Figs. 6-7)", "paper": "good for all controllers",
         "ours": "RMS over shifts: " + ", ".join(f"{CONDITION_LABELS[c]} {100 * min(trk[c].values()):.1f}-"
                                                 f"{100 * max(trk[c].values()):.1f} cm" for c in CONDITIONS),
         "note": "the arms command 6 shoulder coordinates of an 8-DOF closed chain; the other 2 settle freely"},
        {"seed": "002", "item": "overshoot in the left-diagonal shift (Fig. 6)",
         "paper": "very small, UL alone and baseline only",
         "ours": ", ".join(f"{CONDITION_LABELS[c]} {over[c]:+.1f} cm" for c in CONDITIONS),
         "note": "largest excursion along the shift beyond the commanded 10 cm"},
        {"seed": "002", "item": "joints that carry the forward shift (Fig. 8)", "paper": "mainly the ankle; others "
         "relatively constant", "ours": "largest excursions (follower): " + ", ".join(
             f"{pretty_joint(n)} {span[n]:.1f} deg" for n in top)},
        {"seed": "002", "item": "shift protocol: stabilise, ramp, dwell, ramp back, stabilise",
         "paper": "5 + 6 + 8 + 6 + 5 = 30 s", "ours": " + ".join(f"{tm[k]:g}" for k in
                                                              ("stabilise", "ramp", "dwell", "ramp_back", "stabilise_end"))
         + f" = {summary['config']['duration']:g} s"},
        {"seed": "002", "item": "target distance from neutral", "paper": "10 cm",
         "ours": ", ".join(f"{TARGET_LABELS[t]} {100 * np.hypot(*v):.0f}" for t, v in summary["targets"].items()) + " cm",
         "note": f"diagonals read as '{summary['diagonal']}'"},
        {"seed": "002", "item": "effort averaging window", "paper": "0.25-30 s (Methods; Results: 2.5-30 s)",
         "ours": "{:g}-{:g} s".format(*summary["config"]["effort_window"]),
         "note": "the paper's two windows disagree; we use the Methods'"},
    ]


def _overshoot_cm(res) -> float:
    """Largest CoM excursion along the shift direction beyond the commanded one, cm."""
    d = res.com_command - res.com_command[0]
    u = d[np.argmax(np.linalg.norm(d, axis=1))]
    u = u / np.linalg.norm(u)
    return float(100 * (np.max((res.com[:, :2] - res.com_command[0]) @ u) - np.max(d @ u)))


def _min_span(ax, span):
    """A quantity that does not move: show +/- span/2 around it, not its round-off."""
    lo, hi = ax.get_ylim()
    if hi - lo < span:
        mid = 0.5 * (lo + hi)
        ax.set_ylim(mid - span / 2, mid + span / 2)


def _every(res, period=0.1):
    step = max(1, int(round(period / (res.t[1] - res.t[0]))))
    return slice(None, None, step)


def fig6(out, runs):
    fig, axes = plt.subplots(1, 3, figsize=(13, 4.2), sharex=True, sharey=True)
    rows = []
    for ax, c in zip(axes, CONDITIONS):
        for t in TARGETS:
            r = runs[(c, t)]
            ax.plot(r.com_command[:, 1] * 100, r.com_command[:, 0] * 100, "--", color="0.5", lw=1)
            ax.plot(r.com[:, 1] * 100, r.com[:, 0] * 100, color=COLORS[c], lw=1.3)
            ax.plot(r.com_command[np.argmax(np.linalg.norm(r.com_command - r.com_command[0], axis=1)), 1] * 100,
                    r.com_command[np.argmax(np.linalg.norm(r.com_command - r.com_command[0], axis=1)), 0] * 100,
                    "o", mfc="none", color="0.4")
            for i in range(0, len(r.t), max(1, len(r.t) // 300)):
                rows.append([c, t, r.t[i], r.com[i, 0], r.com[i, 1], r.com_command[i, 0], r.com_command[i, 1]])
        ax.set_title(f"({'abc'[CONDITIONS.index(c)]}) {CONDITION_LABELS[c]}", fontsize=10)
        ax.set_xlabel("ML CoM (cm, left +)")
        ax.set_aspect("equal")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("AP CoM (cm from the heels, anterior +)")
    axes[0].invert_xaxis()
    fig.suptitle("Audu et al. 2014, Fig. 6 (ours): actual (solid) and commanded (dashed) CoM paths", fontsize=10)
    png = out("fig6_com_paths.png")
    savefig(fig, png)
    csv = atomic_write_csv(out("fig6_com_paths.csv"),
                           ["condition", "target", "t_s", "com_x_m", "com_y_m", "command_x_m", "command_y_m"], rows)
    return [png, csv]


def fig7(out, runs):
    shown = ("forward", "left", "left_diagonal")
    fig, axes = plt.subplots(2, 3, figsize=(13, 6), sharex=True)
    rows = []
    for j, t in enumerate(shown):
        for i, (axis, lab) in enumerate(((0, "AP"), (1, "ML"))):
            ax = axes[i, j]
            for c in CONDITIONS:
                r = runs[(c, t)]
                ax.plot(r.t, r.com[:, axis] * 100, color=COLORS[c], lw=1.6 if c == "posture_follower" else 0.8,
                        alpha=1.0 if c == "posture_follower" else 0.5, label=f"actual, {CONDITION_LABELS[c]}")
            r = runs[("posture_follower", t)]
            ax.plot(r.t, r.com_command[:, axis] * 100, "--", color="tab:green", lw=1.2, label="commanded")
            _min_span(ax, 1.0)
            ax.set_ylabel(f"{lab} CoM (cm)")
            ax.grid(alpha=0.3)
            if i == 0:
                ax.set_title(t.replace("_", " "), fontsize=10)
        r = runs[("posture_follower", t)]
        sel = _every(r)
        for k in range(len(r.t))[sel]:
            rows.append([t, r.t[k], r.com[k, 0], r.com[k, 1], r.com_command[k, 0], r.com_command[k, 1]])
    for ax in axes[1]:
        ax.set_xlabel("time (s)")
    axes[0, 0].legend(fontsize=7)
    fig.suptitle("Audu et al. 2014, Fig. 7 (ours): CoM histories with the posture follower (bold); "
                 "other conditions faint", fontsize=10)
    png = out("fig7_com_histories.png")
    savefig(fig, png)
    csv = atomic_write_csv(out("fig7_com_histories.csv"),
                           ["target", "t_s", "com_x_m", "com_y_m", "command_x_m", "command_y_m"], rows)
    return [png, csv]


def fig8(out, runs, subject_dir):
    jmap = load_map(subject_dir / "joint_angle_map.json")
    r0 = runs[("posture_follower", "forward")]
    names = r0.meta["joint_names"]
    shown = [n for n in names if n.endswith("_r")] + ["trunk_flexion", "trunk_bending"]
    cmd = np.array([jmap.evaluate(*np.clip(c, [jmap.domain["x_min"], jmap.domain["y_min"]],
                                           [jmap.domain["x_max"], jmap.domain["y_max"]])) for c in r0.com_command])
    cmd = cmd[:, [list(jmap.output_names).index(n) for n in names]]
    fig, axes = plt.subplots(2, 4, figsize=(14, 6), sharex=True)
    rows = []
    for ax, n in zip(axes.ravel(), shown):
        j = names.index(n)
        for c in CONDITIONS:
            r = runs[(c, "forward")]
            ax.plot(r.t, np.degrees(r.z[:, 6 + j]), color=COLORS[c], lw=1, label=CONDITION_LABELS[c])
        ax.plot(r0.t, np.degrees(cmd[:, j]), color="tab:red", ls="--", lw=1.2, label="map (commanded)")
        _min_span(ax, 1.0)
        ax.set_title(pretty_joint(n), fontsize=9)
        ax.grid(alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("time (s)")
    for ax in axes[:, 0]:
        ax.set_ylabel("angle (deg)")
    axes[0, 0].legend(fontsize=6)
    for k in range(len(r0.t))[_every(r0)]:
        rows.append([r0.t[k]] + [float(np.degrees(runs[(c, "forward")].z[k, 6 + names.index(n)]))
                                 for c in CONDITIONS for n in shown] + [float(np.degrees(cmd[k, names.index(n)]))
                                                                         for n in shown])
    fig.suptitle("Audu et al. 2014, Fig. 8 (ours): joint angles in the forward shift (right side and trunk)",
                 fontsize=10)
    png = out("fig8_joint_angles.png")
    savefig(fig, png)
    header = ["t_s"] + [f"{c}_{n}_deg" for c in CONDITIONS for n in shown] + [f"map_{n}_deg" for n in shown]
    csv = atomic_write_csv(out("fig8_joint_angles.csv"), header, rows)
    return [png, csv]


def fig9(out, runs):
    fig, axes = plt.subplots(1, 5, figsize=(16, 3.8), sharey=True)
    rows = []
    for ax, t in zip(axes, TARGETS):
        for c in CONDITIONS:
            r = runs[(c, t)]
            ax.plot(r.t, r.effort, color=COLORS[c], lw=1, label=CONDITION_LABELS[c])
        ax.set_title(t.replace("_", " "), fontsize=10)
        ax.set_xlabel("time (s)")
        ax.grid(alpha=0.3)
        r = runs[("ul_alone", t)]
        for k in range(len(r.t))[_every(r, 0.05)]:
            rows.append([t, r.t[k]] + [float(runs[(c, t)].effort[k]) for c in CONDITIONS])
    axes[0].set_ylabel("UL effort: sum of |F| at both shoulders (N)")
    axes[0].legend(fontsize=7)
    fig.suptitle("Audu et al. 2014, Fig. 9 (ours): upper-limb effort histories", fontsize=10)
    png = out("fig9_effort.png")
    savefig(fig, png)
    csv = atomic_write_csv(out("fig9_effort.csv"), ["target", "t_s"] + [f"{c}_N" for c in CONDITIONS], rows)
    return [png, csv]


def _pair_label(ref, other):
    return f"{CONDITION_LABELS[other]} vs {CONDITION_LABELS[ref]}"


def fig10(out, summary):
    pdiff = {(r["reference"], r["other"], r["target"]): r for r in summary["percent_differences"]}
    fig, ax = plt.subplots(figsize=(9, 4.5))
    width = 0.27
    columns = list(TARGETS) + [str(k) for k in Eq15Mean]        # the five shifts, then both means, labelled
    x = np.arange(len(columns))
    rows = []
    for k, (ref, other) in enumerate(PAIRS):
        vals = [pdiff[(ref, other, t)]["percent_difference"] for t in columns]
        ax.bar(x + (k - 1) * width, vals, width, label=_pair_label(ref, other))
        for t, v in zip(columns, vals):
            rows.append([ref, other, t, pdiff[(ref, other, t)]["reference_effort_N"],
                         pdiff[(ref, other, t)]["other_effort_N"], v])
    ax.axhline(0, color="k", lw=0.8)
    ax.set_xticks(x, [TARGET_LABELS[t] for t in TARGETS] + ["mean of\nshift %", "% of mean\nefforts"])
    ax.set_ylabel("% difference in mean UL effort (Eq. 15; > 0: less effort)")
    ax.legend(fontsize=8)
    ax.grid(axis="y", alpha=0.3)
    ax.set_title("Audu et al. 2014, Fig. 10 (ours): percent difference in mean UL effort, 0.25-30 s", fontsize=10)
    png = out("fig10_percent_difference.png")
    savefig(fig, png)
    csv = atomic_write_csv(out("fig10_percent_difference.csv"),
                           ["reference", "other", "target", "reference_effort_N", "other_effort_N",
                            "percent_difference"], rows)
    return [png, csv]


def _variant_lines(summary) -> list[str]:
    """Our variant beyond the seed: the follower with seed 000's standing minima (not in the gain search)."""
    eff = summary["efforts_N"]
    v = "posture_follower_standing_minimum"
    if v not in eff or not all(t in eff[v] for t in TARGETS):
        return []
    pd = {(r["reference"], r["other"], r["target"]): -r["percent_difference"] for r in summary["percent_differences"]}
    better = [TARGET_LABELS[t] for t in TARGETS if eff[v][t] < eff["baseline"][t]]
    lines = ["## Beyond the seed: the follower with seed 000's standing minima (our variant)", "",
             "The posture follower whose output never falls below the baseline activation of the muscles seed 000 "
             "keeps at a clinically set minimum (quadriceps, hamstrings, gluteus maximus, erector spinae: seed 000, "
             "Methods A, 'never allowed to fall below these minimal levels to ensure the subject's ability to "
             "maintain standing'); same gains, not part of the gain search.", "",
             "| shift | baseline (N) | follower (N) | follower + standing minima (N) | vs baseline | vs UL alone |",
             "|---|---|---|---|---|---|"]
    for t in TARGETS:
        lines.append(f"| {t.replace('_', ' ')} | {eff['baseline'][t]:.1f} | {eff['posture_follower'][t]:.1f} | "
                     f"{eff[v][t]:.1f} | {pd[('baseline', v, t)]:+.0f} % | {pd[('ul_alone', v, t)]:+.0f} % |")
    lines += ["", f"Over the five shifts: {_both_means(pd, 'baseline', v)} against baseline, "
              f"{_both_means(pd, 'ul_alone', v)} against UL alone (paper, follower: -34 % and -50 %); "
              f"less effort than baseline in {len(better)} of 5 shifts ({', '.join(better) or 'none'}).", ""]
    return lines


def table(path, summary, runs, subject_dir=None) -> Path:
    pdiff = {(r["reference"], r["other"], r["target"]): r["percent_difference"] for r in summary["percent_differences"]}
    eff = summary["efforts_N"]
    steady = {c: float(np.mean([steady_effort(runs[(c, t)], 2.0, 5.0) for t in TARGETS])) for c in CONDITIONS}
    dwell = {c: {t: steady_effort(runs[(c, t)], 13.0, 19.0) for t in TARGETS} for c in CONDITIONS}
    track = summary["tracking_rms_m"]
    g = summary["gains"]
    lines = [
        "# Posture shifts: our results beside Audu et al. 2014", "",
        f"Gains: {summary['gains_source']}; right shoulder K_P (x, y, z) = "
        f"{', '.join(f'{v:.0f}' for v in g['kp_N_per_m'][0])} N/m, K_D = "
        f"{', '.join(f'{v:.0f}' for v in g['kd_Ns_per_m'][0])} N s/m (our axes: x anterior, y left, z up).",
        f"Targets: 10 cm from neutral ({summary['diagonal']} reading of the diagonals); 30-s protocol "
        "(5 s, 6-s ramp, 8-s dwell, 6-s ramp, 5 s). Effort = sum over the shoulders of |F|; mean over 0.25-30 s.", "",
        "Changes in mean effort (negative = less effort with the second condition; the paper's 'reductions' "
        "are quoted with a minus sign):", "",
        "| quantity | Audu et al. 2014 | ours |", "|---|---|---|",
        *[f"| {CONDITION_LABELS[o]} vs {CONDITION_LABELS[r]}, {EQ15_MEAN_LABELS[k]} | "
          f"{PAPER[key] if k is Eq15Mean.OF_PERCENTAGES else 'not given'} | {-pdiff[(r, o, str(k))]:+.0f} % |"
          for r, o, key in (("ul_alone", "posture_follower", "follower_vs_ul"),
                            ("baseline", "posture_follower", "follower_vs_baseline"),
                            ("ul_alone", "baseline", "baseline_vs_ul")) for k in Eq15Mean],
        f"| steady effort at neutral (2-5 s), UL alone | {PAPER['steady_ul_alone']} | {steady['ul_alone']:.1f} N |",
        f"| steady effort at neutral (2-5 s), with stimulation | {PAPER['steady_stimulated']} | baseline {steady['baseline']:.1f} N, "
        f"follower {steady['posture_follower']:.1f} N |", "",
        "Per shift (change in mean effort, negative = less effort; Eq. 15 with the sign flipped to read as a change):",
        "", "| shift | UL alone (N) | baseline (N) | follower (N) | baseline vs UL | follower vs UL | "
        "follower vs baseline | dwell effort UL / baseline / follower (N) | CoM tracking RMS UL / base / foll (cm) |",
        "|---|---|---|---|---|---|---|---|---|"]
    for t in TARGETS:
        lines.append(
            f"| {t.replace('_', ' ')} | {eff['ul_alone'][t]:.1f} | {eff['baseline'][t]:.1f} | "
            f"{eff['posture_follower'][t]:.1f} | {-pdiff[('ul_alone', 'baseline', t)]:+.0f} % | "
            f"{-pdiff[('ul_alone', 'posture_follower', t)]:+.0f} % | {-pdiff[('baseline', 'posture_follower', t)]:+.0f} % | "
            f"{dwell['ul_alone'][t]:.0f} / {dwell['baseline'][t]:.0f} / {dwell['posture_follower'][t]:.0f} | "
            f"{100 * track['ul_alone'][t]:.1f} / {100 * track['baseline'][t]:.1f} / "
            f"{100 * track['posture_follower'][t]:.1f} |")
    lines += ["", "Paper, per shift (text of the Results): the follower beat baseline by about 34 % in the forward "
              "and diagonal shifts and by about 8 % in the pure left/right shifts; baseline beat UL alone by about 20 % "
              "in forward and diagonal shifts and both controllers beat UL alone by up to 50 % left/right.", "",
              "## Why ours differ (measured on these runs)", ""] + _why(summary, runs, subject_dir) + [
              "* **Both feet are constrained alike**, so our left/right results are mirror images (the paper's were "
              "not, which it attributes to its one-foot-fixed closed chain).",
              ""] + _variant_lines(summary)
    atomic_write_text(path, "\n".join(lines))
    return path


def animation(out, subject_dir, res) -> Path:
    model = human_model(subject_source(subject_dir))
    fps = 5
    sel = _every(res, 1.0 / fps)
    frames = res.z[sel]
    labels = [f"posture follower, forward shift: t = {t:.1f} s, effort {e:.0f} N"
              for t, e in zip(res.t[sel], res.effort[sel])]
    path = out("posture_shift.html")
    write_static_html(path, model, frames, fps=fps, labels=labels)
    return path


if __name__ == "__main__":
    run_as_script(main, __doc__, "audu2014")
