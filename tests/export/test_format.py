"""The export data model and its versioned, checksummed JSON file."""

import json

import numpy as np
import pytest

from posturemap.export import AccelFeedbackExport, ExportFileError, c_sources, load_export, save_export
from posturemap.infra.artifacts import canonical_checksum
from posturemap.stimulation import table_for_subject

from tests.export.helpers import arrays_of


def test_arrays_are_validated(nat, ann):
    a = arrays_of(ann)
    for patch, msg in [({"W1": np.ones((18, 3))}, "W1"), ({"b1": np.ones(5)}, "b1"), ({"W2": np.ones((22, 4))}, "W2"),
                       ({"x_max": a["x_min"] - 1}, "x_max >= x_min"), ({"output_channels": ["RGS"] * 22}, "distinct"),
                       ({"b2": np.full(22, np.nan)}, "finite"), ({"gains": {**a["gains"], "left": -1.0}}, ">= 0")]:
        with pytest.raises(ValueError, match=msg):
            AccelFeedbackExport.from_arrays(nat, **{**a, **patch})


@pytest.mark.parametrize("which", ["follower", "ann"])
def test_json_round_trip_is_exact(which, follower, ann, nat, tmp_path):
    e = follower if which == "follower" else ann
    path = tmp_path / "c.json"
    checksum = save_export(e, path)
    back = load_export(path, expected_model_hash=e.model_hash, expected_kind=e.kind, expected_table=nat)
    assert back.to_payload() == e.to_payload() and json.loads(path.read_text())["checksum"] == checksum
    rng = np.random.default_rng(3)
    for x, y in rng.uniform(-2, 2, (200, 2)) * (0.1 if which == "follower" else 1):
        p1, f1 = e.step(x, y)
        p2, f2 = back.step(x, y)
        assert np.array_equal(p1, p2) and f1 == f2
    assert c_sources(back, "pm_x") == c_sources(e, "pm_x")


def test_corrupt_or_mismatched_files_are_refused(follower, ann, nat, tmp_path):
    path = tmp_path / "f.json"
    save_export(follower, path)
    text = path.read_text()
    payload = json.loads(text)

    def write(obj=None, raw=None):
        path.write_text(raw if raw is not None else json.dumps(obj))
        return path
    c = payload["controller"]["coefficients"]
    edited = json.loads(text)
    edited["controller"]["coefficients"][0][0] = c[0][0] + 1e-12
    cases = [(lambda: write(raw=text[: len(text) // 2]), "not valid JSON"),
             (lambda: write(edited), "checksum mismatch"),
             (lambda: write({**payload, "schema_version": 2}), "unsupported schema_version"),
             (lambda: write({**payload, "schema": "posturemap.polynomial_map"}), "schema is"),
             (lambda: write(raw=text.replace(repr(c[0][1]), "NaN", 1)), "non-finite")]
    for writer, msg in cases:
        with pytest.raises(ExportFileError, match=msg):
            load_export(writer(), expected_model_hash=None)
    # a consistent checksum over an inconsistent body: refused as malformed
    bad = json.loads(text)
    del bad["checksum"]
    bad["controller"]["channel_gain"] = bad["controller"]["channel_gain"][:-1]
    bad["checksum"] = canonical_checksum(bad)
    with pytest.raises(ExportFileError, match="malformed"):
        load_export(write(bad), expected_model_hash=None)
    save_export(follower, path)
    with pytest.raises(ExportFileError, match="kind"):
        load_export(path, expected_model_hash=None, expected_kind="acceleration_feedback")
    with pytest.raises(ExportFileError, match="other limits"):
        load_export(path, expected_model_hash=None, expected_table=table_for_subject("audu2014"))


def test_an_export_of_another_body_is_refused_naming_both_hashes(tmp_path):
    """The follower export of the audu2014 subject at 70 kg has the same channels: ``expected_table`` alone let
    it load for audu2014.  The loader checks the model hash against the model it is used with."""
    from pathlib import Path

    from posturemap.export import PostureFollowerExport
    from posturemap.model.standing import human_model_hash
    from posturemap.muscles.hill import SEED002_MUSCLES
    from posturemap.posture.polymap import fit_polynomial_map
    shipped = Path(__file__).resolve().parents[2] / "posturemap" / "data" / "subject_audu2014.toml"
    heavier = tmp_path / "audu2014_70kg.toml"
    text = shipped.read_text()
    assert "mass = " in text
    heavier.write_text("\n".join("mass = 70.0" if ln.startswith("mass = ") else ln for ln in text.splitlines()))
    mine, other = human_model_hash("audu2014"), human_model_hash(str(heavier))
    assert mine != other
    rng = np.random.default_rng(1)
    x, y = rng.uniform(-0.02, 0.2, 100), rng.uniform(-0.1, 0.1, 100)
    amap = fit_polynomial_map(x, y, rng.uniform(0, 1, (100, 16)), 3, SEED002_MUSCLES, "1", kind="activation_map",
                              metadata={"model_hash": other})
    table = table_for_subject("audu2014")
    save_export(PostureFollowerExport.from_map(amap, table), tmp_path / "posture_follower.json")
    with pytest.raises(ExportFileError) as exc:
        load_export(tmp_path / "posture_follower.json", expected_model_hash=mine, expected_table=table)
    assert other in str(exc.value) and mine in str(exc.value)
    back = load_export(tmp_path / "posture_follower.json", expected_model_hash=other, expected_table=table)
    assert back.model_hash == other and back.metadata["model_hash"] == other
    with pytest.raises(TypeError, match="expected_model_hash"):            # every caller decides
        load_export(tmp_path / "posture_follower.json", expected_table=table)
