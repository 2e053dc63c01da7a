"""The command line end to end: the quick reproduce run writes every figure and table."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from posturemap.cli import main


@pytest.mark.slow      # every stage and study: 10-20 min on 2 cores
def test_reproduce_quick_writes_figures_and_maps(tmp_path, capsys):
    assert main(["-q", "reproduce", "--quick", "--json", "--results", str(tmp_path), "--workers", "2"]) == 0
    out = json.loads(capsys.readouterr().out)
    audu, nataraj, comparisons = tmp_path / "audu2014", tmp_path / "nataraj2012", tmp_path / "comparisons"
    for name in ("figures/fig1_grid.png", "figures/fig1_grid.csv", "figures/fig1_grid.caption.json",
                 "figures/fig4_joint_maps.png", "figures/fig4_joint_maps.csv", "tables/joint_strategies.md",
                 "figures/fig5_activation_maps.png", "tables/statics_summary.md", "figures/moment_arms.png",
                 "tables/gain_table.md", "figures/fig6_com_paths.png", "figures/fig9_effort.png",
                 "figures/fig10_percent_difference.png", "tables/posture_shifts.md", "figures/posture_shift.html",
                 "figures/postures.html"):
        assert (audu / name).stat().st_size > 0, name
    for name in ("tables/table1_induced.md", "figures/fig4_induced.png", "figures/fig5_accel_map.png",
                 "tables/table2_regression.md", "figures/fig7_tuning.png", "figures/fig8_evaluation.png"):
        assert (nataraj / name).stat().st_size > 0, name
    for name in ("trajopt_lower_bound.png", "trajopt_lower_bound.csv", "trajopt_lower_bound.md",
                 "trajopt_lower_bound.caption.json", "fig1_grid.json", "table1_induced.json", "sensitivity.md",
                 "sensitivity.csv"):
        assert (comparisons / name).stat().st_size > 0, name
    for name in ("REPORT.md", "REPORT.html", "manifest.json", "posturemap.log"):
        assert (tmp_path / name).stat().st_size > 0, name
    # the studies' outputs live only in the study folders: nothing at the top but the report, manifest and log
    assert sorted(p.name for p in tmp_path.iterdir() if p.is_file()) == ["REPORT.html", "REPORT.md", "manifest.json",
                                                                        "posturemap.log", "stage_compute.json"]
    sub = tmp_path / "audu2014"
    for name in ("postures.json", "joint_angle_map.json", "joint_angle_map.csv", "joint_angle_fit.csv",
                 "map_check.json", "map_degree_comparison.csv", "model/audu2014.urdf", "statics.json",
                 "activation_map.json", "export/posture_follower.json", "export/pm_follower.c",
                 "export/pm_follower_safety.c", "gains.json", "protocol_summary.json", "seed000_posture_shift.json",
                 "seed000_posture_shift_ann.json", "lower_bound.json", "dynamic_activation_map.json",
                 "sensitivity.json"):
        assert (sub / name).exists(), name
    bound = json.loads((sub / "lower_bound.json").read_text())
    assert list(bound["targets"]) == ["forward"] and bound["settings"]["intervals"] == 20
    fw = bound["targets"]["forward"]
    assert fw["up"]["n_intervals"] == 20 and fw["mesh"]["up"]["rounds"][0]["n_intervals"] == [20, 40]
    for condition in ("ul_alone", "baseline", "posture_follower", "ann_feedback", "dynamic_map"):
        assert bound["controller_efforts_N"][condition]["forward"] > 0, condition
    assert 0 < fw["bound"]["mean_effort_N"] < bound["controller_efforts_N"]["ul_alone"]["forward"]
    assert out["grid_summary"]["n_feasible"] > 0
    # a rerun with nothing changed reuses the grid
    assert main(["-q", "reproduce", "--quick", "--json", "--results", str(tmp_path), "--no-html"]) == 0
    again = json.loads(capsys.readouterr().out)
    assert again["grid_summary"] == out["grid_summary"]
    assert json.loads((sub / "lower_bound.json").read_text())["key"] == bound["key"]     # the stage was reused
    report = (tmp_path / "REPORT.md").read_text()
    assert "| neutral CoM, AP from the heels' midpoint | 5.2 cm |" in report
    assert "](audu2014/figures/fig1_grid.png)" in report and "](nataraj2012/figures/fig4_induced.png)" in report
    assert "](comparisons/trajopt_lower_bound.png)" in report and "(audu2014/figures/postures.html)" in report
    page = (tmp_path / "REPORT.html").read_text()
    assert page.count('src="data:image/png;base64,') == report.count("![")
    assert 'href="audu2014/figures/postures.html"' in page
    assert "Nataraj et al. 2012" in report and (tmp_path / "nataraj2012" / "seed000" / "ann.json").exists()
    for name in ("accel_feedback.json", "pm_accfb.c", "pm_accfb_safety.c"):
        assert (tmp_path / "nataraj2012" / "seed000" / "export" / name).exists()
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    assert manifest["packages"]["casadi"] and manifest["config_hash"] and manifest["timings_s"]["total"] > 0


def test_console_script_help():
    res = subprocess.run([sys.executable, "-m", "posturemap.cli", "grid", "--help"], capture_output=True, text=True)
    assert res.returncode == 0 and "postures.json" in res.stdout


@pytest.mark.parametrize("args, words", [
    (["model", "--subject", "nobody"], "no shipped subject"),
    (["grid", "--step", "0", "--subject", "audu2014"], "grid.step"),
    (["grid", "--config", "nowhere.toml"], "cannot read study file"),
    (["grid", "--check-every", "-1"], "grid.check_every"),
])
def test_bad_input_exits_with_a_clear_error(tmp_path, capsys, args, words):
    assert main(args + ["--results", str(tmp_path)]) == 2
    assert words in capsys.readouterr().err


def test_grid_method_options(tmp_path, capsys):
    args = ["-q", "grid", "--results", str(tmp_path), "--workers", "1", "--ap", "0", "0.02", "--ml", "0", "0",
            "--starts", "2"]
    grid = tmp_path / "audu2014" / "postures.json"
    assert main(args + ["--method", "multistart"]) == 0
    assert json.loads(grid.read_text())["summary"]["method"] == "multistart"
    assert "every target from random starts" in capsys.readouterr().out      # the printed summary says so
    assert main(args + ["--check-every", "1"]) == 0
    summary = json.loads(grid.read_text())["summary"]
    assert summary["method"] == "continuation" and summary["n_checked"] == 2 and summary["n_beaten"] == 0
    assert "grid: 2 of 2 CoM targets feasible (continuation sweep" in capsys.readouterr().out


def test_replay_subcommand_reads_a_log(tmp_path, capsys):
    from posturemap.stimulation import CsvSink, Stimulator, table_for_subject
    table = table_for_subject("nataraj2012")
    log = tmp_path / "stim.csv"
    with Stimulator(table, sinks=[CsvSink(log)]) as stim:
        for k in range(10):
            stim.step(0.05 * k, table.pw_max if k % 2 else None)
    assert main(["replay", str(log), "--check", "nataraj2012", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["violations"] == 0
    assert main(["replay", str(tmp_path / "missing.csv")]) == 2


@pytest.mark.parametrize("command", ["model", "grid", "fit", "statics", "simulate", "tune", "accel-map", "train",
                                     "seed000", "trajopt", "export", "view", "reproduce", "replay", "live",
                                     "report"])
def test_every_subcommand_says_what_it_reads_and_writes(command, capsys):
    # in this process (the console entry point itself: test_console_script_help)
    with pytest.raises(SystemExit) as exc:
        main([command, "--help"])
    out = capsys.readouterr().out
    assert exc.value.code == 0 and "usage: posturemap" in out
    if command != "replay":
        assert "writes" in out.replace("\n", " ")


def test_version_from_the_package_metadata(capsys):
    import importlib.metadata
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    out = capsys.readouterr().out.strip()
    assert out.startswith("posturemap ") and out.split()[1] == importlib.metadata.version("posturemap")
# --- errors: one line, no traceback ----------------------------------------------------------------

def _one_error_line(err: str, words: str):
    lines = [ln for ln in err.splitlines() if "error" in ln]
    assert len(lines) == 1, err                 # printed once (not also by the console log handler)
    assert words in lines[0] and "Traceback" not in err


def test_an_error_is_printed_once_and_logged(tmp_path, capsys):
    assert main(["model", "--subject", "nobody", "--results", str(tmp_path)]) == 2
    _one_error_line(capsys.readouterr().err, "no shipped subject")
    assert "no shipped subject" in (tmp_path / "posturemap.log").read_text()


def test_results_path_that_is_a_file(tmp_path, capsys):
    (tmp_path / "results").write_text("not a folder")
    assert main(["model", "--results", str(tmp_path / "results")]) == 2
    _one_error_line(capsys.readouterr().err, "results")


@pytest.mark.parametrize("errno_, words", [(13, "Permission denied"), (28, "No space left on device")])
def test_read_only_or_full_disk_is_one_line(tmp_path, capsys, monkeypatch, errno_, words):
    import os
    from posturemap.infra import artifacts

    def refuse(*args, **kwargs):               # a read-only folder (we run as root: chmod would not stop us) / ENOSPC
        raise OSError(errno_, os.strerror(errno_), str(tmp_path / "audu2014"))
    monkeypatch.setattr(artifacts.tempfile, "mkstemp", refuse)
    assert main(["model", "--results", str(tmp_path)]) == 2
    _one_error_line(capsys.readouterr().err, words)


def test_unreachable_scheduler_is_a_message(tmp_path, capsys):
    import time
    t0 = time.monotonic()
    assert main(["-q", "grid", "--results", str(tmp_path), "--scheduler", "tcp://127.0.0.1:1", "--starts", "1"]) == 2
    assert time.monotonic() - t0 < 20
    _one_error_line(capsys.readouterr().err, "cannot reach the Dask scheduler at 'tcp://127.0.0.1:1' within 5 s")


def test_a_folder_named_like_a_shipped_subject_does_not_shadow_it(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "audu2014").mkdir()
    assert main(["-q", "model", "--subject", "audu2014", "--results", str(tmp_path / "res")]) == 0
    assert f"-> {tmp_path / 'res' / 'audu2014' / 'model' / 'audu2014.urdf'}," in capsys.readouterr().out
    assert (tmp_path / "res" / "audu2014" / "model" / "model.json").exists()


def test_a_busy_results_folder_is_refused_after_the_timeout(tmp_path, capsys):
    hold = ("import sys, time\nfrom posturemap.infra.locks import folder_lock\nwith folder_lock(sys.argv[1]):\n"
            "    print('held', flush=True)\n    time.sleep(30)\n")
    proc = subprocess.Popen([sys.executable, "-c", hold, str(tmp_path / "audu2014")], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "held"
        assert main(["model", "--results", str(tmp_path), "--lock-timeout", "0.5"]) == 2
        err = capsys.readouterr().err
        assert "waiting up to 0.5 s" in err
        _one_error_line(err, f"in use by pid {proc.pid}")
    finally:
        proc.kill()
        proc.wait()
        from posturemap.infra import locks
        locks.set_default_timeout(60.0)


def test_export_of_another_body_named_like_a_shipped_subject(tmp_path, capsys):
    other = tmp_path / "audu2014.toml"
    text = (Path(__file__).resolve().parents[1] / "posturemap" / "data" / "subject_audu2014.toml").read_text()
    other.write_text(text.replace("height = 1.72", "height = 1.6"))
    assert main(["-q", "model", "--subject", str(other), "--results", str(tmp_path)]) == 0
    assert not (tmp_path / "audu2014").exists()            # the shipped subject's folder untouched
    assert main(["export", "--subject", str(other), "--results", str(tmp_path)]) == 2
    _one_error_line(capsys.readouterr().err, "activation_map.json")


def test_ctrl_c_is_one_line_saying_how_to_resume(tmp_path, capsys, monkeypatch):
    import posturemap.cli as cli

    def interrupted(args):
        raise KeyboardInterrupt
    parser = cli.build_parser

    def patched():
        p = parser()
        for action in p._subparsers._group_actions:
            for sub in action.choices.values():
                sub.set_defaults(func=interrupted)
        return p
    monkeypatch.setattr(cli, "build_parser", patched)
    assert cli.main(["model", "--results", str(tmp_path)]) == 130
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "interrupted" in err and "run the same command again to resume" in err
    assert "Traceback" not in err
