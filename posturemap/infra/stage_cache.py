"""The one rule by which a stage decides whether its artifact can be reused.

A stage writes one JSON summary holding ``"key"``: the hash of everything it was computed from
(:func:`posturemap.infra.artifacts.input_hash`), and a ``"checksum"`` of its content
(:func:`~posturemap.infra.artifacts.write_verified_json`). A rerun reuses the summary when its
checksum verifies, the key matches and every companion file the stage also wrote verifies too
(``.json`` files by their embedded checksum, binary files such as ``.npz`` by their ``.sha256``
sidecar, :func:`~posturemap.infra.artifacts.verify_artifact`); otherwise it recomputes and writes the
summary atomically. A damaged summary or companion (truncated, edited, ``{}``) is reported by path on
the ``posturemap`` logger and recomputed, never used. Every stage uses :func:`cached_stage` (or
:func:`reusable` + :func:`write_summary`) instead of its own check.
"""
from __future__ import annotations

import hashlib
import json
import logging
import re
from pathlib import Path
from typing import Callable, Iterable

from .artifacts import ArtifactError, read_verified_json, verify_artifact, write_verified_json

log = logging.getLogger("posturemap")


def reusable(path: str | Path, key: str, companions: Iterable[str | Path] = ()) -> dict | None:
    """The stored summary at ``path`` (without its checksum) if it verifies, was computed from ``key``
    and its companion files exist and verify; else None (a damaged file is logged by path)."""
    path = Path(path)
    companions = [Path(c) for c in companions]
    if not path.exists():
        return None
    try:
        old = read_verified_json(path)
    except ArtifactError as exc:
        log.warning("recomputing: %s", exc)
        return None
    if old.get("key") != key:
        return None
    for c in companions:
        if not c.exists():
            return None
        try:
            verify_artifact(c)
        except ArtifactError as exc:
            log.warning("recomputing: %s", exc)
            return None
    return old


def write_summary(path: str | Path, summary: dict) -> Path:
    """Write a stage's summary (with its key) as a verified artifact, as :func:`reusable` reads it."""
    return write_verified_json(path, summary)


def cached_stage(path: str | Path, key: str, compute: Callable[[], dict],
                 companions: Iterable[str | Path] = (), *, write: bool = True) -> dict:
    """Reuse the summary at ``path`` (see :func:`reusable`) or run ``compute()``, stamp ``key`` and write it.

    ``write=False`` for a stage whose ``compute`` writes the summary itself (with other files, in its
    own order, by :func:`write_summary`); its result must then already carry ``key``.
    """
    companions = tuple(companions)
    old = reusable(path, key, companions)
    if old is not None:
        return old
    out = compute()
    if write:
        out["key"] = key
        write_summary(path, out)
    return out


# keys of a stage summary that record how long it took or when and where it ran, not what it computed
_PROVENANCE_KEYS = {"checksum", "sha256", "created", "timings_s", "timings", "total_s", "build_time_s"}
_TIMING = re.compile(r"(^|_)(time|times|wall|elapsed|seconds|duration_wall)(_|$)|_time_s$|^t_solve|solve_time|"
                     r"real_time_factor|compute_s$|^cost_s$")


def _results_only(obj):
    if isinstance(obj, dict):
        return {k: _results_only(v) for k, v in obj.items()
                if k not in _PROVENANCE_KEYS and not _TIMING.search(k)}
    if isinstance(obj, list):
        return [_results_only(v) for v in obj]
    return obj


def content_digest(path: str | Path) -> str | None:
    """Hash of what an upstream stage computed (its verified JSON summary without timings, checksums and
    dates), for a downstream stage's key; None when the file is missing.

    A downstream key built from the upstream's *key* (the hash of its inputs) trusts that equal inputs give equal
    results; built from this digest it is reused only while the upstream results it read are unchanged, so a
    report is never assembled from a reused stage beside a recomputed upstream that came out different."""
    path = Path(path)
    if not path.exists():
        return None
    text = json.dumps(_results_only(read_verified_json(path)), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()
