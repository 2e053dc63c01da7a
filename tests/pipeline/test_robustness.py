"""Bad inputs and interruptions: clear errors, nothing lost, never a truncated result file."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from posturemap.control.base import BaselineStimulation, Observation
from posturemap.model.standing import ModelError, load_robot


@pytest.mark.slow      # a killed 2-process grid: 25-50 s
@pytest.mark.parametrize("workers", ["2", "1"])
def test_killed_grid_run_resumes_and_leaves_no_truncated_file(tmp_path, workers):
    # with one worker too, each point is cached the moment it is solved (not when the grid is done)
    cmd = [sys.executable, "-m", "posturemap.cli", "-q", "grid", "--results", str(tmp_path), "--starts", "40",
           "--workers", workers, "--method", "multistart"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.time() + 120
    cache = tmp_path / "audu2014" / ".cache"
    while time.time() < deadline:
        if len(list(cache.glob("*/point_*.json"))) >= 15:
            break
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)        # no chance to clean up: as a power cut would
    proc.wait()
    done = list(cache.glob("*/point_*.json"))
    assert 15 <= len(done) < 132, "the run finished before it could be interrupted"
    assert not (tmp_path / "audu2014" / "postures.json").exists()
    for f in done:                              # every file that exists is whole
        json.loads(f.read_text())
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    summary = json.loads((tmp_path / "audu2014" / "postures.json").read_text())["summary"]
    assert summary["points_solved_this_run"] <= 132 - len(done) and summary["n_points"] == 132
    leftovers = [p for p in tmp_path.rglob("*.tmp")]
    assert not leftovers


def test_killed_continuation_sweep_resumes_after_its_last_finished_point(tmp_path):
    # a 5-mm grid (45 x 41 points) so that the sweep runs long enough to be killed in the middle
    cmd = [sys.executable, "-m", "posturemap.cli", "-q", "grid", "--results", str(tmp_path), "--step", "0.005",
           "--check-every", "0", "--workers", "1"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.time() + 120
    cache = tmp_path / "audu2014" / ".cache"
    logs = []
    while time.time() < deadline:
        logs = list(cache.glob("*/sweep.jsonl"))
        if logs and logs[0].read_bytes().count(b"\n") >= 100:
            break
        time.sleep(0.01)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    lines = logs[0].read_bytes().count(b"\n")
    assert 100 <= lines < 45 * 41, "the sweep finished before it could be interrupted"
    assert not (tmp_path / "audu2014" / "postures.json").exists()
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    summary = json.loads((tmp_path / "audu2014" / "postures.json").read_text())["summary"]
    assert summary["points_swept_this_run"] == 45 * 41 - lines and summary["n_points"] == 45 * 41
    assert logs[0].read_bytes().count(b"\n") == 45 * 41


def test_soles_that_cannot_reach_the_floor_are_reported(tmp_path):
    # a biped whose "soles" are on the head and the pelvis cannot stand with both flat on the floor
    cfg = tmp_path / "robot.toml"
    cfg.write_text('[robot]\nname = "broken"\nurdf = "example-robot-data:talos_data/robots/talos_reduced.urdf"\n'
                   'sole_frames = ["right_sole_link", "rgbd_link"]\nsole_rect = [-0.1, 0.1, 0.065]\n')
    with pytest.raises(ModelError, match="does not stand on them"):     # refused at load, with the reason
        load_robot(cfg)


def test_controller_fed_nan_raises_instead_of_stimulating():
    c = BaselineStimulation(("a", "b"), [0.2, 0.3])
    with pytest.raises(ValueError, match="finite"):
        c.update(Observation(t=0.0, com=np.array([np.inf, 0.0, 1.0])))
    with pytest.raises(ValueError, match="in \\[0, 1\\]"):
        BaselineStimulation(("a",), [1.5])
