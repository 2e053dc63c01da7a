"""The command line at the edges: names that would write outside --results, and errors in one line."""

import errno
import os
import subprocess
import sys
from pathlib import Path

import pytest

from posturemap.cli import main

ROOT = Path(__file__).resolve().parents[1]
SUBJECT = (ROOT / "posturemap" / "data" / "subject_audu2014.toml").read_text()
TALOS = 'urdf = "example-robot-data:talos_data/robots/talos_reduced.urdf"\nsole_rect = [-0.1, 0.1, 0.065]\n'


def _one_error_line(err: str, words: str):
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert words in lines[0] and "Traceback" not in err, err


def _files(folder: Path) -> set:
    return {p.relative_to(folder) for p in folder.rglob("*")}


# --- item 9: every name that becomes a path component is validated ------------------------------------

@pytest.mark.parametrize("name", ["...toml", "..toml"])
def test_a_subject_file_whose_stem_is_dots_writes_nothing(tmp_path, capsys, name):
    """``...toml`` has the stem ``..`` (its folder would be the parent of --results), ``..toml`` the stem ``.``
    (the results root itself)."""
    box = tmp_path / "box"
    (box / "subjects").mkdir(parents=True)
    subject = box / "subjects" / name
    subject.write_text(SUBJECT)
    results = box / "res"
    before = _files(box)
    assert main(["model", "--subject", str(subject), "--results", str(results)]) == 2
    _one_error_line(capsys.readouterr().err, "cannot name a file or folder")
    assert _files(box) - before <= {Path("res"), Path("res/posturemap.log")}


def test_a_robot_name_that_climbs_out_writes_nothing(tmp_path, capsys, monkeypatch):
    work = tmp_path / "a" / "b" / "c"
    work.mkdir(parents=True)
    monkeypatch.chdir(work)
    robot = work / "escape.toml"
    robot.write_text('[robot]\nname = "../../../escaped"\nsole_frames = ["right_sole_link", "left_sole_link"]\n'
                     + TALOS)
    assert main(["model", "--robot", str(robot), "--results", str(work / "res")]) == 2
    _one_error_line(capsys.readouterr().err, "robot 'name'")
    assert not list(tmp_path.rglob("escaped*"))


# --- item 10: no tracebacks; the log goes with the artifacts -----------------------------------------

@pytest.mark.parametrize("body, words", [
    ('name = "r"\nsole_frames = 5\n' + TALOS, "'sole_frames'"),
    ('name = "r"\nsole_frames = ["a", "b"]\nurdf = 5\nsole_rect = [-0.1, 0.1, 0.065]\n', "'urdf'"),
    ('name = "r"\nsole_frames = ["right_sole_link", "left_sole_link"]\nshoulder_frames = "x"\n' + TALOS,
     "'shoulder_frames'"),
    ('name = "r"\nsole_frames = ["right_sole_link", "left_sole_link"]\nreference_posture = 3\n' + TALOS,
     "'reference_posture'"),
    ('name = 5\nsole_frames = ["right_sole_link", "left_sole_link"]\n' + TALOS, "robot 'name'"),
], ids=["sole_frames-int", "urdf-int", "shoulders-str", "reference-int", "name-int"])
def test_robot_toml_of_wrong_types_is_one_line(tmp_path, capsys, body, words):
    robot = tmp_path / "r.toml"
    robot.write_text("[robot]\n" + body)
    assert main(["model", "--robot", str(robot), "--results", str(tmp_path / "res")]) == 2
    _one_error_line(capsys.readouterr().err, words)


@pytest.mark.parametrize("urdf", ["<robot name='x'><link name='a'/><joint name='j' type='revolute'><parent link='a'/>"
                                  "</joint></robot>", "garbage \x01 not xml", "<html/>"],
                         ids=["bad-joint", "not-xml", "not-robot"])
def test_a_garbage_urdf_prints_one_line(tmp_path, urdf):
    """urdfdom prints its complaints on the C stderr: a subprocess sees them (capsys would not)."""
    (tmp_path / "bad.urdf").write_text(urdf)
    robot = tmp_path / "r.toml"
    robot.write_text('[robot]\nname = "r"\nurdf = "bad.urdf"\nsole_frames = ["a", "b"]\nsole_rect = [-0.1, 0.1, 0.05]\n')
    res = subprocess.run([sys.executable, "-m", "posturemap.cli", "-q", "model", "--robot", str(robot), "--results",
                          str(tmp_path / "res")], capture_output=True, text=True,
                         env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert res.returncode == 2
    _one_error_line(res.stderr, "bad.urdf")


def test_the_log_goes_where_the_study_puts_the_results(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    study = tmp_path / "study.toml"
    study.write_text('[study]\nsubject = "nobody-here"\nresults = "elsewhere"\n')
    assert main(["model", "--config", str(study)]) == 2
    _one_error_line(capsys.readouterr().err, "no shipped subject")
    assert (tmp_path / "elsewhere" / "posturemap.log").exists()
    assert not (tmp_path / "results").exists()


def test_a_full_disk_under_the_log_is_one_line_naming_it(tmp_path, capsys, monkeypatch):
    """0 KiB free: every log record failed with a '--- Logging error ---' traceback (44 stderr lines)."""
    import posturemap.cli as cli

    class Full:
        def write(self, text):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

        def flush(self):
            pass

        def close(self):
            pass
    monkeypatch.setattr(cli._LogFile, "_open", lambda self: Full())
    assert main(["model", "--subject", "nobody", "--results", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "Logging error" not in err and "Traceback" not in err
    lines = err.splitlines()
    assert len(lines) == 2, err
    assert "cannot write the log" in lines[0] and str(tmp_path / "posturemap.log") in lines[0]
    assert "No space left on device" in lines[0] and "no shipped subject" in lines[1]


def test_a_full_disk_under_an_artifact_names_the_file(tmp_path, capsys, monkeypatch):
    """4-400 KiB free: the write of a file fails (ENOSPC without a file name): the message names the file."""
    from posturemap.infra import artifacts

    def full(fd):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    monkeypatch.setattr(artifacts.os, "fsync", full)
    assert main(["model", "--results", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    _one_error_line(err, "No space left on device")
    assert str(tmp_path / "audu2014" / "model") in err


def test_a_binary_subject_file_is_named(tmp_path, capsys):
    garbage = tmp_path / "garbage.toml"
    garbage.write_bytes(bytes(range(256)) * 4)
    assert main(["model", "--subject", str(garbage), "--results", str(tmp_path / "res")]) == 2
    _one_error_line(capsys.readouterr().err, str(garbage))


def test_bad_channel_values_stop_the_model_command(tmp_path, capsys):
    text = (ROOT / "posturemap" / "data" / "subject_nataraj2012.toml").read_text()
    bad = tmp_path / "nat.toml"
    bad.write_text(text.replace("pw_max_us = 50.0", "pw_max_us = -50.0", 1))
    assert main(["model", "--subject", str(bad), "--results", str(tmp_path / "res")]) == 2
    _one_error_line(capsys.readouterr().err, "RGS")
    assert not (tmp_path / "res" / "nat").exists()
