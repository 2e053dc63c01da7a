"""Statics over the grid, the cubic activation map and the controllers built from it."""

import numpy as np
import pytest

from posturemap.muscles.activation_map import (fit_activation_map, mirror_average, mirror_name,
                                               run_statics, seed002_coupling, seed002_muscles)
from posturemap.muscles.hill import SEED002_STIMULATED
from posturemap.muscles.statics import StaticsSettings
from posturemap.pipeline.stages import run_activation_stage
from posturemap.control.base import BaselineStimulation, NoStimulation, Observation, PostureFollower
from posturemap.posture.grid import GridSettings, GridSpec, ModelSpec, run_grid
from posturemap.posture.polymap import load_map


@pytest.fixture(scope="module")
def stage(tmp_path_factory):
    out = tmp_path_factory.mktemp("act")
    grid = run_grid(ModelSpec("human", "audu2014"), out, GridSpec(0.0, 0.16, -0.08, 0.08, 0.04),
                    GridSettings(n_starts=2), workers=1)
    from posturemap.model.standing import human_model
    model = human_model("audu2014")
    return grid, model, out, run_activation_stage(grid, model, out)


def test_statics_over_the_grid(stage):
    grid, model, out, statics = stage
    feasible = sum(p["feasible"] for p in grid["points"])
    assert statics["summary"]["n_postures"] == feasible
    assert statics["summary"]["n_solved"] == feasible
    assert statics["summary"]["max_equilibrium_residual"] < 1e-6
    assert tuple(statics["muscles"]) == SEED002_STIMULATED
    for name in ("statics.json", "statics.csv", "activation_map.json", "activation_map.csv"):
        assert (out / name).exists()


def test_activation_map_is_cubic_and_clipped(stage):
    grid, model, out, statics = stage
    pmap = load_map(out / "activation_map.json", expected_kind="activation_map", expected_model_hash=model.model_hash)
    assert pmap.degree == 3 and pmap.basis[6:] == ["x^3", "y^3", "x^2*y", "x*y^2"]
    d = pmap.domain
    xs, ys = np.meshgrid(np.linspace(d["x_min"], d["x_max"], 9), np.linspace(d["y_min"], d["y_max"], 9))
    a = pmap.evaluate(xs.ravel(), ys.ravel(), clip=(0, 1))
    assert a.min() >= 0 and a.max() <= 1


def test_rerun_reuses_the_statics(stage):
    grid, model, out, statics = stage
    again = run_activation_stage(grid, model, out)
    assert again["key"] == statics["key"] and again["summary"] == statics["summary"]


def test_controllers_share_one_interface(stage, human_neutral):
    grid, model, out, statics = stage
    muscles = seed002_muscles(model)
    base = statics["neutral"]          # the baseline pattern the pipeline reads (spec_from_artifacts)
    names = muscles.names
    ctrls = [NoStimulation(names), BaselineStimulation(names, [base["activations"][n] for n in names]),
             PostureFollower(fit_activation_map(statics), names)]
    obs = Observation(t=0.0, com=np.array(grid["neutral"]["com"]))
    for c in ctrls:
        u = c.update(obs)
        assert u.shape == (len(names),) and np.all((u >= 0) & (u <= 1))
    # at the neutral CoM the follower is close to the baseline pattern
    # (the cubic fit smooths over the grid, so only roughly: the fit error there is what the map can do)
    # at neutral the follower's map is close to the baseline pattern on average (a cubic on this 4-cm test grid
    # cannot follow the two saturating channels exactly)
    assert np.abs(ctrls[2].update(obs) - ctrls[1].update(obs)).mean() < 0.15
    with pytest.raises(ValueError, match="finite"):
        ctrls[2].update(Observation(t=0.0, com=np.array([np.nan, 0, 1.0])))


def test_seed002_set_is_what_the_channels_drive(human):
    muscles, coupling = seed002_muscles(human), seed002_coupling(human)
    assert muscles.names == SEED002_STIMULATED and len(muscles.names) == 24
    assert set(coupling.muscle_names()) == set(SEED002_STIMULATED) and len(coupling.names) == 18
    shares = coupling.as_dict()
    assert shares["RMG"] == {"medgas_r": 1.0, "latgas_r": 1.0, "perlong_r": 1.0}
    assert shares["LTA"] == {"tibant_l": 1.0, "pertert_l": 1.0} and shares["RSO"] == {"soleus_r": 1.0}
    assert muscles.strength_scale == human.subject.strength_scale == 0.5     # the SCI-model rule (posturemap.muscles.hill)


def test_statics_with_channels_report_reserves_per_joint(stage):
    grid, model, out, _ = stage
    muscles, coupling = seed002_muscles(model), seed002_coupling(model)
    st = run_statics(grid, model, muscles, StaticsSettings(force_sharing="unconstrained"), channels=coupling)
    assert st["channels"]["RMG"] == {"medgas_r": 1.0, "latgas_r": 1.0, "perlong_r": 1.0}
    rs = st["summary"]["reserves"]
    assert set(rs["carried_by_upper_limbs"]) == {"trunk_flexion", "trunk_bending"}
    assert set(rs["muscle_joints"]) | set(rs["carried_by_upper_limbs"]) == set(model.joint_names)
    pts = st["points"]
    assert rs["n_holdable_strict"] == sum(p["holdable"] for p in pts) <= rs["n_holdable_lower_limb"]
    assert rs["holdable_fraction_strict"] == pytest.approx(rs["n_holdable_strict"] / len(pts))
    for group in ("muscle_joints", "carried_by_upper_limbs"):
        for j, row in rs[group].items():
            vals = [abs(p["reserves_Nm"][j]) for p in pts]
            assert row["n_above_threshold"] == sum(v > 1.0 for v in vals)
            assert row["max_abs_Nm"] == pytest.approx(max(vals))
    lower = [p for p in pts if not any(j not in rs["carried_by_upper_limbs"] for j in p["needs_reserve"])]
    assert rs["n_holdable_lower_limb"] == len(lower)
    for p in pts:
        assert p["activations"]["latgas_l"] == pytest.approx(p["activations"]["medgas_l"], abs=1e-6)


def test_neutral_anchored_map_gives_the_baseline_at_neutral(stage):
    grid, model, out, statics = stage
    names = statics["muscles"]
    neutral = statics["neutral"]
    base = np.array([neutral["activations"][n] for n in names])
    x0, y0 = neutral["com_target"]
    anchored = fit_activation_map(statics, 3, "neutral_anchored")
    plain = fit_activation_map(statics, 3, "least_squares")
    np.testing.assert_allclose(anchored.evaluate([x0], [y0], extrapolate=True)[0], base, atol=1e-9)
    assert anchored.metadata["fit"] == "neutral_anchored" and plain.metadata["fit"] == "least_squares"
    with pytest.raises(ValueError, match="unknown activation-map fit"):
        fit_activation_map(statics, 3, "spline")


def test_mirror_average_makes_the_data_mirror_symmetric_and_refuses_an_unpaired_grid():
    names = ["vaslat_r", "vaslat_l", "ercspn_r", "ercspn_l"]
    x = np.array([0.1, 0.1, 0.2])
    y = np.array([0.05, -0.05, 0.0])
    a = np.array([[0.2, 0.4, 0.1, 0.3],
                  [0.41, 0.19, 0.29, 0.12],
                  [0.5, 0.52, 0.3, 0.3]])
    avg, rec = mirror_average(x, y, a, names)
    assert rec["used"] and rec["max_asymmetry"] == pytest.approx(0.02)
    np.testing.assert_allclose(avg[0], [0.195, 0.405, 0.11, 0.295])
    np.testing.assert_allclose(avg[1], avg[0][[1, 0, 3, 2]])          # (x, -y) holds the other side's values
    np.testing.assert_allclose(avg[2], [0.51, 0.51, 0.3, 0.3])         # on y = 0 its own partner
    none, why = mirror_average(x, np.array([0.05, -0.04, 0.0]), a, names)
    assert none is None and "no mirror partner" in why["why"]
    none, why = mirror_average(x, y, a, ["vaslat_r", "vaslat_l", "ercspn_r", "soleus_l"])
    assert none is None and "muscle" in why["why"]


def test_the_fitted_map_of_a_mirror_symmetric_grid_is_mirror_symmetric(stage):
    grid, model, out, statics = stage
    pmap = fit_activation_map(statics, 3)
    names = list(pmap.output_names)
    perm = [names.index(mirror_name(n)) for n in names]
    x0, _ = statics["neutral"]["com_target"]
    xs, ys = np.array([x0, x0 + 0.03, x0 + 0.05]), np.array([0.02, 0.04, 0.01])
    assert pmap.metadata["mirror_average"]["used"], pmap.metadata["mirror_average"]   # the grid is symmetric
    np.testing.assert_allclose(pmap.evaluate(xs, -ys, extrapolate=True),
                               pmap.evaluate(xs, ys, extrapolate=True)[:, perm], atol=1e-12)
    plain = fit_activation_map(statics, 3, mirror=False)
    assert plain.metadata["mirror_average"] == {"used": False, "why": "mirror=False"}


def test_the_stage_statics_are_stability_aware_with_the_unconstrained_beside(stage):
    """statics.json (issue 29 item 2): each point's stiffness, the counts, and the unconstrained comparison row; the
    stability-aware activations are never less stiff than the unconstrained ones."""
    _, model, _, statics = stage
    s = statics["summary"]
    assert s["force_sharing"] == "stability_aware" and s["stability_requirement"]["margin_Nm_per_rad"] > 100
    for p in statics["points"] + [statics["neutral"]]:
        st = p["stiffness"]
        assert set(st["mode"]) == set(model.joint_names) and np.isfinite(st["min_eigenvalue_Nm_per_rad"])
    assert s["n_holdable_stable"] == sum(p["meets_stability_margin"] and p["holdable"] for p in statics["points"])
    assert s["neutral_min_eigenvalue_Nm_per_rad"] == statics["neutral"]["stiffness"]["min_eigenvalue_Nm_per_rad"]
    un = statics["force_sharing_comparison"]["unconstrained"]
    assert s["neutral_min_eigenvalue_Nm_per_rad"] >= un["neutral_min_eigenvalue_Nm_per_rad"] - 0.01
    plain = {tuple(p["index"]): p for p in un["points"]}
    for p in statics["points"]:
        assert p["stiffness"]["min_eigenvalue_Nm_per_rad"] >= plain[tuple(p["index"])]["stiffness"]["min_eigenvalue_Nm_per_rad"] - 0.01
