"""The posture grid as a value: :func:`solve_grid` solves it without a results folder.

:func:`posturemap.posture.grid.run_grid` is the pipeline's stage: it writes ``postures.json`` and a
resumable per-point cache into a results folder.  A library caller who only wants the grid (to fit a
map, run statics, simulate) gets the same dictionary from :func:`solve_grid`, computed in a temporary
folder that is removed afterwards, or in ``cache`` when the caller wants an interrupted solve to resume.
"""

from __future__ import annotations

from pathlib import Path
import tempfile

from .grid import GridSettings, GridSpec, ModelSpec, run_grid
from ..model.standing import ModelError, StandingModel, human_model_hash


def solve_grid(subject: str | Path = "audu2014", grid: GridSpec = GridSpec(), settings: GridSettings = GridSettings(),
               *, workers: int | None = 1, cache: str | Path | None = None, model: StandingModel | None = None) -> dict:
    """The optimal posture at every CoM target of ``grid`` (seed 002, Figure 1), as ``run_grid`` returns it.

    ``subject``: a shipped subject name or a subject TOML file (the model is rebuilt from it, also in worker
    processes).  ``grid``: CoM targets as offsets from the neutral CoM (m, x anterior, y left);
    ``settings``: the method (continuation by default) and its starts.  ``workers`` 1 (default) solves in
    this process; None uses every core.  ``cache``: a folder to keep the per-point cache and
    ``postures.json`` in (default: a temporary folder, removed).  ``model``: when given, it must be the
    model ``subject`` builds (checked by its hash), so the grid cannot silently belong to another body.

    The result's ``points`` hold, per target, ``feasible``, the posture ``z`` (base xyz m, rpy rad, 14 joint
    angles rad), ``com`` and ``joint_angles``; ``summary`` the counts.
    """
    if model is not None and human_model_hash(subject) != model.model_hash:
        raise ModelError(f"subject {str(subject)!r} builds model {human_model_hash(subject)}, but the model given "
                         f"is {model.model_hash} ({model.name!r})")
    spec = ModelSpec("human", str(subject))
    if cache is not None:
        result = run_grid(spec, Path(cache), grid, settings, workers=workers)
    else:
        with tempfile.TemporaryDirectory(prefix="posturemap-grid-") as folder:
            result = run_grid(spec, Path(folder), grid, settings, workers=workers)
    return result


__all__ = ["solve_grid"]
