"""The posture grid by continuation: sweep order, same optima as the multistart grid, global check, retries, resume."""

import dataclasses
import json

import numpy as np
import pytest

from posturemap.model.standing import human_model
from posturemap.posture import continuation
from posturemap.posture.continuation import check_indices, sweep_order
from posturemap.posture.grid import GridSettings, GridSpec, ModelSpec, run_grid

SPEC = ModelSpec("human", "audu2014")
QUICK = GridSpec(0.0, 0.16, -0.08, 0.08, 0.04)        # the --quick grid: 5 AP x 5 ML
TINY = GridSpec(0.0, 0.08, -0.04, 0.04, 0.04)          # 3 x 3
TINY_SETTINGS = GridSettings(n_starts=3, check_every=2)   # sweep positions 0, 2, 4, 6, 8 checked


def by_index(grid):
    return {tuple(p["index"]): p for p in grid["points"]}


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    cont = run_grid(SPEC, tmp_path_factory.mktemp("cont"), QUICK, GridSettings(check_every=5), workers=2)
    multi = run_grid(SPEC, tmp_path_factory.mktemp("multi"), QUICK, GridSettings(method="multistart"), workers=2)
    return cont, multi


def test_sweep_order_starts_each_point_from_a_neighbour_nearer_neutral():
    ap, ml = GridSpec().offsets()
    order = sweep_order(ap, ml)
    points = [p for p, _ in order]
    assert len(points) == len(set(points)) == ap.size * ml.size
    assert order[0] == ((0, 5), None)                    # nearest the neutral CoM, started from neutral
    seen, depth = {(0, 5)}, {(0, 5): 0}
    for p, parent in order[1:]:
        assert parent in seen and abs(p[0] - parent[0]) + abs(p[1] - parent[1]) == 1
        assert abs(p[1] - 5) + p[0] == abs(parent[1] - 5) + parent[0] + 1     # one step further from neutral
        depth[p] = depth[parent] + 1
        seen.add(p)
    assert max(depth.values()) == 11 + 5                 # chains as short as the grid allows
    parents = dict(order)
    for (i, j), parent in order[1:]:                     # mirror points have mirror chains
        mi, mj = parents[(i, 10 - j)]
        assert (mi, 10 - mj) == parent
    assert check_indices(order, set(points), 25) == [points[k] for k in (6, 31, 56, 81, 106, 131)]
    assert check_indices(order, set(points), 0) == []


def test_continuation_gives_the_multistart_optima(quick):
    cont, multi = quick
    a, b = by_index(cont), by_index(multi)
    assert a.keys() == b.keys()
    assert {k for k in a if a[k]["feasible"]} == {k for k in b if b[k]["feasible"]}
    feasible = [k for k in a if a[k]["feasible"]]
    assert len(feasible) == 25
    for k in feasible:
        assert np.max(np.abs(np.subtract(a[k]["z"], b[k]["z"]))) <= 1e-6
        assert a[k]["objective_best"] == pytest.approx(b[k]["objective_best"], abs=1e-9)
        assert a[k]["residuals"]["max_violation"] <= 1e-8
        assert a[k]["com"][2] >= cont["com_height_threshold"]


def test_continuation_records_method_and_check(quick):
    cont, multi = quick
    s, b = cont["summary"], by_index(multi)
    assert s["method"] == "continuation" and s["sweep_solver"] == "sqp"
    assert s["n_checked"] == 5 and s["n_beaten"] == 0 and s["beaten"] == [] and s["n_retried"] == 0
    assert s["max_check_z_difference"] <= 1e-6
    for p in cont["points"]:
        assert p["method"] == "continuation" and p["retry_reason"] is None
        assert p["warm_start"]["accepted"] and len(p["starts"]) == 1 and p["starts"][0]["status"] == "Solve_Succeeded"
        assert p["checked"] == (p["index"] in s["checked"])
        assert not any(k.startswith("_") for k in p)
        if p["checked"]:
            c, ref = p["check"], b[tuple(p["index"])]
            assert not c["beaten"] and abs(c["improvement"]) <= 1e-9 and c["n_starts"] == 40
            # the check is the multistart grid's computation at that point
            assert c["objective_best"] == pytest.approx(ref["objective_best"], abs=1e-12)
            assert sum(c["statuses"].values()) == 40
        else:
            assert p["check"] is None
    root = next(p for p in cont["points"] if p["sweep_position"] == 0)
    assert root["warm_start"]["from"] == "neutral" and root["index"] == [0, 2]


def test_continuation_grid_is_mirror_symmetric(quick):
    model = human_model("audu2014")
    pts = by_index(quick[0])
    worst = max(np.max(np.abs(model.mirror_z(np.array(pts[(i, 4 - j)]["z"]))[6:] - np.array(p["z"])[6:]))
                for (i, j), p in pts.items())
    assert worst <= 1e-6


def test_ipopt_sweep_gives_the_same_optima(tmp_path, quick):
    grid = run_grid(SPEC, tmp_path, QUICK, GridSettings(sweep_solver="ipopt", check_every=0), workers=1)
    a, b = by_index(grid), by_index(quick[0])
    assert grid["summary"]["n_checked"] == 0 and grid["summary"]["sweep_solver"] == "ipopt"
    assert max(np.max(np.abs(np.subtract(a[k]["z"], b[k]["z"]))) for k in a) <= 1e-6


def _log_lines(out):
    log = next((out / ".cache").iterdir()) / "sweep.jsonl"
    return log, log.read_text().splitlines(keepends=True)


def test_killed_sweep_resumes_after_the_last_finished_point(tmp_path):
    settings = dataclasses.replace(TINY_SETTINGS, check_every=0)
    first = run_grid(SPEC, tmp_path, TINY, settings, workers=1)
    assert first["summary"]["points_swept_this_run"] == 9
    (tmp_path / "postures.json").unlink()
    log, lines = _log_lines(tmp_path)
    log.write_text("".join(lines[:4]) + lines[4][: len(lines[4]) // 2])     # killed while writing point 5
    second = run_grid(SPEC, tmp_path, TINY, settings, workers=1)
    assert second["summary"]["points_swept_this_run"] == 5
    assert len(log.read_text().splitlines()) == 9
    for a, b in zip(first["points"], second["points"]):
        assert a["z"] == b["z"]


def test_beaten_point_takes_the_restart_optimum_and_is_reported(tmp_path):
    first = run_grid(SPEC, tmp_path, TINY, TINY_SETTINGS, workers=1)
    assert first["summary"]["checked"] == [[0, 1], [0, 2], [1, 0], [2, 1], [2, 2]]
    # make the sweep's optimum at the checked point (2, 1), and downstream of it at (2, 0), look worse
    (tmp_path / "postures.json").unlink()
    log, lines = _log_lines(tmp_path)
    recs = [{k: v for k, v in json.loads(line).items() if k != "checksum"} for line in lines]
    for r in recs:
        if tuple(r["index"]) in ((2, 1), (2, 0)):
            r["objective_best"] += 1e-3
    log.write_text("".join(continuation._log_line(r) for r in recs))       # re-checksummed: taken as solved
    grid = run_grid(SPEC, tmp_path, TINY, TINY_SETTINGS, workers=1)
    s, pts, ref = grid["summary"], by_index(grid), by_index(first)
    assert s["n_beaten"] == 1 and s["beaten"] == [[2, 1]]
    assert s["improved_downstream_of_beaten"] == [[2, 0]] and s["points_swept_this_run"] == 0
    p = pts[(2, 1)]
    assert p["method"] == "multistart" and p["retry_reason"] == "beaten in the global check"
    assert p["check"]["beaten"] and p["check"]["improvement"] == pytest.approx(1e-3, rel=1e-6)
    assert len(p["starts"]) == 3 and p["objective_best"] == pytest.approx(ref[(2, 1)]["objective_best"], abs=1e-12)
    q = pts[(2, 0)]
    assert q["resweep_after_beaten"] and q["objective_before_resweep"] == pytest.approx(
        ref[(2, 0)]["objective_best"] + 1e-3)
    assert q["objective_best"] == pytest.approx(ref[(2, 0)]["objective_best"], abs=1e-10)
    assert not pts[(2, 2)].get("resweep_after_beaten")      # downstream too, but not worse than the re-sweep


def test_failed_warm_start_is_retried_from_random_starts(tmp_path, monkeypatch):
    real = continuation.sweep_solver
    target_offset = np.array([0.04, 0.04])

    class Failing:
        def __init__(self, inner):
            self.inner = inner

        def solve(self, target, z0, lam_x0=None, lam_g0=None):
            sol = self.inner.solve(target, z0, lam_x0, lam_g0)
            neutral = continuation.context(SPEC, TINY_SETTINGS)[2]
            if np.allclose(np.asarray(target) - neutral.com[:2], target_offset):
                return dataclasses.replace(sol, success=False, status="Forced_Failure")
            return sol

    monkeypatch.setattr(continuation, "sweep_solver", lambda spec, settings: Failing(real(spec, settings)))
    settings = dataclasses.replace(TINY_SETTINGS, check_every=0)
    grid = run_grid(SPEC, tmp_path, TINY, settings, workers=1)
    s, p = grid["summary"], by_index(grid)[(1, 2)]
    assert s["n_retried"] == 1 and s["retried"] == [[1, 2]]
    assert p["method"] == "multistart" and "not accepted (Forced_Failure" in p["retry_reason"]
    assert p["warm_start"]["accepted"] is False and p["warm_start"]["from"] == [1, 1]
    assert p["feasible"] and len(p["starts"]) == 3 and p["n_accepted"] == 3


def test_an_edited_sweep_line_is_solved_again_not_used(tmp_path, caplog):
    """An edited sweep.jsonl line (a joint +0.3 rad) landed in postures.json silently: each line carries its
    checksum; the log is cut at the first line that does not match, and the rest is solved again."""
    settings = dataclasses.replace(TINY_SETTINGS, check_every=0)
    first = run_grid(SPEC, tmp_path, TINY, settings, workers=1)
    (tmp_path / "postures.json").unlink()
    log, lines = _log_lines(tmp_path)
    rec = json.loads(lines[2])
    rec["z"][7] += 0.3
    log.write_text("".join(lines[:2]) + json.dumps(rec) + "\n" + "".join(lines[3:]))
    with caplog.at_level("WARNING", logger="posturemap"):
        second = run_grid(SPEC, tmp_path, TINY, settings, workers=1)
    assert f"{log}:3" in caplog.text and "checksum mismatch" in caplog.text
    assert second["summary"]["points_swept_this_run"] == 7
    for a, b in zip(first["points"], second["points"]):
        assert np.max(np.abs(np.subtract(a["z"], b["z"]))) <= 1e-9


def test_a_truncated_check_point_file_is_solved_again(tmp_path, caplog):
    """A truncated check point_*.json gave exit 2 on every rerun."""
    first = run_grid(SPEC, tmp_path, TINY, TINY_SETTINGS, workers=1)
    (tmp_path / "postures.json").unlink()
    point = sorted((tmp_path / ".cache").glob("*/point_*.json"))[0]
    point.write_text(point.read_text()[:100])
    with caplog.at_level("WARNING", logger="posturemap"):
        second = run_grid(SPEC, tmp_path, TINY, TINY_SETTINGS, workers=1)
    assert str(point) in caplog.text
    assert second["summary"]["points_checked_this_run"] == 1 and second["summary"]["points_swept_this_run"] == 0
    assert [p["z"] for p in second["points"]] == [p["z"] for p in first["points"]]


@pytest.mark.parametrize("damage", ["edited", "truncated", "empty", "no-checksum"])
def test_a_damaged_postures_json_is_recomputed_and_refused_by_load_grid(tmp_path, caplog, damage):
    """postures.json was trusted unchecked: an edit (a joint +0.3 rad) was used silently, a truncated or empty
    file stopped every later run until deleted."""
    from posturemap.infra.artifacts import ArtifactError
    from posturemap.posture.grid import load_grid
    settings = dataclasses.replace(TINY_SETTINGS, check_every=0)
    first = run_grid(SPEC, tmp_path, TINY, settings, workers=1)
    final = tmp_path / "postures.json"
    data = json.loads(final.read_text())
    if damage == "edited":
        data["points"][4]["z"][7] += 0.3
        final.write_text(json.dumps(data))
    elif damage == "truncated":
        final.write_text(final.read_text()[:5000])
    elif damage == "empty":
        final.write_text("")
    else:
        data.pop("checksum")
        final.write_text(json.dumps(data))
    with pytest.raises(ArtifactError, match="postures.json"):
        load_grid(final)
    with caplog.at_level("WARNING", logger="posturemap"):
        again = run_grid(SPEC, tmp_path, TINY, settings, workers=1)
    assert "recomputing the posture grid" in caplog.text and again["summary"]["points_swept_this_run"] == 0
    assert [p["z"] for p in again["points"]] == [p["z"] for p in first["points"]]
    assert load_grid(final)["points"][4]["z"] == first["points"][4]["z"]
