"""Console progress: a tqdm bar on a terminal, a line per tenth otherwise, nothing when off; it only counts."""

import io
import re
import shlex
import shutil
import subprocess
import sys

import pytest

from posturemap.infra import progress
from posturemap.infra.executors import make_executor


@pytest.fixture
def on():
    before = progress.enabled()
    progress.enable(True)
    yield
    progress.enable(before)


def _square(x):
    return x * x


def test_off_prints_nothing_and_changes_nothing(capsys):
    progress.enable(False)
    assert list(progress.track(range(5), "loop")) == [0, 1, 2, 3, 4]
    with make_executor(None, 1, label="tasks") as ex:
        assert ex.submit(_square, 3).result() == 9
    assert capsys.readouterr().err == ""


def test_lines_when_not_a_terminal(on):
    out = io.StringIO()
    with progress.Bar("trials", 40, "trial", stream=out) as bar:
        for _ in range(40):
            bar.update()
    lines = out.getvalue().splitlines()
    assert len(lines) == 11                      # 1/40 and every tenth after it
    assert lines[-1].startswith("trials: 100% 40/40 [") and "trial/s]" in lines[-1]
    assert "<" in lines[3]                       # elapsed<remaining


def test_a_bar_closed_early_says_where_it_stopped(on):
    out = io.StringIO()
    bar = progress.Bar("ANN training", 500, "epoch", stream=out)
    for _ in range(37):
        bar.update()
    bar.close()
    assert out.getvalue().splitlines()[-1].startswith("ANN training:   7% 37/500")


def test_tqdm_bar_on_a_terminal(on):
    class Tty(io.StringIO):
        def isatty(self):
            return True
    out = Tty()
    with progress.Bar("grid", 3, "task", stream=out) as bar:
        for _ in range(3):
            bar.update()
    assert "\r" in out.getvalue() and "3/3" in out.getvalue()


@pytest.mark.parametrize("workers", [1, 2])
def test_executor_counts_every_task(on, capsys, workers):
    with make_executor(None, workers, label="demo") as ex:
        futures = [ex.submit(_square, i) for i in range(12)]
        assert [f.result() for f in futures] == [i * i for i in range(12)]
        more = [ex.submit(_square, i) for i in range(3)]           # the total may grow
        [f.result() for f in more]
    assert (ex.done, ex.submitted) == (15, 15)
    assert "demo: 100% 15/15" in capsys.readouterr().err


def test_track_yields_the_same_items(on, capsys):
    assert list(progress.track(iter("abc"), "letters", total=3)) == ["a", "b", "c"]
    assert "letters: 100% 3/3" in capsys.readouterr().err


@pytest.mark.skipif(shutil.which("script") is None, reason="util-linux `script` (a pseudo-terminal) not installed")
def test_a_stage_draws_a_live_bar_on_a_terminal(tmp_path):
    # `script` gives the command a pseudo-terminal with no window size (0 x 0), as a CI runner's may be:
    # tqdm draws nothing there unless it is given a size (posturemap.infra.progress.Bar)
    cmd = (f"{shlex.quote(sys.executable)} -m posturemap.cli grid --results {shlex.quote(str(tmp_path / 'r'))} "
           "--ap 0 0.04 --ml 0 0.04 --step 0.02 --workers 1")
    out = subprocess.run(["script", "-qfec", cmd, "/dev/null"], capture_output=True, text=True, timeout=300,
                         cwd=tmp_path)
    assert out.returncode == 0, out.stdout[-2000:]
    bars = re.findall(r"posture grid \(continuation\): +([0-9]+)%\|", out.stdout)
    assert bars and bars[-1] == "100", out.stdout[-2000:]
    assert re.search(r"\d+/9 \[[0-9:]+<[0-9:?]+", out.stdout)          # count and time left, tqdm's format
