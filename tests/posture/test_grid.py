"""The posture grid by the multistart method: feasibility reporting, mirror symmetry, resume, atomic output,
Dask path, grid file versions (the continuation method: test_continuation.py)."""

import json

import numpy as np
import pytest

from posturemap.posture.grid import GridSettings, GridSpec, ModelSpec, feasible_arrays, load_grid, run_grid
from posturemap.model.standing import human_model

SPEC = ModelSpec("human", "audu2014")
SMALL = GridSpec(ap_min=0.0, ap_max=0.24, ml_min=-0.08, ml_max=0.08, step=0.08)   # 4 AP x 3 ML
FEW = GridSettings(n_starts=3, method="multistart")


@pytest.fixture(scope="module")
def small_grid(tmp_path_factory):
    return run_grid(SPEC, tmp_path_factory.mktemp("grid"), SMALL, FEW, workers=1)


def test_default_grid_is_the_seeds():
    ap, ml = GridSpec().offsets()
    assert ap.size == 12 and ml.size == 11 and ap.size * ml.size == 132
    assert ap[0] == 0.0 and ap[-1] == pytest.approx(0.22) and ml[0] == pytest.approx(-0.10)


def test_every_point_is_reported(small_grid):
    pts = small_grid["points"]
    assert small_grid["complete"] and len(pts) == 12
    for p in pts:
        assert len(p["starts"]) == (0 if p["distance_inside_support"] < 0 else 3)
        assert p["method"] == "multistart" and p["checked"] is False and p["check"] is None
        if p["feasible"]:
            assert p["reason"] is None and p["n_accepted"] >= 1
            assert p["residuals"]["max_violation"] <= 1e-4
            assert np.allclose(p["com"][:2], p["com_target"], atol=1e-6)
            assert p["com"][2] >= small_grid["com_height_threshold"]
            assert p["objective_spread"]["min"] == p["objective_best"]
        else:
            assert p["reason"]


def test_targets_beyond_the_toes_are_infeasible_with_reason(small_grid):
    front = [p for p in small_grid["points"] if p["offset"][0] == pytest.approx(0.24, abs=0.03)]
    toe_x = max(np.array(small_grid["base_of_support"])[:, 0])
    for p in small_grid["points"]:
        if p["com_target"][0] > toe_x:
            assert not p["feasible"] and "outside the base of support" in p["reason"]
    assert all(not p["feasible"] for p in front)


def test_grid_is_mirror_symmetric(small_grid):
    model = human_model("audu2014")
    by_index = {tuple(p["index"]): p for p in small_grid["points"]}
    n_ml = len(small_grid["grid"]["ml_offsets"])
    worst = 0.0
    for (i, j), p in by_index.items():
        m = by_index[(i, n_ml - 1 - j)]
        assert p["feasible"] == m["feasible"]
        if p["feasible"]:
            worst = max(worst, np.max(np.abs(model.mirror_z(np.array(m["z"]))[6:] - np.array(p["z"])[6:])))
    assert worst <= 1e-6


def test_resume_reuses_finished_points(tmp_path):
    spec_grid = GridSpec(0.0, 0.04, -0.02, 0.02, 0.02)     # 3 x 3
    first = run_grid(SPEC, tmp_path, spec_grid, FEW, workers=1)
    assert first["summary"]["points_solved_this_run"] == 9
    # simulate an interrupted run: final file never written, two point files lost
    (tmp_path / "postures.json").unlink()
    cache = next((tmp_path / ".cache").iterdir())
    for f in sorted(cache.glob("point_*.json"))[:2]:
        f.unlink()
    second = run_grid(SPEC, tmp_path, spec_grid, FEW, workers=1)
    assert second["summary"]["points_solved_this_run"] == 2
    for a, b in zip(first["points"], second["points"]):
        assert a["z"] == b["z"]
    # a complete file with the same inputs is reused whole
    third = run_grid(SPEC, tmp_path, spec_grid, FEW, workers=1)
    assert third["summary"]["points_solved_this_run"] == 2  # the stored summary of the run that completed it


def test_changed_inputs_do_not_reuse(tmp_path):
    g1 = run_grid(SPEC, tmp_path, GridSpec(0.0, 0.0, 0.0, 0.0, 0.02), GridSettings(n_starts=2, method="multistart"),
                  workers=1)
    g2 = run_grid(SPEC, tmp_path, GridSpec(0.0, 0.0, 0.0, 0.0, 0.02), FEW, workers=1)
    assert g1["key"] != g2["key"] and len(g2["points"][0]["starts"]) == 3


def test_incomplete_or_foreign_grid_file_is_refused(tmp_path, small_grid):
    from posturemap.infra.artifacts import write_verified_json
    bad = dict(small_grid, complete=False)
    write_verified_json(tmp_path / "g.json", bad)
    with pytest.raises(ValueError, match="incomplete"):
        load_grid(tmp_path / "g.json")
    write_verified_json(tmp_path / "g.json", {"schema": "other"})
    with pytest.raises(ValueError, match="schema"):
        load_grid(tmp_path / "g.json")
    (tmp_path / "g.json").write_text(json.dumps(dict(small_grid, complete=False)))      # no checksum
    with pytest.raises(ValueError, match="no checksum"):
        load_grid(tmp_path / "g.json")
    (tmp_path / "g.json").write_text('{"schema": ')
    with pytest.raises(ValueError, match="cannot read"):
        load_grid(tmp_path / "g.json")


def test_local_processes_give_the_same_grid(tmp_path, small_grid):
    par = run_grid(SPEC, tmp_path, SMALL, FEW, workers=2)
    for a, b in zip(small_grid["points"], par["points"]):
        assert a.get("z") == b.get("z") and a["feasible"] == b["feasible"]


def test_dask_cluster_by_address(tmp_path, small_grid):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, host="127.0.0.1", dashboard_address=None,
                                  processes=True) as cluster:
        grid = run_grid(SPEC, tmp_path, GridSpec(0.0, 0.08, 0.0, 0.08, 0.08), FEW, scheduler=cluster.scheduler_address)
    ref = {tuple(p["index"]): p for p in small_grid["points"]}
    assert grid["complete"] and len(grid["points"]) == 4
    # same point, same seeded starts -> same posture as the local run (ML +0.08 is column 2 of SMALL)
    p = next(p for p in grid["points"] if p["index"] == [1, 1])
    assert p["z"] == ref[(1, 2)]["z"]


def test_feasible_arrays(small_grid):
    x, y, q = feasible_arrays(small_grid)
    assert q.shape == (x.size, 14) and x.size == sum(p["feasible"] for p in small_grid["points"])


def test_bad_grid_settings():
    with pytest.raises(ValueError, match="step"):
        GridSpec(step=0)
    with pytest.raises(ValueError, match="n_starts"):
        GridSettings(n_starts=0)
    with pytest.raises(ValueError, match="min <= max"):
        GridSpec(ap_min=0.1, ap_max=0.0)
    with pytest.raises(ValueError, match="method"):
        GridSettings(method="random")
    with pytest.raises(ValueError, match="sweep_solver"):
        GridSettings(sweep_solver="slsqp")
    with pytest.raises(ValueError, match="check_every"):
        GridSettings(check_every=-1)


def test_multistart_key_ignores_the_continuation_settings():
    from posturemap.posture.grid import grid_key
    a, b = FEW, GridSettings(n_starts=3, method="multistart", check_every=7, sweep_solver="ipopt")
    assert grid_key(SPEC, SMALL, a, "h") == grid_key(SPEC, SMALL, b, "h")
    assert grid_key(SPEC, SMALL, a, "h") != grid_key(SPEC, SMALL, GridSettings(n_starts=3), "h")


def test_version_1_grid_file_still_loads(tmp_path, small_grid):
    old = json.loads(json.dumps(small_grid))
    old["schema_version"] = 1
    for p in old["points"]:
        for k in ("method", "checked", "check"):
            p.pop(k)
    old["summary"].pop("method")
    from posturemap.infra.artifacts import write_verified_json
    old.pop("checksum", None)
    write_verified_json(tmp_path / "v1.json", old)
    grid = load_grid(tmp_path / "v1.json")
    assert all(p["method"] == "multistart" and p["checked"] is False for p in grid["points"])
    assert grid["summary"]["method"] == "multistart"
    write_verified_json(tmp_path / "v9.json", dict(old, schema_version=9))
    with pytest.raises(ValueError, match="schema version"):
        load_grid(tmp_path / "v9.json")


def test_an_edited_point_file_is_recomputed_not_used(tmp_path, caplog):
    import json as _json
    from posturemap.posture.grid import GridSettings, GridSpec, ModelSpec, run_grid
    spec, grid = ModelSpec("human", "audu2014"), GridSpec(0.0, 0.04, 0.0, 0.04, 0.04)
    settings = GridSettings(n_starts=2, method="multistart")
    first = run_grid(spec, tmp_path, grid, settings, workers=1)
    points = sorted((tmp_path / ".cache").glob("*/point_*.json"))
    assert len(points) == 4
    d = _json.loads(points[0].read_text())
    d["feasible"] = not d["feasible"]                      # an edit the checksum does not match
    points[0].write_text(_json.dumps(d))
    (tmp_path / "postures.json").unlink()
    with caplog.at_level("WARNING", logger="posturemap"):
        again = run_grid(spec, tmp_path, grid, settings, workers=1)
    assert "damaged grid point" in caplog.text
    assert [p["feasible"] for p in again["points"]] == [p["feasible"] for p in first["points"]]
    assert [p["z"] for p in again["points"]] == [p["z"] for p in first["points"]]


@pytest.mark.parametrize("spec, ap, ml", [
    (GridSpec(ap_max=0.22, step=0.04), [0.0, 0.04, 0.08, 0.12, 0.16, 0.20], [-0.1, -0.06, -0.02, 0.02, 0.06, 0.1]),
    (GridSpec(ap_max=0.5, ml_min=0.0, ml_max=0.0, step=0.3), [0.0, 0.3], [0.0]),
    (GridSpec(ap_min=-0.05, ap_max=0.05, ml_min=-0.1, ml_max=0.1, step=0.03), [-0.05, -0.02, 0.01, 0.04],
     [-0.1, -0.07, -0.04, -0.01, 0.02, 0.05, 0.08]),
    (GridSpec(), [round(0.02 * k, 10) for k in range(12)], [round(-0.1 + 0.02 * k, 10) for k in range(11)]),
], ids=["step-0.04", "step-0.3", "step-0.03", "default"])
def test_grid_points_stay_within_the_requested_range(spec, ap, ml):
    """``--step 0.04`` solved AP offsets up to 0.24 m with ap_max 0.22; GridSpec(ap_max=0.5, step=0.3) gave 0.6."""
    a, m = spec.offsets()
    np.testing.assert_allclose(a, ap, atol=1e-12)
    np.testing.assert_allclose(m, ml, atol=1e-12)
    assert a.max() <= spec.ap_max and m.max() <= spec.ml_max and a.min() >= spec.ap_min and m.min() >= spec.ml_min


def test_the_outside_support_reason_is_never_zero_cm():
    """A row 0.064 mm past the toes read "outside the base of support by 0.0 cm"."""
    from posturemap.posture.grid_points import _distance
    assert _distance(0.064e-3) == "0.064 mm" and _distance(0.0123) == "1.2 cm" and _distance(0.001) == "0.1 cm"
    assert _distance(3e-7) == "0.0003 mm"
