"""Seed 002's posture shifts as meshcat animations: one self-contained page per condition and shift.

Reads the 15 simulations of the posture-shift stage (``<subject>/simulations/<condition>_<target>.npz``) and
writes ``<study>/figures/animation_<condition>_<target>.html`` (:func:`posturemap.model.playback.write_run_html`:
the body, the CoM's path and its commanded path on the floor, the shoulder forces as arrows, the activations as
bars, a time slider; ``page.html#t=SECONDS`` opens it at that time) and ``<study>/tables/shift_animations.md``,
the pages as a shift x condition table of links (relative to ``REPORT.html``, which also lists them).
"""

from __future__ import annotations

from pathlib import Path

from posturemap.infra.artifacts import atomic_write_text
from posturemap.model.playback import write_run_html
from posturemap.model.standing import human_model
from posturemap.pipeline.folders import subject_source
from posturemap.pipeline.playback_files import load_run
from posturemap.simulation.protocol import CONDITION_LABELS, CONDITIONS, TARGETS

from ._common import FIGURES, figure_path, run_as_script, table_path

FPS = 4.0          # samples a second of run time in the pages (30-s runs: 121 frames, ~1.5 MB a page)

# drawn with meshcat (ZMQ): runs in the reproducing process, not a forked worker (pipeline.reproduce)
IN_PROCESS = True


def page_name(condition: str, target: str) -> str:
    return f"animation_{condition}_{target}.html"


def main(results: Path, subject_dir: Path, *, conditions=CONDITIONS, targets=TARGETS) -> list[Path]:
    """The study's files for the runs of ``conditions`` x ``targets`` (default all 15)."""
    results, subject_dir = Path(results), Path(subject_dir)
    folder = subject_dir / "simulations"
    paths = {(c, t): folder / f"{c}_{t}.npz" for c in conditions for t in targets}
    missing = [p.name for p in paths.values() if not p.exists()]
    if missing:
        raise FileNotFoundError(f"{folder} lacks {', '.join(missing)}: run the posture-shift stage first "
                                "(posturemap simulate)")
    model = human_model(subject_source(subject_dir))
    study = subject_dir.name
    written = []
    for (c, t), p in paths.items():
        frames = load_run(p, model).frames
        written.append(write_run_html(figure_path(results, study, page_name(c, t)), model, frames, fps=FPS))
    lines = ["## Seed 002's posture shifts, animated", "",
             "Each page plays one 30-s run in meshcat (body, CoM path red and commanded path blue on the floor, "
             "shoulder forces as green arrows, activations as bars; the Animations panel has the time slider). "
             "Links are relative to REPORT.html.", "",
             "| shift | " + " | ".join(CONDITION_LABELS[c] for c in conditions) + " |",
             "|---|" + "---|" * len(conditions)]
    for t in targets:
        cells = [f"[{t.replace('_', ' ')}]({study}/{FIGURES}/{page_name(c, t)})" for c in conditions]
        lines.append(f"| {t.replace('_', ' ')} | " + " | ".join(cells) + " |")
    written.append(atomic_write_text(table_path(results, study, "shift_animations.md"), "\n".join(lines) + "\n"))
    return written


if __name__ == "__main__":
    run_as_script(main, __doc__, "audu2014")
