"""Seed 000's perturbations and protocols on the simulator: reaching, pushes, loading change, tuning helpers."""

import dataclasses

import numpy as np
import pytest

from posturemap.control.base import constant_stimulation
from posturemap.feedback.controller import AccelerationFeedback
from posturemap.feedback.experiments import cubic_minimum, loading_change
from posturemap.feedback.perturbations import INCH, OneArmSupport, PelvisPush, reaching_arm, run_trial
from posturemap.feedback.setup import seed000_context


@pytest.fixture(scope="module")
def ctx():
    return seed000_context("nataraj2012")


def test_loading_change_and_cubic_minimum():
    t = np.arange(0, 4, 0.01)
    load = 10 + np.where((t > 1.0) & (t < 1.5), 4.0, 0.0)
    ch = loading_change(t, load, [1.0, 3.0])
    assert ch[0] == pytest.approx(4.0 * 49 / 101) and ch[1] == 0.0      # 49 of the 101 samples in [1, 2] s are up
    x = np.array([0, 0.25, 0.5, 0.75, 1, 1.5, 2])
    best, c = cubic_minimum(x, (x - 0.6) ** 2 + 3, 0, 2)
    assert best == pytest.approx(0.6, abs=0.05)


def test_reaching_arm_paths_and_loads(ctx):
    m, z = ctx.setup.model, ctx.z_quiet
    arm = reaching_arm(m, z, "ap", "lift", n_shifts=2, first_onset=1.0)
    assert np.allclose(arm.onsets(), [1.0, 3.0])
    mv = arm.moves[0]
    p_end = arm.hand(mv.onset + mv.duration)[0]
    assert p_end[0] == pytest.approx(6 * INCH) and p_end[2] == pytest.approx(0.0, abs=1e-12)
    assert np.allclose(arm.hand(mv.onset)[1], 0) and np.allclose(arm.hand(mv.onset + mv.duration)[1], 0)
    # mid-lift the hand carries the jar (weight + inertia) and the arm's own inertia; at rest, nothing
    tm = mv.onset + 0.5 * mv.duration
    a_z = arm.hand(tm)[2][2]
    assert arm.hand(tm)[3] == 1.0 and a_z < 0                      # carrying, decelerating at the top of the lift
    assert arm.force(tm)[2] == pytest.approx(-arm.object_mass * (9.80665 + a_z) - arm.arm_mass * a_z)
    assert np.allclose(arm.force(0.5), 0)
    back = arm.moves[1]
    assert np.allclose(back.start, mv.end) and np.allclose(back.end, 0)
    slide = reaching_arm(m, z, "ml", "slide", n_shifts=1, first_onset=1.0)
    mvs = slide.moves[0]
    f = slide.force(mvs.onset + 0.5 * mvs.duration)             # peak speed: friction opposes the motion (+y)
    assert f[1] < 0 and f[2] == 0.0
    tune = reaching_arm(m, z, "ap", "slide", n_shifts=3, return_immediately=True)
    assert len(tune.moves) == 6 and tune.object_mass < 0.1


def test_reaching_arm_vectorised_path_is_the_per_step_one(ctx):
    """hand_many / com_corrections (the trial's post-processing) give what hand / com_correction (the simulator's
    steps) give at every 5-ms instant, touching moves and rest included; moves that overlap are refused."""
    m, z = ctx.setup.model, ctx.z_quiet
    for axis, mode, back in (("ap", "lift", False), ("ml", "slide", False), ("ap", "slide", True)):
        arm = reaching_arm(m, z, axis, mode, n_shifts=3, return_immediately=back, rng=np.random.default_rng(3),
                           jitter=0.1)
        t = np.r_[np.arange(0.0, arm.onsets()[-1] + 2.0, 0.005), [mv.onset + mv.duration for mv in arm.moves]]
        many = arm.hand_many(t)
        for i, ti in enumerate(t):
            one = arm.hand(ti)
            for k in range(3):
                assert np.allclose(many[k][i], one[k], rtol=0, atol=1e-12), (axis, mode, ti, k)
            assert many[3][i] == pytest.approx(one[3], abs=1e-12) and bool(many[4][i]) == one[4]
        assert np.allclose(arm.com_corrections(t), [arm.com_correction(ti) for ti in t], rtol=0, atol=1e-12)
    mv = arm.moves[0]
    with pytest.raises(ValueError, match="follow one another"):
        dataclasses.replace(arm, moves=(mv, dataclasses.replace(mv, onset=mv.onset + 0.5 * mv.duration)))


def test_loaded_dynamics_obeys_newton(ctx):
    """A pelvis push changes (contact forces + push) by exactly M times the CoM acceleration change."""
    import pinocchio as pin
    dyn = ctx.sim.dynamics
    s = ctx.setup
    z, v = ctx.z_quiet, np.zeros(dyn.nv)
    a = s.table.activations(s.table.pw_min, s.muscles.names)
    push = PelvisPush(onset=0.0, duration=0.2, amplitude=40.0, direction=(1, 0.5, 0))
    out = []
    for loads in ([], [push]):
        dyn.loads = loads
        dyn.tick(0.1)
        _, vdot, _ = dyn.evaluate(z, v, a, a, np.zeros((2, 3)))
        q = dyn.q_from_z(z)
        data = s.model.model.createData()
        pin.centerOfMass(s.model.model, data, q, v, vdot)
        pin.framesForwardKinematics(s.model.model, data, q)
        fw = 0
        for cm, w in zip(dyn.constraint_models, dyn.contact_wrenches()):
            R = data.oMf[s.model.model.getFrameId(cm.name)].rotation
            fw = fw + R @ w[:3]
        out.append((data.acom[0].copy(), fw))
    dyn.loads = []
    dacom = out[1][0] - out[0][0]
    dforce = out[1][1] - out[0][1] + push.force(0.1)
    assert np.allclose(s.model.total_mass * dacom, dforce, atol=1e-6 * np.abs(dforce).max())


def test_one_arm_support_and_a_trial(ctx):
    s = ctx.setup
    assert isinstance(ctx.sim.upper_limb, OneArmSupport)
    tr = run_trial(ctx.sim, constant_stimulation(s.table, s.muscles.names), z0=ctx.z_quiet, duration=1.0)
    assert np.allclose(tr.result.shoulder_forces[:, 0], 0.0)          # the right arm does not support
    assert len(tr.t) == 201 and np.allclose(np.diff(tr.t), 0.005)
    assert tr.support_load.max() < 30.0                               # quiet standing on one arm
    assert np.abs(tr.com_acc[:, :2]).max() < 0.05


def test_feedback_reduces_the_support_load_after_a_push(ctx, net_and_problem):
    from posturemap.feedback.accelerometers import TrueComAcceleration
    net, _ = net_and_problem
    s = ctx.setup
    push = PelvisPush(onset=0.5, duration=0.2, amplitude=57.0, direction=(0, 1, 0))
    res = {}
    for cond in ("constant", "feedback"):
        c = (constant_stimulation(s.table, s.muscles.names) if cond == "constant" else
             AccelerationFeedback(net, s.table, s.muscles.names, estimator=TrueComAcceleration(ctx.sim.dynamics, s.model)))
        tr = run_trial(ctx.sim, c, [push], z0=ctx.z_quiet, duration=1.8)
        res[cond] = loading_change(tr.t, tr.support_load, [0.5])[0]
    assert res["feedback"] < res["constant"]
