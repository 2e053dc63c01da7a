"""REPORT.md and REPORT.html from the study folders: sections per seed, figures with captions, tables, pages."""

import json
import re

import pytest

from posturemap.infra.artifacts import atomic_write_text
from posturemap.pipeline.report import collect, write_report
from posturemap.pipeline.report_html import markdown_to_html
from posturemap.studies._common import (comparison_path, figure_path, plt, savefig, table_path, write_comparison,
                                        write_figure_caption)


def make_results(root):
    """A results folder as the studies leave it: two figures of seed 002, one of seed 000, a lower bound."""
    def figure(study, name, caption):
        fig, ax = plt.subplots(figsize=(2, 1.5))
        ax.plot([0, 1], [0, 1])
        png = figure_path(root, study, name) if study != "comparisons" else comparison_path(root, name)
        savefig(fig, png)
        write_figure_caption(png, caption)
    figure("audu2014", "fig10_percent_difference.png", "Seed 002, Figure 10 (ours).")
    figure("audu2014", "fig1_grid.png", "Seed 002, Figure 1: the **grid** (ours).")
    figure("nataraj2012", "fig4_induced.png", "Seed 000, Figure 4 (simulated).")
    figure("comparisons", "trajopt_lower_bound.png", "Least upper-limb effort.")
    atomic_write_text(table_path(root, "audu2014", "gain_table.md"),
                      "# Gains\n\nSome *text* with `code`.\n\n| a | b |\n|---|---|\n| 1 | 2 |\n\n"
                      "## Why\n\n* one\n* two\n")
    atomic_write_text(comparison_path(root, "trajopt_lower_bound.md"), "# The least effort\n\nok\n")
    atomic_write_text(figure_path(root, "audu2014", "postures.html"), "<html><body>meshcat</body></html>")
    write_comparison(root, "fig1_grid", [{"seed": "002", "item": "targets", "paper": "132", "ours": "110"},
                                         {"seed": "000", "item": "channels kept", "paper": "12", "ours": "17"}])
    (root / "manifest.json").write_text(json.dumps({
        "created": "2026-01-01T00:00:00+00:00", "git_commit": "abc", "config_hash": "123", "platform": "linux",
        "models": {"results/audu2014": "h"}, "packages": {"numpy": "2"}, "timings_s": {"grid": 1.0, "total": 2.0}}))
    return root


def test_sections_follow_the_study_folders(tmp_path):
    secs = collect(make_results(tmp_path))
    assert [s.folder for s in secs] == ["audu2014", "nataraj2012", "comparisons"]
    audu = secs[0]
    assert [f for f, _ in audu.figures] == ["audu2014/figures/fig1_grid.png",
                                            "audu2014/figures/fig10_percent_difference.png"]   # natural order
    assert audu.pages == ["audu2014/figures/postures.html"] and [r["item"] for r in audu.rows] == ["targets"]
    assert [r["item"] for r in secs[1].rows] == ["channels kept"]
    assert secs[2].figures[0][0] == "comparisons/trajopt_lower_bound.png"


def test_markdown_and_html_reports(tmp_path):
    root = make_results(tmp_path)
    md = write_report(root, root / "manifest.json").read_text()
    assert "![Seed 002, Figure 1: the **grid** (ours).](audu2014/figures/fig1_grid.png)" in md
    assert "](nataraj2012/figures/fig4_induced.png)" in md and "](comparisons/trajopt_lower_bound.png)" in md
    assert "#### Gains" in md and "##### Why" in md             # the table's headings under the report's
    assert "- [audu2014/figures/postures.html](audu2014/figures/postures.html)" in md
    assert "| targets | 132 | 110 |  |" in md and "commit `abc`" in md
    page = (root / "REPORT.html").read_text()
    assert page.count('<img src="data:image/png;base64,') == 4
    assert "<strong>grid</strong>" in page and 'href="audu2014/figures/postures.html"' in page
    assert "<td>grid</td><td>1.0</td>" in page                  # the manifest's stage timings
    assert not re.search(r'src="(?!data:)', page)               # nothing fetched: every image inline


def test_markdown_subset():
    h = markdown_to_html("# T\n\npara *it* **b** `x<y` [l](a.md)\ncontinued\n\n| a | b |\n|---|---|\n| 1 | 2 |\n\n"
                         "* one\n  more\n* two\n", level_offset=2)
    assert "<h3>T</h3>" in h and "<em>it</em>" in h and "<strong>b</strong>" in h and "<code>x&lt;y</code>" in h
    assert '<a href="a.md">l</a>' in h and "continued</p>" in h
    assert "<th>a</th><th>b</th>" in h and "<td>1</td><td>2</td>" in h
    assert "<li>one more</li><li>two</li>" in h
    assert "<p>2 * 3 = 6 and 4 * 5</p>" in markdown_to_html("2 * 3 = 6 and 4 * 5")


def test_the_run_line_names_what_the_results_cost_from_the_ledger():
    from posturemap.pipeline.report import run_summary
    manifest = {"created": "t", "git_commit": "c", "config_hash": "h",
                "timings_s": {"audu2014/gain_search": 0.1, "total": 0.5},
                "stage_compute_s": {"audu2014/gain_search": 155.4, "export": 0.02}, "stage_compute_total_s": 155.42}
    line = run_summary(manifest)
    assert "total 0.5 s (audu2014/gain_search 0.1 s)" in line
    assert "cost to compute" in line and "155 s (audu2014/gain_search 155 s)" in line and "export" not in line.split("cost")[1]
    assert "ledger" not in run_summary({**manifest, "stage_compute_s": {}})


def test_git_commit_ignores_rewritten_results_but_not_changed_code(tmp_path):
    import subprocess
    from posturemap.pipeline.report import git_commit
    run = lambda *a: subprocess.run(["git", *a], cwd=tmp_path, check=True, capture_output=True)
    run("init", "-q")
    (tmp_path / "results").mkdir()
    (tmp_path / "results" / "statics.json").write_text("{}")
    (tmp_path / "code.py").write_text("x = 1\n")
    run("add", "-A")
    run("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "c")
    assert not git_commit(tmp_path).endswith("(with uncommitted changes)")
    (tmp_path / "results" / "statics.json").write_text('{"rewritten": true}')     # what a run does
    assert not git_commit(tmp_path).endswith("(with uncommitted changes)")
    (tmp_path / "code.py").write_text("x = 2\n")
    assert git_commit(tmp_path).endswith("(with uncommitted changes)")


def test_console_summary_names_the_report_and_the_headline_rows(tmp_path):
    import json
    from posturemap.pipeline.report import console_summary
    (tmp_path / "comparisons").mkdir()
    (tmp_path / "comparisons" / "fig6_10_posture_shifts.json").write_text(json.dumps({"rows": [
        {"item": "Figs. 6-10: change in mean UL effort, posture follower vs baseline (mean of 5 shifts)",
         "paper": "-34 %", "ours": "+12 %"}, {"item": "something else", "paper": "1", "ours": "2"}]}))
    text = console_summary(tmp_path, 125.0)
    assert "2.1 min" in text and str((tmp_path / "REPORT.html").resolve()) in text
    assert "posture follower vs baseline (mean of 5 shifts): ours +12 %, paper -34 %" in text
    assert "something else" not in text and len(text.splitlines()) == 3


def test_the_manifest_records_every_seed():
    from posturemap.pipeline.report import random_seeds
    from posturemap.pipeline.settings import load_config
    cfg = load_config("audu2014")
    seeds = random_seeds(cfg)
    assert seeds["posture_grid_random_starts"] == cfg["grid"]["seed"]
    assert all(isinstance(v, int) for v in seeds.values()) and len(seeds) == 5


@pytest.mark.parametrize("url", ["javascript:alert(1)", "JavaScript:alert(1)", "java\tscript:alert(1)",
                                 "javascript&#58;alert(1)", "&#106;avascript:alert(1)", "data:text/html,<b>x</b>",
                                 "vbscript:x", "file:///etc/passwd", " javascript:alert(1)"])
def test_report_links_allow_only_http_relative_and_fragments(url):
    """``[x](javascript:...)`` in a caption or a table cell became a clickable javascript: link in REPORT.html."""
    from posturemap.pipeline.report_html import inline
    for h in (inline(f"see [x]({url}) here"), markdown_to_html(f"| a |\n|---|\n| [x]({url}) |\n")):
        assert "<a " not in h.replace("<a>", ""), h
        assert "x" in h
    for ok in ("https://example.org/a?b=1&c=2", "http://x.org", "figures/fig1.png", "#run", "../REPORT.md"):
        h = inline(f"[y]({ok})")
        assert h.startswith('<a href="') and h.endswith(">y</a>"), h
    assert inline("[y](https://example.org/a?b=1&c=2)") == '<a href="https://example.org/a?b=1&amp;c=2">y</a>'
