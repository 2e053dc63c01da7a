"""The simulator's compiled engine runs what its Pinocchio engine runs: same records and metrics."""

import dataclasses

import numpy as np
import pytest

from posturemap.control.base import BaselineStimulation, NoStimulation
from posturemap.feedback.perturbations import OneArmSupport
from posturemap.simulation.dynamics import PointForce, StepLog
from posturemap.simulation.simulator import SimulationConfig, Simulator
from posturemap.simulation.upper_limb import UpperLimbPD

from .test_simulator import Push, _pelvis_push

SERIES = ("z", "v", "com", "shoulder_forces", "activations", "excitations", "contact_wrenches", "muscle_forces",
          "torso_moments", "torso_pitch", "drift_position")
METRICS = ("effort_integral_Ns", "mean_effort_N", "tracking_integral_m2s", "force_squared_integral_N2s",
           "max_drift_position_m", "simulated_time_s", "mean_walker_hand_force_N")


def _pair(sim, **changes):
    mk = lambda engine: sim.copy(upper_limb=UpperLimbPD(sim.upper_limb.gains), engine=engine, **changes)
    return mk("compiled"), mk("pinocchio")


def _same(rc, rp, atol=1e-8):
    assert rc.metrics["engine"] == "compiled" and rp.metrics["engine"] == "pinocchio"
    assert rc.t.shape == rp.t.shape
    np.testing.assert_array_equal(rc.t, rp.t)
    for k in SERIES:
        np.testing.assert_allclose(getattr(rc, k), getattr(rp, k), rtol=1e-7, atol=atol, err_msg=k)
    np.testing.assert_allclose(rc.com, rp.com, atol=1e-9)
    for k in METRICS:
        if rp.metrics[k] is None:
            assert rc.metrics[k] is None
        else:
            np.testing.assert_allclose(rc.metrics[k], rp.metrics[k], rtol=1e-8, atol=1e-12, err_msg=k)
    assert rc.metrics["failed"] == rp.metrics["failed"] and rc.metrics["failure"] == rp.metrics["failure"]


@pytest.mark.slow      # two engines, two runs: about 30 s
def test_engines_agree_on_a_pushed_shoulder_run_with_the_walker(sim, human, human_neutral, baseline, muscles):
    c, p = _pair(sim, duration=1.0, record_period=0.01)
    ctrl = BaselineStimulation(muscles.names, baseline)
    cmd = Push(human, human_neutral.z)
    _same(c.run(ctrl, cmd), p.run(ctrl, cmd))


def test_engines_agree_without_a_walker_and_with_observation_noise(sim, baseline, muscles):
    c, p = _pair(sim, duration=0.6, walker=None, com_noise_std=0.002, seed=4)
    ctrl = BaselineStimulation(muscles.names, baseline)
    _same(c.run(ctrl), p.run(ctrl))


def test_engines_agree_with_a_load_and_an_observer_step_by_step(sim, baseline, muscles):
    c, p = _pair(sim, duration=0.5)
    ctrl = BaselineStimulation(muscles.names, baseline)
    lc, lp = StepLog(), StepLog()
    push = PointForce("pelvis", _pelvis_push)
    rc, rp = c.run(ctrl, loads=[push], observers=[lc]), p.run(ctrl, loads=[push], observers=[lp])
    _same(rc, rp)
    assert len(lc.log) == len(lp.log) == 101
    np.testing.assert_allclose([s.vdot for s in lc.log], [s.vdot for s in lp.log], rtol=1e-7, atol=1e-7)
    np.testing.assert_array_equal([s.t for s in lc.log], [s.t for s in lp.log])


def test_engines_agree_on_one_arm_support(sim, human, human_neutral, muscles, baseline):
    ctrl = BaselineStimulation(muscles.names, baseline)
    runs = []
    for engine in ("compiled", "pinocchio"):
        cfg = dataclasses.replace(sim.config, duration=0.4, engine=engine)
        s = Simulator(human, muscles, human_neutral.z, cfg, OneArmSupport(), dynamics=sim.dynamics)
        runs.append(s.run(ctrl))
    _same(*runs)
    assert np.all(runs[0].shoulder_forces[:, 0] == 0.0)          # the right arm is free


def test_engines_agree_on_a_fall(sim, human_neutral, muscles):
    c, p = _pair(sim, duration=3.0, walker=None, upper_limb_period=0.005, on_failure="stop")
    weak = dataclasses.replace  # noqa: F841  (documenting: no support, no stimulation)
    from posturemap.simulation.upper_limb import UpperLimbGains
    soft = UpperLimbGains(np.full((2, 3), 1e-3), np.zeros((2, 3)))
    c = c.copy(upper_limb=UpperLimbPD(soft))
    p = p.copy(upper_limb=UpperLimbPD(soft))
    rc, rp = c.run(NoStimulation(muscles.names)), p.run(NoStimulation(muscles.names))
    assert rp.metrics["failed"] and "fell" in rp.metrics["failure"]
    _same(rc, rp, atol=1e-6)


def test_engine_choice_is_reported_and_checked(sim, muscles, baseline):
    ctrl = BaselineStimulation(muscles.names, baseline)
    auto = sim.copy(upper_limb=UpperLimbPD(sim.upper_limb.gains), duration=0.1)
    assert auto.engine_for(ctrl) == ("compiled" if sim.dynamics.compiled else "pinocchio")
    euler = sim.copy(upper_limb=UpperLimbPD(sim.upper_limb.gains), duration=0.1, integrator="euler")
    assert euler.engine_for(ctrl) == "pinocchio"
    assert euler.run(ctrl).metrics["engine"] == "pinocchio"
    with pytest.raises(ValueError, match="integrator 'euler'"):
        sim.copy(upper_limb=UpperLimbPD(sim.upper_limb.gains), duration=0.1, integrator="euler",
                 engine="compiled").run(ctrl)
    halved = sim.copy(upper_limb=UpperLimbPD(sim.upper_limb.gains), duration=0.1, dt=0.0025, engine="compiled")
    with pytest.raises(ValueError, match="dt 0.0025"):
        halved.run(ctrl)
    with pytest.raises(ValueError, match="engine must be one of"):
        SimulationConfig(engine="fast")

    class Odd(UpperLimbPD):
        def update(self, shoulder_positions, commanded_positions):
            return 2.0 * super().update(shoulder_positions, commanded_positions)

    assert sim.copy(upper_limb=Odd(sim.upper_limb.gains), duration=0.1).engine_for(ctrl) == "pinocchio"


def _cubic_follower(human, human_neutral, muscles, baseline, degree=3):
    """A posture follower on a smooth synthetic cubic around the neutral CoM (activations 0-1, clipped)."""
    from posturemap.control.base import PostureFollower
    from posturemap.posture.polymap import fit_polynomial_map
    rng = np.random.default_rng(3)
    c0 = human_neutral.com[:2]
    x, y = c0[0] + rng.uniform(-0.1, 0.1, 60), c0[1] + rng.uniform(-0.1, 0.1, 60)
    a = np.clip(baseline[None, :] + 3.0 * np.outer(x - c0[0], rng.uniform(-1, 1, len(baseline)))
                + 2.0 * np.outer(y - c0[1], rng.uniform(-1, 1, len(baseline))), 0, 1)
    pmap = fit_polynomial_map(x, y, a, degree, list(muscles.names), "1", kind="activation_map")
    return PostureFollower(pmap, muscles.names, minimum=0.5 * np.asarray(baseline))


def test_blocks_with_the_law_in_c_run_what_the_python_periods_run(sim, human, human_neutral, muscles, baseline,
                                                                  monkeypatch):
    import posturemap.simulation.compiled_run as cr
    ctrl = _cubic_follower(human, human_neutral, muscles, baseline)
    c, p = _pair(sim, duration=2.5, record_period=0.01)
    cmd = Push(human, human_neutral.z)
    blocks = c.run(ctrl, cmd)
    monkeypatch.setattr(cr, "law_vector", lambda *a: None)          # every period through controller.update
    periods = c.run(ctrl, cmd)
    # the law's products may fuse (FMA) in C: the two paths agree to rounding, the stiff shoulder springs
    # (5030 N/m) turning 1e-15 m into 1e-11 N
    for k in ("com", "excitations", "activations", "z"):
        np.testing.assert_allclose(getattr(blocks, k), getattr(periods, k), rtol=0, atol=1e-12, err_msg=k)
    np.testing.assert_allclose(blocks.shoulder_forces, periods.shoulder_forces, rtol=0, atol=1e-9)
    assert blocks.metrics["mean_effort_N"] == pytest.approx(periods.metrics["mean_effort_N"], rel=1e-13)
    _same(blocks, p.run(ctrl, cmd))


def test_only_a_law_the_controller_class_declares_is_compiled(human, human_neutral, muscles, baseline):
    from types import SimpleNamespace
    from posturemap.control.base import compiled_law
    from posturemap.simulation.compiled_run import law_vector
    base = BaselineStimulation(muscles.names, baseline)
    law = compiled_law(base)
    assert law["degree"] == 0 and np.array_equal(law["coefficients"][:, 0], baseline)

    class Doubled(BaselineStimulation):
        def compute(self, obs):
            return 2 * super().compute(obs)

    class Renamed(BaselineStimulation):
        name = "renamed"

    assert compiled_law(Doubled(muscles.names, baseline)) is None           # its compute is not the law's
    assert compiled_law(Renamed(muscles.names, baseline)) is not None
    plan, cs = SimpleNamespace(order=list(range(len(muscles.names)))), SimpleNamespace(nm=len(muscles.names))
    assert law_vector(_cubic_follower(human, human_neutral, muscles, baseline, degree=4), plan, cs) is None
    L = law_vector(_cubic_follower(human, human_neutral, muscles, baseline, degree=2), plan, cs)
    assert L is not None and L.size == 4 + 10 * len(muscles.names) + len(muscles.names)


def test_a_recording_log_and_a_quiet_load_leave_the_run_unchanged(sim, muscles, baseline, monkeypatch):
    """A StepLog (passive) gets its samples after the run and a load that says when it acts is evaluated only
    then: the run, the log and the failure bookkeeping are those of the step-by-step run, bit for bit."""
    import posturemap.simulation.compiled_run as cr
    from posturemap.feedback.perturbations import PelvisPush

    class Reading(BaselineStimulation):
        reads_step_log = True                      # as a controller with a log-reading estimator

    push = PelvisPush(onset=0.31, duration=0.2, amplitude=40.0, direction=(0, 1, 0))
    c = sim.copy(upper_limb=UpperLimbPD(sim.upper_limb.gains), duration=1.23, engine="compiled")
    runs = []
    for ctrl in (BaselineStimulation(muscles.names, baseline), Reading(muscles.names, baseline)):
        log = StepLog()
        runs.append((c.run(ctrl, loads=[push], observers=[log]), log.trajectory()))
    monkeypatch.setattr(cr, "load_active", lambda *a: True)
    log = StepLog()
    runs.append((c.run(BaselineStimulation(muscles.names, baseline), loads=[push], observers=[log]), log.trajectory()))
    (r0, l0), *others = runs
    assert len(l0["t"]) == 247 and push.active(0.3, 0.31) and not push.active(0.52, 0.6)
    for r, lg in others:
        for k in ("t", "z", "v", "a", "u", "vdot"):
            np.testing.assert_array_equal(l0[k], lg[k], err_msg=k)
        np.testing.assert_array_equal(r0.com, r.com)
        np.testing.assert_array_equal(r0.shoulder_forces, r.shoulder_forces)
