"""Seed 002's body: the sensitivity of our results to the elements that are our assumptions (issue 14).

Reads ``<subject>/sensitivity.json`` (the sensitivity stage, posturemap.pipeline.sensitivity: strength scale of
paralysed muscle, passive joint moments' scale, walker torso stiffness, one at a time); writes
``comparisons/sensitivity.md`` (the table and what it says) and ``comparisons/sensitivity.csv``.
"""

from pathlib import Path

from posturemap.infra.artifacts import atomic_write_csv, atomic_write_text
from posturemap.pipeline.sensitivity import value_text

from ._common import comparison_path, read_stage, run_as_script

HEADER = ["element", "value", "source", "holdable_strict", "holdable_lower_limb", "n_postures",
          "unstable_modes_baseline", "unstable_modes_follower", "min_eigenvalue_baseline", "min_eigenvalue_follower",
          "neutral_effort_ul_alone_N", "neutral_effort_baseline_N", "neutral_effort_follower_N",
          "shift_effort_baseline_N", "shift_effort_follower_N", "falls", "stable_statics", "holdable_stable",
          "margin_Nm_per_rad"]


def _num(v, fmt=".0f"):
    return "fell" if v is None else format(v, fmt)


def _falls(row: dict) -> str:
    falls = [f"neutral/{c}" for c, m in row["neutral"].items() if m["failed"]]
    falls += [f"{c}/{t}" for c, s in row["shifts"].items() for t in s["failed_targets"]]
    return ", ".join(falls) or "none"


def _cells(e: dict, value, row: dict) -> list:
    st, stab, neu, sh = row["statics"], row["stability"], row["neutral"], row["shifts"]
    return [e["name"], value, "default" if row["id"] == "default" else e["source_status"], st["n_holdable_strict"],
            st["n_holdable_lower_limb"], st["n_postures"], stab["baseline"]["n_unstable"],
            stab["posture_follower"]["n_unstable"], stab["baseline"]["min_eigenvalue"],
            stab["posture_follower"]["min_eigenvalue"], neu["ul_alone"]["steady_effort_N"],
            neu["baseline"]["steady_effort_N"], neu["posture_follower"]["steady_effort_N"],
            sh["baseline"]["mean_effort_N"], sh["posture_follower"]["mean_effort_N"], _falls(row),
            st.get("n_stable"), st.get("n_holdable_stable"),
            (st.get("stability_requirement") or {}).get("margin_Nm_per_rad")]


def _wins(row: dict) -> str:
    """'k of n': the shifts (both conditions standing) where the follower's mean effort is below baseline's."""
    b, f = row["shifts"]["baseline"]["efforts_N"], row["shifts"]["posture_follower"]["efforts_N"]
    common = [t for t in b if t in f]
    return f"{sum(f[t] < b[t] for t in common)} of {len(common)}"


def _findings(out: dict, rows: dict) -> list[str]:
    """What the numbers say, element by element (sentences from the values, nothing typed in)."""
    d = rows["default"]
    said = []
    for e in out["elements"]:
        vs = [(v, rows[i]) for v, i in zip(e["values"], e["rows"])]
        ll = ", ".join(f"{r['statics']['n_holdable_lower_limb']}" for _, r in vs)
        unstable = [value_text(v) for v, r in vs if any(s["n_unstable"] for s in r["stability"].values())]
        b = [r["shifts"]["baseline"]["mean_effort_N"] for _, r in vs]
        f = [r["shifts"]["posture_follower"]["mean_effort_N"] for _, r in vs]
        better = [value_text(v) for (v, _), x, y in zip(vs, b, f) if x is not None and y is not None and y < x]
        falls = [value_text(v) for v, r in vs if _falls(r) != "none"]
        statics = ("the statics do not change (designed with the nominal walker)" if e["name"] == "walker_hand_stiffness"
                   else "the statics do not change (damping does not act in them)" if e["name"] == "joint_damping"
                   else f"holdable by the lower limbs {ll} of {d['statics']['n_postures']} postures")
        said.append(
            f"* **{e['name']}** ({', '.join(value_text(v) for v in e['values'])} {e['unit']}; {e['source_status']}): "
            f"{statics}; the stance at neutral is "
            + (f"statically unstable at {', '.join(unstable)}" if unstable else "statically stable throughout")
            + "; the shifts' mean effort is " + ", ".join(_num(x) for x in b) + " N under baseline and "
            + ", ".join(_num(y) for y in f) + " N under the follower ("
            + (f"the follower needs less at {', '.join(better)}" if better else "the follower never needs less")
            + ")" + (f"; falls at {', '.join(falls)}" if falls else "; no run fell")
            + "; shifts where the follower needs less than baseline: "
            + ", ".join(f"{_wins(r)} at {value_text(v)}" for v, r in vs) + ".")
    return said


def main(results: Path, subject_dir: Path) -> list[Path]:
    results, subject_dir = Path(results), Path(subject_dir)
    out = read_stage(subject_dir / "sensitivity.json", "sensitivity")
    rows = {r["id"]: r for r in out["variants"]}
    table = [_cells(e, v, rows[i]) for e in out["elements"] for v, i in zip(e["values"], e["rows"])]
    csv = atomic_write_csv(comparison_path(results, "sensitivity.csv"), HEADER, table)
    lines = [f"# Sensitivity of the seed-002 body ({subject_dir.name}) to the elements that are our assumptions", "",
             "Each row changes one element and keeps the others at the subject's (the default row: every element at "
             "its default). Holdable: postures of the grid the muscles hold with reserves below the threshold at every "
             "joint (strict) / at every joint but the trunk's, which the upper limbs carry (lower limb). Stability at "
             "neutral (`stance_stability`): unstable modes and the least eigenvalue (N m/rad; > 0 stable) with the "
             "muscles' stiffness under baseline stimulation (B) and the posture follower (F, the map's CoM feedback "
             f"included). Neutral effort: the upper-limb effort over the last {out['steady_window_s']:g} s of "
             f"{sum(out['timing'].values()):g} s standing at neutral (UL alone / B / F). Shift effort: the mean over "
             f"the five shifts of the mean upper-limb effort (Eq. 15; targets that fell left out). Gains: "
             f"{out['gains_source']}, the same for every row (not re-searched per variant).", "",
             "| element | value | source | holdable strict / lower limb | stable / holdable and stable (margin) | "
             "unstable B / F | least eig. B / F | neutral effort UL / B / F (N) | shift effort B / F (N) | falls |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for c in table:
        margin = "" if c[18] is None else f" ({c[18]:.0f} N m/rad)"
        lines.append(f"| {c[0]} | {value_text(c[1])} | {c[2]} | {c[3]} / {c[4]} of {c[5]} | "
                     f"{'n/a' if c[16] is None else c[16]} / {'n/a' if c[17] is None else c[17]}{margin} | "
                     f"{c[6]} / {c[7]} | "
                     f"{c[8]:.1f} / {c[9]:.1f} | {_num(c[10])} / {_num(c[11])} / {_num(c[12])} | "
                     f"{_num(c[13])} / {_num(c[14])} | {c[15]} |")
    walker = rows["default"]["body"]
    k = [rows[i]["body"]["walker_stiffness_Nm_per_rad"] for e in out["elements"] if e["name"] == "walker_hand_stiffness"
         for i in e["rows"]]
    lines += ["", f"Walker torso stiffness K = n_arms k_hand d^2: {walker['walker_stiffness_Nm_per_rad']:.1f} N m/rad "
              f"at the default k_hand = {walker['walker_hand_stiffness_N_per_m']:g} N/m; the rows' K: "
              + ", ".join(f"{x:.1f}" for x in k) + " N m/rad.", "",
              "What the numbers say:", "", *_findings(out, rows), ""]
    md = atomic_write_text(comparison_path(results, "sensitivity.md"), "\n".join(lines))
    return [md, csv]


if __name__ == "__main__":
    run_as_script(main, __doc__, "audu2014")
