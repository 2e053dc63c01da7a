"""The ``posturemap`` command: one subcommand per stage, and ``reproduce``.

Settings come from a study TOML file (``--config``; by default the shipped
study of the subject, ``posturemap/data/study_<subject>.toml``); options given
on the command line override the file.  Every subcommand says in its
``--help`` what it reads and writes.  Results go under ``--results`` (default
``results/``), one folder per subject or robot; a log of each run is appended
to ``<results>/posturemap.log``.
"""

from __future__ import annotations

from pathlib import Path
import argparse
import importlib.metadata
import json
import logging
import sys
import time

import numpy as np

from .infra import locks, progress
from .infra.artifacts import is_bare_name, require_model
from .infra.errors import PosturemapError
from .model.playback import RunScene, write_run_html
from .model.viewer import PostureViewer, write_static_html
from .pipeline.folders import locked
from .pipeline.playback_files import load_run
from .pipeline.report import console_summary, write_report
from .pipeline.reproduce import REPORT_ORDER, reproduce, run_trajopt
from .pipeline.settings import ConfigError, load_config
from .pipeline import summaries
from .pipeline.stages import (PostureStageConfig, run_export_stage, run_posture_stages, run_seed000_stages,
                              run_shift_stages, stage_dir)
from .posture.grid import load_grid
from .posture.polymap import load_map
from .pipeline.seed002 import run_gain_search_stage
from .simulation.gain_search import GainSearchSettings
from .stimulation.adapters import table_for_subject
from .stimulation.replay import main as replay_main


log = logging.getLogger("posturemap")

QUICK_GRID = {"ap_min": 0.0, "ap_max": 0.16, "ml_min": -0.08, "ml_max": 0.08, "step": 0.04, "n_starts": 4}
QUICK_GAINS = {"per_condition_evals": 1, "joint_evals": 1}
QUICK_SEED000 = {"induced_trials": 6, "regression_reps": 2, "regression_shifts": 2, "tuning_shifts": 2,
                 "evaluation_trials": 3}
# --quick: one shift on a coarse mesh, the mesh check without refinement, no replay
QUICK_TRAJOPT = {"targets": "forward", "intervals": 20, "refine_rounds": 0, "replay": False}


# --- options ------------------------------------------------------------------------------------

def _common(p):
    p.add_argument("--config", default=None,
                   help="study TOML file or shipped study name (default: the subject's shipped study)")
    p.add_argument("--subject", default=None,
                   help="shipped subject (audu2014, nataraj2012) or a subject TOML file (overrides study.subject)")
    p.add_argument("--robot", default=None, help="a robot TOML file (any two-footed URDF) instead of a subject")
    p.add_argument("--results", type=Path, default=None, help="results folder (default results/)")
    p.add_argument("--workers", type=int, default=None, help="local worker processes (default: all cores)")
    p.add_argument("--scheduler", default=None, help="Dask scheduler address (tcp://host:port) to run on a cluster")
    p.add_argument("--lock-timeout", type=float, default=None, metavar="SECONDS",
                   help="how long to wait for a results folder another run is using before refusing "
                        f"(default {locks.DEFAULT_TIMEOUT_S:g} s; 0: refuse at once)")


def _grid_opts(p):
    p.add_argument("--ap", nargs=2, type=float, default=None, metavar=("MIN", "MAX"),
                   help="AP offsets of the CoM targets from neutral, m (anterior +)")
    p.add_argument("--ml", nargs=2, type=float, default=None, metavar=("MIN", "MAX"),
                   help="ML offsets from neutral, m (left +)")
    p.add_argument("--step", type=float, default=None, help="grid step, m")
    p.add_argument("--method", default=None, choices=["continuation", "multistart"],
                   help="grid method: continuation (default: one warm-started solve per point and a global check) "
                        "or multistart (the seed's: --starts random starts at every point)")
    p.add_argument("--check-every", type=int, default=None, metavar="K",
                   help="continuation: also solve every K-th point from --starts random starts (0: no check)")
    p.add_argument("--starts", type=int, default=None, help="random starts per point (multistart, check, retries)")
    p.add_argument("--seed", type=int, default=None, help="seed of the random starts")
    p.add_argument("--degree", type=int, default=None, help="degree of the joint-angle map (seed 002: 2)")


def _trajopt_opts(p):
    p.add_argument("--intervals", type=int, default=None, help="first collocation mesh of every ramp (trajopt)")
    p.add_argument("--endpoints", default=None, choices=["least-effort", "posture-optimisation"],
                   help="end postures of the ramps (trajopt)")
    p.add_argument("--targets", default=None, help="'all' or comma-separated shifts, e.g. forward,left (trajopt)")
    p.add_argument("--refine-rounds", type=int, default=None, help="adaptive mesh refinements per ramp (trajopt)")
    p.add_argument("--no-mesh-check", action="store_true", help="skip the mesh check and refinement (trajopt)")


def _overrides(args) -> dict:
    o = {"study": {}, "grid": {}, "maps": {}}
    for key, attr in (("subject", "subject"), ("workers", "workers"), ("scheduler", "scheduler")):
        if getattr(args, attr, None) is not None:
            o["study"][key] = getattr(args, attr)
    if getattr(args, "results", None) is not None:
        o["study"]["results"] = str(args.results)
    if getattr(args, "ap", None):
        o["grid"]["ap_min"], o["grid"]["ap_max"] = args.ap
    if getattr(args, "ml", None):
        o["grid"]["ml_min"], o["grid"]["ml_max"] = args.ml
    for key, attr in (("step", "step"), ("n_starts", "starts"), ("seed", "seed"), ("method", "method"),
                      ("check_every", "check_every")):
        if getattr(args, attr, None) is not None:
            o["grid"][key] = getattr(args, attr)
    if getattr(args, "degree", None) is not None:
        o["maps"]["joint_degree"] = args.degree
    o["trajopt"] = {}
    if getattr(args, "quick", False):
        o["grid"].update({k: v for k, v in QUICK_GRID.items() if k not in o["grid"]})
        o["gains"] = dict(QUICK_GAINS)
        o["seed000"] = dict(QUICK_SEED000)
        o["trajopt"] = dict(QUICK_TRAJOPT)
    for key, attr in (("intervals", "intervals"), ("endpoints", "endpoints"), ("targets", "targets"),
                      ("refine_rounds", "refine_rounds")):
        if getattr(args, attr, None) is not None:
            o["trajopt"][key] = getattr(args, attr)
    if getattr(args, "no_mesh_check", False):
        o["trajopt"]["mesh_check"] = False
    if getattr(args, "no_trajopt", False):
        o["trajopt"]["run"] = False
    return {k: v for k, v in o.items() if v}


def _config(args) -> dict:
    study = args.config
    if study is None:
        subject = args.subject or "audu2014"
        study = subject if is_bare_name(subject) else None       # a shipped name, whatever the cwd holds
        try:
            return load_config(study, _overrides(args))
        except ConfigError:
            if study is None:
                raise
            return load_config(None, _overrides(args))   # a subject with no shipped study: defaults
    return load_config(study, _overrides(args))


def _stage_cfg(args, cfg):
    robot = str(Path(args.robot).resolve()) if getattr(args, "robot", None) else None
    return PostureStageConfig.from_config(cfg, robot)


def _run_kwargs(args, cfg):
    return {"scheduler": cfg["study"]["scheduler"] or None, "workers": cfg["study"]["workers"] or None,
            "progress": not args.quiet}


# --- commands -----------------------------------------------------------------------------------

def _stage_command(upto):
    def run(args):
        cfg = _config(args)
        scfg = _stage_cfg(args, cfg)
        if scfg.spec.kind == "human":
            table_for_subject(scfg.spec.source)      # bad channel values stop here, not stages later
        res = run_posture_stages(scfg, cfg["study"]["results"], upto=upto, **_run_kwargs(args, cfg))
        print(summaries.posture_stages(res))
    return run


def _view_run(args, cfg, model):
    """``view --run FILE``: play a simulated shift or a trajectory-optimisation solution (see model.playback)."""
    run = load_run(args.run, model)
    frames = run.frames
    if args.plot:
        from .studies.run_timeseries import plot_run      # matplotlib: loaded only by the commands that plot
        jm = stage_dir(cfg["study"]["results"], _stage_cfg(args, cfg).spec) / "joint_angle_map.json"
        jmap = load_map(jm, expected_kind="joint_angle_map", expected_model_hash=model.model_hash) if jm.exists() else None
        written = plot_run(run, jmap, args.plot)
        print(f"wrote {', '.join(map(str, written))}" + ("" if jmap else f" (no {jm}: no commanded joint angles)"))
        if not args.html:
            return
    if args.html:
        write_run_html(args.html, model, frames, fps=args.fps)
        print(f"wrote {args.html}")
        return
    with PostureViewer(model, host=args.host) as viewer:
        RunScene(viewer, frames.resample(args.fps)).play(args.fps, repetitions=1000)
        print(f"meshcat viewer at {viewer.url()}: {frames.title}, {frames.duration:.1f} s "
              "(the Animations panel has the time slider; Ctrl-C to stop)")
        try:
            while True:
                time.sleep(1.0)
        except KeyboardInterrupt:
            pass


def cmd_view(args):
    cfg = _config(args)
    if args.run is not None:
        return _view_run(args, cfg, _stage_cfg(args, cfg).spec.build())
    scfg = _stage_cfg(args, cfg)
    path = stage_dir(cfg["study"]["results"], scfg.spec) / "postures.json"
    grid = load_grid(path)
    model = scfg.spec.build()
    require_model(path, grid["model"]["hash"], model.model_hash, "posture grid")
    postures = [p["z"] for p in grid["points"] if p["feasible"]]
    if args.html:
        write_static_html(args.html, model, postures)
        print(f"wrote {args.html}")
        return
    with PostureViewer(model, host=args.host) as viewer:
        print(f"meshcat viewer at {viewer.url()} (Ctrl-C to stop)")
        try:
            while True:
                for z in postures:
                    viewer.display(z)
                    time.sleep(0.5)
        except KeyboardInterrupt:
            pass


def cmd_reproduce(args):
    cfg = _config(args)
    kw = _run_kwargs(args, cfg)
    res = reproduce(cfg, _stage_cfg(args, cfg), scheduler=kw["scheduler"], workers=kw["workers"],
                    progress=kw["progress"], seed000=not args.seed002_only, html=not args.no_html)
    if args.json:
        print(json.dumps(res, indent=1))
    else:
        print(console_summary(Path(cfg["study"]["results"]), res["total_s"]))


def cmd_simulate(args, only_gains=False):
    cfg = _config(args)
    scfg = _stage_cfg(args, cfg)
    if scfg.spec.kind != "human":
        raise ValueError("the posture-shift simulations need a posturemap human subject, not a robot")
    res = run_posture_stages(scfg, cfg["study"]["results"], **_run_kwargs(args, cfg))
    kw = {k: v for k, v in _run_kwargs(args, cfg).items() if k != "progress"}
    progress = None if args.quiet else (lambda s: log.info("gains: %s", s))
    if only_gains:
        g = cfg["gains"]
        with locked(res["out"]):
            out = run_gain_search_stage(Path(res["out"]), GainSearchSettings(
                max_evaluations_per_condition=g["per_condition_evals"], max_evaluations_joint=g["joint_evals"],
                step=float(np.log(g["initial_step_factor"])), min_step=float(np.log(g["min_step_factor"]))),
                progress=progress, **kw)
        print(json.dumps({"gains": out["final_gains"], "converged": out.get("converged")}, indent=1))
        return
    run_shift_stages(cfg, Path(res["out"]), progress=progress, **kw)
    print(summaries.shift_stages(Path(res["out"])))


def cmd_seed000(args, upto=None):
    cfg = _config(args)
    res = run_seed000_stages(cfg, Path(cfg["study"]["results"]), upto=upto)
    print(json.dumps(res, indent=1))


def cmd_trajopt(args):
    cfg = _config(args)
    scfg = _stage_cfg(args, cfg)
    if scfg.spec.kind != "human":
        raise ValueError("the trajectory optimisation needs a posturemap human subject (muscles), not a robot")
    out = stage_dir(cfg["study"]["results"], scfg.spec)
    for name in ("postures.json", "protocol_summary.json"):
        if not (out / name).exists():
            raise FileNotFoundError(f"{out / name} is missing: run 'posturemap simulate' (or reproduce) first")
    kw = _run_kwargs(args, cfg)
    written = run_trajopt(cfg, out, scheduler=kw["scheduler"], workers=kw["workers"])
    print(json.dumps({"written": [str(p) for p in written]}, indent=1))


def cmd_export(args):
    cfg = _config(args)
    scfg = _stage_cfg(args, cfg)
    out = stage_dir(cfg["study"]["results"], scfg.spec)
    written = run_export_stage(out, cfg["study"]["subject"])
    print(summaries.written(written))


def cmd_report(args):
    cfg = _config(args)
    results = Path(cfg["study"]["results"])
    scfg = _stage_cfg(args, cfg)
    manifest = results / "manifest.json"
    md = write_report(results, manifest if manifest.exists() else None, order=REPORT_ORDER,
                      folders={"002": stage_dir(results, scfg.spec).name, "000": Path(cfg["seed000"]["subject"]).stem})
    print(summaries.written([md, md.with_name("REPORT.html")]))


def version() -> str:
    try:
        return importlib.metadata.version("posturemap")
    except importlib.metadata.PackageNotFoundError:        # a source tree on PYTHONPATH, not installed
        return "unknown (not installed)"


def cmd_replay(args):
    code = replay_main(args.replay_args)
    if code:
        raise SystemExit(code)


def cmd_live(args):
    """``posturemap live``: an exported controller against a stimulator (posturemap.pipeline.live)."""
    from .pipeline.live import run_live
    from .stimulation.sciencemode import NotArmedError, Terminated
    try:
        report = run_live(args.export, args.subject or "audu2014", args.rehastim, armed=args.arm,
                          inputs=args.inputs, duration_s=args.duration, device_map=args.device_map,
                          log_path=args.log)
    except NotArmedError as exc:
        print(exc)
        return
    except (KeyboardInterrupt, Terminated) as exc:   # the session already sent the stop command
        print("posturemap live: interrupted; stimulation stopped", file=sys.stderr)
        raise SystemExit(exc.code if isinstance(exc, Terminated) else 130) from None
    print(json.dumps(report.to_dict(), indent=1))


def _add_live(sub):
    text = ("run an exported controller live against a RehaStim2 (or the emulated one) on a simulated or logged "
            "input; reads EXPORT (export/*.json) and the subject's channel table and [stimulator] map, writes only "
            "--log JSONL; nothing is stimulated without --arm (docs/stimulator.md)")
    p = sub.add_parser("live", help=text, description=text)
    p.add_argument("export", type=Path, help="an exported controller (export/posture_follower.json, combined.json)")
    p.add_argument("--subject", default=None, help="shipped subject or subject TOML: the channel table and, "
                   "without --device-map, the [stimulator] channel map (default audu2014)")
    p.add_argument("--rehastim", required=True, metavar="PORT",
                   help="serial port of the RehaStim2 (e.g. /dev/ttyUSB0), or 'emulator' for the emulated device")
    p.add_argument("--device-map", default=None, metavar="TOML", help="a TOML file with the [stimulator] map")
    p.add_argument("--inputs", default="sway", metavar="sway|CSV",
                   help="the controller's input: 'sway' (a simulated AP sway) or a CSV log t_s,<inputs> "
                        "(default sway)")
    p.add_argument("--duration", type=float, default=10.0, metavar="S", help="seconds to run (default 10)")
    p.add_argument("--log", type=Path, default=None, metavar="JSONL", help="also log every frame (replay reads it)")
    p.add_argument("--arm", action="store_true",
                   help="really stimulate (without it the plan is printed and the port is not opened)")
    p.set_defaults(func=cmd_live)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="posturemap", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("-q", "--quiet", action="store_true", help="no progress output")
    ap.add_argument("-v", "--verbose", action="store_true", help="debug output on the console")
    ap.add_argument("--version", action="version", version=f"posturemap {version()}")
    sub = ap.add_subparsers(dest="command", required=True)

    def add(name, text):
        return sub.add_parser(name, help=text, description=text)
    p = add("model", "build a model; reads the subject TOML, writes <results>/<subject>/model/{<name>.urdf,model.json}")
    _common(p)
    p.set_defaults(func=_stage_command("model"))
    p = add("grid", "model + posture grid (--method); writes <results>/<subject>/postures.json (resumable cache "
                   "in .cache/)")
    _common(p)
    _grid_opts(p)
    p.set_defaults(func=_stage_command("grid"))
    p = add("fit", "grid + CoM->joint-angle map; reads postures.json, writes joint_angle_map.json/.csv, "
                   "joint_angle_fit.csv, map_check.json, map_degree_comparison.csv")
    _common(p)
    _grid_opts(p)
    p.set_defaults(func=_stage_command("fit"))
    p = add("statics", "grid + maps + static force sharing + activation map; reads postures.json, writes "
                       "statics.json/.csv, activation_map.json/.csv")
    _common(p)
    _grid_opts(p)
    p.set_defaults(func=_stage_command("statics"))
    p = add("view", "show the grid postures in meshcat (reads <results>/<subject>/postures.json), or play a run "
                    "(--run FILE); --html FILE writes a self-contained page instead")
    _common(p)
    p.add_argument("--html", type=Path, default=None)
    p.add_argument("--run", type=Path, default=None, metavar="RESULT",
                   help="play a run instead of the grid: a simulation result (<results>/<subject>/simulations/"
                        "*.npz: seed 002's shifts, seed 000's feedback runs) or a trajectory-optimisation solution "
                        "(<results>/<subject>/trajopt/**/*.json), with the CoM's path and its command on the floor, "
                        "the shoulder forces as arrows and the activations as bars")
    p.add_argument("--fps", type=float, default=10.0, help="--run: samples a second of run time played (default 10)")
    p.add_argument("--plot", type=Path, default=None, metavar="PNG",
                   help="--run: write the run's time series (joint angles vs the map's, UL effort, activations, CoM) "
                        "to PNG (+ .csv beside it) instead of playing it (with --html: both)")
    p.add_argument("--host", default="127.0.0.1", metavar="ADDRESS",
                   help="address the meshcat server listens on (default loopback 127.0.0.1; e.g. 0.0.0.0 to let "
                        "other machines watch: an explicit choice, the viewer has no authentication)")
    p.set_defaults(func=cmd_view)
    p = add("simulate", "seed 002's dynamic stages: the upper-limb gain search (Eq. 14) and the posture-shift "
                        "runs (five shifts under the seed's three conditions -- UL alone, baseline, posture "
                        "follower -- and our standing-minimum variant of the follower: 20 runs); reads the maps "
                        "and statics (runs them if needed), writes <results>/<subject>/"
                        "{gains.json,simulations/*.npz,protocol_summary.json}")
    _common(p)
    p.set_defaults(func=cmd_simulate)
    p = add("tune", "the upper-limb PD-gain search alone (Eq. 14, budget from the study's [gains]); writes "
                    "<results>/<subject>/gains.json")
    _common(p)
    p.set_defaults(func=lambda a: cmd_simulate(a, only_gains=True))
    p = add("accel-map", "seed 000: induced CoM accelerations per channel, the acceleration-stimulation QP grid and "
                         "the ANN trained on it; writes <results>/nataraj2012/seed000/{induced,accel_map,ann}.json")
    _common(p)
    p.set_defaults(func=lambda a: cmd_seed000(a, upto="accel_map_and_ann"))
    p = add("train", "seed 000: the same stages as accel-map (the ANN is trained on the QP grid it builds); "
                     "writes <results>/nataraj2012/seed000/ann.json")
    _common(p)
    p.set_defaults(func=lambda a: cmd_seed000(a, upto="accel_map_and_ann"))
    p = add("seed000", "every seed-000 stage: accel-map, accelerometer regression, gain tuning and evaluation; "
                       "writes <results>/nataraj2012/seed000/*.json")
    _common(p)
    p.set_defaults(func=cmd_seed000)
    p = add("trajopt", "the optimal lower bound of upper-limb effort for the five posture shifts (direct "
                       "collocation, IPOPT, adaptive mesh refinement; settings in the study's [trajopt]); reads "
                       "postures.json, protocol_summary.json, simulations/ and seed000_posture_shift.json, writes "
                       "<results>/<subject>/{trajopt/,lower_bound*.json,dynamic_activation_map*.json} and "
                       "<results>/comparisons/trajopt_lower_bound*.{png,csv,md}")
    _common(p)
    _trajopt_opts(p)
    p.set_defaults(func=cmd_trajopt)
    p = add("export", "the posture follower for embedded use; reads <results>/<subject>/activation_map.json and "
                      "the subject's channel table, writes <results>/<subject>/export/posture_follower.json, "
                      "pm_follower.{h,c}, pm_follower_safety.{h,c} and pm_follower_harness.c")
    _common(p)
    p.set_defaults(func=cmd_export)
    p = add("report", "collect what the studies wrote into one report; reads <results>/<subject>/{figures,tables}/, "
                      "<results>/comparisons/ and manifest.json, writes <results>/REPORT.md and REPORT.html "
                      "(self-contained: figures embedded)")
    _common(p)
    p.set_defaults(func=cmd_report)
    p = sub.add_parser("replay", add_help=False, help="read a stimulator log (CSV or JSON lines) back; "
                       "'posturemap replay --help' for its options")
    p.add_argument("replay_args", nargs=argparse.REMAINDER)
    p.set_defaults(func=cmd_replay)
    _add_live(sub)
    p = add("reproduce", "runs every stage of both seeds and every study; writes figures (PNG + CSV + caption, "
                         "meshcat pages) and tables (markdown + CSV) into <results>/<subject>/{figures,tables}/ per "
                         "seed, paper-vs-ours rows and the lower bound into <results>/comparisons/, then "
                         "<results>/{REPORT.md,REPORT.html,manifest.json}")
    _common(p)
    _grid_opts(p)
    p.add_argument("--quick", action="store_true", help="coarse grid (4 cm) and 4 starts: a fast smoke run")
    p.add_argument("--no-html", action="store_true", help="skip the meshcat HTML page")
    p.add_argument("--seed002-only", action="store_true", help="skip seed 000's CoM-acceleration feedback stages")
    p.add_argument("--no-trajopt", action="store_true", help="skip the trajectory-optimisation lower bound")
    p.add_argument("--json", action="store_true",
                   help="print the run's summary as JSON (files written, posture-stage summary) instead of the "
                        "few lines naming the report and the headline numbers")
    _trajopt_opts(p)
    p.set_defaults(func=cmd_reproduce)
    return ap


class _ConsoleFilter(logging.Filter):
    """Keeps records meant for the log file only (an error the command prints itself) off the console."""
    def filter(self, record):
        return not getattr(record, "file_only", False)


class _LogFile(logging.FileHandler):
    """The log file; when it cannot be written (a full disk) it says so once, in one line naming the file, and
    stops writing (the logging module would print a traceback for every record)."""
    failed = False

    def emit(self, record):
        if not self.failed:
            super().emit(record)

    def handleError(self, record):
        exc = sys.exc_info()[1]
        if not self.failed:
            self.failed = True
            print(f"posturemap: warning: cannot write the log {self.baseFilename}: "
                  f"{_one_line(exc) if exc else 'write failed'} (log writing stopped)", file=sys.stderr)


def _results_folder(args) -> Path:
    """Where the command writes: ``--results``, else the study's ``[study] results`` (so the log goes with the
    artifacts)."""
    if getattr(args, "results", None) is not None:
        return Path(args.results)
    if not hasattr(args, "config"):                       # replay: writes no results
        return Path("results")
    return Path(_config(args)["study"]["results"])


def _setup_logging(args, results: Path):
    results.mkdir(parents=True, exist_ok=True)
    log.setLevel(logging.DEBUG)
    log.handlers.clear()
    fh = _LogFile(results / "posturemap.log")
    fh.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(message)s"))
    log.addHandler(fh)
    console = logging.StreamHandler(sys.stderr)
    console.setLevel(logging.DEBUG if args.verbose else logging.WARNING if args.quiet else logging.INFO)
    console.addFilter(_ConsoleFilter())
    log.addHandler(console)


# errors a command reports in one line (exit status 2); anything else is a bug and keeps its traceback
_REPORTED = (PosturemapError, OSError, ValueError, NotImplementedError, RuntimeError)


def _one_line(exc: BaseException) -> str:
    text = str(exc) or type(exc).__name__
    if isinstance(exc, OSError) and exc.filename is not None and str(exc.filename) not in text:
        text = f"{text}: {exc.filename}"
    return " ".join(text.split())


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv and argv[0] == "replay":       # its own parser: every option goes to posturemap.replay
        return replay_main(argv[1:])
    args = build_parser().parse_args(argv)
    try:
        results = _results_folder(args)
    except _REPORTED as exc:               # the study or subject cannot be read
        print(f"posturemap {args.command}: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    try:
        _setup_logging(args, results)
    except OSError as exc:                 # the results folder cannot hold the log: nothing can be written
        print(f"posturemap {args.command}: error: results folder {results}: {_one_line(exc)}", file=sys.stderr)
        return 2
    progress.enable(not args.quiet)
    if getattr(args, "lock_timeout", None) is not None:
        try:
            locks.set_default_timeout(args.lock_timeout)
        except ValueError as exc:
            print(f"posturemap {args.command}: error: {exc}", file=sys.stderr)
            return 2
    log.debug("posturemap %s", " ".join(argv))
    try:
        args.func(args)
    except _REPORTED as exc:
        message = f"posturemap {args.command}: error: {_one_line(exc)}"
        log.error(message, extra={"file_only": True})       # in the log file; printed once below
        print(message, file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        # every stage writes what it finished as it finishes (the grid point by point, each stage's artifact
        # atomically): a rerun of the same command picks up there
        message = (f"posturemap {args.command}: interrupted; finished work is kept under "
                   f"{results}/ -- run the same command again to resume")
        log.warning(message, extra={"file_only": True})
        print(message, file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
