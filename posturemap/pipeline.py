"""The stages as functions of their inputs, writing their artifacts under one results folder.

    model -> postures (grid) -> joint-angle map (+ checks) -> statics -> activation map

Each stage reads only what the stages before it wrote, and each artifact is
written atomically.  The grid stage caches per point (see
:mod:`posturemap.grid`), so a rerun with the same inputs reuses everything.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np

from .artifacts import atomic_write_csv, atomic_write_json, atomic_write_text
from .grid import GridSettings, GridSpec, ModelSpec, feasible_arrays, load_grid, run_grid
from .maps import (JOINT_ANGLE_MAP, between_grid_targets, check_map_postures, degree_comparison, fit_joint_angle_map,
                   fit_table)
from .polymap import save_map, save_map_csv


@dataclasses.dataclass(frozen=True)
class PostureStageConfig:
    spec: ModelSpec = ModelSpec("human", "audu2014")
    grid: GridSpec = GridSpec()
    settings: GridSettings = GridSettings()
    map_degree: int = 2
    activation_degree: int = 3
    compare_degrees: tuple = (1, 2, 3, 4)


def stage_dir(results: str | Path, spec: ModelSpec) -> Path:
    name = Path(spec.source).stem if spec.kind == "robot" else Path(spec.source).stem
    return Path(results) / name


def run_model_stage(spec: ModelSpec, out: Path):
    model = spec.build()
    atomic_write_text(out / "model" / f"{model.name}.urdf", model.urdf_text)
    atomic_write_json(out / "model" / "model.json", {
        "name": model.name, "hash": model.model_hash, "total_mass_kg": model.total_mass,
        "joint_names": list(model.joint_names), "joint_lower_rad": model.joint_lower, "joint_upper_rad": model.joint_upper,
        "sole_frames": list(model.stance.sole_frames), "base_of_support": model.base_of_support(),
        "axes": "x anterior, y left, z up (ground frame origin on the floor between the heels)"})
    return model


def run_posture_stages(cfg: PostureStageConfig, results: str | Path, *, scheduler=None, workers=None,
                       progress=False) -> dict:
    """Model, grid, map fit, export and map checks; returns a summary with timings."""
    out = stage_dir(results, cfg.spec)
    timings = {}
    t = time.perf_counter()
    model = run_model_stage(cfg.spec, out)
    timings["model"] = time.perf_counter() - t

    t = time.perf_counter()
    grid = run_grid(cfg.spec, out, cfg.grid, cfg.settings, scheduler=scheduler, workers=workers, progress=progress)
    timings["grid"] = time.perf_counter() - t

    t = time.perf_counter()
    pmap = fit_joint_angle_map(grid, cfg.map_degree)
    save_map(pmap, out / "joint_angle_map.json")
    save_map_csv(pmap, out / "joint_angle_map.csv")
    table = fit_table(pmap, model)
    atomic_write_csv(out / "joint_angle_fit.csv", list(table[0].keys()), [list(r.values()) for r in table])
    x, y, _ = feasible_arrays(grid)
    base0 = np.array(grid["neutral"]["z"][:6])
    on_grid = check_map_postures(pmap, model, np.c_[x, y], base0)
    between = check_map_postures(pmap, model, between_grid_targets(grid, model), base0)
    comparison = degree_comparison(grid, model, cfg.compare_degrees)
    atomic_write_csv(out / "map_degree_comparison.csv", list(comparison[0].keys()), [list(r.values()) for r in comparison])

    def summary(rows):
        if not rows:
            return {"n": 0}
        return {"n": len(rows), "max_com_error_mm": 1000 * max(r["com_error_m"] for r in rows),
                "mean_com_error_mm": 1000 * float(np.mean([r["com_error_m"] for r in rows])),
                "max_closure_position_mm": 1000 * max(r["closure_position_m"] for r in rows),
                "max_closure_rotation_deg": float(np.degrees(max(r["closure_rotation_rad"] for r in rows)))}

    check = {"map": JOINT_ANGLE_MAP, "degree": cfg.map_degree, "on_grid": summary(on_grid),
             "between_grid": summary(between), "points_on_grid": on_grid, "points_between_grid": between}
    atomic_write_json(out / "map_check.json", check)
    timings["maps"] = time.perf_counter() - t
    result = {"out": str(out), "model_hash": model.model_hash, "grid_summary": grid["summary"],
              "map_check": {"on_grid": check["on_grid"], "between_grid": check["between_grid"]},
              "timings_s": timings}
    if cfg.spec.kind == "human":
        from .activation import run_activation_stage
        t = time.perf_counter()
        statics = run_activation_stage(grid, model, out, cfg.activation_degree)
        timings["statics_and_activation_map"] = time.perf_counter() - t
        result["statics_summary"] = statics["summary"]
    atomic_write_json(out / "stage_summary.json", result)
    return result


def load_stage(results: str | Path, spec: ModelSpec):
    out = stage_dir(results, spec)
    return load_grid(out / "postures.json"), out
