"""posturemap.trajopt.solution: the solution's file round trip."""


import numpy as np
import pytest

from posturemap import trajopt as to


def test_solution_round_trip(tmp_path, tiny_solution):
    path = tiny_solution.save(tmp_path / "sol.json")
    back = to.PostureShiftSolution.load(path)
    assert back.status == tiny_solution.status and back.converged == tiny_solution.converged
    np.testing.assert_array_equal(back.shoulder_forces, tiny_solution.shoulder_forces)
    np.testing.assert_array_equal(back.multipliers["x"], tiny_solution.multipliers["x"])
    assert set(back.multipliers["g"]) == set(tiny_solution.multipliers["g"])
    np.testing.assert_array_equal(back.torso_moments, tiny_solution.torso_moments)
    np.testing.assert_array_equal(back.effort, tiny_solution.effort)
    assert back.to_dict()["schema"] == "posturemap.trajopt_solution" == to.SCHEMA and to.SCHEMA_VERSION == 2
    # a version-1 file (before the walker's torso moment) loads with zero torso moments
    d = tiny_solution.to_dict()
    d["schema_version"] = 1
    d.pop("torso_moments")
    from posturemap.infra.artifacts import write_verified_json
    d.pop("checksum", None)
    write_verified_json(tmp_path / "v1.json", d)                     # checksummed, as every artifact
    old = to.PostureShiftSolution.load(tmp_path / "v1.json")
    assert np.all(old.torso_moments == 0) and old.torso_moments.shape == tiny_solution.t.shape
    (tmp_path / "bad.json").write_text('{"schema": "other"}')
    with pytest.raises(to.TrajOptError, match="schema"):
        to.PostureShiftSolution.load(tmp_path / "bad.json")
