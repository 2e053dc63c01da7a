"""README.md is an entrance: short, every link resolves, the methods live in docs/ and the benchmark table in one place."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
LINK = re.compile(r"\]\(([^)#\s]+)(?:#[^)]*)?\)")
PAGES = [ROOT / "README.md", *(ROOT / "docs").rglob("*.md"), ROOT / "CHANGELOG.md"]


def test_the_readme_is_short():
    lines = README.splitlines()
    assert len(lines) <= 150
    assert max(len(line) for line in lines) <= 120


def test_the_first_screen_has_the_two_commands_and_the_tutorial():
    head = "\n".join(README.splitlines()[:45])
    assert "posturemap reproduce" in head and "python -m pytest -q" in head and "](docs/tutorial.md)" in head


def test_every_relative_link_of_every_page_resolves():
    broken = []
    for page in PAGES:
        for target in LINK.findall(page.read_text()):
            if "://" in target or target.startswith("mailto:"):
                continue
            if not (page.parent / target).exists():
                broken.append(f"{page.relative_to(ROOT)} -> {target}")
    assert not broken, "broken links:\n" + "\n".join(broken)


def test_the_methods_have_their_pages_and_the_readme_links_each():
    for name in ("model", "posture", "muscles-and-statics", "simulation", "feedback", "trajectory-optimisation",
                 "stimulator"):
        assert (ROOT / "docs" / "methods" / f"{name}.md").exists(), name
        assert f"](docs/methods/{name}.md)" in README, name
    assert "](docs/differences.md)" in README


def test_the_benchmark_table_has_one_copy():
    marker = "<!-- benchmarks:begin -->"
    copies = [p for p in PAGES if marker in p.read_text() or "| `bench_" in p.read_text()]
    assert copies == [], f"a copy of the benchmark table in {copies}: link to benchmarks/results.md instead"
    assert "](benchmarks/results.md)" in README
    assert "| `bench_" in (ROOT / "benchmarks" / "results.md").read_text()
