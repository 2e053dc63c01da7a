"""A posture shift simulated in memory equals the pipeline's run of the same maps read from files."""

import numpy as np
import pytest

from posturemap.control.base import PostureFollower
from posturemap.muscles.activation_map import fit_activation_map, run_statics, seed002_coupling, seed002_muscles
from posturemap.posture.grid import GridSettings, GridSpec
from posturemap.posture.in_memory import solve_grid
from posturemap.posture.joint_map import fit_joint_angle_map
from posturemap.posture.polymap import save_map
from posturemap.simulation.posture_shift import (NoBaselineError, baseline_stimulation, shift_command,
                                                 simulate_posture_shift)
from posturemap.simulation.protocol import ProtocolContext, ProtocolSpec, ShiftTiming
from posturemap.simulation.simulator import SimulationConfig
from posturemap.simulation.upper_limb import UpperLimbGains

SHORT = ShiftTiming(0.5, 1.0, 0.5, 1.0, 0.5)       # 3.5 s


@pytest.fixture(scope="module")
def maps(human):
    grid = solve_grid("audu2014", GridSpec(0.0, 0.08, -0.04, 0.04, 0.04), GridSettings(n_starts=2), model=human)
    statics = run_statics(grid, human, seed002_muscles(human), channels=seed002_coupling(human))
    return grid, fit_joint_angle_map(grid), statics, fit_activation_map(statics, degree=2)


def test_solve_grid_is_the_stage_without_a_folder(maps, human, tmp_path):
    grid = maps[0]
    assert grid["complete"] and grid["model"]["hash"] == human.model_hash
    assert grid["summary"]["n_points"] == 9 and grid["summary"]["n_feasible"] == 9
    kept = solve_grid("audu2014", GridSpec(0.0, 0.08, -0.04, 0.04, 0.04), GridSettings(n_starts=2), cache=tmp_path)
    assert (tmp_path / "postures.json").exists()
    np.testing.assert_allclose([p["z"] for p in kept["points"]], [p["z"] for p in grid["points"]], atol=1e-8)


def test_solve_grid_refuses_a_model_of_another_subject(human):
    with pytest.raises(ValueError, match="builds model"):
        solve_grid("nataraj2012", GridSpec(0.0, 0.0, 0.0, 0.0, 0.04), model=human)


def test_baseline_is_the_pipelines_baseline(maps):
    statics = maps[2]
    base = baseline_stimulation(statics)
    expected = [float(np.clip(statics["neutral"]["activations"][n], 0, 1)) for n in statics["muscles"]]
    assert base.muscle_names == tuple(statics["muscles"])
    np.testing.assert_array_equal(base.activations, expected)
    with pytest.raises(NoBaselineError, match="did not solve"):
        baseline_stimulation({**statics, "neutral": {**statics["neutral"], "solved": False, "status": "x"}})


def test_in_memory_shift_equals_the_protocol_run_from_files(maps, human, tmp_path):
    _, joint_map, statics, activation_map = maps
    save_map(joint_map, tmp_path / "joint_angle_map.json")
    save_map(activation_map, tmp_path / "activation_map.json")
    config = SimulationConfig(duration=SHORT.duration, record_period=0.02, on_failure="stop",
                              effort_window=(0.25, SHORT.duration))
    spec = ProtocolSpec(joint_map_path=str(tmp_path / "joint_angle_map.json"),
                        activation_map_path=str(tmp_path / "activation_map.json"),
                        baseline_activations=tuple(baseline_stimulation(statics).activations), amplitude=0.05,
                        timing=SHORT, config=config)
    gains = UpperLimbGains.paper()
    ctx = ProtocolContext.get(spec)
    for condition, controller in (("posture_follower", PostureFollower(activation_map)),
                                  ("baseline", baseline_stimulation(statics))):
        theirs = ctx.run(condition, "left", gains)
        mine = simulate_posture_shift(human, joint_map, controller, "left", amplitude=0.05, timing=SHORT,
                                      config=config)
        assert not mine.metrics["failed"]
        assert mine.metrics["mean_effort_N"] == pytest.approx(theirs.metrics["mean_effort_N"], rel=1e-9)
        np.testing.assert_allclose(mine.com, theirs.com, atol=1e-12)
    # the protocol's window runs to 30 s: a shorter run's is cut at its end, not padded with its last sample
    short = simulate_posture_shift(human, joint_map, controller, "left", amplitude=0.05, timing=SHORT)
    assert tuple(short.metrics["effort_window_s"]) == (0.25, SHORT.duration)
    assert short.metrics["mean_effort_N"] == pytest.approx(mine.metrics["mean_effort_N"], rel=1e-6)


def test_shift_command_goes_to_the_target(maps, human, human_neutral):
    cmd = shift_command(human, maps[1], "forward", amplitude=0.05, timing=SHORT)
    np.testing.assert_allclose(cmd.com(0.0), human_neutral.com[:2], atol=1e-12)
    np.testing.assert_allclose(cmd.com(1.5), human_neutral.com[:2] + [0.05, 0.0], atol=1e-12)
