"""Reading runs to play: simulation results, trajectory-optimisation solutions; the view --run command."""

from pathlib import Path

import numpy as np
import pytest

from posturemap.cli import main as cli_main
from posturemap.infra.artifacts import ArtifactError
from posturemap.model.viewer import scene_commands
from posturemap.pipeline.playback_files import (
    RunFileError,
    RunKind,
    commanded_joint_angles,
    load_run,
    run_kind,
)
from posturemap.posture.polymap import load_map
from posturemap.simulation.simulator import SimulationResult
from posturemap.simulation.upper_limb import shoulder_positions

ROOT = Path(__file__).resolve().parents[2]
SOLUTION = ROOT / "results" / "audu2014" / "trajopt" / "least-effort" / "forward_up_N40.json"
JOINT_MAP = ROOT / "results" / "audu2014" / "joint_angle_map.json"


def _result(model, z0, n=11, *, model_hash=None, fail_at=None) -> SimulationResult:
    nz, nm = z0.size, 2
    t = np.linspace(0.0, 1.0, n)
    z = np.repeat(z0[None], n, axis=0)
    z[:, 6] += 0.1 * t                                          # some motion of the first joint
    com = np.array([model.com(zi) for zi in z])
    forces = np.zeros((n, 2, 3))
    forces[:, :, 2] = 50.0 + 10 * t[:, None]
    arrays = dict(t=t, z=z, q=np.zeros((n, model.model.nq)), v=np.zeros((n, nz)), com=com,
                  com_command=com[:, :2] + 0.001, shoulder_positions=np.array([shoulder_positions(model, zi) for zi in z]),
                  shoulder_commands=np.zeros((n, 2, 3)), shoulder_forces=forces, activations=np.tile([0.2, 0.3], (n, 1)),
                  excitations=np.zeros((n, nm)), drift_position=np.zeros(n), drift_rotation=np.zeros(n),
                  contact_wrenches=np.zeros((n, 2, 6)), muscle_forces=np.zeros((n, nm)), torso_pitch=np.zeros(n),
                  torso_pitch_command=np.zeros(n), torso_moments=np.zeros(n))
    if fail_at is not None:
        for k in ("z", "com"):
            arrays[k][fail_at:] = np.nan
    meta = {"label": "posture_follower/left_diagonal", "model": model.name,
            "model_hash": model.model_hash if model_hash is None else model_hash,
            "joint_names": list(model.joint_names), "muscle_names": ["vaslat_r", "vaslat_l"],
            "controller": "posture follower", "walker": None}
    return SimulationResult(**arrays, metrics={}, meta=meta)


def test_a_simulation_result_plays_with_its_series(human, human_neutral, tmp_path):
    res = _result(human, human_neutral.z)
    path = res.save(tmp_path / "posture_follower_left_diagonal.npz")
    run = load_run(path, human)
    assert run.kind is RunKind.SIMULATION and run.frames.title == "posture follower, left diagonal shift"
    np.testing.assert_allclose(run.frames.z, res.z)
    np.testing.assert_allclose(run.frames.effort, 2 * (50 + 10 * res.t))          # Eq. 15: both shoulders
    assert run.frames.muscle_names == ("vaslat_r", "vaslat_l")
    assert run.joint_names == tuple(human.joint_names)


def test_a_failed_run_plays_up_to_its_last_finite_sample(human, human_neutral, tmp_path):
    path = _result(human, human_neutral.z, fail_at=7).save(tmp_path / "ul_alone_forward.npz")
    frames = load_run(path, human).frames
    assert len(frames.t) == 7 and np.all(np.isfinite(frames.z))


def test_a_run_of_another_model_or_an_unknown_file_is_refused(human, human_neutral, tmp_path):
    path = _result(human, human_neutral.z, model_hash="0123456789abcdef").save(tmp_path / "x.npz")
    with pytest.raises(ArtifactError, match="0123456789abcdef"):
        load_run(path, human)
    with pytest.raises(RunFileError, match="not a run file"):
        run_kind(tmp_path / "x.csv")
    with pytest.raises(FileNotFoundError):
        load_run(tmp_path / "missing.npz", human)


@pytest.mark.skipif(not SOLUTION.exists(), reason=f"{SOLUTION} is not in this checkout")
def test_a_trajopt_solution_plays_with_the_model_placing_the_shoulders(human):
    run = load_run(SOLUTION, human)
    f = run.frames
    assert run.kind is RunKind.TRAJOPT and f.title == "least-effort solution, forward up"
    np.testing.assert_allclose(f.shoulder_positions[5], shoulder_positions(human, f.z[5]))
    assert f.com_command.shape == (len(f.t), 2) and f.effort.shape == f.t.shape
    assert f.duration == pytest.approx(6.0)


@pytest.mark.skipif(not JOINT_MAP.exists(), reason=f"{JOINT_MAP} is not in this checkout")
def test_commanded_angles_clip_the_command_to_the_map_domain():
    jmap = load_map(JOINT_MAP)
    d = jmap.domain
    inside = np.array([[d["x_max"], 0.0], [d["x_min"], d["y_min"]]])
    outside = inside + [[0.05, 0.0], [-0.05, -0.05]]
    np.testing.assert_allclose(commanded_joint_angles(jmap, outside), commanded_joint_angles(jmap, inside))
    np.testing.assert_allclose(commanded_joint_angles(jmap, inside[:1])[0], jmap.evaluate(*inside[0]))


def test_view_run_writes_a_page_and_refuses_a_bad_file_in_one_line(human, human_neutral, tmp_path, capsys):
    path = _result(human, human_neutral.z).save(tmp_path / "posture_follower_left_diagonal.npz")
    page = tmp_path / "run.html"
    assert cli_main(["-q", "view", "--run", str(path), "--html", str(page), "--fps", "5",
                     "--results", str(tmp_path / "results")]) == 0
    anim = [c for c in scene_commands(page.read_text()) if c["type"] == "set_animation"]
    assert len(anim) == 1 and any(a["path"].endswith("/run/force_left") for a in anim[0]["animations"])
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    assert cli_main(["-q", "view", "--run", str(bad), "--html", str(page), "--results", str(tmp_path / "results")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bad.npz" in err[0]


def test_view_run_plot_writes_the_time_series_beside_the_run(human, human_neutral, tmp_path):
    path = _result(human, human_neutral.z).save(tmp_path / "baseline_forward.npz")
    png = tmp_path / "baseline_forward.png"
    assert cli_main(["-q", "view", "--run", str(path), "--plot", str(png), "--results", str(tmp_path / "results")]) == 0
    assert png.stat().st_size > 10_000
    header = png.with_suffix(".csv").read_text().splitlines()[0].split(",")
    assert header[0] == "t_s" and "effort_N" in header and "vaslat_r_activation" in header
    assert not any(h.startswith("map_") for h in header)          # no joint-angle map in this results folder
