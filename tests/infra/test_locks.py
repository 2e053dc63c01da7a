"""posturemap.infra.locks: one run per results folder; a second waits with a message, then refuses."""

import logging
import subprocess
import sys
import textwrap
import time

import pytest

from posturemap.infra.locks import LockError, folder_lock

HOLD = textwrap.dedent("""
    import sys, time
    from posturemap.infra.locks import folder_lock
    with folder_lock(sys.argv[1]):
        print("held", flush=True)
        time.sleep(float(sys.argv[2]))
""")


def _holder(folder, seconds):
    proc = subprocess.Popen([sys.executable, "-c", HOLD, str(folder), str(seconds)], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "held"
    return proc


def test_second_run_waits_then_refuses_naming_the_holder(tmp_path, caplog):
    proc = _holder(tmp_path, 30)
    try:
        t0 = time.monotonic()
        with caplog.at_level(logging.WARNING, logger="posturemap"):
            with pytest.raises(LockError, match=f"{tmp_path}.*in use by pid {proc.pid}"):
                with folder_lock(tmp_path, timeout=0.6):
                    pass
        assert 0.5 < time.monotonic() - t0 < 5
        assert any("waiting up to" in r.getMessage() for r in caplog.records)
    finally:
        proc.kill()
        proc.wait()
    with folder_lock(tmp_path, timeout=0):       # the kernel released it when the holder died
        pass


def test_waiting_run_proceeds_when_the_first_finishes(tmp_path):
    proc = _holder(tmp_path, 1.0)
    t0 = time.monotonic()
    try:
        with folder_lock(tmp_path, timeout=20):
            assert time.monotonic() - t0 > 0.7    # got it only when the holder let go
    finally:
        proc.wait()


def test_reentrant_within_a_process(tmp_path):
    with folder_lock(tmp_path, timeout=0) as path:
        with folder_lock(tmp_path, timeout=0):    # a stage inside reproduce
            pass
        assert path.read_text().startswith("pid ")
    proc = _holder(tmp_path, 0)                   # released at the end of the outer block
    proc.wait()


def test_taking_the_lock_removes_what_a_killed_write_left(tmp_path):
    from posturemap.infra.locks import folder_lock
    (tmp_path / "sub").mkdir()
    leftover = tmp_path / "sub" / ".point_001_004.json.07krj19u.tmp"
    leftover.write_text("{\"half")                      # a write killed between mkstemp and rename
    kept = [tmp_path / "notes.tmp", tmp_path / "sub" / "point_001_004.json"]
    for f in kept:
        f.write_text("{}")
    with folder_lock(tmp_path):
        assert not leftover.exists()
    assert all(f.exists() for f in kept)


FAIL_INSIDE = textwrap.dedent("""
    import sys
    from posturemap.infra.locks import folder_lock
    with folder_lock(sys.argv[1]):
        raise SystemExit(3)
""")


def test_a_run_removes_its_lock_file_whether_it_succeeds_or_fails(tmp_path):
    with folder_lock(tmp_path / "ok", timeout=0):
        assert (tmp_path / "ok" / ".lock").exists()
    assert not (tmp_path / "ok" / ".lock").exists()
    with pytest.raises(RuntimeError):
        with folder_lock(tmp_path / "bad", timeout=0):
            raise RuntimeError("stage failed")
    assert not (tmp_path / "bad" / ".lock").exists()
    rc = subprocess.run([sys.executable, "-c", FAIL_INSIDE, str(tmp_path / "proc")]).returncode
    assert rc == 3 and not (tmp_path / "proc" / ".lock").exists()


def test_a_waiter_never_holds_a_lock_on_an_unlinked_file(tmp_path):
    # the holder unlinks .lock on release; the waiter must lock the file the path names, so a third run that
    # creates a new .lock cannot hold the folder at the same time
    proc = _holder(tmp_path, 1.0)
    try:
        with folder_lock(tmp_path, timeout=20) as path:
            assert path.exists()
            third = subprocess.run([sys.executable, "-c", HOLD.replace("folder_lock(sys.argv[1])",
                                                                       "folder_lock(sys.argv[1], timeout=0)"),
                                    str(tmp_path), "0"], capture_output=True, text=True)
            assert third.returncode != 0 and "LockError" in third.stderr
    finally:
        proc.wait()


def test_leftover_temporaries_under_another_lock_are_not_touched(tmp_path):
    sub = tmp_path / "subject"
    sub.mkdir()
    proc = _holder(sub, 30)
    try:
        theirs = sub / ".statics.json.abc123.tmp"
        theirs.write_text("being written by the run holding the subject folder")
        ours = tmp_path / ".manifest.json.xyz789.tmp"
        ours.write_text("left by a killed run")
        with folder_lock(tmp_path, timeout=0):
            pass
        assert theirs.exists() and not ours.exists()
    finally:
        proc.kill()
        proc.wait()
