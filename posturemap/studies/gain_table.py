"""Seed 002, Table: the upper-limb PD gains from the Eq. 14 optimisation, ours beside the paper's.

Reads ``<subject>/gains.json`` (written by the gain-search stage, posturemap.pipeline.run_shift_stages;
its budget is the study configuration's [gains] table); writes ``gain_table.md``, ``gain_table.csv``
and ``gain_search_history.csv`` (objective per iteration of each search).
"""

from pathlib import Path

import numpy as np

from posturemap.infra.artifacts import atomic_write_csv, atomic_write_text, read_json
from posturemap.simulation.gain_search import BOUND_NOTE, BOUND_TOLERANCE
from posturemap.simulation.upper_limb import N_FILTER, PAPER_AXIS_TO_OURS, PAPER_TABLE, UL_UPDATE_PERIOD, UpperLimbGains

from ._common import run_as_script, table_path, write_comparison


def _runs_text(out: dict) -> str:
    """How many 30-s runs one evaluation takes per condition, and why (the mirror record of gains.json)."""
    runs = out.get("runs_per_condition")
    mirror = out.get("mirror", {})
    if not runs or not mirror.get("used"):
        why = f"; mirror not used: {mirror['why']}" if mirror.get("why") else ""
        return f"{len(runs) if runs else 5} thirty-second simulations{why}"
    start, final = mirror["check_at_start"], mirror.get("check_at_final_gains", {})
    return (f"{len(runs)} thirty-second simulations: forward, left and left-diagonal, the right-side shifts counted as "
            f"the left-side ones mirrored; mirror check, both sides run: largest relative difference of a pair's "
            f"Eq. 14 terms {start['max_relative_difference']:.2g} at the start gains and "
            f"{final.get('max_relative_difference', float('nan')):.2g} at the final gains, tolerance {start['tolerance']:g}")


FLAT = 5e-4    # a gain whose final-poll changes of J are all below this (relative) is not decided by Eq. 14


def _status(d: dict) -> str:
    """A search's status as recorded (gains.json before the at_bound rule: from its converged flag)."""
    return d.get("status") or ("converged" if d.get("converged") else "NOT converged")


def _at_bound(search: dict, row: dict, side: int) -> str | None:
    """Which bound (lower, upper, none) one Table gain sits on in a search's record (None: not recorded)."""
    names = {b["name"]: b["at_bound"] for b in search.get("gain_bounds", [])}
    base = f"K_{row['gain']} {row['our_axis']}"
    return names.get(base, names.get(f"K_{row['gain']} {('right', 'left')[side]} {row['our_axis']}"))


def main(results: Path, subject_dir: Path) -> list[Path]:
    study = Path(subject_dir).name
    results, subject_dir = Path(results), Path(subject_dir)
    path = subject_dir / "gains.json"
    if not path.exists():
        raise FileNotFoundError(f"{path} is missing: run the gain-search stage first (posturemap reproduce)")
    out = read_json(path)
    final = UpperLimbGains.from_dict(out["final_gains"])
    per = {c: UpperLimbGains.from_dict(d["gains"]) for c, d in out["per_condition"].items()}
    rows = []
    for r in final.paper_table_rows():
        side = 0 if r["shoulder"] == "right" else 1
        col = ("x anterior", "y left", "z up").index(r["our_axis"])
        vals = {c: float((g.KP if r["gain"] == "P" else g.KD)[side, col]) for c, g in per.items()}
        bound = {c: _at_bound(d, r, side) for c, d in [*out["per_condition"].items(), ("joint", out["joint"])]}
        rows.append([r["shoulder"], r["gain"], r["unit"], r["table_axis"], r["our_axis"], r["paper"], r["value"],
                     r["value"] / r["paper"], bound["joint"], vals.get("ul_alone"), vals.get("baseline"),
                     vals.get("posture_follower"), bound.get("ul_alone"), bound.get("baseline"),
                     bound.get("posture_follower")])
    header = ["shoulder", "gain", "unit", "table_axis", "our_axis", "paper", "ours_final", "ratio_final_to_paper",
              "at_bound_final", "ours_ul_alone", "ours_baseline", "ours_posture_follower", "at_bound_ul_alone",
              "at_bound_baseline", "at_bound_posture_follower"]
    csv = atomic_write_csv(table_path(results, study, "gain_table.csv"), header, rows)
    hist = []
    for c, d in list(out["per_condition"].items()) + [("joint", out["joint"])]:
        for it, evals, f, step in d["history"]:
            hist.append([c, it, evals, f, step])
    hcsv = atomic_write_csv(table_path(results, study, "gain_search_history.csv"),
                            ["search", "iteration", "evaluations", "objective", "log_step"], hist)
    axis_name = {"x": "x (fore-aft)", "y": "y (inferior-superior)", "z": "z (medial-lateral)"}
    s = out["settings"]
    lines = ["# Upper-limb PD gains (seed 002, Table): ours beside the paper's", "",
             "Axes as in the paper's Table (x fore-aft, y inferior-superior, z medial-lateral); our model's axes are "
             "x anterior, y left, z up, so the Table's y is our z and its z our y.", "",
             "| shoulder | gain | axis | paper | ours (final, joint search) | ours / paper | final at a bound | "
             "ours: UL alone | ours: baseline | ours: posture follower |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        per_c = " | ".join(f"{v:.3g}" + ("" if b in (None, "none") else f" ({b} bound)")
                           for v, b in zip(r[9:12], r[12:15]))
        lines.append(f"| {r[0]} | {r[1]} ({r[2]}) | {axis_name[r[3]]} | {r[5]:.3g} | {r[6]:.3g} | {r[7]:.2f} | "
                     f"{r[8]} | {per_c} |")
    w = out["W"]
    lines += ["", f"**W** (Eq. 14), set as the seed says (the tracking and effort terms equal for 30 s of standing at "
              f"neutral with baseline stimulation and the Table's gains): **{w['W']:.3g}** (m^2 per N^2; tracking "
              f"term {w['tracking_term_m2s']:.3g} m^2 s, effort term {w['effort_term_N2s']:.3g} N^2 s). The paper "
              "reports W = 1.0e-3 without units.", "",
              "Objective (Eq. 14, summed over the five shifts) before and after each search:", "",
              "| search | start | end | evaluations | iterations | status | gains at a bound |",
             "|---|---|---|---|---|---|---|"]
    for c, d in out["per_condition"].items():
        lines.append(f"| {c} (from the Table) | {d['objective_at_paper_gains']:.4g} | {d['objective']:.4g} | "
                     f"{d['n_evaluations']} | {d['n_iterations']} | {_status(d)} | {', '.join(d.get('at_bound', [])) or 'none'} |")
    j = out["joint"]
    lines.append(f"| joint, all three conditions (from the mean) | {j['objective_at_mean']:.4g} | {j['objective']:.4g} "
                 f"| {j['n_evaluations']} | {j['n_iterations']} | {_status(j)} | {', '.join(j.get('at_bound', [])) or 'none'} |")
    poll = j.get("final_poll")
    if poll:
        def pct(v):
            return "not evaluated" if v is None else f"{100 * v:+.3f} %"
        lines += ["", f"How Eq. 14 changes around the final gains (the joint search's last poll: each gain alone "
                  f"divided and multiplied by {poll[0]['factor']:.3g}; > 0 = worse; both > 0: a minimum at that "
                  "resolution, near 0: J hardly depends on the gain there):", "",
                  "| gain (our axes) | gain / factor | gain x factor |", "|---|---|---|"]
        lines += [f"| {r['name']} | {pct(r['relative_change_down'])} | {pct(r['relative_change_up'])} |" for r in poll]
        flat = [r["name"] for r in poll if all(v is not None and abs(v) < FLAT for v in
                                               (r["relative_change_down"], r["relative_change_up"]))]
        if flat:
            lines += ["", f"Eq. 14 changes by less than {100 * FLAT:g} % when any of {', '.join(flat)} is divided or "
                      f"multiplied by {poll[0]['factor']:.3g}: on this body the objective does not decide "
                      f"{'that gain' if len(flat) == 1 else 'those gains'}; the values above are where the search "
                      "stopped (its sufficient-decrease criterion), not a sharp optimum."]
    sym = ("symmetric (one gain per axis for both shoulders: our model and the shift set are mirror-symmetric)"
           if s["symmetric"] else "all 12 gains")
    lines += ["", f"Search: compass (generating-set) search in log-gains, bounds 1/{s['bound_factor']:g}-"
              f"{s['bound_factor']:g} x the Table ({BOUND_NOTE}; a gain within {100 * BOUND_TOLERANCE:g} % of a bound "
              f"is reported at it, and its search is then not converged), first step x2, {sym}, "
              f"opportunistic polls; budget {s['max_evaluations_per_condition']} evaluations per condition and "
              f"{s['max_evaluations_joint']} for the joint search (each evaluation = {_runs_text(out)} per "
              f"condition). Wall time {out['wall_time_s']:.0f} s. The paper ran APPSPACK on two 32-processor nodes.",
              "", f"Convergence: {_status(out)} -- "
              f"{out.get('convergence_criterion', 'criterion not recorded')}; {out.get('n_evaluations', '?')} "
              "evaluations in all.", "",
              f"Why the gains differ: W = {out['W']['W']:.3g} by the seed's rule (the two Eq. 14 terms equal at nominal "
              "standing with baseline stimulation and the Table's gains) on our body, whose muscles, passive moments "
              "and walker torso support differ from the paper's SIMM model; the search then trades arm force "
              "against CoM tracking on that body.", ""]
    md = atomic_write_text(table_path(results, study, "gain_table.md"), "\n".join(lines))
    cmp_rows = [{**r, "item": f"Table: {r['item']}"} for r in _comparison_rows(final, out)]
    cmp_ = write_comparison(results, "gain_table", cmp_rows)
    return [md, csv, hcsv, cmp_]


def _comparison_rows(final: UpperLimbGains, out: dict) -> list[dict]:
    """Seed 002's Table, its mean gains, W and the search set-up, beside ours (the joint search's final gains)."""
    def both(arr, axis):                    # right / left value of one Table axis, and their mean
        v = arr[:, PAPER_AXIS_TO_OURS[axis]]
        return f"R {v[0]:.3g}, L {v[1]:.3g}; mean {v.mean():,.0f}"
    why = (f"Eq. 14 on our body, 30-s shifts, search {_status(out)} in {out.get('n_evaluations', '?')} evaluations; "
           "see gain_table.md")

    def note(arr, gtype, axis):
        start = np.mean([PAPER_TABLE[side][gtype][axis] for side in PAPER_TABLE])
        moved = abs(arr[:, PAPER_AXIS_TO_OURS[axis]].mean() / start - 1) > 0.01
        return why if moved else "the search (started from the Table) left this gain where it started"
    def ratio(arr, gtype, axis):
        start = np.mean([PAPER_TABLE[side][gtype][axis] for side in PAPER_TABLE])
        return f"; {arr[:, PAPER_AXIS_TO_OURS[axis]].mean() / start:.2f} x the paper's"
    rows = [{"seed": "002", "item": f"K_P {label} (Table {axis}), right, left; mean", "note": note(final.KP, "P", axis),
             "paper": f"R {PAPER_TABLE['right']['P'][axis]:.3g}, L {PAPER_TABLE['left']['P'][axis]:.3g}; "
                      f"mean {mean} N/m", "ours": both(final.KP, axis) + " N/m" + ratio(final.KP, "P", axis)}
            for axis, label, mean in (("y", "inferior-superior", "5,020"), ("x", "fore-aft", "3,170"),
                                      ("z", "medial-lateral", "1,330"))]
    rows.append({"seed": "002", "item": "K_D, all six (x, y, z; both shoulders); mean",
                 "note": "; ".join(sorted({note(final.KD, "D", a) for a in "xyz"})),
                 "paper": "1.09e2 each; mean 109 N s/m",
                 "ours": "; ".join(f"{side} x/y/z " + "/".join(f"{final.KD[i, PAPER_AXIS_TO_OURS[a]]:.3g}"
                                                             for a in "xyz") for i, side in enumerate("RL"))
                 + f"; mean {final.KD.mean():.0f} N s/m ({final.KD.mean() / 109:.2f} x the paper's)"})
    w, s, j = out["W"], out["settings"], out["joint"]
    rows += [
        {"seed": "002", "item": "weighting W of Eq. 14", "paper": "1.0e-3 (no units given)",
         "ours": f"{w['W']:.3g} m^2/N^2",
         "note": f"set as the seed says (tracking = effort term standing at neutral with baseline stimulation): our "
                 f"body barely loads the arms standing still (effort term {w['effort_term_N2s']:.3g} N^2 s)"},
        {"seed": "002", "item": "gains searched", "paper": "6 proportional + 6 derivative",
         "ours": "3 + 3 (one per axis, both shoulders)" if s["symmetric"] else "6 + 6",
         "note": "our model and shift set are mirror-symmetric" if s["symmetric"] else ""},
        {"seed": "002", "item": "gain search", "paper": "APPSPACK on two 32-processor nodes",
         "ours": "compass search, evaluations " + ", ".join(f"{c} {d['n_evaluations']}" for c, d in
                                                            out["per_condition"].items())
                 + f", joint {j['n_evaluations']}; {_status(out)}"
                 + (f" (at a bound: {'; '.join(f'{k}: ' + ', '.join(v) for k, v in out['at_bound'].items())})"
                    if out.get("at_bound") else "") + f"; {out['wall_time_s']:.0f} s",
         "note": "each evaluation = 5 thirty-second shifts; budget from the [gains] configuration"},
        {"seed": "002", "item": "derivative filter constant N (Eq. 12)", "paper": "between 8 and 16", "ours": f"{N_FILTER}"},
        {"seed": "002", "item": "controller update step", "paper": "0.005 s", "ours": f"{UL_UPDATE_PERIOD:g} s"},
    ]
    return rows


if __name__ == "__main__":
    run_as_script(main, __doc__, "audu2014")
