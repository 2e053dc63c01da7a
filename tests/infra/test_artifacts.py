"""posturemap.infra.artifacts: verified (checksummed) artifacts, errors that name the file, shipped names."""

import io

import numpy as np
import pytest

from posturemap.config.subject import SubjectError, load_subject
from posturemap.infra import artifacts as A


def test_verified_json_round_trip_and_every_damage_named(tmp_path):
    path = tmp_path / "summary.json"
    A.write_verified_json(path, {"key": "k1", "x": np.arange(3), "y": np.float64(0.5)})
    assert A.read_verified_json(path) == {"key": "k1", "x": [0, 1, 2], "y": 0.5}
    text = path.read_text()
    cases = {"edited": text.replace('"y": 0.5', '"y": 0.6'), "truncated": text[: len(text) // 2], "empty object": "{}",
             "not an object": "[1, 2]"}
    for what, damaged in cases.items():
        path.write_text(damaged)
        with pytest.raises(A.ArtifactError, match="summary.json") as err:
            A.read_verified_json(path)
        assert str(path) in str(err.value), what
    with pytest.raises(A.ArtifactError, match="cannot read"):
        A.read_verified_json(tmp_path / "missing.json")


def test_map_files_verify_as_artifacts(tmp_path):
    # files of write_checksummed_json (maps, networks) use the same checksum
    path = tmp_path / "map.json"
    A.write_checksummed_json(path, {"schema": "s", "schema_version": 1, "a": [1.0, 2.0]})
    assert A.read_verified_json(path)["a"] == [1.0, 2.0]
    A.verify_artifact(path)


def test_read_json_names_a_truncated_file(tmp_path):
    path = tmp_path / "point_000_001.json"
    path.write_text('{"index": [0, 1], "feas')
    with pytest.raises(A.ArtifactError, match="point_000_001.json.*not valid JSON"):
        A.read_json(path)


def _npz_bytes():
    buf = io.BytesIO()
    np.savez_compressed(buf, a=np.arange(100.0), b=np.eye(3))
    return buf.getvalue()


def test_npz_with_sidecar_verified_and_damage_named(tmp_path):
    path = tmp_path / "grid.npz"
    A.write_verified_bytes(path, _npz_bytes())
    assert (tmp_path / "grid.npz.sha256").exists()
    arrays = A.load_verified_npz(path)
    np.testing.assert_array_equal(arrays["b"], np.eye(3))
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])                 # truncated: BadZipFile without the check
    with pytest.raises(A.ArtifactError, match="grid.npz.*checksum mismatch"):
        A.load_verified_npz(path)
    (tmp_path / "other.npz").write_bytes(data)               # whole, but no sidecar
    with pytest.raises(A.ArtifactError, match="other.npz"):
        A.verify_artifact(tmp_path / "other.npz")


def test_require_model_names_both_hashes():
    A.require_model("x.json", "aaaa", "aaaa")
    with pytest.raises(A.ArtifactError, match="'bbbb'.*'aaaa'"):
        A.require_model("x.json", "bbbb", "aaaa", "activation map")


def test_a_folder_named_like_a_shipped_subject_does_not_shadow_it(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "audu2014").mkdir()                           # a results folder, say
    assert load_subject("audu2014").name == "audu2014"
    (tmp_path / "bob").write_text('[subject]\nname = "bob"\nheight = 1.8\nmass = 80.0\n')
    assert load_subject("bob").height == 1.8                  # a bare name that is only a file: the file
    with pytest.raises(SubjectError, match="no shipped subject"):
        load_subject("nobody")
    assert A.is_bare_name("audu2014") and not A.is_bare_name("./audu2014") and not A.is_bare_name("a.toml")


def test_remove_write_leftovers_takes_only_atomic_write_temporaries(tmp_path):
    from posturemap.infra.artifacts import atomic_write_text, remove_write_leftovers
    atomic_write_text(tmp_path / "a.json", "{}")
    (tmp_path / ".a.json.x1y2z3.tmp").write_text("{")
    (tmp_path / "b.tmp").write_text("mine")
    assert [p.name for p in remove_write_leftovers(tmp_path)] == [".a.json.x1y2z3.tmp"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.json", "b.tmp"]


def test_atomic_writes_follow_the_users_umask(tmp_path):
    import os
    from posturemap.infra import artifacts
    p = artifacts.atomic_write_text(tmp_path / "a.txt", "x")
    assert (os.stat(p).st_mode & 0o777) == 0o666 & ~artifacts._UMASK
    assert (os.stat(p).st_mode & 0o777) != 0o600 or artifacts._UMASK == 0o177
