"""Our 20 musculotendon units against OpenSim's own gait2392, scaled to our subject.

Postures: the neutral stance (posture solver) and 12 feasible points of ``<subject>/postures.json``
spread over AP and ML (solved here around the neutral if the grid is missing or too small).
Writes ``gait2392_geometry.csv`` (one row per muscle and quantity), ``gait2392_geometry.md``
(the table, pass/fail against lengths within 10 %, moment arms within 15 % or 3 mm) and
``gait2392_force_length.csv`` (active force-length multipliers at the neutral fibre lengths).
Needs ``opensim`` (a dependency of the default install; run in a child process); see :mod:`posturemap.muscles.gait2392_check`.
"""

from pathlib import Path

import numpy as np

from posturemap.infra.artifacts import atomic_write_csv, atomic_write_text
from posturemap.model.standing import human_model
from posturemap.muscles import gait2392_check as gc
from posturemap.muscles.table import segment_scales
from posturemap.model.anthropometry import anthropometry
from posturemap.posture.grid import load_grid
from posturemap.posture.solver import PostureSolver, neutral_posture

from ._common import run_as_script, table_path

N_GRID_POSTURES = 12
# CoM offsets from the neutral CoM (m, AP x ML) solved when the grid file cannot provide the postures
FALLBACK_OFFSETS = [(ap, ml) for ap in (0.0, 0.06, 0.12, 0.17) for ml in (-0.08, 0.0, 0.08)]

# Causes found for quantities that fail, by gait2392 coordinate (printed under a failure of that coordinate).
# None is left: the subtalar arms failed while our subtalar axis was the foot's anterior one (gait2392's is
# oblique, 37 deg above the horizontal, Inman's axis in Delp 1990), peroneus longus's ankle arm while our ankle
# axis was mediolateral (gait2392's is tilted 12 deg; the muscle passes 29 mm lateral of the tibia's axis); both
# axes are gait2392's now (posturemap.model.urdf_builder).
CAUSES: dict[str, str] = {}


def _postures(model, subject_dir: Path):
    """(label -> z, notes): neutral plus grid postures (or solved ones)."""
    neutral = neutral_posture(model)
    postures, notes = {"neutral": neutral.z}, []
    path = Path(subject_dir) / "postures.json"
    try:
        grid = load_grid(path)
        points = gc.spread_grid_points(grid, N_GRID_POSTURES)
        if grid["model"].get("hash") != model.model_hash:
            notes.append(f"{path} was built for model hash {grid['model'].get('hash')}, ours is "
                         f"{model.model_hash}: its joint angles are used as they are.")
        for p in points:
            ap, ml = (round(v, 3) + 0.0 for v in p["com_target"][:2])
            postures[f"grid AP {ap:+.3f} ML {ml:+.3f}"] = gc.z_from_joint_angles(model, p["joint_angles"])
        notes.append(f"{len(points)} feasible points of {path} (farthest-point spread over AP and ML).")
    except (OSError, ValueError) as exc:
        solver = PostureSolver(model)
        for ap, ml in FALLBACK_OFFSETS:
            target = neutral.com[:2] + np.array([ap, ml])
            sol = solver.solve(target, neutral.z)
            if sol.success and sol.max_violation <= 1e-6:
                ap, ml = (round(float(v), 3) + 0.0 for v in target)
                postures[f"solved AP {ap:+.3f} ML {ml:+.3f}"] = sol.z
        notes.append(f"grid postures unavailable ({exc}); {len(postures) - 1} postures solved around the neutral.")
    return postures, notes


def _fmt_arm(row) -> str:
    rel = "" if np.isnan(row["max_rel_error"]) else f", {100 * row['max_rel_error']:.0f} %"
    return f"{1000 * row['max_abs_error']:.1f} mm{rel}{'' if row['pass'] else ' **FAIL**'}"


def _markdown(model, cmp, rows, notes, fl_rows) -> str:
    theirs = cmp["gait2392"]
    ours_len = gc.our_segment_lengths(model)
    table_scales = segment_scales(anthropometry(model.subject))
    failing = gc.failing_quantities(rows)
    lines = [f"# Muscle geometry against OpenSim gait2392 (subject {model.subject.name})", "",
             "gait2392 (`Thelen2003Muscle`, OpenSim 4.6) scaled by `Model.scale` to our segment lengths; same joint "
             "angles (mapping and signs: `posturemap.muscles.gait2392_check`).  Normalised fibre length: rigid "
             "tendon in both models.  Targets: lengths within 10 %, moment arms within 15 % or 3 mm, at every "
             "posture.", "", "## Scaling", "",
             "| segment | ours (m) | gait2392 (m) | factor | muscle table's factor |", "|---|---|---|---|---|"]
    for seg, factor in theirs["scale_factors"].items():
        lines.append(f"| {seg} | {ours_len[seg]:.4f} | {theirs['gait2392_lengths'][seg]:.4f} | {factor:.4f} | "
                     f"{getattr(table_scales, seg):.4f} |")
    lines += ["", "## Postures", ""] + [f"* {n}" for n in notes] + [f"* {label}" for label in cmp["labels"]]
    lines += ["", "## Summary", "", "Per muscle: worst relative error over the postures of the MTU length and the "
              "normalised fibre length; per joint (gait2392 coordinate) the worst absolute moment-arm error and the "
              "worst relative one (where gait2392's arm is at least 3 mm).", "",
              "| muscle | gait2392 | result | MTU length | norm. fibre length | moment arms |", "|---|---|---|---|---|---|"]
    by_muscle = {}
    for r in rows:
        by_muscle.setdefault(r["muscle"], {})[r["quantity"]] = r
    for name, q in by_muscle.items():
        arms = "; ".join(f"{k.split(':', 1)[1]} {_fmt_arm(r)}" for k, r in q.items() if k.startswith("moment_arm:"))
        lines.append(f"| {name} | {q['mtu_length']['gait2392_muscle']} | {'FAIL' if failing[name] else 'pass'} | "
                     f"{100 * q['mtu_length']['max_rel_error']:.1f} % | "
                     f"{100 * q['normalized_fiber_length']['max_rel_error']:.1f} % | {arms} |")
    lines += ["", "## Failures and their causes", ""]
    failed = [r for r in rows if not r["pass"]]
    for r in failed:
        lines.append(f"* {r['muscle']} {r['quantity']}: worst at {r['worst_posture']}, ours "
                     f"{1000 * r['ours']:.1f} mm, gait2392 {1000 * r['gait2392']:.1f} mm.")
    for base, text in CAUSES.items():
        if any(r["quantity"].startswith(f"moment_arm:{base}") for r in failed):
            lines += ["", f"Cause ({base}): {text}"]
    if not failed:
        lines.append("None.")
    lines += ["", "## gait2392 coordinates our model lacks", ""]
    lines += [f"* {r['muscle']}: {r['coordinate']} moment arm up to {1000 * r['max_abs_moment_arm']:.1f} mm"
              for r in gc.unmodelled_rows(cmp)] or ["None with a moment arm above 0.1 mm."]
    ours = cmp["ours"]
    lopt = np.max(np.abs(ours["optimal_fiber_length"] / theirs["optimal_fiber_length"] - 1))
    lts = np.max(np.abs(ours["tendon_slack_length"] / theirs["tendon_slack_length"] - 1))
    lines += ["", "## Parameters", "", f"Optimal fibre length and tendon slack length against OpenSim's scaled "
              f"values: within {100 * lopt:.2f} % and {100 * lts:.2f} %.", "",
              "## Active force-length multiplier at the neutral normalised fibre lengths", "",
              "De Groote 2016 (hill.py), the same widened by OpenSim's `active_force_width_scale` 1.5, Thelen 2003 "
              "with gamma 0.45 and with gait2392's `KshapeActive`, all at our rigid-tendon lengths; OpenSim's "
              "Thelen2003Muscle at its equilibrium length (activation 0.05).", "",
              "| muscle | l/l_opt ours | gait2392 rigid | gait2392 equilibrium | De Groote | De Groote x1.5 | "
              "Thelen 0.45 | Thelen gait2392 | OpenSim |", "|---|---|---|---|---|---|---|---|---|"]
    for r in fl_rows:
        lines.append(f"| {r['muscle']} | {r['nfl_ours']:.3f} | {r['nfl_gait2392_rigid']:.3f} | "
                     f"{r['nfl_gait2392_equilibrium']:.3f} | {r['degroote']:.3f} | {r['degroote_wide']:.3f} | "
                     f"{r['thelen045']:.3f} | {r['thelen_gait2392']:.3f} ({r['kshape_active_gait2392']:g}) | "
                     f"{r['opensim_equilibrium']:.3f} |")
    return "\n".join(lines) + "\n"


def main(results: Path, subject_dir: Path) -> list[Path]:
    results = Path(results)
    ok, why = gc.opensim_available()
    if not ok or not gc.osim_path().exists():
        # the main install has no OpenSim (a test extra): say so in the results instead of failing the run
        reason = why if not ok else f"{gc.osim_path()} not found"
        return [atomic_write_text(table_path(results, Path(subject_dir).name, "gait2392_geometry.md"),
                                  "# Muscle geometry against OpenSim's gait2392\n\nNot run: " + reason +
                                  " (OpenSim comes with the default install, `pip install .`; set "
                                  f"${gc.GAIT2392_OSIM_ENV} to the gait2392 model if it is elsewhere).\n")]
    model = human_model(Path(subject_dir).name)
    postures, notes = _postures(model, subject_dir)
    cmp = gc.compare(model, postures)
    rows = gc.check_rows(cmp)
    fl_rows = gc.force_length_rows(cmp, "neutral")
    keys = ["muscle", "gait2392_muscle", "quantity", "max_abs_error", "max_rel_error", "pass", "worst_posture",
            "ours", "gait2392"]
    study = Path(subject_dir).name
    csv = atomic_write_csv(table_path(results, study, "gait2392_geometry.csv"), keys, [[r[k] for k in keys] for r in rows])
    fl_keys = list(fl_rows[0])
    fl_csv = atomic_write_csv(table_path(results, study, "gait2392_force_length.csv"), fl_keys, [[r[k] for k in fl_keys] for r in fl_rows])
    md = atomic_write_text(table_path(results, study, "gait2392_geometry.md"), _markdown(model, cmp, rows, notes, fl_rows))
    return [csv, md, fl_csv]


if __name__ == "__main__":
    run_as_script(main, __doc__, "audu2014")
