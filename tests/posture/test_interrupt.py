"""Ctrl-C in a multistart grid: IPOPT swallowed it (exit 0, the interrupted start cached as a failed start)."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.slow
@pytest.mark.parametrize("workers, group", [("1", True), ("2", False), ("2", True)],
                         ids=["workers1", "workers2-parent-only", "workers2-terminal"])
def test_ctrl_c_in_a_multistart_grid_stops_and_caches_nothing_interrupted(tmp_path, workers, group):
    cmd = [sys.executable, "-m", "posturemap.cli", "-q", "grid", "--method", "multistart", "--workers", workers,
           "--starts", "40", "--results", str(tmp_path)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONPATH": str(ROOT)},
                            preexec_fn=lambda: (signal.signal(signal.SIGINT, signal.SIG_DFL), os.setpgrp()))
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not list(tmp_path.glob("audu2014/.cache/*/point_*.json")):
            time.sleep(0.05)
        time.sleep(0.5)                                   # in the middle of the next point's starts
        os.killpg(proc.pid, signal.SIGINT) if group else proc.send_signal(signal.SIGINT)   # terminal / kill -INT
        t0 = time.monotonic()
        err = proc.communicate(timeout=60)[1]
        stop_s = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 130, err
    assert stop_s < 5.0, stop_s
    lines = [ln for ln in err.splitlines() if ln.startswith("posturemap")]
    assert len(lines) == 1 and "interrupted" in lines[0] and "Traceback" not in err, err
    points = list(tmp_path.glob("audu2014/.cache/*/point_*.json"))
    assert points and not (tmp_path / "audu2014" / "postures.json").exists()
    for p in points:
        statuses = {s["status"] for s in json.loads(p.read_text())["starts"]}
        assert "NonIpopt_Exception_Thrown" not in statuses, p
    assert subprocess.run(["pgrep", "-g", str(proc.pid)], capture_output=True).stdout == b""   # no worker left
