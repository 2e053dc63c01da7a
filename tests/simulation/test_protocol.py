import dataclasses

import numpy as np
import pytest

from posturemap.posture.joint_map import JOINT_ANGLE_MAP
from posturemap.muscles.activation_map import seed002_coupling, seed002_muscles
from posturemap.muscles.hill import SEED002_MUSCLES, MuscleSet  # noqa: F401
from posturemap.posture.polymap import fit_polynomial_map, save_map
from posturemap.simulation.protocol import (CONDITIONS, TARGETS, Eq15Mean, ProtocolContext, ProtocolSpec, ShiftTiming,
                                 eq15_means, eq15_means_table, mean_effort,
                                 percent_difference, percent_difference_table, run_protocol, spec_from_artifacts,
                                 summarise, target_offset, tracking_error)
from posturemap.simulation.simulator import SimulationConfig, SimulationResult
from posturemap.muscles.statics import StaticProblem, StaticsSettings
from posturemap.simulation.upper_limb import UpperLimbGains, torso_pitch


def test_timing_and_path_parameter():
    tm = ShiftTiming()
    assert tm.duration == 30.0
    s = tm.path_parameter([0, 5, 8, 11, 15, 19, 22, 25, 30])
    np.testing.assert_allclose(s, [0, 0, 0.5, 1, 1, 1, 0.5, 0, 0])
    with pytest.raises(ValueError):
        ShiftTiming(ramp=0)
    with pytest.raises(ValueError):
        ShiftTiming(dwell=-1)


def test_targets():
    np.testing.assert_allclose(target_offset("forward"), [0.1, 0])
    np.testing.assert_allclose(target_offset("right"), [0, -0.1])
    np.testing.assert_allclose(np.linalg.norm(target_offset("left_diagonal")), 0.1)
    np.testing.assert_allclose(target_offset("right_diagonal", diagonal="square"), [0.1, -0.1])
    assert set(TARGETS) == {"forward", "left", "right", "left_diagonal", "right_diagonal"}
    with pytest.raises(ValueError, match="unknown target"):
        target_offset("backward")
    with pytest.raises(ValueError, match="diagonal"):
        target_offset("left_diagonal", diagonal="both")


def test_mean_effort_on_synthetic_signals():
    t = np.arange(0, 30.0, 0.01)
    f = np.zeros((t.size, 2, 3))
    f[:, 0, 2] = 30.0                  # right shoulder: 30 N up
    f[:, 1, 0] = 40.0                  # left: 3-4-5 triangle: 50 N
    f[:, 1, 2] = 30.0
    assert mean_effort(t, f) == pytest.approx(80.0)
    # the force during 0 <= t < 0.25 s is ignored
    f2 = f.copy()
    f2[t < 0.25] = 1e6
    assert mean_effort(t, f2) == pytest.approx(80.0)
    # a step: 0 N before 15 s, 100 N after (held values): mean over [0.25, 30] = 100 * 15 / 29.75
    g = np.zeros((t.size, 2, 3))
    g[t >= 15.0, 0, 0] = 100.0
    assert mean_effort(t, g) == pytest.approx(100 * 15 / 29.75, rel=1e-9)
    assert mean_effort(t, g, window=(15.0, 30.0)) == pytest.approx(100.0)
    # the walker's hand force |M| / d adds to the shoulders' (Eq. 15 + the torso moment)
    m = np.full(t.size, -11.0)
    assert mean_effort(t, f, torso_moments=m, lever_arm=0.55) == pytest.approx(80.0 + 20.0)
    with pytest.raises(ValueError, match="lever arm"):
        mean_effort(t, f, torso_moments=m)
    with pytest.raises(ValueError, match="increasing"):
        mean_effort(t[::-1], f)
    with pytest.raises(ValueError, match="need times"):
        mean_effort(t, f[:, 0])
    with pytest.raises(ValueError, match="window"):
        mean_effort(t, f, window=(3, 1))
    with pytest.raises(ValueError, match="cover"):
        mean_effort(t[100:110], f[100:110], window=(0.0, 0.5))     # samples start after the window


def test_percent_difference_eq15():
    assert percent_difference(100.0, 50.0) == pytest.approx(50.0)
    assert percent_difference(100.0, 120.0) == pytest.approx(-20.0)
    with pytest.raises(ValueError, match="> 0"):
        percent_difference(0.0, 1.0)
    with pytest.raises(ValueError, match="finite"):
        percent_difference(np.nan, 1.0)
    efforts = {"ul_alone": {"forward": 100.0, "left": 80.0}, "baseline": {"forward": 70.0, "left": 60.0},
               "posture_follower": {"forward": 50.0, "left": 56.0}}
    rows = percent_difference_table(efforts)
    get = {(r["reference"], r["other"], r["target"]): r["percent_difference"] for r in rows}
    assert get[("ul_alone", "baseline", "forward")] == pytest.approx(30.0)
    assert get[("ul_alone", "posture_follower", "left")] == pytest.approx(30.0)
    assert get[("baseline", "posture_follower", "forward")] == pytest.approx(100 * 20 / 70)
    assert get[("ul_alone", "baseline", "mean_of_shift_percentages")] == pytest.approx(27.5)
    assert get[("ul_alone", "baseline", "percent_of_mean_efforts")] == pytest.approx(100 * (90 - 65) / 90)
    assert len(rows) == 3 * 4


def test_eq15s_two_means_differ_and_are_labelled():
    """The mean of the per-shift percentages weighs the shifts alike; the percentage of the mean efforts weighs
    them by effort: one shift where the controller fails (its effort quadruples) moves the two apart."""
    efforts = {"ul_alone": {"forward": 100.0, "left": 100.0, "right": 400.0},
               "baseline": {"forward": 50.0, "left": 50.0, "right": 1600.0}}
    m = eq15_means(efforts, "ul_alone", "baseline")
    assert m.targets == ("forward", "left", "right")
    assert m.mean_of_shift_percentages == pytest.approx((50 + 50 - 300) / 3)
    assert m.percent_of_mean_efforts == pytest.approx(100 * (200 - 1700 / 3) / 200)
    assert m.value(Eq15Mean.OF_PERCENTAGES) == m.mean_of_shift_percentages
    d = m.to_dict()
    assert d["mean_of_shift_percentages"] == m.mean_of_shift_percentages and "Figure 10" in d["labels"][
        "mean_of_shift_percentages"]
    rows = {r["target"]: r for r in percent_difference_table(efforts)}
    assert rows["mean_of_shift_percentages"]["percent_difference"] == pytest.approx(m.mean_of_shift_percentages)
    assert rows["percent_of_mean_efforts"]["percent_difference"] == pytest.approx(m.percent_of_mean_efforts)
    assert "mean" not in rows                               # no unlabelled mean
    assert eq15_means_table(efforts)["ul_alone/baseline"]["percent_of_mean_efforts"] == m.percent_of_mean_efforts
    with pytest.raises(ValueError, match="no shift"):
        eq15_means(efforts, "ul_alone", "posture_follower")


SHORT = ShiftTiming(stabilise=0.5, ramp=1.0, dwell=0.5, ramp_back=1.0, stabilise_end=0.5)


@pytest.fixture(scope="module")
def spec(human, human_neutral, human_solver, tmp_path_factory):
    """Maps fitted on a 3 x 3 patch of CoM targets, saved as files; a 3.5-s protocol with 5-cm shifts."""
    c0 = human_neutral.com[:2]
    muscles = seed002_muscles(human)                      # the muscles the subject's channels drive
    statics = StaticProblem(human, muscles, StaticsSettings(force_sharing="unconstrained"), channels=seed002_coupling(human))
    pts, qs, acts = [], [], []
    for dx in (0.0, 0.04, 0.08):
        for dy in (-0.06, 0.0, 0.06):
            sol = human_solver.solve(c0 + [dx, dy], human_neutral.z)
            assert sol.success
            pts.append(c0 + [dx, dy])
            qs.append(sol.z[6:])
            st = statics.solve(sol.z)
            acts.append(np.clip([st["activations"][n] for n in muscles.names], 0, 1))
    pts = np.array(pts)
    folder = tmp_path_factory.mktemp("maps")
    jm = fit_polynomial_map(pts[:, 0], pts[:, 1], np.array(qs), 2, list(human.joint_names), "rad",
                            kind=JOINT_ANGLE_MAP, metadata={"model_hash": human.model_hash})
    am = fit_polynomial_map(pts[:, 0], pts[:, 1], np.array(acts), 2, list(muscles.names), "1",
                            kind="activation_map", metadata={"model_hash": human.model_hash})
    save_map(jm, folder / "joint_angle_map.json")
    save_map(am, folder / "activation_map.json")
    base = statics.solve(human_neutral.z)
    return ProtocolSpec(joint_map_path=str(folder / "joint_angle_map.json"),
                        activation_map_path=str(folder / "activation_map.json"),
                        baseline_activations=tuple(np.clip([base["activations"][n] for n in muscles.names], 0, 1)),
                        amplitude=0.05, timing=SHORT, config=SimulationConfig(duration=SHORT.duration))


def test_spec_validation(spec):
    with pytest.raises(ValueError, match="duration"):
        dataclasses.replace(spec, config=SimulationConfig(duration=30.0))
    with pytest.raises(ValueError, match="amplitude"):
        dataclasses.replace(spec, amplitude=0.5)


def test_shift_command_follows_the_protocol(spec, human_neutral):
    ctx = ProtocolContext.get(spec)
    cmd = ctx.command("left_diagonal")
    c0 = human_neutral.com[:2]
    np.testing.assert_allclose(cmd.com(0.0), c0)
    np.testing.assert_allclose(cmd.com(1.5), c0 + target_offset("left_diagonal", 0.05))
    times = np.linspace(0, SHORT.duration, 30)
    com, sh = cmd.batch(times)
    np.testing.assert_allclose(com, [cmd.com(t) for t in times])
    np.testing.assert_allclose(sh, [cmd.shoulders(t) for t in times], atol=1e-12)
    assert sh[10, 1, 1] > sh[0, 1, 1]                      # the shoulders go left with the CoM
    # the walker's command: the commanded posture's torso pitch, anchored at the neutral posture's
    pitch = cmd.torso_pitches(times)
    assert pitch.shape == times.shape
    assert pitch[0] == pytest.approx(torso_pitch(ctx.model, ctx.neutral.z), abs=1e-12)
    path = cmd.path
    np.testing.assert_allclose(path.torso_pitch(path.s_knots), path.pitch_knots, atol=1e-12)
    assert path.pitch_knots[-1] - path.pitch_knots[0] == pytest.approx(
        torso_pitch(ctx.model, path.postures[-1]) - torso_pitch(ctx.model, path.postures[0]), abs=1e-12)
    np.testing.assert_allclose(pitch, path.torso_pitch(SHORT.path_parameter(times)), atol=1e-12)
    assert cmd.describe()["target"] == "left_diagonal"
    with pytest.raises(ValueError, match="unknown condition"):
        ctx.controller("joystick")


def test_protocol_runs_all_conditions_and_summarises(spec, tmp_path):
    gains = UpperLimbGains.paper()
    metrics = run_protocol(spec, gains, tmp_path, targets=("forward", "left"))
    assert set(metrics) == set(CONDITIONS)
    for c in CONDITIONS:
        for t in ("forward", "left"):
            m = metrics[c][t]
            assert not m["failed"] and m["mean_effort_N"] > 0
            assert m["max_drift_position_m"] < 1e-6
            res = SimulationResult.load(tmp_path / f"{c}_{t}.npz")
            assert res.meta["controller"] in ("upper limbs alone", "baseline", "posture follower")
            assert tracking_error(res)["rms_m"] == pytest.approx(m["tracking_rms_m"], rel=0.05)
            w0, w1 = res.meta["config"]["effort_window"]
            window = (w0, min(w1, m["simulated_time_s"]))        # the run ends at 3.5 s; the metric stops there
            assert mean_effort(res.t, res.shoulder_forces, window, res.torso_moments,
                               res.walker_lever_arm) == pytest.approx(m["mean_effort_N"], rel=0.05)
    s = summarise(metrics)
    assert {r["target"] for r in s["percent_differences"]} == {"forward", "left", "mean_of_shift_percentages",
                                                               "percent_of_mean_efforts"}
    assert set(s["eq15_means"]) == {"ul_alone/baseline", "ul_alone/posture_follower", "baseline/posture_follower"}
    assert not s["failed"]
    # with no stimulation the body follows the arms; with the follower the muscles change the load
    res_pf = SimulationResult.load(tmp_path / "posture_follower_left.npz")
    assert np.ptp(res_pf.excitations, axis=0).max() > 0.0
    res_ul = SimulationResult.load(tmp_path / "ul_alone_left.npz")
    np.testing.assert_array_equal(res_ul.activations, 0.0)


def test_posture_stability_is_the_drift_from_the_maps_posture(spec, tmp_path):
    """issue 29 item 3: the largest joint distance from the map's posture at the commanded CoM over 0-5 s, and the
    largest knee flexion; a run moved 3 deg at one joint reads 3 deg more."""
    import dataclasses as dc
    from posturemap.simulation.protocol import ProtocolContext, posture_stability, run_one
    ctx = ProtocolContext.get(spec)
    res = ctx.run("baseline", "forward", UpperLimbGains.paper())
    names = ctx.model.joint_names
    got = posture_stability(res, ctx.joint_map, names, first=spec.timing.stabilise)
    nb = res.z.shape[1] - len(names)
    sel = res.t <= spec.timing.stabilise + 1e-9
    order = [list(ctx.joint_map.output_names).index(n) for n in names]
    ref = np.array([np.asarray(ctx.joint_map.evaluate(*c))[order] for c in res.com_command[sel]])
    assert got["max_joint_drift_first_5s_deg"] == pytest.approx(np.degrees(np.abs(res.z[sel, nb:] - ref).max()))
    knees = [nb + i for i, n in enumerate(names) if n.startswith("knee")]
    assert got["max_knee_flexion_deg"] == pytest.approx(np.degrees(res.z[:, knees].max()))
    z = res.z.copy()
    z[:, nb + names.index("knee_flexion_r")] += np.radians(3.0)
    moved = posture_stability(dc.replace(res, z=z), ctx.joint_map, names, first=spec.timing.stabilise)
    assert moved["max_knee_flexion_deg"] == pytest.approx(got["max_knee_flexion_deg"] + 3.0, abs=1e-9)
    assert moved["max_joint_drift_first_5s_deg"] >= 3.0 - got["max_joint_drift_first_5s_deg"]
    m = run_one(spec, "baseline", "forward", UpperLimbGains.paper().as_vector().tolist())
    assert {"max_knee_flexion_deg", "max_joint_drift_first_5s_deg"} <= set(m)


def test_spec_from_artifacts_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="missing"):
        spec_from_artifacts(tmp_path)
    from posturemap.infra.artifacts import ArtifactError, write_verified_json
    from posturemap.model.standing import human_model_hash
    for name in ("joint_angle_map.json", "activation_map.json"):
        (tmp_path / name).write_text("{}")
    write_verified_json(tmp_path / "statics.json", {"model_hash": "0123456789abcdef"})
    with pytest.raises(ArtifactError, match=f"'0123456789abcdef', not to model '{human_model_hash('audu2014')}'"):
        spec_from_artifacts(tmp_path, "audu2014")            # statics of another model
    (tmp_path / "statics.json").write_text('{"model_hash": "x", "neutral"')
    with pytest.raises(ArtifactError, match="statics.json"):
        spec_from_artifacts(tmp_path, "audu2014")            # truncated


def test_cache_identity_ignores_where_the_maps_live():
    from posturemap.simulation.protocol import ProtocolSpec
    a = ProtocolSpec(joint_map_path="/here/joint_angle_map.json", activation_map_path="/here/activation_map.json",
                     baseline_activations=(0.1,) * 16)
    b = ProtocolSpec(joint_map_path="/else/joint_angle_map.json", activation_map_path="/else/activation_map.json",
                     baseline_activations=(0.1,) * 16)
    assert a.identity() == b.identity() and "joint_map_path" not in a.identity()
    c = ProtocolSpec(joint_map_path="/here/joint_angle_map.json", activation_map_path="/here/activation_map.json",
                     baseline_activations=(0.2,) * 16)
    assert c.identity() != a.identity()


def test_simulators_of_other_gains_share_the_compiled_dynamics(spec):
    ctx = ProtocolContext.get(spec)
    g1 = UpperLimbGains.paper()
    g2 = UpperLimbGains(g1.KP * 1.5, g1.KD)
    s1, s2 = ctx.simulator(g1), ctx.simulator(g2)
    assert s2.dynamics is s1.dynamics and s2.config == s1.config == spec.config
    assert s1.upper_limb.gains == g1 and s2.upper_limb.gains == g2 and s2.upper_limb is not s1.upper_limb
    assert ctx.simulator(g2) is s2                                   # cached per gain set
    # the copy runs like a simulator of its own
    from posturemap.simulation.simulator import Simulator
    from posturemap.simulation.upper_limb import UpperLimbPD
    own = Simulator(ctx.model, ctx.muscles, ctx.neutral.z, spec.config, UpperLimbPD(g2, spec.n_filter))
    cmd = ctx.command("forward")
    r_copy = s2.run(ctx.controller("baseline"), cmd)
    r_own = own.run(ctx.controller("baseline"), cmd)
    np.testing.assert_array_equal(r_copy.z, r_own.z)
    np.testing.assert_array_equal(r_copy.shoulder_forces, r_own.shoulder_forces)


def test_standing_minimum_variant_never_drops_the_support_muscles_below_baseline(spec):
    from posturemap.control.base import Observation, PostureFollower
    from posturemap.simulation.protocol import STANDING_MINIMUM_MUSCLES, VARIANT_CONDITIONS
    ctx = ProtocolContext.get(spec)
    names = ctx.muscles.names
    plain = ctx.controller("posture_follower")
    floored = ctx.controller(VARIANT_CONDITIONS[0])
    support = np.array([n[:-2] in STANDING_MINIMUM_MUSCLES for n in names])
    assert support.sum() == 8                              # vasti, semimembranosus, gluteus maximus, erector spinae x 2
    base = np.clip(ctx.baseline, 0, 1)
    d = plain.map.domain
    for x in np.linspace(d["x_min"], d["x_max"], 4):
        for y in np.linspace(d["y_min"], d["y_max"], 4):
            com = np.array([x, y, 1.0])
            a0, a1 = plain.compute(Observation(0.0, com, np.zeros(3))), floored.compute(Observation(0.0, com, np.zeros(3)))
            assert np.all(a1[support] >= base[support] - 1e-12)
            np.testing.assert_array_equal(a1[~support], a0[~support])           # the others are the map's
            np.testing.assert_array_equal(a1[support], np.maximum(a0[support], base[support]))
    with pytest.raises(ValueError, match="minimum"):
        PostureFollower(plain.map, names, minimum=np.full(len(names), 1.5))
