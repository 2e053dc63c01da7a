"""Writing results so that nothing computed is lost and nothing partial passes as complete.

Every file is written to a temporary name in its destination folder, flushed
to disk and then renamed over the destination (``os.replace`` is atomic on
POSIX), so an interrupted run leaves either the old file or the new one,
never a truncated one.  Stage outputs are keyed by a hash of their inputs.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path
import hashlib
import json
import os
import re
import tempfile
import tomllib

import numpy as np

from .errors import PosturemapError


class ArtifactError(PosturemapError, ValueError):
    """An artifact that cannot be used: unreadable, truncated, edited, or of another model or settings."""


class PathNameError(PosturemapError, ValueError):
    """A name (subject, robot, file stem) that cannot become a file or folder name under the results folder."""


# one path component: no separator, not "." or "..", no leading dot (hidden files, "..."), printable ASCII
_COMPONENT = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.+-]{0,99}")


def check_path_component(name, what: str) -> str:
    """``name`` if it can be one file or folder name (letters, digits, ``_``, ``-``, ``+`` and ``.``, not
    first; at most 100 characters), else :class:`PathNameError` naming ``what``: a subject file named
    ``...toml`` (stem ``..``) or a robot named ``../../escaped`` must not write outside the results folder."""
    if not isinstance(name, str) or not _COMPONENT.fullmatch(name):
        raise PathNameError(f"{what} {name!r} cannot name a file or folder: use letters, digits, '_', '-', '+' "
                            "and '.' (not first), at most 100 characters")
    return name


def _default(obj):
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating,)):
        return float(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"cannot serialise {type(obj).__name__} to JSON")


WRITE_SUFFIX = ".tmp"      # an atomic write's temporary: ".<name>.<random>.tmp" beside its target


def remove_write_leftovers(folder: str | Path) -> list[Path]:
    """Delete what atomic writes killed mid-way (SIGKILL, power cut) left under ``folder``: the temporaries
    ``.<name>.<random>.tmp`` that never became their target.  Call it only while holding the folder's lock
    (:func:`posturemap.infra.locks.folder_lock` does, on taking it), when no write of ours is under way there."""
    folder = Path(folder)
    # a subfolder with a .lock of its own is another lock's domain (a results root holds subject folders that
    # another run may be writing into): leave its temporaries to that lock's holder
    others = [p.parent for p in folder.rglob(".lock") if p.parent != folder]
    gone = []
    for f in folder.rglob(f".*{WRITE_SUFFIX}"):
        if any(o in f.parents for o in others):
            continue
        if f.is_file() and f.name.count(".") >= 3:
            try:
                f.unlink()
                gone.append(f)
            except FileNotFoundError:
                pass
    return gone


def _current_umask() -> int:
    # os.umask can only be read by setting it; restore at once (called before any worker thread writes)
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


_UMASK = _current_umask()


def apply_umask(fd: int) -> None:
    """Give a file made by :func:`tempfile.mkstemp` (mode 600) the mode an ordinary ``open`` would give it
    (0o666 less the user's umask), so results are as readable as the user's other files."""
    os.fchmod(fd, 0o666 & ~_UMASK)


def apply_umask_path(path: str | Path) -> None:
    """:func:`apply_umask` for a file named by its path."""
    os.chmod(path, 0o666 & ~_UMASK)


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=WRITE_SUFFIX, dir=path.parent)
    try:
        apply_umask(fd)
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException as exc:
        if os.path.exists(tmp):
            os.unlink(tmp)
        if isinstance(exc, OSError) and exc.filename is None:
            exc.filename = str(path)          # a full disk names the file it could not write
        raise
    return path


def atomic_write_text(path: str | Path, text: str) -> Path:
    return atomic_write_bytes(path, text.encode("utf-8"))


def canonical_checksum(payload) -> str:
    """SHA-256 of the canonical JSON of a payload (keys sorted, no spaces, no NaN)."""
    text = json.dumps(payload, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def _load_json(path, error: type, label: str):
    """The parsed JSON of ``path``; ``error`` naming ``label`` (the file) when unreadable or truncated."""
    try:
        with open(path, encoding="utf-8") as fh:
            return json.load(fh)
    except (OSError, UnicodeDecodeError) as exc:
        raise error(f"cannot read {label}: {exc}") from exc
    except json.JSONDecodeError as exc:
        raise error(f"{label} is not valid JSON (truncated or damaged?): {exc}") from exc


def write_checksummed_json(path: str | Path, payload: dict, indent: int = 1) -> str:
    """Write ``payload`` plus its ``checksum`` atomically; returns the checksum."""
    out = dict(payload)
    out["checksum"] = canonical_checksum(payload)
    atomic_write_text(path, json.dumps(out, indent=indent, allow_nan=False) + "\n")
    return out["checksum"]


def read_checksummed_json(path, *, schema: str, versions, error: type, what: str) -> dict:
    """Read a file of :func:`write_checksummed_json`, refusing with ``error`` one that is unreadable,
    truncated, of another schema or version (checked before the checksum, so an old file says so),
    or whose checksum does not match (corrupt or edited).  Returns the payload without its checksum."""
    payload = _load_json(path, error, f"{what} file {path}")
    if not isinstance(payload, dict):
        raise error(f"{path}: {what} payload is not a JSON object")
    if payload.get("schema") != schema:
        raise error(f"{path}: schema is {payload.get('schema')!r}, expected {schema!r}")
    ver = payload.get("schema_version")
    if type(ver) is not int or ver not in tuple(versions):
        raise error(f"{path}: unsupported schema_version {ver!r}; supported versions: {list(versions)}")
    stored = payload.pop("checksum", None)
    try:
        actual = canonical_checksum(payload)
    except ValueError as exc:
        raise error(f"{path}: non-finite numbers in file: {exc}") from exc
    if stored != actual:
        raise error(f"{path}: checksum mismatch (file corrupt or edited): stored {stored!r}, computed {actual!r}")
    return payload


def is_bare_name(path_or_name) -> bool:
    """A name such as ``audu2014``: no suffix and no folder part (``./audu2014`` is a path)."""
    text = str(path_or_name)
    return bool(text) and os.sep not in text and "/" not in text and not Path(text).suffix


def shipped_file(path_or_name, shipped_prefix: str):
    """The shipped ``posturemap/data/<shipped_prefix><name>.toml`` a bare name means, or None."""
    if not is_bare_name(path_or_name):
        return None
    shipped = resources.files("posturemap") / "data" / f"{shipped_prefix}{path_or_name}.toml"
    return shipped if shipped.is_file() else None


def read_toml(path_or_name, *, shipped_prefix: str, error: type, what: str, unknown_name: str) -> dict:
    """A TOML file by path, or a file shipped in ``posturemap/data`` as ``<shipped_prefix><name>.toml``.

    A bare name (no suffix, no folder) that a shipped file has is always the shipped file, whatever
    the current folder holds (a folder or file of that name there does not shadow it; write
    ``./name`` to mean a file).  Another bare name is a file when one exists, else unknown.
    ``error`` is raised with ``unknown_name`` for a name with no shipped file, and with a message
    naming ``what`` for an unreadable or invalid file."""
    path = Path(path_or_name)
    shipped = shipped_file(path_or_name, shipped_prefix)
    if shipped is not None:
        text = shipped.read_text()
    elif is_bare_name(path_or_name) and not path.is_file():
        raise error(unknown_name)
    else:
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as exc:
            raise error(f"cannot read {what} file {path}: {exc}") from exc
        except UnicodeDecodeError as exc:
            raise error(f"{what} file {path} is not a text (UTF-8) file: {exc}") from exc
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{what} file {path_or_name} is not valid TOML: {exc}") from exc


def to_json(obj) -> str:
    # allow_nan=False: a NaN must be written as null on purpose, never as the non-standard literal
    return json.dumps(obj, default=_default, indent=1, allow_nan=False)


def to_json_line(obj) -> str:
    """``obj`` as one line of compact JSON (a record of a JSON-lines log)."""
    return json.dumps(obj, default=_default, separators=(",", ":"), allow_nan=False)


def atomic_write_json(path: str | Path, obj) -> Path:
    return atomic_write_text(path, to_json(obj) + "\n")


def read_json(path: str | Path):
    """A JSON file; a file that is not valid JSON (truncated?) raises :class:`ArtifactError` naming it."""
    with open(path, encoding="utf-8") as fh:
        try:
            return json.load(fh)
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise ArtifactError(f"{path} is not valid JSON (truncated or damaged?): {exc}") from exc


# --- verified artifacts: every cached file carries a checksum, checked on every read -----------

def write_verified_json(path: str | Path, obj) -> Path:
    """Write a JSON object with an embedded ``checksum`` (SHA-256 of its canonical JSON) atomically.

    The object is what :func:`read_verified_json` returns (numpy values as plain JSON numbers)."""
    if not isinstance(obj, dict):
        raise TypeError(f"a verified JSON artifact must be an object, got {type(obj).__name__}")
    payload = json.loads(to_json({k: v for k, v in obj.items() if k != "checksum"}))
    payload["checksum"] = canonical_checksum(payload)
    return atomic_write_text(path, json.dumps(payload, indent=1, allow_nan=False) + "\n")


def read_verified_json(path: str | Path) -> dict:
    """The object of a file written by :func:`write_verified_json` (or :func:`write_checksummed_json`),
    without its checksum.  Raises :class:`ArtifactError` naming the path for a missing, unreadable,
    truncated file, one that is not an object, has no checksum, or whose checksum does not match
    (edited or damaged)."""
    return verified_payload(_load_json(path, ArtifactError, str(path)), path)


def verified_payload(payload, path) -> dict:
    """``payload`` (a parsed JSON object with an embedded ``checksum``) without its checksum, after
    checking it; :class:`ArtifactError` naming ``path`` otherwise (see :func:`read_verified_json`)."""
    if not isinstance(payload, dict):
        raise ArtifactError(f"{path}: not a JSON object")
    payload = dict(payload)
    stored = payload.pop("checksum", None)
    if stored is None:
        raise ArtifactError(f"{path}: no checksum (written by an older version, or not an artifact)")
    try:
        actual = canonical_checksum(payload)
    except ValueError as exc:
        raise ArtifactError(f"{path}: non-finite numbers in file: {exc}") from exc
    if stored != actual:
        raise ArtifactError(f"{path}: checksum mismatch (file damaged or edited)")
    return payload


def _sidecar(path: Path) -> Path:
    return path.with_name(path.name + ".sha256")


def write_verified_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` atomically with a checksum sidecar ``<path>.sha256`` (for binary artifacts: ``.npz``).

    The sidecar is written after the file, so a file without a matching sidecar is never taken as whole."""
    path = Path(path)
    atomic_write_bytes(path, data)
    atomic_write_text(_sidecar(path), f"{hashlib.sha256(data).hexdigest()}  {path.name}\n")
    return path


def verify_file(path: str | Path) -> Path:
    """Check a binary artifact against its sidecar; :class:`ArtifactError` naming the path when it is
    missing, has no sidecar, or does not match it (truncated, damaged or replaced)."""
    path = Path(path)
    try:
        data = path.read_bytes()
        stored = _sidecar(path).read_text(encoding="utf-8").split()[0]
    except (OSError, UnicodeDecodeError, IndexError) as exc:
        raise ArtifactError(f"cannot read {path} (or its checksum {_sidecar(path).name}): {exc}") from exc
    if hashlib.sha256(data).hexdigest() != stored:
        raise ArtifactError(f"cannot read {path}: checksum mismatch with {_sidecar(path).name} "
                            "(file truncated, damaged or replaced)")
    return path


def load_verified_npz(path: str | Path) -> dict:
    """The arrays of a ``.npz`` written by :func:`write_verified_bytes`, verified first; every failure
    (bad checksum, not a zip archive, a damaged member) raises :class:`ArtifactError` naming the path."""
    import io
    import zipfile
    verify_file(path)
    try:
        with np.load(io.BytesIO(Path(path).read_bytes()), allow_pickle=False) as f:
            return {k: f[k] for k in f.files}
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
        raise ArtifactError(f"cannot read {path}: {exc}") from exc


def verify_artifact(path: str | Path) -> None:
    """Verify one cached artifact by its kind: ``.json`` by its embedded checksum, anything else by its
    sidecar; :class:`ArtifactError` naming the path when it is damaged."""
    path = Path(path)
    if path.suffix == ".json":
        read_verified_json(path)
    else:
        verify_file(path)


def require_model(path, found: str | None, expected: str, what: str = "artifact") -> None:
    """Refuse an artifact made for another model: the message names both hashes."""
    if found != expected:
        raise ArtifactError(f"{path}: this {what} belongs to model {found!r}, not to model {expected!r} "
                            "it is used with (rerun the stage that writes it)")


def input_hash(*parts) -> str:
    """Stable short hash of JSON-serialisable inputs (dict keys sorted)."""
    text = json.dumps(parts, default=_default, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def atomic_write_csv(path: str | Path, header: list[str], rows) -> Path:
    lines = [",".join(header)]
    for row in rows:
        lines.append(",".join(_csv_cell(v) for v in row))
    return atomic_write_text(path, "\n".join(lines) + "\n")


def _csv_cell(v) -> str:
    if isinstance(v, (float, np.floating)):
        return repr(float(v))
    text = str(v)
    return f'"{text}"' if ("," in text or '"' in text) else text
