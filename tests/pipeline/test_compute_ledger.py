"""pipeline.compute_ledger: a cached stage keeps the compute time of the run that produced its artifact."""
from posturemap.infra.artifacts import read_json
from posturemap.pipeline.compute_ledger import LEDGER, update_ledger


def test_reused_artifacts_keep_their_compute_time(tmp_path):
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "postures.json").write_text('{"a": 1}')
    first = update_ledger(tmp_path, {"sub/grid": 40.0, "studies": 3.0, "total": 50.0}, "sub", "s0")
    assert first == {"sub/grid": 40.0, "studies": 3.0}
    again = update_ledger(tmp_path, {"sub/grid": 0.1, "studies": 2.5, "total": 3.0}, "sub", "s0")
    assert again == {"sub/grid": 40.0, "studies": 2.5}            # grid reused: its cost stands
    (tmp_path / "sub" / "postures.json").write_text('{"a": 2}')    # recomputed: a different artifact
    third = update_ledger(tmp_path, {"sub/grid": 35.0, "total": 36.0}, "sub", "s0")
    assert third == {"sub/grid": 35.0}
    assert read_json(tmp_path / LEDGER)["sub/grid"]["compute_s"] == 35.0


def test_a_stage_that_reused_cached_sub_results_counts_their_cost(tmp_path):
    (tmp_path / "sub").mkdir()
    art = tmp_path / "sub" / "lower_bound.json"
    art.write_text('{"reused_compute_wall_s": 600.0}')              # the ramp solves it reused cost 600 s
    out = update_ledger(tmp_path, {"trajopt_lower_bound": 11.0}, "sub", "s0")
    assert out == {"trajopt_lower_bound": 611.0}
    entry = read_json(tmp_path / LEDGER)["trajopt_lower_bound"]
    assert entry["run_s"] == 11.0 and entry["reused_inside_s"] == 600.0
    art.write_text('{"reused_compute_wall_s": 0}')                  # everything solved in this run
    assert update_ledger(tmp_path, {"trajopt_lower_bound": 700.0}, "sub", "s0") == {"trajopt_lower_bound": 700.0}


def test_an_artifact_recomputed_in_this_run_to_the_same_bits_takes_this_runs_time(tmp_path):
    """Faster code recomputing a stage to an identical artifact: the ledger must say what it costs now, which it
    knows from the artifact being written after the run started."""
    import os
    import time
    (tmp_path / "sub").mkdir()
    art = tmp_path / "sub" / "postures.json"
    art.write_text('{"a": 1}')
    os.utime(art, (time.time() - 100, time.time() - 100))
    assert update_ledger(tmp_path, {"sub/grid": 40.0}, "sub", "s0") == {"sub/grid": 40.0}
    started = time.time() - 10
    # reused (written before the run started): the old cost stands
    assert update_ledger(tmp_path, {"sub/grid": 0.1}, "sub", "s0", started) == {"sub/grid": 40.0}
    art.write_text('{"a": 1}')                                       # the same bits, written in this run
    assert update_ledger(tmp_path, {"sub/grid": 25.0}, "sub", "s0", started) == {"sub/grid": 25.0}
