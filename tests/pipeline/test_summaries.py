"""The stage commands' printed summaries: a few lines with the numbers that matter and where the files are."""

import json

from posturemap.pipeline import summaries


def _write(path, payload):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(payload))


def test_posture_stages_print_one_line_per_stage(tmp_path):
    out = tmp_path / "lea"
    _write(out / "model" / "model.json", {"name": "lea", "total_mass_kg": 58.04, "joint_names": ["j"] * 14})
    (out / "model" / "lea.urdf").write_text("<robot/>")
    _write(out / "statics.json", {"muscles": ["medgas_r", "glmed_r"]})
    result = {"out": str(out),
              "grid_summary": {"n_points": 25, "n_feasible": 24, "method": "continuation", "n_checked": 1, "n_beaten": 0},
              "map_check": {"on_grid": {"max_com_error_mm": 0.384}, "between_grid": {"max_com_error_mm": 0.245}},
              "statics_summary": {"n_postures": 24, "n_solved": 24, "max_reserve_Nm": 18.06,
                                  "reserves": {"threshold_Nm": 1.0, "n_holdable_strict": 0, "n_holdable_lower_limb": 3}}}
    lines = summaries.posture_stages(result).splitlines()
    assert lines[0] == f"model lea: 58.0 kg, 14 joints -> {out / 'model' / 'lea.urdf'}, model.json"
    assert lines[1].startswith("grid: 24 of 25 CoM targets feasible (continuation sweep") and "1 target(s)" in lines[1]
    assert "within 0.4 mm of the targets on the grid, 0.2 mm between them" in lines[2]
    assert "24 of 24 postures solved with 2 stimulated muscles" in lines[3]
    assert "1 N m: 0 (every joint), 3 (the lower limbs); largest reserve 18.1 N m" in lines[3]
    assert lines[4].startswith("activation map: 2 muscles (medgas_r, glmed_r)")
    assert len(summaries.posture_stages({"out": str(out)}).splitlines()) == 1      # `posturemap model`


def test_shift_stages_print_the_gain_search_and_the_mean_efforts(tmp_path):
    _write(tmp_path / "gains.json", {"n_evaluations": 4, "converged": False})
    efforts = {"ul_alone": {"forward": 450.0, "left": 470.0}, "baseline": {"forward": 450.0, "left": 470.0},
               "posture_follower": {"forward": 440.0, "left": 470.0}}
    _write(tmp_path / "protocol_summary.json", {"efforts_N": efforts, "targets": ["forward", "left"], "failed": [],
                                                "metrics": {c: dict.fromkeys(v) for c, v in efforts.items()}})
    lines = summaries.shift_stages(tmp_path).splitlines()
    assert lines[0].startswith("gain search (Eq. 14): 4 evaluations, not converged")
    assert lines[1].startswith("posture shifts: 6 runs (2 targets x 3 conditions), 0 fell")
    assert lines[3].split() == ["UL", "effort", "alone", "460.0", "N"]
    assert lines[5].split()[-2:] == ["455.0", "N"] and len(lines) == 6


def test_written_groups_the_files_by_folder(tmp_path):
    text = summaries.written([tmp_path / "a" / "x.json", tmp_path / "a" / "y.c", tmp_path / "b.md"])
    assert text.splitlines() == [f"wrote {tmp_path / 'a'}/: x.json, y.c", f"wrote {tmp_path}/: b.md"]
