"""The ``posturemap`` command: one subcommand per stage, and ``reproduce``.

Every subcommand says in its ``--help`` what it reads and writes.  Results go
under ``--results`` (default ``results/``), one folder per subject or robot.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
import time
from pathlib import Path

from .grid import GridSettings, GridSpec, ModelSpec
from .pipeline import PostureStageConfig, run_model_stage, run_posture_stages, stage_dir

STUDIES = ("fig1_grid", "fig4_joint_maps", "joint_strategies", "fig5_activation_maps")


def _spec(args) -> ModelSpec:
    if getattr(args, "robot", None):
        return ModelSpec("robot", str(Path(args.robot).resolve()))
    return ModelSpec("human", args.subject)


def _grid_args(p):
    p.add_argument("--ap", nargs=2, type=float, default=(0.0, 0.22), metavar=("MIN", "MAX"),
                   help="AP offsets of the CoM targets from neutral, m (anterior +; default 0 0.22)")
    p.add_argument("--ml", nargs=2, type=float, default=(-0.10, 0.10), metavar=("MIN", "MAX"),
                   help="ML offsets from neutral, m (left +; default -0.10 0.10)")
    p.add_argument("--step", type=float, default=0.02, help="grid step, m (default 0.02)")
    p.add_argument("--starts", type=int, default=40, help="random starts per point (default 40)")
    p.add_argument("--seed", type=int, default=2014, help="seed of the random starts (default 2014)")
    p.add_argument("--workers", type=int, default=None, help="local worker processes (default: all cores)")
    p.add_argument("--scheduler", default=None, help="Dask scheduler address (tcp://host:port) to run on a cluster")
    p.add_argument("--degree", type=int, default=2, help="degree of the joint-angle map (seed 002: 2)")


def _model_args(p):
    p.add_argument("--subject", default="audu2014",
                   help="shipped subject name (audu2014, nataraj2012) or a subject TOML file (default audu2014)")
    p.add_argument("--robot", default=None, help="a robot TOML file (any two-footed URDF) instead of a subject")
    p.add_argument("--results", type=Path, default=Path("results"), help="results folder (default results/)")


def _config(args) -> PostureStageConfig:
    return PostureStageConfig(
        spec=_spec(args), grid=GridSpec(args.ap[0], args.ap[1], args.ml[0], args.ml[1], args.step),
        settings=GridSettings(n_starts=args.starts, seed=args.seed), map_degree=args.degree)


def _studies_dir() -> Path:
    here = Path(__file__).resolve().parents[1] / "studies"
    return here if here.is_dir() else Path.cwd() / "studies"


def run_studies(results: Path, subject_dir: Path, names=STUDIES) -> list[Path]:
    sys.path.insert(0, str(_studies_dir().parent))
    written = []
    for name in names:
        module = importlib.import_module(f"studies.{name}")
        written += module.main(results, subject_dir)
    return written


def cmd_model(args):
    model = run_model_stage(_spec(args), stage_dir(args.results, _spec(args)))
    print(json.dumps({"name": model.name, "hash": model.model_hash, "mass_kg": model.total_mass,
                      "joints": list(model.joint_names), "out": str(stage_dir(args.results, _spec(args)) / "model")},
                     indent=1))


def cmd_grid(args):
    res = run_posture_stages(_config(args), args.results, scheduler=args.scheduler, workers=args.workers,
                             progress=not args.quiet)
    print(json.dumps(res, indent=1))


def cmd_view(args):
    from .grid import load_grid
    from .model import human_model, load_robot
    from .viewer import PostureViewer, write_static_html
    spec = _spec(args)
    grid = load_grid(stage_dir(args.results, spec) / "postures.json")
    model = human_model(spec.source) if spec.kind == "human" else load_robot(spec.source)
    postures = [p["z"] for p in grid["points"] if p["feasible"]]
    if args.html:
        write_static_html(args.html, model, postures)
        print(f"wrote {args.html}")
        return
    with PostureViewer(model) as viewer:
        print(f"meshcat viewer at {viewer.url()} (Ctrl-C to stop)")
        try:
            while True:
                for z in postures:
                    viewer.display(z)
                    time.sleep(0.5)
        except KeyboardInterrupt:
            pass


def cmd_reproduce(args):
    t0 = time.perf_counter()
    cfg = _config(args)
    if args.quick:
        cfg = PostureStageConfig(spec=cfg.spec, grid=GridSpec(0.0, 0.16, -0.08, 0.08, 0.04),
                                 settings=GridSettings(n_starts=4, seed=args.seed), map_degree=cfg.map_degree)
    res = run_posture_stages(cfg, args.results, scheduler=args.scheduler, workers=args.workers, progress=not args.quiet)
    written = run_studies(args.results, Path(res["out"]))
    if not args.no_html:
        from .grid import load_grid
        from .viewer import write_static_html
        grid = load_grid(Path(res["out"]) / "postures.json")
        model = cfg.spec.build()
        html = args.results / "postures.html"
        write_static_html(html, model, [p["z"] for p in grid["points"] if p["feasible"]])
        written.append(html)
    print(json.dumps({**res, "written": [str(p) for p in written], "total_s": time.perf_counter() - t0}, indent=1))


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="posturemap", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("-q", "--quiet", action="store_true", help="no progress output")
    sub = ap.add_subparsers(dest="command", required=True)

    def add(name, text):
        return sub.add_parser(name, help=text, description=text)
    p = add("model", "build a model; writes <results>/<subject>/model/{<name>.urdf,model.json}")
    _model_args(p)
    p.set_defaults(func=cmd_model)
    p = add("grid", "model + posture grid + joint-angle map; reads the subject, writes "
                                    "<results>/<subject>/{postures.json,joint_angle_map.json/.csv,"
                                    "joint_angle_fit.csv,map_check.json,map_degree_comparison.csv}")
    _model_args(p)
    _grid_args(p)
    p.set_defaults(func=cmd_grid)
    p = add("view", "show the grid postures in meshcat (reads <results>/<subject>/postures.json); "
                                    "--html FILE writes a self-contained page instead")
    _model_args(p)
    p.add_argument("--html", type=Path, default=None)
    p.set_defaults(func=cmd_view)
    p = add("reproduce", "every stage and every figure/table into <results>/ "
                                         "(figures as PNG + CSV, postures.html)")
    _model_args(p)
    _grid_args(p)
    p.add_argument("--quick", action="store_true", help="coarse grid (4 cm) and 4 starts: a fast smoke run")
    p.add_argument("--no-html", action="store_true", help="skip the meshcat HTML page")
    p.set_defaults(func=cmd_reproduce)
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        args.func(args)
    except (ValueError, FileNotFoundError, NotImplementedError) as exc:
        print(f"posturemap {args.command}: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
