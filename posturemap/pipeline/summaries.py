"""What a stage command prints: a few lines a person reads, not the stage's dictionary.

Each stage returns (and writes) its full record; the command line prints these summaries of it instead
(``posturemap model | grid | fit | statics | simulate | export | report`` and the study scripts), and
``docs/tutorial.md`` shows them as each step's expected output.  A line says what was computed, the
numbers that matter, and where the artifact is.  Every number printed is rounded to what it means (mm,
N m, N), so that a rerun on another machine prints the same lines.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..infra.artifacts import read_json
from ..simulation.protocol import CONDITION_LABELS, CONDITIONS, VARIANT_CONDITIONS


def posture_stages(result: dict) -> str:
    """The lines for :func:`~posturemap.pipeline.stages.run_posture_stages`'s result (model, grid, map, statics)."""
    out = Path(result["out"])
    lines = []
    model = read_json(out / "model" / "model.json")
    urdf = next(iter(sorted((out / "model").glob("*.urdf"))), None)
    lines.append(f"model {model['name']}: {model['total_mass_kg']:.1f} kg, {len(model['joint_names'])} joints "
                 f"-> {urdf if urdf else out / 'model'}, model.json")
    grid = result.get("grid_summary")
    if grid is not None:
        how = ("continuation sweep from the neutral posture; "
               f"{grid.get('n_checked', 0)} target(s) re-solved from random starts as a check, "
               f"{grid.get('n_beaten', 0)} improved" if grid.get("method") == "continuation"
               else "every target from random starts, the best accepted solution kept")
        lines.append(f"grid: {grid['n_feasible']} of {grid['n_points']} CoM targets feasible ({how}) "
                     f"-> {out / 'postures.json'}")
    check = result.get("map_check")
    if check is not None:
        on, between = check["on_grid"], check["between_grid"]
        lines.append(f"joint-angle map: its postures put the CoM within {on['max_com_error_mm']:.1f} mm of the "
                     f"targets on the grid, {between.get('max_com_error_mm', float('nan')):.1f} mm between them "
                     f"-> {out / 'joint_angle_map.json'}")
    statics = result.get("statics_summary")
    if statics is not None:
        r = statics["reserves"]
        muscles = read_json(out / "statics.json").get("muscles", [])
        lines.append(f"statics: {statics['n_solved']} of {statics['n_postures']} postures solved with "
                     f"{len(muscles)} stimulated muscles; held without a reserve torque above "
                     f"{r['threshold_Nm']:g} N m: {r['n_holdable_strict']} (every joint), {r['n_holdable_lower_limb']} "
                     f"(the lower limbs); largest reserve {statics['max_reserve_Nm']:.1f} N m "
                     f"-> {out / 'statics.json'}")
        lines.append(f"activation map: {len(muscles)} muscles ({', '.join(muscles)}) as cubic surfaces over the CoM "
                     f"-> {out / 'activation_map.json'}")
    return "\n".join(lines)


def shift_stages(out: Path) -> str:
    """The lines for the posture-shift stages: the gain search and the protocol's efforts (from their files)."""
    out = Path(out)
    gains = read_json(out / "gains.json")
    summary = read_json(out / "protocol_summary.json")
    efforts = summary["efforts_N"]
    runs = sum(len(v) for v in summary["metrics"].values())
    verdict = "converged" if gains.get("converged") else "not converged (stopped by the study's evaluation budget)"
    lines = [f"gain search (Eq. 14): {gains['n_evaluations']} evaluations, {verdict} -> {out / 'gains.json'}",
             f"posture shifts: {runs} runs ({len(summary['targets'])} targets x {len(summary['metrics'])} conditions), "
             f"{len(summary['failed'])} fell -> {out / 'simulations'}/, {out / 'protocol_summary.json'}",
             f"mean upper-limb effort over the {len(summary['targets'])} shifts:"]
    for c in (*CONDITIONS, *VARIANT_CONDITIONS):
        if c in efforts and efforts[c]:
            mean = float(np.mean(list(efforts[c].values())))
            lines.append(f"  {CONDITION_LABELS[c]:42s} {mean:6.1f} N")
    return "\n".join(lines)


def written(paths) -> str:
    """One line per folder: ``wrote FOLDER/: a, b, c`` for the files a command wrote."""
    by_folder: dict[str, list[str]] = {}
    for p in paths:
        p = Path(p)
        by_folder.setdefault(str(p.parent), []).append(p.name)
    return "\n".join(f"wrote {folder}/: {', '.join(names)}" for folder, names in by_folder.items())


__all__ = ["posture_stages", "shift_stages", "written"]
