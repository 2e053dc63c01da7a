"""The meshcat page of the posture grid: every optimised posture in turn, with the CoM marker and the soles.

Reads ``<subject>/postures.json``; writes ``<study>/figures/postures.html`` (self-contained, opens without a
server; run by ``posturemap reproduce`` unless ``--no-html``).
"""

from pathlib import Path

from posturemap.model.viewer import write_static_html
from posturemap.posture.grid import ModelSpec, load_grid

from ._common import figure_path, run_as_script


# drawn with meshcat (ZMQ): runs in the reproducing process, not a forked worker (pipeline.reproduce)
IN_PROCESS = True

def main(results: Path, subject_dir: Path) -> list[Path]:
    grid = load_grid(Path(subject_dir) / "postures.json")
    model = ModelSpec(**grid["model"]["spec"]).build()
    page = figure_path(results, Path(subject_dir).name, "postures.html")
    write_static_html(page, model, [p["z"] for p in grid["points"] if p["feasible"]])
    return [page]


if __name__ == "__main__":
    run_as_script(main, __doc__, "audu2014")
