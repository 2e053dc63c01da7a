import dataclasses

import numpy as np
import pytest

from posturemap.muscles.activation_map import seed002_muscles
from posturemap.simulation.gain_search import (MIRROR_TOLERANCE, BoundSide, GainSearchSettings, Objective,
                                               SearchStatus, mirror_check, mirror_weights, overall_status,
                                               final_poll, pattern_search, run_gain_search,
                                               weight_at_nominal_standing)
from posturemap.simulation.protocol import TARGETS
from posturemap.infra.executors import make_executor
from posturemap.simulation.upper_limb import UpperLimbGains

from tests.simulation.test_protocol import spec  # noqa: F401, E402  (module fixture: small maps, 3.5-s protocol)


def quadratic(points):
    c = np.array([0.3, -0.7, 0.1])
    return [float(np.sum((np.asarray(p) - c) ** 2 * [1, 4, 9])) for p in points]


def test_pattern_search_finds_the_minimum_of_a_quadratic():
    res = pattern_search(quadratic, np.zeros(3), step=0.5, min_step=1e-4, max_evaluations=2000)
    assert res.converged
    np.testing.assert_allclose(res.x, [0.3, -0.7, 0.1], atol=2e-4)
    assert res.history[0][2] > res.f
    # opportunistic polling gets there too, and evaluations are counted
    calls = []

    def counted(points):
        calls.append(len(points))
        return quadratic(points)
    res2 = pattern_search(counted, np.zeros(3), step=0.5, min_step=1e-4, max_evaluations=2000, batch=1)
    np.testing.assert_allclose(res2.x, [0.3, -0.7, 0.1], atol=2e-4)
    assert sum(calls) == res2.n_evaluations and max(calls) == 1


def test_pattern_search_respects_bounds_and_budget():
    res = pattern_search(quadratic, np.zeros(3), step=0.5, lower=[-1, -0.2, -1], upper=[1, 1, 1],
                         max_evaluations=500)
    assert res.x[1] == pytest.approx(-0.2)
    res = pattern_search(quadratic, np.zeros(3), step=0.5, max_evaluations=5)
    assert res.n_evaluations <= 5 and not res.converged
    with pytest.raises(ValueError, match="lower"):
        pattern_search(quadratic, np.zeros(3), lower=[1, 1, 1])
    with pytest.raises(ValueError, match="max_evaluations"):
        pattern_search(quadratic, np.zeros(3), max_evaluations=0)


def test_an_optimum_beyond_a_bound_is_at_bound_and_never_converged():
    """The quadratic's optimum (0.3, -0.7, 0.1) lies beyond the upper bound 0.1 of the first coordinate and the
    lower bound -0.2 of the second: the search ends there, reports both gains at their bounds and is not
    converged; with bounds that hold the optimum the same search converges, no coordinate at a bound."""
    names = ["K_P x", "K_P y", "K_P z"]
    out = pattern_search(quadratic, np.zeros(3), step=0.5, min_step=1e-4, lower=[-1, -0.2, -1], upper=[0.1, 1, 1],
                         max_evaluations=2000, names=names)
    assert out.status is SearchStatus.AT_BOUND and not out.converged
    assert [(b.name, b.at_bound) for b in out.at_bound] == [("K_P x", BoundSide.UPPER), ("K_P y", BoundSide.LOWER)]
    assert out.bounds[2].at_bound is BoundSide.NONE
    d = out.to_dict()
    assert d["status"] == "at_bound" and d["converged"] is False and d["at_bound"] == ["K_P x", "K_P y"]
    inside = pattern_search(quadratic, np.zeros(3), step=0.5, min_step=1e-4, lower=[-1, -1, -1], upper=[1, 1, 1],
                            max_evaluations=2000, names=names)
    assert inside.status is SearchStatus.CONVERGED and inside.converged and not inside.at_bound
    np.testing.assert_allclose(inside.x, [0.3, -0.7, 0.1], atol=2e-4)
    assert inside.to_dict()["at_bound"] == []


def test_near_a_bound_counts_as_at_it_within_the_tolerance():
    """An optimum 0.5 % inside a bound of a log-gain is at it (default tolerance 1 % of the gain); 5 % inside is
    not."""
    def f(points, c):
        return [float(np.sum((np.asarray(p) - c) ** 2)) for p in points]
    for inside, expect in ((np.log(1.005), SearchStatus.AT_BOUND), (np.log(1.05), SearchStatus.CONVERGED)):
        c = np.array([1.0 - inside])
        res = pattern_search(lambda pts: f(pts, c), np.zeros(1), step=0.25, min_step=1e-5, lower=[-1.0],
                             upper=[1.0], max_evaluations=2000)
        assert res.status is expect, (inside, res.x)


def test_one_status_for_several_searches():
    C, B, S = SearchStatus.CONVERGED, SearchStatus.AT_BOUND, SearchStatus.BUDGET_SPENT
    assert overall_status([C, C]) is C
    assert overall_status([C, B, S]) is B
    assert overall_status(["converged", "budget_spent"]) is S
    with pytest.raises(ValueError):
        overall_status([])


def test_a_search_started_below_its_convergence_step_is_not_converged():
    res = pattern_search(quadratic, np.zeros(3), step=0.1, min_step=0.2, max_evaluations=100)
    assert res.n_iterations == 0 and not res.converged          # no poll was made: nothing is known
    res = pattern_search(quadratic, np.array([0.3, -0.7, 0.1]), step=0.25, min_step=0.2, max_evaluations=100)
    assert res.converged and res.n_evaluations == 7              # one full poll without decrease, then stop


def test_objective_maps_log_gains_symmetrically(spec):  # noqa: F811
    obj = Objective(spec, 1e-5, ("baseline",), ("forward",))
    assert obj.n == 6
    g = obj.gains(np.r_[np.log(2.0), 0, 0, 0, 0, np.log(0.5)])
    paper = UpperLimbGains.paper()
    np.testing.assert_allclose(g.KP[:, 0], 2 * paper.KP[:, 0])
    np.testing.assert_allclose(g.KD[:, 2], 0.5 * paper.KD[:, 2])
    np.testing.assert_allclose(obj.x_of(g), [np.log(2.0), 0, 0, 0, 0, np.log(0.5)], atol=1e-12)
    full = Objective(spec, 1e-5, symmetric=False)
    assert full.n == 12
    np.testing.assert_allclose(full.gains(np.zeros(12)).as_vector(), paper.as_vector())
    with pytest.raises(ValueError, match="W"):
        Objective(spec, 0.0)
    with pytest.raises(ValueError, match="unknown conditions"):
        Objective(spec, 1.0, ("joystick",))


def test_tiny_gain_search_runs_the_seeds_procedure(spec):  # noqa: F811
    w = weight_at_nominal_standing(spec)
    assert w["W"] > 0 and w["tracking_term_m2s"] == pytest.approx(w["W"] * w["effort_term_N2s"])
    settings = GainSearchSettings(max_evaluations_per_condition=2, max_evaluations_joint=2)
    with make_executor(None, 1) as ex:
        out = run_gain_search(spec, settings, ex, targets=("forward",))
    for c in ("ul_alone", "baseline", "posture_follower"):
        pc = out["per_condition"][c]
        assert pc["n_evaluations"] <= 2 and pc["objective"] <= pc["objective_at_paper_gains"]
    assert out["joint"]["objective"] <= out["joint"]["objective_at_mean"]
    assert out["joint"]["n_evaluations"] == 2                    # the joint search polls (at least min_step)
    g = UpperLimbGains.from_dict(out["final_gains"])
    assert np.all(g.KP > 0)
    # every searched gain is reported against its bounds; converged only when every search converged
    for rec in [*out["per_condition"].values(), out["joint"]]:
        assert [b["name"] for b in rec["gain_bounds"]] == [f"K_{t} {a}" for t in "PD" for a in
                                                           ("x anterior", "y left", "z up")]
        assert all(b["lower"] < b["upper"] for b in rec["gain_bounds"])
        assert rec["converged"] == (rec["status"] == "converged")
        assert [r["name"] for r in rec["final_poll"]] == [b["name"] for b in rec["gain_bounds"]]
    assert out["converged"] == all(r["converged"] for r in [*out["per_condition"].values(), out["joint"]])
    # symmetric search: both shoulders share their gains
    np.testing.assert_allclose(g.KP[0], g.KP[1])


def test_the_per_condition_searches_run_concurrently_on_a_pool_with_the_inline_result(spec):  # noqa: F811
    """On a process pool the three per-condition searches are driven from threads; each search's path is its
    own, so the result equals the inline (sequential) one exactly."""
    settings = GainSearchSettings(max_evaluations_per_condition=2, max_evaluations_joint=2)
    with make_executor(None, 1) as ex:
        inline = run_gain_search(spec, settings, ex, targets=("forward",))
    with make_executor(None, 2) as ex:
        pooled = run_gain_search(spec, settings, ex, targets=("forward",))
    for c in ("ul_alone", "baseline", "posture_follower"):
        assert pooled["per_condition"][c]["history"] == inline["per_condition"][c]["history"]
    assert pooled["final_gains"] == inline["final_gains"]


def test_mirror_weights_count_each_right_side_shift_on_its_left_side_image():
    assert mirror_weights(TARGETS) == {"forward": 1, "left": 2, "left_diagonal": 2}
    assert mirror_weights(("left", "right")) == {"left": 2}
    assert mirror_weights(("right", "forward")) == {"right": 1, "forward": 1}     # no image in the set: run it
    with pytest.raises(ValueError, match="symmetric"):
        GainSearchSettings(symmetric=False)                                    # mirror is on by default
    assert GainSearchSettings(symmetric=False, mirror=False).mirror is False


def test_the_mirrored_objective_equals_the_two_sided_one_on_a_symmetric_body(spec):  # noqa: F811
    with pytest.raises(ValueError, match="symmetric"):
        Objective(spec, 1e-5, ("baseline",), ("left", "right"), symmetric=False, mirror=True)
    w = weight_at_nominal_standing(spec)["W"]
    x = [np.r_[np.log(1.5), 0, 0, 0, np.log(0.8), 0]]
    both = Objective(spec, w, ("ul_alone", "baseline"), ("left", "right"))(x)[0]
    mirrored = Objective(spec, w, ("ul_alone", "baseline"), ("left", "right"), mirror=True)
    assert mirrored.runs == {"left": 2}
    assert mirrored(x)[0] == pytest.approx(both, rel=1e-9)
    check = mirror_check(spec, mirrored.gains(x[0]), w, targets=("left", "right"), conditions=("baseline",))
    assert check["passed"] and check["max_relative_difference"] < 1e-9, check
    assert [r["pair"] for r in check["pairs"]] == [["left", "right"]]


def test_an_asymmetric_body_fails_the_mirror_check_and_the_search_runs_both_sides(spec, human):  # noqa: F811
    acts = np.array(spec.baseline_activations)
    right = [i for i, n in enumerate(seed002_muscles(human).names) if n.endswith("_r")]
    assert len(acts) == len(seed002_muscles(human).names) and right
    acts[right] = np.clip(acts[right] + 0.3, 0, 1)             # stimulate the right leg harder than the left
    lopsided = dataclasses.replace(spec, baseline_activations=tuple(acts))
    settings = GainSearchSettings(max_evaluations_per_condition=1, max_evaluations_joint=1)
    with make_executor(None, 1) as ex:
        out = run_gain_search(lopsided, settings, ex, targets=("left", "right"))
    assert out["mirror"]["used"] is False and not out["mirror"]["check_at_start"]["passed"]
    assert out["mirror"]["check_at_start"]["max_relative_difference"] > MIRROR_TOLERANCE
    assert out["runs_per_condition"] == {"left": 1, "right": 1}
    assert "check_at_final_gains" not in out["mirror"]


def test_the_relative_decrease_criterion_does_not_depend_on_the_objectives_units():
    """With relative_decrease the forcing function is scaled by |f|: f and 1000 f take the same path."""
    def scaled(points):
        return [1000.0 * v for v in quadratic(points)]
    kw = dict(step=0.5, min_step=1e-3, max_evaluations=500, sufficient_decrease=10.0, relative_decrease=True)
    a, b = pattern_search(quadratic, np.ones(3), **kw), pattern_search(scaled, np.ones(3), **kw)
    assert a.n_evaluations == b.n_evaluations
    np.testing.assert_array_equal(a.x, b.x)
    # the absolute criterion does depend on them
    kw.update(relative_decrease=False)
    c, d = pattern_search(quadratic, np.ones(3), **kw), pattern_search(scaled, np.ones(3), **kw)
    assert c.n_evaluations != d.n_evaluations or not np.array_equal(c.x, d.x)


def test_the_final_poll_shows_how_flat_the_objective_is_around_the_result():
    """A quadratic steep in x0 and flat in x1: the final poll's relative changes are large for x0, ~0 for x1."""
    import types

    def f(points):
        vals = [float(1.0 + 100 * (p[0] - 0.3) ** 2 + 1e-6 * p[1] ** 2) for p in points]
        obj.log += [{"x": list(map(float, p)), "f": v} for p, v in zip(points, vals)]
        return vals
    obj = types.SimpleNamespace(names=["steep", "flat"], log=[])
    res = pattern_search(f, np.array([0.25, 0.0]), step=0.5, min_step=0.01, max_evaluations=500, batch=None)
    assert res.converged
    rows = {r["name"]: r for r in final_poll(obj, res)}
    assert rows["steep"]["relative_change_down"] > 1e-3 and rows["steep"]["relative_change_up"] > 1e-3
    assert abs(rows["flat"]["relative_change_up"]) < 1e-6 and abs(rows["flat"]["relative_change_down"]) < 1e-6
    assert rows["steep"]["factor"] == pytest.approx(np.exp(2 * res.step))
