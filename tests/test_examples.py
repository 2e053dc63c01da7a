"""Every script in examples/ runs (in an empty folder, this source tree on PYTHONPATH) and does what it says."""

import os
import subprocess
import sys
from pathlib import Path


ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = sorted((ROOT / "examples").glob("*.py"))


def run(script: str, tmp_path, *args) -> str:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH")) if p)}
    res = subprocess.run([sys.executable, str(ROOT / "examples" / script), *args], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-3000:]
    return res.stdout


def test_every_example_is_tested_and_listed():
    tested = {"solve_and_view.py", "evaluate_map.py", "my_controller.py", "udp_stream.py"}
    assert {p.name for p in EXAMPLES} == tested
    listing = (ROOT / "examples" / "README.md").read_text()
    assert all(f"`{name}`" in listing for name in tested)


def test_solve_and_view(tmp_path):
    out = run("solve_and_view.py", tmp_path, "--forward", "0.04")
    assert "status Solve_Succeeded" in out and "StandingModel('audu2014'" in out
    page = (tmp_path / "posture.html").read_text()
    assert "<html" in page.lower() and "CoM 4 cm forward" in page


def test_evaluate_map(tmp_path):
    out = run("evaluate_map.py", tmp_path, "--x", "0.1", "--y", "0.02")
    assert "PolynomialMap('joint_angle_map', degree 2, 14 outputs" in out
    assert "ankle_dorsiflexion_r" in out and "outside the domain" in out and "(5, 14)" in out


def test_my_controller(tmp_path):
    out = run("my_controller.py", tmp_path)
    lines = {line.split()[0] + line.split()[1]: line for line in out.splitlines() if "mean upper-limb effort" in line}
    assert set(lines) == {"upperlimbs", "anklestrategy"}
    effort = {k: float(v.split("effort ")[1].split(" N")[0]) for k, v in lines.items()}
    assert 0 < effort["anklestrategy"] < effort["upperlimbs"]     # the plantarflexors take load off the arms


def test_udp_stream(tmp_path):
    out = run("udp_stream.py", tmp_path)
    assert "received 12 frames, 0 rejected, 0 lost" in out
    assert "NAN_INPUT" in out and "MISSING_UPDATE" in out and "RATE_LIMITED" in out
