"""Which folder of ``results/`` a model's artifacts go to, which subject a folder holds, and its lock.

* :func:`stage_dir`: ``<results>/<stem>/``, the stem of the subject name or file (``results/audu2014/``,
  ``results/nataraj2012/``, ``results/talos/``: stable paths). A subject or robot file whose stem is a
  shipped subject's name but whose model differs from the shipped one (a file ``audu2014.toml``
  describing another body) goes to ``<stem>-<model hash, 8 hex>/`` instead, so it never overwrites
  the shipped subject's artifacts; a file describing the shipped model shares its folder. Within a
  folder every artifact records the model hash it was made for and every stage checks it.
* :func:`subject_source`: the subject (shipped name or file) a folder's artifacts were made from, as
  ``model/model.json`` records it, so later stages rebuild that model and not the folder's name.
* :func:`locked`: one run at a time per folder (:func:`posturemap.infra.locks.folder_lock`).
"""
from __future__ import annotations

from pathlib import Path

from ..config.subject import shipped_subjects
from ..infra.artifacts import ArtifactError, check_path_component, is_bare_name, read_verified_json
from ..infra.locks import folder_lock
from ..model.standing import human_model_hash
from ..posture.grid import ModelSpec


def folder_name(spec: ModelSpec) -> str:
    """``<stem>``, or ``<stem>-<hash8>`` for a file whose stem is a shipped subject's but whose model is not.

    The stem must be one plain file name (:func:`~posturemap.infra.artifacts.check_path_component`): a file
    ``...toml`` (stem ``..``) or ``..toml`` (stem ``.``) would put the folder outside the results folder."""
    stem = check_path_component(Path(spec.source).stem, f"the {spec.kind} file name's stem (of {spec.source})")
    if stem not in shipped_subjects() or (spec.kind == "human" and is_bare_name(spec.source)):
        return stem
    digest = human_model_hash(spec.source) if spec.kind == "human" else spec.build().model_hash
    if spec.kind == "human" and digest == human_model_hash(stem):
        return stem
    return f"{stem}-{digest[:8]}"


def stage_dir(results: str | Path, spec: ModelSpec) -> Path:
    """The folder of ``spec``'s artifacts under ``results`` (see the module docstring)."""
    return Path(results) / folder_name(spec)


def subject_dir(results: str | Path, subject: str) -> Path:
    """:func:`stage_dir` of a human subject (shipped name or TOML file)."""
    return stage_dir(results, ModelSpec("human", str(subject)))


def subject_source(folder: str | Path) -> str:
    """The subject a folder's artifacts were made from (``model/model.json``), else the folder's name."""
    path = Path(folder) / "model" / "model.json"
    if not path.exists():
        return Path(folder).name
    spec = read_verified_json(path).get("spec") or {}
    if spec.get("kind") != "human":
        raise ArtifactError(f"{path}: the folder holds model {spec.get('source')!r} ({spec.get('kind')}), "
                            "not a posturemap human subject")
    return spec["source"]


def locked(folder: str | Path):
    """``with locked(folder):`` -- hold the folder's lock (waits, then refuses: :mod:`posturemap.infra.locks`)."""
    return folder_lock(folder)
