"""The 2-18-O acceleration -> stimulation network (seed 000 Step 3): LM training, mapminmax, file format."""

import json

import numpy as np
import pytest

from posturemap.feedback import ann
from posturemap.infra.artifacts import canonical_checksum
from posturemap.feedback.ann import (AnnFileError, TrainSettings, load_ann, mapminmax_apply,
                            mapminmax_reverse, mapminmax_settings, save_ann, split_indices, train_ann)


def toy_data(n=400, O=3, seed=0):
    """A smooth map like the QP's: W_i = clip(a_i . x / s + 0.3, 0, 1) for a few directions a_i."""
    rng = np.random.default_rng(seed)
    X = rng.uniform(-0.5, 0.5, (n, 2))
    dirs = np.stack([np.cos(np.arange(O) * 2.1), np.sin(np.arange(O) * 2.1)], axis=1)
    Y = np.clip(X @ dirs.T / 0.6 + 0.3, 0.0, 1.0)
    return X, Y, tuple(f"ch{i}" for i in range(O))


@pytest.fixture(scope="module")
def trained():
    X, Y, names = toy_data()
    square = np.array([[-0.5, -0.5], [0.5, -0.5], [0.5, 0.5], [-0.5, 0.5]])
    net = train_ann(X, Y, names, TrainSettings(max_epochs=150, seed=7), polygon=square,
                    metadata={"model_hash": "abc123"})
    return net, X, Y, names


def test_normal_equations_match_a_finite_difference_jacobian():
    rng = np.random.default_rng(1)
    O, N = 4, 9
    Xn, Yn = rng.uniform(-1, 1, (2, N)), rng.uniform(-1, 1, (O, N))
    th = ann._initial_theta(O, rng)

    def residual(t):
        return (ann._forward(t, Xn, O)[1] - Yn.T).ravel()
    J = np.empty((N * O, th.size))
    for i in range(th.size):
        d = np.zeros(th.size)
        d[i] = 1e-6
        J[:, i] = (residual(th + d) - residual(th - d)) / 2e-6
    JtJ, Jte, sse = ann._normal_equations(th, Xn, Yn, O)
    assert np.allclose(JtJ, J.T @ J, atol=1e-7)
    assert np.allclose(Jte, J.T @ residual(th), atol=1e-7)
    assert sse == pytest.approx(np.sum(residual(th) ** 2))
    assert th.size == 2 * 18 + 18 + 18 * O + O


def test_mapminmax_like_matlab():
    X = np.array([[0.0, 5.0, 10.0], [2.0, 2.0, 2.0]])
    lo, hi = mapminmax_settings(X)
    Y = mapminmax_apply(X, lo, hi)
    assert np.allclose(Y[0], [-1, 0, 1])
    assert np.allclose(Y[1], -1)                       # a constant row maps to ymin (MATLAB's fix)
    assert np.allclose(mapminmax_reverse(Y, lo, hi), X)


def test_split_proportions():
    tr, va, te = split_indices(1000, np.random.default_rng(0))
    assert (len(tr), len(va), len(te)) == (700, 100, 200)
    assert len(np.unique(np.r_[tr, va, te])) == 1000


def test_training_fits_and_is_seeded(trained):
    net, X, Y, names = trained
    t = net.training
    assert t["n_train"] + t["n_validation"] + t["n_test"] == len(X)
    assert t["output_error_W"]["sd"] < 0.02 and abs(t["output_error_W"]["mean"]) < 0.005
    assert t["best_epoch"] <= t["epochs_run"] <= 150
    again = train_ann(X, Y, names, TrainSettings(max_epochs=150, seed=7))
    assert np.array_equal(again.W1, net.W1) and np.array_equal(again.b2, net.b2)
    other = train_ann(X, Y, names, TrainSettings(max_epochs=5, seed=8))
    assert not np.array_equal(other.W1, net.W1)


def test_early_stopping_returns_the_best_validation_epoch():
    X, Y, names = toy_data(n=120, seed=3)
    Y = Y + np.random.default_rng(0).normal(0, 0.05, Y.shape)      # noise: validation error turns up
    net = train_ann(X, Y, names, TrainSettings(max_epochs=400, max_fail=10, seed=1))
    t = net.training
    assert t["stop"] in ("validation", "mu_max", "min_grad")
    if t["stop"] == "validation":
        assert t["epochs_run"] == t["best_epoch"] + 10
    assert t["mse_normalised"]["validation"] == pytest.approx(min(t["history"]["validation_mse"]))


def test_evaluate_is_vectorised(trained):
    net, X, Y, _ = trained
    W = net.evaluate(X[:, 0], X[:, 1])
    assert W.shape == (len(X), 3)
    assert np.allclose(W[5], net.evaluate(X[5, 0], X[5, 1]))
    grid = net.evaluate(np.zeros((4, 5)), np.linspace(-0.2, 0.2, 5))
    assert grid.shape == (4, 5, 3)
    clipped = net.evaluate(X[:, 0], X[:, 1], clip=True)
    assert clipped.min() >= 0 and clipped.max() <= 1
    with pytest.raises(ValueError):
        net.evaluate(np.nan, 0.0)


def test_clamp_scales_demands_into_the_polygon(trained):
    net, *_ = trained
    ap, ml = net.clamp(np.array([0.2, 2.0, -3.0]), np.array([0.1, 0.0, 3.0]))
    assert np.allclose([ap[0], ml[0]], [0.2, 0.1])           # inside: unchanged
    assert np.allclose([ap[1], ml[1]], [0.5, 0.0])           # outside: radially onto the edge
    assert np.allclose([ap[2], ml[2]], [-0.5, 0.5])


def test_file_round_trip_is_exact(trained, tmp_path):
    net, X, *_ = trained
    path = tmp_path / "ann.json"
    save_ann(net, path)
    back = load_ann(path, expected_outputs=net.output_names, expected_model_hash="abc123")
    assert np.array_equal(back.evaluate(X[:, 0], X[:, 1]), net.evaluate(X[:, 0], X[:, 1]))
    d = json.loads(path.read_text())
    assert d["schema"] == "posturemap.ann" and d["schema_version"] == 1
    assert np.asarray(d["W1"]).shape == (18, 2) and np.asarray(d["W2"]).shape == (3, 18)
    assert d["inputs"][0]["unit"] == "m/s^2" and d["outputs"]["names"] == list(net.output_names)


def _rewrite(path, edit, fix_checksum=True):
    d = json.loads(path.read_text())
    edit(d)
    if fix_checksum:
        d.pop("checksum", None)
        d["checksum"] = canonical_checksum(d)
    path.write_text(json.dumps(d))


def test_loader_refuses_bad_files(trained, tmp_path):
    net, *_ = trained
    path = tmp_path / "ann.json"

    def fresh():
        save_ann(net, path)
        return path
    # edited weight without a new checksum
    _rewrite(fresh(), lambda d: d["W1"][0].__setitem__(0, 1.0), fix_checksum=False)
    with pytest.raises(AnnFileError, match="checksum"):
        load_ann(path)
    # another schema version
    _rewrite(fresh(), lambda d: d.__setitem__("schema_version", 2))
    with pytest.raises(AnnFileError, match="schema_version"):
        load_ann(path)
    # wrong shapes (consistent checksum)
    _rewrite(fresh(), lambda d: d["W2"].pop())
    with pytest.raises(AnnFileError, match="W2"):
        load_ann(path)
    # truncated
    fresh().write_text(path.read_text()[:200])
    with pytest.raises(AnnFileError, match="JSON"):
        load_ann(path)
    # another schema entirely
    _rewrite(fresh(), lambda d: d.__setitem__("schema", "posturemap.polynomial_map"))
    with pytest.raises(AnnFileError, match="schema"):
        load_ann(path)
    # other channels / another model
    fresh()
    with pytest.raises(AnnFileError, match="outputs"):
        load_ann(path, expected_outputs=("a", "b", "c"))
    with pytest.raises(AnnFileError, match="model_hash"):
        load_ann(path, expected_model_hash="zzz")
    with pytest.raises(AnnFileError):
        load_ann(tmp_path / "missing.json")


def test_bad_training_data_refused():
    with pytest.raises(ValueError):
        train_ann(np.zeros((10, 2)), np.zeros((10, 1)), ("a",))
    with pytest.raises(ValueError):
        train_ann(np.zeros((30, 3)), np.zeros((30, 1)), ("a",))


def test_training_in_chunks_gives_the_same_network_on_every_run():
    """The data are evaluated in TRAIN_CHUNKS fixed pieces on threads and summed in order: two trainings give
    the same bits (no dependence on thread timing)."""
    rng = np.random.default_rng(7)
    X = rng.uniform(-1, 1, (400, 2))
    Y = np.tanh(X @ rng.standard_normal((2, 3)))
    a = ann.train_ann(X, Y, ["a", "b", "c"], ann.TrainSettings(max_epochs=15))
    b = ann.train_ann(X, Y, ["a", "b", "c"], ann.TrainSettings(max_epochs=15))
    for k in ("W1", "b1", "W2", "b2"):
        assert np.array_equal(getattr(a, k), getattr(b, k))
    assert a.training["history"] == b.training["history"] and ann.TRAIN_CHUNKS == 2
