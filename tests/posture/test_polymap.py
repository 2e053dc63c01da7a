import csv
import dataclasses
import json
import math
import os
import sys

import numpy as np
import pytest

try:
    import posturemap.posture.polymap  # noqa: F401
except ImportError:  # running from a checkout without the package installed
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from posturemap.posture.polymap import (
    DomainError, MapFileError, PolynomialMap, basis_names, basis_terms,
    design_matrix, fit_polynomial_map, load_map, save_map, save_map_csv,
)


def _grid(n=15, seed=0):
    rng = np.random.default_rng(seed)
    x = rng.uniform(-0.08, 0.12, n * n)
    y = rng.uniform(-0.10, 0.10, n * n)
    return x, y


def _exact_map(degree, n_out=3, seed=1, unit_scale=False):
    rng = np.random.default_rng(seed)
    x, y = _grid()
    if unit_scale:
        x, y = x * 10, y * 10
    coef = rng.normal(size=(n_out, len(basis_terms(degree))))
    vals = design_matrix(x, y, degree) @ coef.T
    return x, y, vals, coef


def _fitted(degree=3, kind="joint_angle_map", metadata=None, n_out=3):
    x, y, vals, _ = _exact_map(degree, n_out)
    vals = vals + np.random.default_rng(5).normal(scale=0.01, size=vals.shape)
    return fit_polynomial_map(x, y, vals, degree, [f"q{i}" for i in range(n_out)], "rad",
                              kind=kind, metadata=metadata or {"model_hash": "abc123"})


def test_basis_order_matches_papers():
    assert basis_names(2) == ["1", "x", "y", "x^2", "y^2", "x*y"]
    assert basis_names(3) == ["1", "x", "y", "x^2", "y^2", "x*y",
                              "x^3", "y^3", "x^2*y", "x*y^2"]
    assert basis_terms(2) == [(0, 0), (1, 0), (0, 1), (2, 0), (0, 2), (1, 1)]
    assert basis_names(0) == ["1"]


@pytest.mark.parametrize("d", range(7))
def test_term_count(d):
    terms = basis_terms(d)
    assert len(terms) == (d + 1) * (d + 2) // 2
    assert len(set(terms)) == len(terms)
    assert all(px + py <= d for px, py in terms)


@pytest.mark.parametrize("d", [-1, 7, 2.0, True])
def test_bad_degree(d):
    with pytest.raises(ValueError):
        basis_terms(d)


def test_design_matrix_values():
    phi = design_matrix([2.0], [3.0], 3)
    assert phi.tolist() == [[1, 2, 3, 4, 9, 6, 8, 27, 12, 18]]


# At CoM scale (~0.1 m) the x^6 column is ~1e-6, so rounding in the data alone limits
# degree-5/6 coefficient recovery to ~1e-8; unit-scale inputs isolate the solver.
@pytest.mark.parametrize("d,unit_scale", [(d, True) for d in range(7)]
                         + [(d, False) for d in range(7)])
def test_exact_recovery(d, unit_scale):
    x, y, vals, coef = _exact_map(d, unit_scale=unit_scale)
    m = fit_polynomial_map(x, y, vals, d, ["a", "b", "c"], ["rad"] * 3, kind="joint_angle_map")
    np.testing.assert_allclose(m.coefficients, coef, rtol=0,
                               atol=1e-10 if unit_scale or d <= 4 else 1e-6)
    for name in m.output_names:
        assert m.fit_stats[name]["rmse"] < 1e-10
        assert m.fit_stats[name]["max_abs_error"] < 1e-9
    assert m.domain == {"x_min": x.min(), "x_max": x.max(), "y_min": y.min(), "y_max": y.max()}


def test_noisy_fit_stats():
    m = _fitted(2)
    for name in m.output_names:
        st = m.fit_stats[name]
        assert 0 < st["rmse"] < 0.05 and st["max_abs_error"] >= st["rmse"]
        assert 0.5 < st["r2"] < 1
        assert st["data_range"] == pytest.approx(st["data_max"] - st["data_min"])
        assert st["rmse_percent_of_range"] == pytest.approx(100 * st["rmse"] / st["data_range"])
        assert 0 < st["nmse_percent"] < 50
        assert st["note"] == ""


def test_constant_output_r2_nan():
    x, y = _grid()
    m = fit_polynomial_map(x, y, np.full(x.size, 0.3), 2, ["a"], ["1"], kind="activation_map")
    st = m.fit_stats["a"]
    assert math.isnan(st["r2"]) and math.isnan(st["rmse_percent_of_range"])
    assert "variance" in st["note"]


def test_fit_input_errors():
    x, y = _grid()
    v = np.zeros((x.size, 2))
    with pytest.raises(ValueError, match="mismatched"):
        fit_polynomial_map(x[:-1], y, v, 2, ["a", "b"], "rad", kind="k")
    bad = x.copy()
    bad[3] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        fit_polynomial_map(bad, y, v, 2, ["a", "b"], "rad", kind="k")
    with pytest.raises(ValueError, match="at least 10 points"):
        fit_polynomial_map(x[:9], y[:9], v[:9], 3, ["a", "b"], "rad", kind="k")
    with pytest.raises(ValueError, match="output_names"):
        fit_polynomial_map(x, y, v, 2, ["a"], "rad", kind="k")
    with pytest.raises(ValueError):
        fit_polynomial_map(x, y, v, 7, ["a", "b"], "rad", kind="k")
    with pytest.raises(ValueError, match="rank"):  # collinear points
        fit_polynomial_map(x, x, v, 2, ["a", "b"], "rad", kind="k")


def test_evaluate_shapes_and_domain():
    m = _fitted(3)
    assert m.evaluate(0.0, 0.0).shape == (3,)
    assert m.evaluate([0.0, 0.01], [0.0, 0.02]).shape == (2, 3)
    np.testing.assert_array_equal(m.evaluate(0.01, 0.02), m.evaluate([0.01], [0.02])[0])
    d = m.domain
    m.evaluate(d["x_max"] + 5e-10, d["y_min"])  # within tolerance
    with pytest.raises(DomainError, match="outside the map domain") as ei:
        m.evaluate(d["x_max"] + 0.01, 0.0)
    assert isinstance(ei.value, ValueError)
    out = m.evaluate(d["x_max"] + 0.01, 0.0, extrapolate=True)
    assert out.shape == (3,) and np.all(np.isfinite(out))
    with pytest.raises(ValueError, match="NaN"):
        m.evaluate(np.nan, 0.0)
    with pytest.raises(ValueError):
        m.evaluate(0.0, np.inf, extrapolate=True)


@pytest.mark.parametrize("degree", [0, 1, 3, 5])
def test_one_point_queries_equal_the_batched_path_bit_for_bit(degree):
    """A scalar query takes a fast path (Python floats); it must give the batched path's bits, clipped or not,
    extrapolated or not, and on integer or numpy-scalar input."""
    m = _fitted(degree, n_out=4)
    x, y = _grid()                    # the fitted points: inside the domain
    x, y = x[:40], y[:40]
    batched = m.evaluate(x, y)
    clipped = m.evaluate(x, y, clip=(-0.5, 0.5))
    for i in range(x.size):
        assert np.array_equal(m.evaluate(x[i], y[i]), batched[i])
        assert np.array_equal(m.evaluate(np.float64(x[i]), float(y[i]), clip=(-0.5, 0.5)), clipped[i])
    far = m.evaluate([0.5], [-0.4], extrapolate=True)[0]
    assert np.array_equal(m.evaluate(0.5, -0.4, extrapolate=True), far)
    assert np.array_equal(m.evaluate(0, 0), m.evaluate([0.0], [0.0])[0])
    with pytest.raises(ValueError, match="exceeds upper bound"):
        m.evaluate(0.0, 0.0, clip=(1.0, 0.0))


def test_clip():
    m = _fitted(2)
    x, y = _grid()
    raw = m.evaluate(x, y)
    c = m.evaluate(x, y, clip=(0.0, 1.0))
    assert c.min() >= 0 and c.max() <= 1
    assert raw.min() < 0 or raw.max() > 1  # clipping actually did something
    np.testing.assert_array_equal(c, np.clip(raw, 0, 1))


def test_map_is_immutable():
    m = _fitted(2)
    with pytest.raises(ValueError):
        m.coefficients[0, 0] = 1.0
    with pytest.raises(AttributeError):
        m.degree = 3


def test_round_trip_bit_exact(tmp_path):
    m = _fitted(3)
    p = tmp_path / "map.json"
    save_map(m, p)
    m2 = load_map(p, expected_kind="joint_angle_map", expected_model_hash="abc123")
    assert np.array_equal(m.coefficients, m2.coefficients)
    rng = np.random.default_rng(9)
    d = m.domain
    x = rng.uniform(d["x_min"], d["x_max"], 1000)
    y = rng.uniform(d["y_min"], d["y_max"], 1000)
    assert np.array_equal(m.evaluate(x, y), m2.evaluate(x, y))
    assert m2.output_names == m.output_names and m2.output_units == m.output_units
    assert m2.domain == m.domain and m2.metadata == m.metadata
    assert m2.fit_stats == m.fit_stats
    data = json.loads(p.read_text())
    assert data["schema"] == "posturemap.polynomial_map" and data["schema_version"] == 1
    assert data["basis"]["terms"] == basis_names(3)
    assert [i["name"] for i in data["inputs"]] == ["com_x", "com_y"]
    assert len(data["checksum"]) == 64
    assert sorted(os.listdir(tmp_path)) == ["map.json"]  # no temp files left


def test_round_trip_nan_stats(tmp_path):
    x, y = _grid()
    m = fit_polynomial_map(x, y, np.full(x.size, 0.3), 1, ["a"], ["1"], kind="activation_map")
    save_map(m, tmp_path / "m.json")
    json.loads((tmp_path / "m.json").read_text(), parse_constant=pytest.fail)  # strict JSON
    assert math.isnan(load_map(tmp_path / "m.json").fit_stats["a"]["r2"])


def _rewrite(p, fn):
    data = json.loads(p.read_text())
    fn(data)
    p.write_text(json.dumps(data))


@pytest.fixture
def saved(tmp_path):
    p = tmp_path / "map.json"
    save_map(_fitted(2), p)
    return p


def test_edited_coefficient_detected(saved):
    _rewrite(saved, lambda d: d["outputs"][0]["coefficients"].__setitem__(1, 0.123))
    with pytest.raises(MapFileError, match="file corrupt or edited"):
        load_map(saved)


def test_truncated_file(saved):
    text = saved.read_text()
    saved.write_text(text[: len(text) // 2])
    with pytest.raises(MapFileError, match="not valid JSON"):
        load_map(saved)


def test_missing_file(tmp_path):
    with pytest.raises(MapFileError, match="cannot read"):
        load_map(tmp_path / "nope.json")


def test_schema_version_2(saved):
    _rewrite(saved, lambda d: d.__setitem__("schema_version", 2))
    with pytest.raises(MapFileError, match=r"supported versions: \[1\]"):
        load_map(saved)


def test_wrong_schema(saved):
    _rewrite(saved, lambda d: d.__setitem__("schema", "something.else"))
    with pytest.raises(MapFileError, match="schema"):
        load_map(saved)


def test_coefficient_count_mismatch(saved):
    from posturemap.infra.artifacts import canonical_checksum as _canonical_checksum

    def edit(d):
        d["outputs"][0]["coefficients"].append(0.0)
        d.pop("checksum")
        d["checksum"] = _canonical_checksum(d)
    _rewrite(saved, edit)
    with pytest.raises(MapFileError, match="coefficients"):
        load_map(saved)


def test_kind_and_hash_mismatch(saved):
    with pytest.raises(MapFileError, match="activation_map"):
        load_map(saved, expected_kind="activation_map")
    with pytest.raises(MapFileError, match="abc123.*ffff"):
        load_map(saved, expected_model_hash="ffff")


def test_dict_round_trip():
    m = _fitted(2)
    m2 = PolynomialMap.from_dict(m.to_dict())
    assert np.array_equal(m.coefficients, m2.coefficients)
    with pytest.raises(MapFileError):
        PolynomialMap.from_dict({**m.to_dict(), "degree": 3})


def test_csv_export(tmp_path):
    m = _fitted(2)
    p = tmp_path / "map.csv"
    save_map_csv(m, p)
    rows = list(csv.reader(p.open()))
    assert rows[0] == ["output", "unit", *basis_names(2), "rmse", "max_abs_error", "r2"]
    assert len(rows) == 1 + m.n_outputs
    assert [float(v) for v in rows[1][2:8]] == m.coefficients[0].tolist()
    assert sorted(os.listdir(tmp_path)) == ["map.csv"]


def test_anchored_fit_passes_through_the_anchor_and_stays_least_squares_elsewhere():
    x, y = _grid()
    rng = np.random.default_rng(3)
    vals = np.column_stack([np.sin(8 * x) + y ** 2, np.clip(5 * x - 2 * y, 0, 1)]) + 0.01 * rng.standard_normal((x.size, 2))
    x0, y0, v0 = float(x.mean()), float(y.mean()), [0.7, -0.2]
    free = fit_polynomial_map(x, y, vals, 3, ["a", "b"], "1", kind="activation_map")
    pinned = fit_polynomial_map(x, y, vals, 3, ["a", "b"], "1", kind="activation_map", anchor=(x0, y0, v0))
    np.testing.assert_allclose(pinned.evaluate([x0], [y0])[0], v0, atol=1e-10)
    assert not np.allclose(free.evaluate([x0], [y0])[0], v0, atol=1e-3)     # the anchor did something
    # the anchored surface is the least-squares one among those through the anchor: a perturbation that keeps
    # the anchor (a basis term vanishing at it) cannot lower the residual
    sse = lambda m: float(((m.evaluate(x, y, extrapolate=True) - vals) ** 2).sum())
    assert sse(free) <= sse(pinned)
    for k in range(1, pinned.coefficients.shape[1]):
        for eps in (1e-3, -1e-3):
            c = pinned.coefficients.copy()
            phi0 = design_matrix(np.array([x0]), np.array([y0]), 3)[0]
            c[:, k] += eps
            c[:, 0] -= eps * phi0[k]           # keep the anchor
            other = dataclasses.replace(pinned, coefficients=c)
            assert sse(other) >= sse(pinned) - 1e-12
    with pytest.raises(ValueError, match="anchor"):
        fit_polynomial_map(x, y, vals, 3, ["a", "b"], "1", kind="k", anchor=(x0, y0, [1.0]))
