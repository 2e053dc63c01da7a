"""Forward-simulation benchmark: the compiled engine against the Pinocchio engine; compiled against interpreted body.

    python benchmarks/bench_simulation.py [--subject-dir results/audu2014] [--workers N] [--compare-duration 10]
                                          [--rounds 3] [--quick] [--json PATH]

Compared, in interleaved rounds, on a ``--compare-duration``-s run of the posture follower's forward shift:
(1) the compiled engine (``SimulationConfig(engine="compiled")``: the whole 5-ms step in C) against the
Pinocchio engine (``engine="pinocchio"``: Python RK4 over Pinocchio's ``constraintDynamics`` and the
compiled body terms -- the simulator before the compiled engine); (2) the Pinocchio engine with the
body terms compiled against interpreted (``compile=False``, what runs without a C compiler).
Prints (does not assert) also: the real-time factor of a 30-s forward shift with all muscles and the
posture follower (target >= 100x), the constraint drift, the step-halving check of the integrator
(RK4 at 5 ms vs 2.5 ms vs 1.25 ms, on the Pinocchio engine, which takes any dt), and the wall time of
all protocol runs on the grid's executor (no baseline: timed once).  Needs the subject's joint-angle
map, activation map and statics (``posturemap reproduce`` writes them); without them it benchmarks
standing at neutral with baseline stimulation.  ``--quick``: 2-s runs, step halving over 2 s, no
30-s run and no protocol runs.
"""

import _rounds

_rounds.pin_blas_env()

import argparse
import dataclasses
import os
import time
from pathlib import Path

import numpy as np

from posturemap.muscles.activation_map import baseline_activations, seed002_muscles
from posturemap.control.base import BaselineStimulation
from posturemap.infra.executors import make_executor
from posturemap.model.standing import human_model
from posturemap.posture.solver import neutral_posture
from posturemap.simulation.protocol import ProtocolContext, run_protocol, spec_from_artifacts
from posturemap.simulation.simulator import SimulationConfig, Simulator
from posturemap.simulation.upper_limb import UpperLimbGains


def interpreted_twin(sim: Simulator) -> Simulator:
    """The same simulator (model, muscles, config, upper-limb model) on dynamics built with compile=False."""
    ul = type(sim.upper_limb)(sim.upper_limb.gains, sim.upper_limb.n, sim.upper_limb.period)
    return Simulator(sim.model, sim.muscles, sim.neutral_z,
                     dataclasses.replace(sim.config, compile=False, engine="pinocchio"), ul)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--subject-dir", type=Path, default=Path("results/audu2014"))
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--compare-duration", type=float, default=None,
                    help="simulated seconds per run in the compiled/interpreted rounds (default 10; --quick: 2)")
    _rounds.add_arguments(ap)
    a = ap.parse_args(argv)
    report = _rounds.Report("bench_simulation", a)
    duration = a.compare_duration or (2.0 if a.quick else 10.0)
    gains = UpperLimbGains.paper()
    try:
        spec = spec_from_artifacts(a.subject_dir)
    except (FileNotFoundError, ValueError) as exc:
        report.note(f"no protocol artifacts ({exc}); benchmarking standing at neutral")
        spec = None
    if spec is not None:
        ctx = ProtocolContext.get(spec)
        t0 = time.perf_counter()
        sim = ctx.simulator(gains)
        ctrl = ctx.controller("posture_follower")
        cmd = ctx.command("forward")
        sim.with_duration(0.1).run(ctrl, cmd)                   # warm-up: compile, shoulder path
        print(f"set-up (model, muscles, compiled dynamics, shoulder path): {time.perf_counter() - t0:.2f} s")
        what = f"forward simulation, {duration:g} s of the posture follower's forward shift"
    else:
        model = human_model("audu2014")
        muscles = seed002_muscles(model)
        neutral = neutral_posture(model)
        base = baseline_activations(model, muscles, neutral.z)
        sim = Simulator(model, muscles, neutral.z, SimulationConfig())
        ctrl = BaselineStimulation(muscles.names, np.clip([base["activations"][n] for n in muscles.names], 0, 1))
        cmd = None
        what = f"forward simulation, {duration:g} s standing at neutral, baseline stimulation"
    n_muscles = len(sim.muscles.names)
    base_what = what
    eng_c, eng_p = sim.copy(engine="compiled", duration=duration), sim.copy(engine="pinocchio", duration=duration)
    eng_c.run(ctrl, cmd)                                          # warm-up: the compiled step (cached on disk)
    res = _rounds.run_rounds([_rounds.Contender("compiled engine", lambda: eng_c.run(ctrl, cmd)),
                              _rounds.Contender("pinocchio engine", lambda: eng_p.run(ctrl, cmd))],
                             a.rounds, blas_threads=a.blas_threads)
    dc = float(np.abs(res.values["compiled engine"].com - res.values["pinocchio engine"].com).max())
    print(f"max CoM difference compiled vs Pinocchio engine over {duration:g} s: {dc:.1e} m")
    report.add(res.compare("compiled engine", "pinocchio engine",
                           f"{base_what} ({n_muscles} muscles): compiled engine vs Pinocchio engine",
                           note=f"max CoM difference {dc:.0e} m"))
    sim = sim.copy(engine="pinocchio")
    what += f" ({n_muscles} muscles), Pinocchio engine: compiled vs interpreted body terms"
    if not sim.dynamics.compiled:
        report.add(_rounds.Comparison.missing(what, "compiled", "interpreted",
                                              "no C compiler: the dynamics are interpreted, nothing to compare",
                                              a.rounds, a.blas_threads))
    else:
        t0 = time.perf_counter()
        slow = interpreted_twin(sim)
        print(f"interpreted twin (compile=False) built in {time.perf_counter() - t0:.2f} s")
        fast_d, slow_d = sim.with_duration(duration), slow.with_duration(duration)
        res = _rounds.run_rounds([_rounds.Contender("compiled", lambda: fast_d.run(ctrl, cmd)),
                                  _rounds.Contender("interpreted", lambda: slow_d.run(ctrl, cmd))],
                                 a.rounds, blas_threads=a.blas_threads)
        dc = float(np.abs(res.values["compiled"].com - res.values["interpreted"].com).max())
        print(f"max CoM difference compiled vs interpreted over {duration:g} s: {dc:.1e} m")
        report.add(res.compare("compiled", "interpreted", what, note=f"max CoM difference {dc:.0e} m"))
    if spec is not None and not a.quick:
        res = ctx.run("posture_follower", "forward", gains)
        m = res.metrics
        print(f"one 30-s run ({n_muscles} muscles, posture follower, forward shift, {m.get('engine')} engine): "
              f"{m['wall_time_s']:.2f} s wall, "
              f"real-time factor {m['real_time_factor']:.1f}x (target >= 100x), {m['n_evaluations']} RHS evaluations "
              f"({1e6 * m['wall_time_s'] / m['n_evaluations']:.0f} us each incl. overhead), compiled: {m['compiled']}")
        print(f"max constraint drift over 30 s: {m['max_drift_position_m']:.2e} m, "
              f"{m['max_drift_rotation_rad']:.2e} rad (target <= 1e-6 m)")
        report.timing("one 30-s posture-follower run (once)", m["wall_time_s"], real_time_factor=m["real_time_factor"])
    elif spec is None:
        m = sim.run(ctrl).metrics
        print(f"one 30-s run standing: real-time factor {m['real_time_factor']:.1f}x, drift "
              f"{m['max_drift_position_m']:.2e} m")
    # step halving over the first seconds of the run
    span = 2.0 if a.quick else 10.0
    runs = {}
    for dt in (0.005, 0.0025, 0.00125):
        ul = type(sim.upper_limb)(sim.upper_limb.gains, sim.upper_limb.n, sim.upper_limb.period)
        runs[dt] = sim.copy(upper_limb=ul, dt=dt, duration=span).run(ctrl, cmd)      # shares the compiled dynamics
    e1 = np.abs(runs[0.005].com - runs[0.00125].com).max()
    e2 = np.abs(runs[0.0025].com - runs[0.00125].com).max()
    print(f"step halving (RK4, first {span:g} s): max CoM difference to dt = 1.25 ms: dt 5 ms {e1:.2e} m, "
          f"2.5 ms {e2:.2e} m (ratio {e1 / e2:.1f}; 4th order ~ 15)")
    if spec is not None and not a.quick:
        t0 = time.perf_counter()
        with make_executor(None, a.workers) as ex:
            metrics = run_protocol(spec, gains, None, executor=ex)
        wall = time.perf_counter() - t0
        n = sum(len(v) for v in metrics.values())
        print(f"all {n} protocol runs on {a.workers} worker(s): {wall:.1f} s wall "
              f"({wall / n:.2f} s per run; includes worker start-up and compilation cache loads)")
        report.timing(f"all {n} protocol runs on {a.workers} workers (once)", wall)
    return report.finish()


if __name__ == "__main__":
    main()
