"""pipeline.ramp_solves: a ramp's guesses tried in order, or all with the best kept; what the attempts cost."""
import pytest

from posturemap.pipeline import ramp_solves as rs


def test_a_ramp_tries_its_guesses_in_order_and_records_the_one_that_converged(tmp_path, monkeypatch):
    class Fake:
        def __init__(self, source):
            self.converged = source == "simulation"
            self.status, self.iterations, self.solve_time_s, self.build_time_s, self.problem = "s", 3, 0.5, 0.0, {}
            self.objective = 1.0

        def save(self, path):
            self.saved = path

    monkeypatch.setattr(rs.to, "solve_posture_shift", lambda problem, guess: Fake(guess["source"]))

    def no_way_out():
        raise rs.to.TrajOptError("the way out did not converge")

    log = []
    sol = rs._solve_cached(None, tmp_path / "r.json", [("reversed up-ramp", no_way_out),
                                                        ("first", lambda: {"source": "reversed opposite ramp"}),
                                                        ("simulation", lambda: {"source": "simulation"})], log)
    assert sol.converged and sol.problem["initial_guess"] == "simulation"
    assert sol.problem["guess_solves_s"] == 1.0                   # two attempts of 0.5 s
    assert "no reversed up-ramp guess (the way out did not converge)" in log[0]
    assert "reversed opposite ramp" in log[1] and "simulation" in log[2] and len(log) == 3


def test_the_best_of_several_guesses_is_kept(tmp_path, monkeypatch):
    objective = {"simulation": 2.4, "quasi-static holds": 0.03, "other": 0.01}

    class Fake:
        def __init__(self, source):
            self.converged, self.objective = source != "other", objective[source]
            self.status, self.iterations, self.solve_time_s, self.build_time_s, self.problem = "s", 3, 1.0, 0.0, {}

        def save(self, path):
            pass

    monkeypatch.setattr(rs.to, "solve_posture_shift", lambda problem, guess: Fake(guess["source"]))
    monkeypatch.setattr(rs.to, "quasi_static_guess", lambda problem: {"source": "quasi-static holds"})
    log = []
    sol = rs._solve_cached(None, tmp_path / "r.json", [("other", lambda: {"source": "other"}),
                                                        ("simulation", lambda: {"source": "simulation"})], log,
                           keep="best")
    # the unconverged attempt is never kept, however low its objective; the least converged one is
    assert sol.objective == 0.03 and sol.problem["initial_guess"] == "quasi-static holds"
    assert sol.problem["guess_solves_s"] == 3.0 and "kept the solution from the quasi-static holds guess" in log[-1]
    with pytest.raises(ValueError, match="keep"):
        rs._solve_cached(None, tmp_path / "r.json", [], [], keep="any")
