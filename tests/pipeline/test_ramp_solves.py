"""pipeline.ramp_solves: a ramp's guesses tried in order, or all with the best kept; what the attempts cost."""
import pytest

from posturemap.pipeline import ramp_solves as rs
from posturemap.trajopt.physics import NodeFunctions


def test_a_ramp_tries_its_guesses_in_order_and_records_the_one_that_converged(tmp_path, monkeypatch):
    class Fake:
        def __init__(self, source):
            self.converged = source == "simulation"
            self.status, self.iterations, self.solve_time_s, self.build_time_s, self.problem = "s", 3, 0.5, 0.0, {}
            self.objective = 1.0

        def save(self, path):
            self.saved = path

    monkeypatch.setattr(rs.to, "solve_posture_shift", lambda problem, guess, ipopt_options=None: Fake(guess["source"]))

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

    monkeypatch.setattr(rs.to, "solve_posture_shift", lambda problem, guess, ipopt_options=None: Fake(guess["source"]))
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


def test_the_better_candidate_is_kept_with_what_both_cost(tmp_path, monkeypatch):
    saved = {}

    class Sol:
        def __init__(self, converged, objective, guess):
            self.converged, self.objective, self.problem = converged, objective, {"initial_guess": guess}

        def save(self, path):
            saved[path] = self

        def summary(self):
            return {"objective": self.objective, "converged": self.converged}

    sols = {"a.json": Sol(True, 2.25, "simulation"), "b.json": Sol(True, 0.029, "quasi-static holds"),
            "c.json": Sol(False, 0.001, "other")}
    monkeypatch.setattr(rs.to.PostureShiftSolution, "load", staticmethod(lambda f: sols[f]))
    rec = lambda f, c, r: {"target": "forward", "ramp": "up", "file": f, "log": [f"{f} solved"], "compute_s": c,
                           "wall_time_s": c, "reused": r}
    out = rs.pick_best([rec("a.json", 130.0, False), rec("b.json", 7.0, True), rec("c.json", 1.0, False)],
                       tmp_path / "forward_up.json")
    kept = saved[tmp_path / "forward_up.json"]
    assert kept is sols["b.json"] and kept.problem["guess_solves_s"] == 138.0     # unconverged never kept
    assert out["compute_s"] == 138.0 and not out["reused"] and out["file"] == str(tmp_path / "forward_up.json")
    assert "kept the solution from the quasi-static holds guess" in out["log"][-1] and len(out["log"]) == 4


def test_a_candidate_solves_from_its_one_guess_within_its_budget(tmp_path, monkeypatch):
    seen = []

    class Fake:
        converged, status, iterations, solve_time_s, build_time_s, objective = False, "Maximum_Iterations_Exceeded", 3, 1.0, 0.0, 5.0

        def __init__(self):
            self.problem = {}

        def save(self, path):
            pass

    def solve(problem, guess, ipopt_options=None):
        seen.append((guess["source"], ipopt_options))
        return Fake()

    monkeypatch.setattr(rs.to, "solve_posture_shift", solve)
    log = []
    sol = rs._solve_cached(None, tmp_path / "c.json", [("quasi-static", lambda: {"source": "quasi-static"})], log,
                           fallback=False, ipopt_options={"max_iter": 3})
    assert seen == [("quasi-static", {"max_iter": 3})] and not sol.converged      # no fallback attempt
    assert sol.problem["initial_guess"] == "quasi-static" and len(log) == 1
    with pytest.raises(rs.to.TrajOptError, match="no initial guess"):
        rs._solve_cached(None, tmp_path / "d.json", [], [], fallback=False)


def test_a_stored_ramp_solved_with_other_ipopt_options_is_solved_again(tmp_path, monkeypatch):
    """Another pivot order or tolerance takes another iterate path (measured: other local optima), so the stored
    solution is reused only for the same problem AND the same solver options."""
    problem_dict = {"label": "x up", "n_intervals": 4}

    class Problem:
        def to_dict(self):
            return dict(problem_dict)

    class Stored:
        status, converged = "Solve_Succeeded", True

        def __init__(self, options):
            self.problem = {**problem_dict, "initial_guess": "simulation", "guess_solves_s": 1.0,
                            "solver_options": options}

    solved = []

    class Fresh:
        converged, status, iterations, solve_time_s, build_time_s, objective = True, "s", 2, 0.25, 0.0, 1.0

        def __init__(self):
            self.problem = dict(problem_dict)

        def save(self, path):
            pass

    monkeypatch.setattr(rs.to.PostureShiftSolution, "load", staticmethod(lambda path: stored))
    monkeypatch.setattr(rs.to, "solve_posture_shift",
                        lambda problem, guess, ipopt_options=None: solved.append(ipopt_options) or Fresh())
    path = tmp_path / "r.json"
    path.write_text("{}")
    stored = Stored(rs.solver_options())
    log = []
    assert rs._solve_cached(Problem(), path, [("simulation", lambda: {"source": "simulation"})], log) is stored
    assert "reused" in log[0] and not solved
    stored = Stored({**rs.solver_options(), "mumps_pivot_order": 7})
    sol = rs._solve_cached(Problem(), path, [("simulation", lambda: {"source": "simulation"})], log)
    assert solved == [None] and sol.problem["solver_options"] == rs.solver_options()
    assert rs.solver_options({"max_iter": 300})["max_iter"] == 300 != rs.solver_options()["max_iter"]


def test_the_stage_records_how_the_derivatives_were_evaluated(monkeypatch):
    """Each solved ramp says whether its per-node derivatives were the compiled libraries; the stage counts them."""
    class Fn:
        def __init__(self, kind):
            self.kind = kind

        def is_a(self, name):
            return name == "External" and self.kind == "C"

    class Physics:
        def __init__(self, kind):
            self.kind = kind

        def compiled(self, weights):
            return NodeFunctions(Fn(self.kind), Fn(self.kind), Fn(self.kind))

    class Problem:
        weights = None

    monkeypatch.setattr(rs.to, "node_physics", lambda problem: Physics("C"))
    assert rs.derivatives_used(Problem()) == "compiled"
    monkeypatch.setattr(rs.to, "node_physics", lambda problem: Physics("VM"))
    assert rs.derivatives_used(Problem()) == "interpreted"
    first = {("f", "up"): {"compute_s": 2.0, "reused": False, "derivatives": "compiled"},
             ("f", "back"): {"compute_s": 1.0, "reused": True, "derivatives": "reused"},
             ("r", "up"): {"compute_s": 0.0, "reused": False, "mirror_of": "f", "derivatives": "compiled"}}
    mesh = {("f", "up"): {"compute_s": 3.0, "reused": False, "derivatives": "interpreted"}}
    costs = rs.ramp_costs(first, mesh, 2)
    assert costs["derivatives"] == {"compiled": 1, "interpreted": 1} and costs["solved_now_s"] == 5.0


def test_a_running_compiler_takes_a_local_worker_slot():
    class Job:
        def __init__(self, n):
            self.n = n

        def running(self):
            return self.n

    assert rs.solve_slots(None, 2, cores=2) == 2 and rs.solve_slots(Job(0), 2, cores=2) == 2
    assert rs.solve_slots(Job(1), 2, cores=2) == 1 and rs.solve_slots(Job(3), 2, cores=2) == 0
    assert rs.solve_slots(Job(3), 8, cores=8) == 5 and rs.solve_slots(Job(3), 1, cores=8) == 1
    assert rs.solve_slots(Job(0), 0, cores=2) == 1                # never none once no compiler runs
    assert rs.solve_slots(Job(3), None) > 100                     # a cluster's workers are not this machine's


def test_the_task_queue_keeps_to_its_slots_and_takes_tasks_added_meanwhile():
    import concurrent.futures
    import threading
    import time

    lock, state = threading.Lock(), {"now": 0, "most": 0, "order": []}
    slots = {"n": 0}

    def task(name):
        with lock:
            state["now"] += 1
            state["most"] = max(state["most"], state["now"])
            state["order"].append(name)
        time.sleep(0.05)
        with lock:
            state["now"] -= 1
        return name.upper()

    with concurrent.futures.ThreadPoolExecutor(4) as ex:
        q = rs.TaskQueue(ex, lambda: slots["n"])
        for name in ("a", "b", "c"):
            q.add(name, task, name)
        threading.Timer(0.3, lambda: slots.update(n=2)).start()   # no slot until a "compiler" ends
        t0, seen = time.perf_counter(), []
        for tag, result in q.results():
            seen.append((tag, result))
            if tag == "a":
                q.add("d", task, "d")
    assert time.perf_counter() - t0 >= 0.3 and state["most"] == 2
    assert state["order"][:2] == ["a", "b"] and sorted(seen) == [("a", "A"), ("b", "B"), ("c", "C"), ("d", "D")]


def test_the_task_queue_hands_out_the_lowest_priority_first():
    order = []

    class Now:                                                  # an executor that runs each task at once
        def submit(self, fn, *args):
            import concurrent.futures
            f = concurrent.futures.Future()
            f.set_result(fn(*args))
            return f

    q = rs.TaskQueue(Now(), lambda: 1)
    q.add("mesh", order.append, "mesh", priority=1)
    q.add("up", order.append, "up")
    q.add("back", order.append, "back")
    assert [tag for tag, _ in q.results()] == ["up", "back", "mesh"] and order == ["up", "back", "mesh"]
