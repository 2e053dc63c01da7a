"""The per-run studies: time-series plots (with the map's commanded angles) and the animation pages the report links."""

import csv
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from posturemap.pipeline.report import write_report
from posturemap.simulation.protocol import CONDITIONS
from posturemap.studies import run_timeseries, shift_animations
from tests.pipeline.test_playback_files import _result

ROOT = Path(__file__).resolve().parents[2]
JOINT_MAP = ROOT / "results" / "audu2014" / "joint_angle_map.json"


@pytest.fixture
def subject_dir(human, human_neutral, tmp_path):
    if not JOINT_MAP.exists():
        pytest.skip(f"{JOINT_MAP} is not in this checkout")
    d = tmp_path / "results" / "audu2014"
    (d / "simulations").mkdir(parents=True)
    shutil.copy(JOINT_MAP, d / "joint_angle_map.json")
    for c in CONDITIONS:
        _result(human, human_neutral.z).save(d / "simulations" / f"{c}_forward.npz")
    return d


def test_time_series_plot_per_run_with_the_commanded_angles(subject_dir):
    written = run_timeseries.main(subject_dir.parent, subject_dir, targets=("forward",))
    figures = subject_dir / "figures"
    assert {p.name for p in written} >= {f"run_{c}_forward.{ext}" for c in CONDITIONS for ext in ("png", "csv")}
    with open(figures / "run_posture_follower_forward.csv") as f:
        rows = list(csv.reader(f))
    header = rows[0]
    assert "knee_flexion_r_deg" in header and "map_knee_flexion_r_deg" in header and "effort_N" in header
    k = header.index("map_knee_flexion_r_deg")
    cmd = float(rows[1][k])
    assert np.isfinite(cmd) and abs(cmd) < 90                     # the map's angle at the commanded CoM, deg
    assert float(rows[1][header.index("effort_N")]) == pytest.approx(100.0)     # 2 x 50 N at t = 0
    caption = json.loads((figures / "run_ul_alone_forward.caption.json").read_text())["caption"]
    assert "Fig. 8" in caption and "Fig. 9" in caption and "Fig. 7" in caption
    with pytest.raises(FileNotFoundError, match="ul_alone_left.npz"):
        run_timeseries.main(subject_dir.parent, subject_dir, targets=("left",))


def test_animation_pages_are_linked_from_the_report(subject_dir):
    results = subject_dir.parent
    shift_animations.main(results, subject_dir, conditions=("ul_alone",), targets=("forward",))
    page = subject_dir / "figures" / "animation_ul_alone_forward.html"
    assert "posturemap-meta" in page.read_text()
    table = (subject_dir / "tables" / "shift_animations.md").read_text()
    assert "(audu2014/figures/animation_ul_alone_forward.html)" in table
    write_report(results, None)
    report = (results / "REPORT.html").read_text()
    assert 'href="audu2014/figures/animation_ul_alone_forward.html"' in report
