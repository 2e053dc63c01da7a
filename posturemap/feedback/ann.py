"""The acceleration -> stimulation network (seed 000, Methods D Step 3, Figure 5 bottom).

A 2-18-O feed-forward network: inputs the target CoM acceleration (AP, ML,
m/s^2), 18 tanh hidden units (MATLAB's ``tansig`` is exactly tanh), O linear
outputs (one normalised stimulation W per channel under feedback).  Inputs and
outputs are scaled to [-1, 1] row-wise as MATLAB's ``mapminmax`` with its default
settings (a constant row maps to -1, MATLAB's divide-by-zero fix).  The feasible
map points are split at random (seeded) 70 % training / 10 % validation / 20 %
testing, the seed's proportions.

Training: Levenberg-Marquardt (Hagan & Menhaj 1994, IEEE Trans Neural Netw
5:989-993; MATLAB's ``trainlm``: step (J'J + mu I)^-1 J'e on the sum of squared
errors, mu starting at 1e-3, times 0.1 after a successful step and 10 after a
failed one, mu_max 1e10, minimum gradient 1e-7).  J'J and J'e are assembled
exactly from the network's analytic Jacobian without forming J (its block
structure: output layer kron(I_O, Phi'Phi), hidden layer (Z'Z) o (W2'W2 (x) 1)),
so an epoch costs a few milliseconds even with 10^4 points x 12 outputs; each epoch starts from the residuals
its predecessor's step test computed (measured: 116,512 points x 18 outputs, 60 epochs, 6.6 -> 4.3 s, the same
bits).
Early stopping on the validation set: stop after ``max_fail`` consecutive epochs
without a new validation minimum (the seed: 250) or at ``max_epochs`` (the seed:
10,000; default here 500: on our maps the validation error changes by < 5 % between
epoch 300 and 1,500 while the run time grows five-fold -- the epochs run are reported) and return the weights of the best
validation epoch, as ``trainlm`` does.  Initialisation: Nguyen-Widrow for the
hidden layer (MATLAB's ``initnw``), uniform [-1, 1] scaled by 1/sqrt(18) for the
output layer; seeded.

File format (JSON, schema ``posturemap.ann`` version 1, sha-256 checksum over the
canonical JSON like :mod:`posturemap.polymap`): input names/units, output channel
names, mapminmax settings, weights W1 (18 x 2), b1, W2 (O x 18), b2, the
reachable-acceleration polygon (the controller clamps demands into it), training
statistics and metadata.  :func:`load_ann` refuses another schema or version, a
corrupt or edited file, wrong shapes or a network for other channels / another model.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import time
from typing import Any

import numpy as np
from scipy.linalg import cho_factor, cho_solve

from ..infra import progress
from ..infra.artifacts import read_checksummed_json, write_checksummed_json
from ..infra.blas import limit_blas_threads
from ..infra.errors import PosturemapError

SCHEMA = "posturemap.ann"
SCHEMA_VERSION = 1
N_HIDDEN = 18
TRAIN_CHUNKS = 2             # pieces the data are evaluated in (threads); fixed: results do not depend on cores
SEED_ERROR = {"mean": 0.0036, "sd": 0.0698}
INPUTS = ({"name": "com_acc_ap", "unit": "m/s^2", "axis": "anterior (+) / posterior (-)"},
          {"name": "com_acc_ml", "unit": "m/s^2", "axis": "left (+) / right (-)"})
OUTPUT_UNIT = "normalised stimulation: 0 = standing-minimum pulse width, 1 = maximum"


class AnnFileError(PosturemapError, ValueError):
    """Network file unreadable, corrupt, of another schema, or for other channels/model."""


# --- mapminmax ------------------------------------------------------------------------------------
def mapminmax_settings(X) -> tuple[np.ndarray, np.ndarray]:
    """Row-wise (min, max) of X (features x samples)."""
    X = np.asarray(X, float)
    return X.min(axis=1), X.max(axis=1)


def mapminmax_apply(X, xmin, xmax) -> np.ndarray:
    """y = 2 (x - xmin) / (xmax - xmin) - 1 per row; a constant row maps to -1 (gain 1, as MATLAB)."""
    X = np.asarray(X, float)
    rng = xmax - xmin
    gain = np.where(rng > 0, 2.0 / np.where(rng > 0, rng, 1.0), 1.0)
    return gain[:, None] * (X - xmin[:, None]) - 1.0


def mapminmax_reverse(Y, xmin, xmax) -> np.ndarray:
    rng = xmax - xmin
    gain = np.where(rng > 0, 2.0 / np.where(rng > 0, rng, 1.0), 1.0)
    return (np.asarray(Y, float) + 1.0) / gain[:, None] + xmin[:, None]


# --- the network ------------------------------------------------------------------------------------
def _unpack(theta, n_out, n_hidden=N_HIDDEN, n_in=2):
    i = 0
    W1 = theta[i:i + n_hidden * n_in].reshape(n_hidden, n_in); i += n_hidden * n_in
    b1 = theta[i:i + n_hidden]; i += n_hidden
    W2 = theta[i:i + n_out * n_hidden].reshape(n_out, n_hidden); i += n_out * n_hidden
    b2 = theta[i:i + n_out]
    return W1, b1, W2, b2


def _forward(theta, Xn, n_out):
    W1, b1, W2, b2 = _unpack(theta, n_out)
    H = np.tanh(Xn.T @ W1.T + b1)              # (N, 18)
    return H, H @ W2.T + b2                    # (N, O)


def _residuals(theta, Xn, Yn, n_out):
    """(hidden outputs H (N, 18), residuals E = net(X) - Y (N, O)) -- what :func:`_normal_equations` needs."""
    H, E = _forward(theta, Xn, n_out)
    E -= Yn.T
    return H, E


def _normal_equations(theta, Xn, Yn, n_out, residuals=None):
    """(J'J, J'e, SSE) of the residuals e = net(X) - Y, exactly, without forming J.

    ``Xn`` (2, N), ``Yn`` (O, N); fastest when their transposes are C-contiguous (:func:`_train` passes them so:
    every product below then runs over contiguous (N, .) arrays).  ``residuals``: :func:`_residuals` at ``theta``
    when already computed (the training's step test computed them: the same numbers, a third of the cost)."""
    W1, b1, W2, b2 = _unpack(theta, n_out)
    N, S = Xn.shape[1], N_HIDDEN
    XT = Xn.T                                              # (N, 2)
    G = np.empty((N, 4 * S + 1))                           # [Z, H, 1], Z[:, (k, i)] = d_k u_i with u = [x, 1]
    H, E = _residuals(theta, Xn, Yn, n_out) if residuals is None else residuals     # (N, 18), (N, O)
    G[:, 3 * S:4 * S] = H
    G[:, 4 * S] = 1.0
    D = 1.0 - H * H                                        # (N, 18)
    U = np.empty((N, 3))
    U[:, 0:2] = XT
    U[:, 2] = 1.0
    # written into G through a view (were it a copy, G would keep garbage and the finite-difference test fail),
    # one input column at a time (a third of the cost of one broadcast over (N, 18, 3); the same products)
    Z = G[:, :3 * S].reshape(N, S, 3)
    np.multiply(D, XT[:, 0:1], out=Z[:, :, 0])
    np.multiply(D, XT[:, 1:2], out=Z[:, :, 1])
    Z[:, :, 2] = D
    GG = G.T @ G                                           # one product gives Z'Z, Z'Phi and Phi'Phi (Phi = [h, 1])
    ZZ, ZPhi, PhiPhi = GG[:3 * S, :3 * S], GG[:3 * S, 3 * S:], GG[3 * S:, 3 * S:]
    C = W2.T @ W2                                          # (18, 18)
    JhJh = ZZ * np.kron(C, np.ones((3, 3)))                # (54, 54) in (k, i) order
    # cross block: hidden (k, i) x output (o, k'') = W2[o, k] * ZPhi[(k, i), k'']
    w2k = np.repeat(W2, 3, axis=1)                         # (O, 54): W2[o, k] for each (k, i)
    cross = (w2k.T[:, :, None] * ZPhi[:, None, :]).reshape(S * 3, n_out * (S + 1))
    JoJo = np.kron(np.eye(n_out), PhiPhi)
    JtJ_kin = np.block([[JhJh, cross], [cross.T, JoJo]])
    M = (E @ W2) * D                                       # (N, 18)
    Jh_e = (M.T @ U).reshape(-1)                           # (18, 3) in (k, i) order
    Jo_e = np.concatenate([H.T @ E, E.sum(axis=0)[None, :]], axis=0).T.reshape(-1)   # (O, 19): [W2[o, :], b2[o]]
    Jte_kin = np.r_[Jh_e, Jo_e]
    # reorder from (hidden (k, i), output (o, [k'', 1])) to theta = [W1 (k, i<2), b1, W2 (o, k), b2]
    perm = _theta_order(n_out)
    return JtJ_kin[np.ix_(perm, perm)], Jte_kin[perm], float(np.einsum("ij,ij->", E, E))


def _theta_order(n_out):
    S = N_HIDDEN
    w1 = [3 * k + i for k in range(S) for i in range(2)]
    b1 = [3 * k + 2 for k in range(S)]
    base = 3 * S
    w2 = [base + o * (S + 1) + k for o in range(n_out) for k in range(S)]
    b2 = [base + o * (S + 1) + S for o in range(n_out)]
    return np.array(w1 + b1 + w2 + b2)


def _initial_theta(n_out, rng):
    """Nguyen-Widrow hidden layer (inputs in [-1, 1]) as MATLAB's initnw; small uniform output layer."""
    S, R = N_HIDDEN, 2
    beta = 0.7 * S ** (1.0 / R)
    W1 = rng.uniform(-1, 1, (S, R))
    W1 = beta * W1 / np.linalg.norm(W1, axis=1, keepdims=True)
    b1 = beta * np.linspace(-1, 1, S) * np.sign(W1[:, 0])
    W2 = rng.uniform(-1, 1, (n_out, S)) / np.sqrt(S)
    b2 = rng.uniform(-1, 1, n_out) / np.sqrt(S)
    return np.concatenate([W1.ravel(), b1, W2.ravel(), b2])


@dataclasses.dataclass(frozen=True)
class TrainSettings:
    seed: int = 2012
    max_epochs: int = 500
    max_fail: int = 250            # the seed: 250 consecutive epochs of increasing validation error
    mu: float = 1e-3
    mu_dec: float = 0.1
    mu_inc: float = 10.0
    mu_max: float = 1e10
    min_grad: float = 1e-7
    split: tuple = (0.7, 0.1, 0.2)   # train, validation, test


@dataclasses.dataclass(frozen=True, eq=False)
class AnnMap:
    """The trained network (treat as immutable)."""

    W1: np.ndarray
    b1: np.ndarray
    W2: np.ndarray
    b2: np.ndarray
    x_min: np.ndarray
    x_max: np.ndarray
    y_min: np.ndarray
    y_max: np.ndarray
    output_names: tuple
    polygon: np.ndarray | None = None      # reachable CoM accelerations (CCW, (M, 2) m/s^2)
    training: dict = dataclasses.field(default_factory=dict)
    metadata: dict = dataclasses.field(default_factory=dict)

    @property
    def n_outputs(self) -> int:
        return len(self.output_names)

    def clamp(self, acc_ap, acc_ml):
        """Scale demands radially (towards zero) into the reachable polygon; unchanged inside it."""
        ap = np.asarray(acc_ap, float)
        ml = np.asarray(acc_ml, float)
        if self.polygon is None:
            return ap, ml
        P = self.polygon
        edges = np.roll(P, -1, axis=0) - P
        normals = np.stack([edges[:, 1], -edges[:, 0]], axis=1)      # outward for CCW
        offsets = np.einsum("ij,ij->i", normals, P)                     # > 0: origin inside
        pts = np.stack([ap.ravel(), ml.ravel()], axis=1)
        proj = pts @ normals.T                                          # (K, M)
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(proj > 0, offsets / proj, np.inf)
        s = np.minimum(1.0, ratio.min(axis=1))
        return (ap.ravel() * s).reshape(ap.shape), (ml.ravel() * s).reshape(ml.shape)

    def evaluate(self, acc_ap, acc_ml, *, clip: bool = False, clamp: bool = False) -> np.ndarray:
        """W (..., O) for target accelerations (m/s^2), vectorised over matching array shapes."""
        ap = np.asarray(acc_ap, float)
        ml = np.asarray(acc_ml, float)
        if not (np.all(np.isfinite(ap)) and np.all(np.isfinite(ml))):
            raise ValueError(f"network inputs must be finite, got {acc_ap!r}, {acc_ml!r}")
        ap, ml = np.broadcast_arrays(ap, ml)
        shape = ap.shape
        if clamp:
            ap, ml = self.clamp(ap, ml)
        X = np.vstack([ap.ravel(), ml.ravel()])
        Xn = mapminmax_apply(X, self.x_min, self.x_max)
        H = np.tanh(self.W1 @ Xn + self.b1[:, None])
        Y = mapminmax_reverse(self.W2 @ H + self.b2[:, None], self.y_min, self.y_max)
        if clip:
            Y = np.clip(Y, 0.0, 1.0)
        return Y.T.reshape(shape + (self.n_outputs,))

    # --- file ------------------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        return {"schema": SCHEMA, "schema_version": SCHEMA_VERSION,
                "inputs": [dict(i) for i in INPUTS],
                "outputs": {"names": list(self.output_names), "unit": OUTPUT_UNIT},
                "architecture": {"n_inputs": 2, "n_hidden": N_HIDDEN, "hidden": "tanh", "output": "linear"},
                "mapminmax": {"x_min": self.x_min.tolist(), "x_max": self.x_max.tolist(),
                              "y_min": self.y_min.tolist(), "y_max": self.y_max.tolist(), "range": [-1.0, 1.0]},
                "W1": self.W1.tolist(), "b1": self.b1.tolist(), "W2": self.W2.tolist(), "b2": self.b2.tolist(),
                "polygon": None if self.polygon is None else np.asarray(self.polygon).tolist(),
                "training": _jsonable(self.training), "metadata": _jsonable(self.metadata)}

    @classmethod
    def from_dict(cls, d: dict) -> "AnnMap":
        try:
            names = tuple(d["outputs"]["names"])
            mm = d["mapminmax"]
            arr = {k: np.asarray(d[k], float) for k in ("W1", "b1", "W2", "b2")}
            mmx = {k: np.asarray(mm[k], float) for k in ("x_min", "x_max", "y_min", "y_max")}
            poly = None if d.get("polygon") is None else np.asarray(d["polygon"], float)
        except (KeyError, TypeError, ValueError) as exc:
            raise AnnFileError(f"network payload lacks or mangles a field: {exc!r}") from exc
        O = len(names)
        want = {"W1": (N_HIDDEN, 2), "b1": (N_HIDDEN,), "W2": (O, N_HIDDEN), "b2": (O,)}
        for k, shape in want.items():
            if arr[k].shape != shape:
                raise AnnFileError(f"{k} has shape {arr[k].shape}, expected {shape} for {O} outputs")
        for k, n in (("x_min", 2), ("x_max", 2), ("y_min", O), ("y_max", O)):
            if mmx[k].shape != (n,):
                raise AnnFileError(f"mapminmax {k} has shape {mmx[k].shape}, expected ({n},)")
        if poly is not None and (poly.ndim != 2 or poly.shape[1] != 2 or len(poly) < 3):
            raise AnnFileError(f"polygon must be (M >= 3, 2), got {poly.shape}")
        for k, v in list(arr.items()) + list(mmx.items()):
            if not np.all(np.isfinite(v)):
                raise AnnFileError(f"{k} holds non-finite numbers")
        if len(set(names)) != O or not O:
            raise AnnFileError(f"output names must be distinct and non-empty, got {names}")
        return cls(arr["W1"], arr["b1"], arr["W2"], arr["b2"], mmx["x_min"], mmx["x_max"], mmx["y_min"],
                   mmx["y_max"], names, poly, dict(d.get("training", {})), dict(d.get("metadata", {})))


def _jsonable(obj):
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        return None if not np.isfinite(obj) else float(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    return obj


def save_ann(net: AnnMap, path) -> None:
    """Write the network as checksummed, versioned JSON (atomically)."""
    write_checksummed_json(path, net.to_dict())


def load_ann(path, *, expected_outputs=None, expected_model_hash: str | None = None) -> AnnMap:
    """Read a network written by :func:`save_ann`; refuse corrupt, foreign or mismatched files."""
    payload = read_checksummed_json(path, schema=SCHEMA, versions=(SCHEMA_VERSION,), error=AnnFileError,
                                    what="network")
    try:
        net = AnnMap.from_dict(payload)
    except AnnFileError as exc:
        raise AnnFileError(f"{path}: {exc}") from None
    if expected_outputs is not None and tuple(expected_outputs) != net.output_names:
        raise AnnFileError(f"{path}: network outputs {net.output_names}, expected {tuple(expected_outputs)}")
    if expected_model_hash is not None and net.metadata.get("model_hash") != expected_model_hash:
        raise AnnFileError(f"{path}: network was trained for model_hash {net.metadata.get('model_hash')!r}, "
                           f"expected {expected_model_hash!r}")
    return net


# --- training ----------------------------------------------------------------------------------------
def split_indices(n: int, rng, fractions=(0.7, 0.1, 0.2)):
    """Random (train, validation, test) index arrays in the given proportions."""
    perm = rng.permutation(n)
    n_tr = int(round(fractions[0] * n))
    n_va = int(round(fractions[1] * n))
    return np.sort(perm[:n_tr]), np.sort(perm[n_tr:n_tr + n_va]), np.sort(perm[n_tr + n_va:])


def train_ann(inputs, outputs, output_names, settings: TrainSettings = TrainSettings(), polygon=None,
              metadata=None) -> AnnMap:
    """Fit the 2-18-O network to (inputs (M, 2) m/s^2, outputs (M, O) W) with LM and early stopping."""
    X = np.asarray(inputs, float).T             # (2, M)
    Y = np.asarray(outputs, float).T            # (O, M)
    if X.shape[0] != 2 or Y.shape[1] != X.shape[1] or Y.shape[0] != len(output_names):
        raise ValueError(f"need inputs (M, 2) and outputs (M, {len(output_names)}), got {X.T.shape}, {Y.T.shape}")
    if X.shape[1] < 20 or not (np.all(np.isfinite(X)) and np.all(np.isfinite(Y))):
        raise ValueError("need at least 20 finite data points to train the network")
    with limit_blas_threads(1):
        return _train(X, Y, tuple(output_names), settings, polygon, metadata)


def _train(X, Y, output_names, settings, polygon, metadata) -> AnnMap:
    O = Y.shape[0]
    t0 = time.perf_counter()
    rng = np.random.default_rng(settings.seed)
    tr, va, te = split_indices(X.shape[1], rng, settings.split)
    x_min, x_max = mapminmax_settings(X)
    y_min, y_max = mapminmax_settings(Y)
    Xn, Yn = mapminmax_apply(X, x_min, x_max), mapminmax_apply(Y, y_min, y_max)
    theta = _initial_theta(O, rng)

    def subset(idx):
        """(inputs (2, n), targets (O, n)) of a subset, their transposes C-contiguous (:func:`_normal_equations`)."""
        return np.ascontiguousarray(Xn[:, idx].T).T, np.ascontiguousarray(Yn[:, idx].T).T

    # every subset in TRAIN_CHUNKS fixed contiguous pieces, evaluated at once on threads (numpy releases the GIL
    # in its products and elementwise loops) and summed in order: the same sums, hence the same bits, with one
    # core or many; two cores train about twice as fast
    data = {name: [subset(part) for part in np.array_split(idx, TRAIN_CHUNKS)]
            for name, idx in (("train", tr), ("validation", va), ("test", te))}
    sizes = {name: sum(y.size for _, y in chunks) for name, chunks in data.items()}
    pool = concurrent.futures.ThreadPoolExecutor(TRAIN_CHUNKS)

    kept = {}              # the training set's residuals at the last tested parameters: the next epoch's start

    def chunk_sse(th, x, y):
        return _residuals(th, x, y, O)

    def sse_of(th, part):
        res = list(pool.map(lambda c: chunk_sse(th, *c), data[part]))
        if part == "train":
            kept["theta"], kept["residuals"] = th, res
        return sum(float(np.einsum("ij,ij->", e, e)) for _, e in res)

    def mse(th, part):
        return sse_of(th, part) / sizes[part]

    def normal_equations(th):
        res = kept["residuals"] if kept.get("theta") is th else [None] * len(data["train"])
        parts = list(pool.map(lambda c, r: _normal_equations(th, *c, O, r), data["train"], res))
        return sum(p[0] for p in parts[1:]) + parts[0][0], sum(p[1] for p in parts[1:]) + parts[0][1], \
            sum(p[2] for p in parts)

    mu = settings.mu
    best_val, best_theta, best_epoch, fails = mse(theta, "validation"), theta.copy(), 0, 0
    stop, epoch = "max_epochs", 0
    I = np.eye(theta.size)
    history_train, history_val = [], []
    bar = progress.Bar("ANN training", settings.max_epochs, "epoch")      # early stopping closes it short
    for epoch in range(1, settings.max_epochs + 1):
        bar.update()
        JtJ, Jte, sse = normal_equations(theta)
        if np.max(np.abs(2 * Jte)) < settings.min_grad:
            stop = "min_grad"
            break
        while True:
            try:
                step = -cho_solve(cho_factor(JtJ + mu * I, check_finite=False), Jte, check_finite=False)
            except np.linalg.LinAlgError:
                mu *= settings.mu_inc
                if mu > settings.mu_max:
                    break
                continue
            cand = theta + step
            if sse_of(cand, "train") < sse:
                theta, mu = cand, max(mu * settings.mu_dec, 1e-20)
                break
            mu *= settings.mu_inc
            if mu > settings.mu_max:
                break
        if mu > settings.mu_max:
            stop = "mu_max"
            break
        v = mse(theta, "validation")
        history_train.append(sse / sizes["train"])
        history_val.append(v)
        if v < best_val:
            best_val, best_theta, best_epoch, fails = v, theta.copy(), epoch, 0
        else:
            fails += 1
            if fails >= settings.max_fail:
                stop = "validation"
                break
    bar.close()
    theta = best_theta
    W1, b1, W2, b2 = _unpack(theta, O)
    net = AnnMap(W1.copy(), b1.copy(), W2.copy(), b2.copy(), x_min, x_max, y_min, y_max, tuple(output_names),
                 None if polygon is None else np.asarray(polygon, float), {}, dict(metadata or {}))
    pred = net.evaluate(X[0], X[1])                         # (M, O), W units
    err = pred - Y.T
    training = {
        "algorithm": "Levenberg-Marquardt (Hagan & Menhaj 1994), exact J'J, early stopping on validation",
        "settings": dataclasses.asdict(settings), "epochs_run": epoch, "best_epoch": best_epoch, "stop": stop,
        "n_points": int(X.shape[1]), "n_train": int(tr.size), "n_validation": int(va.size), "n_test": int(te.size),
        "mse_normalised": {"train": mse(theta, "train"), "validation": mse(theta, "validation"),
                           "test": mse(theta, "test")},
        "output_error_W": {"mean": float(err.mean()), "sd": float(err.std(ddof=1)),
                           "max_abs": float(np.abs(err).max()),
                           "test_rmse": float(np.sqrt(np.mean(err[te] ** 2)))},
        "seed_output_error": SEED_ERROR, "time_s": time.perf_counter() - t0,
        "history": {"train_mse_before_step": history_train, "validation_mse": history_val},
    }
    pool.shutdown()          # (on an exception its idle threads end when it is collected)
    return dataclasses.replace(net, training=training)
