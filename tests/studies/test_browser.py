"""The pages as a user sees them in headless Chromium: the meshcat page draws the model (not a blank canvas);
REPORT.html shows every figure and raises no console error.

.ci/run installs Debian's chromium; without it these tests are skipped (they install nothing themselves).
"""

import re
import shutil
import subprocess

import numpy as np
import pytest

from posturemap.model.viewer import write_static_html
from posturemap.pipeline.report import write_report
from tests.pipeline.test_report import make_results

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


_FLAGS = ["--headless=new", "--no-sandbox", "--disable-gpu"]


def _screenshot(html, png):
    cmd = [CHROMIUM, "--headless=new", "--no-sandbox", "--disable-gpu", "--use-gl=swiftshader",
           "--enable-unsafe-swiftshader", "--window-size=800,600", "--virtual-time-budget=8000",
           f"--screenshot={png}", f"file://{html}"]
    subprocess.run(cmd, capture_output=True, timeout=120, check=True)


def _foreground_pixels(png, rows=slice(40, 250), cols=slice(150, 650)):
    # the region where the standing body's trunk, head and shoulders appear (below the page's
    # label and controls bar, above the floor)
    from PIL import Image
    img = np.asarray(Image.open(png).convert("RGB"), dtype=float)[rows, cols]
    background = np.median(img, axis=1, keepdims=True)      # the page's vertical gradient, row by row
    return int(np.sum(np.max(np.abs(img - background), axis=2) > 40))


@pytest.mark.skipif(CHROMIUM is None, reason="Debian's chromium is not installed (.ci/run installs it)")
def test_static_page_draws_the_model(human, human_neutral, tmp_path):
    html = tmp_path / "postures.html"
    write_static_html(html, human, [human_neutral.z, human_neutral.z])
    png = tmp_path / "shot.png"
    _screenshot(html, png)
    # the upper part of the view holds the trunk, head and shoulders: thousands of model pixels
    assert _foreground_pixels(png) > 2000
    # control: the same scene with the body moved 50 m below the floor leaves that part of the view empty
    away = human_neutral.z.copy()
    away[2] -= 50.0
    empty = tmp_path / "empty.html"
    write_static_html(empty, human, [away, away])
    _screenshot(empty, tmp_path / "empty.png")
    assert _foreground_pixels(tmp_path / "empty.png") < 200


def _dump_dom(html):
    """The DOM after load, and the console messages Chromium logged (``--enable-logging=stderr``)."""
    cmd = [CHROMIUM, *_FLAGS, "--enable-logging=stderr", "--v=0", "--virtual-time-budget=10000", "--dump-dom",
           f"file://{html}"]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=120, check=True)
    console = [line for line in res.stderr.splitlines() if ":CONSOLE" in line]
    return res.stdout, console


@pytest.mark.skipif(CHROMIUM is None, reason="Debian's chromium is not installed (.ci/run installs it)")
def test_report_page_shows_every_figure_without_errors(tmp_path, human, human_neutral):
    root = make_results(tmp_path)
    write_static_html(root / "audu2014" / "figures" / "postures.html", human, [human_neutral.z])
    write_report(root, root / "manifest.json")
    page = root / "REPORT.html"
    dom, console = _dump_dom(page)
    n = page.read_text().count("<img ")
    assert n == 4
    body = re.search(r"<body[^>]*>", dom).group(0)
    assert f'data-images="{n}/{n}"' in body, body          # every embedded image decoded
    assert 'data-errors="0"' in body, body
    assert console == [], console                           # no console message at all (errors or otherwise)
    for href in re.findall(r'<a href="([^"#][^"]*)"', dom):   # every linked page is there, beside the report
        assert (root / href).is_file(), href
    # the linked meshcat page loads on its own, offline, without a script error (WebGL driver notes are fine)
    _, console = _dump_dom(root / "audu2014" / "figures" / "postures.html")
    assert not [c for c in console if "Uncaught" in c or "Error" in c], console


def test_the_check_sees_a_broken_page(tmp_path):
    """Control: a page with a broken image and a script error is caught by the same check."""
    if CHROMIUM is None:
        pytest.skip("Debian's chromium is not installed (.ci/run installs it)")
    from posturemap.pipeline.report_html import CHECK_SCRIPT
    page = tmp_path / "bad.html"
    page.write_text(f"<html><head><script>{CHECK_SCRIPT}</script></head><body><img src='data:image/png;base64,AAAA'>"
                    "<script>undefinedFunction();</script></body></html>")
    dom, console = _dump_dom(page)
    body = re.search(r"<body[^>]*>", dom).group(0)
    assert 'data-images="0/1"' in body and 'data-errors="1"' in body
    assert any("Uncaught ReferenceError" in c for c in console)
