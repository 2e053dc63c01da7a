"""Bivariate polynomial maps from centre-of-mass position to output vectors.

Reproduces the CoM -> joint-angle (and CoM -> muscle-activation) surface fits of
Audu et al. 2014.  Each output ``q_i`` is modelled as ``q_i(x, y) = c_i . phi(x, y)``.

Inputs (ground frame: origin on the floor at the midpoint between the heels,
z up):

* ``x`` -- CoM antero-posterior position, anterior positive, metres.
* ``y`` -- CoM medio-lateral position, left positive, metres.

Outputs are whatever was fitted (joint angles in rad, activations in [0, 1], ...);
their names and units travel with the map.

Basis order ``phi`` (fixed; coefficient files depend on it): for each total degree
k = 0..d, first ``x^k``, then ``y^k`` (k = 0 contributes only the constant), then the
mixed terms ``x^(k-1) y, x^(k-2) y^2, ..., x y^(k-1)``.  Hence

* d = 2: ``[1, x, y, x^2, y^2, x*y]``                          (Audu 2014, Eq. 3)
* d = 3: ``[1, x, y, x^2, y^2, x*y, x^3, y^3, x^2*y, x*y^2]``  (Audu 2014, Eq. 6)

A degree-d basis has (d+1)(d+2)/2 terms.  Maps are only trusted inside the
axis-aligned bounding box of the fitted CoM points (``domain``).
"""
from __future__ import annotations

import copy
import csv
import io
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..infra.artifacts import atomic_write_text, read_checksummed_json, write_checksummed_json
from ..infra.errors import PosturemapError

SCHEMA = "posturemap.polynomial_map"
SCHEMA_VERSION = 1
SUPPORTED_SCHEMA_VERSIONS = (1,)
MAX_DEGREE = 6
DOMAIN_TOL = 1e-9  # metres; absorbs float noise when querying at the fitted box edges
FRAME = ("ground frame: origin on the floor at the midpoint between the heels; "
         "x anterior (+) / posterior (-), y left (+) / right (-), z up; metres")
INPUTS = (
    {"name": "com_x", "axis": "anterior (+) / posterior (-)", "unit": "m"},
    {"name": "com_y", "axis": "left (+) / right (-)", "unit": "m"},
)


class DomainError(PosturemapError, ValueError):
    """Query point lies outside the map's validity domain."""


class MapFileError(PosturemapError, ValueError):
    """Map file is unreadable, corrupt, of an unsupported schema or the wrong map."""


def clamp_to_domain(domain: dict, x, y):
    """(x, y) clipped to a map's box ``domain`` (``x_min`` … ``y_max``, m): a follower keeps its map's edge
    value outside the fitted region rather than extrapolating a polynomial."""
    return np.clip(x, domain["x_min"], domain["x_max"]), np.clip(y, domain["y_min"], domain["y_max"])


def _check_degree(degree: int) -> int:
    if isinstance(degree, bool) or not isinstance(degree, (int, np.integer)):
        raise ValueError(f"degree must be an integer, got {degree!r}")
    if not 0 <= degree <= MAX_DEGREE:
        raise ValueError(f"degree must be in 0..{MAX_DEGREE}, got {degree}")
    return int(degree)


def basis_terms(degree: int) -> list[tuple[int, int]]:
    """Exponent pairs (px, py) of the basis, in the documented order."""
    d = _check_degree(degree)
    terms = [(0, 0)]
    for k in range(1, d + 1):
        terms += [(k, 0), (0, k)] + [(k - j, j) for j in range(1, k)]
    return terms


def _term_name(px: int, py: int) -> str:
    parts = [f"{v}^{p}" if p > 1 else v for v, p in (("x", px), ("y", py)) if p > 0]
    return "*".join(parts) if parts else "1"


def basis_names(degree: int) -> list[str]:
    """Human-readable term names, e.g. ``["1", "x", "y", "x^2", "y^2", "x*y"]``."""
    return [_term_name(px, py) for px, py in basis_terms(degree)]


def _powers(v: np.ndarray, d: int) -> list[np.ndarray]:
    # Repeated multiplication rather than np.power: elementwise IEEE products give
    # identical results for scalar and batched queries (np.power may special-case).
    out = [np.ones_like(v)]
    for _ in range(d):
        out.append(out[-1] * v)
    return out


def design_matrix(x, y, degree: int) -> np.ndarray:
    """Matrix of basis values, shape (n_points, n_terms)."""
    d = _check_degree(degree)
    x = np.atleast_1d(np.asarray(x, dtype=float)).ravel()
    y = np.atleast_1d(np.asarray(y, dtype=float)).ravel()
    if x.shape != y.shape:
        raise ValueError(f"x and y lengths differ: {x.size} vs {y.size}")
    xp, yp = _powers(x, d), _powers(y, d)
    return np.column_stack([xp[px] * yp[py] for px, py in basis_terms(d)])


def _fit_stats(values: np.ndarray, pred: np.ndarray) -> dict[str, Any]:
    resid = values - pred
    n = values.size
    mse = float(np.mean(resid ** 2))
    vmin, vmax = float(values.min()), float(values.max())
    rng = vmax - vmin
    var = float(np.var(values))
    # Relative threshold: an output that is constant up to rounding has no
    # meaningful R^2 / normalised error, and dividing by ~0 would produce noise.
    constant = rng <= 1e-12 * max(1.0, abs(vmin), abs(vmax))
    rmse = math.sqrt(mse)
    return {
        "n_points": int(n),
        "rmse": rmse,
        "max_abs_error": float(np.max(np.abs(resid))),
        "r2": math.nan if constant else 1.0 - float(np.sum(resid ** 2)) / (var * n),
        "data_min": vmin,
        "data_max": vmax,
        "data_range": rng,
        "rmse_percent_of_range": math.nan if constant else 100.0 * rmse / rng,
        "nmse_percent": math.nan if constant else 100.0 * mse / var,
        "note": ("data variance ~0: r2, nmse_percent and rmse_percent_of_range "
                 "undefined (nan)") if constant else "",
    }


def _check_schema(payload) -> None:
    if not isinstance(payload, dict):
        raise MapFileError("map payload is not a JSON object")
    if payload.get("schema") != SCHEMA:
        raise MapFileError(f"schema is {payload.get('schema')!r}, expected {SCHEMA!r}")
    ver = payload.get("schema_version")
    if type(ver) is not int or ver not in SUPPORTED_SCHEMA_VERSIONS:
        raise MapFileError(f"unsupported schema_version {ver!r}; supported versions: "
                           f"{list(SUPPORTED_SCHEMA_VERSIONS)}")


@dataclass(frozen=True, eq=False)
class PolynomialMap:
    """A fitted polynomial from the CoM (x anterior, y left; m, ground frame) to named outputs (treat as immutable).

    ``evaluate(x, y)``: one value per output in its ``output_units`` (rad for the joint-angle map, activation
    0-1 for the activation map); a query outside ``domain`` (m) is refused unless asked to extrapolate.
    """

    degree: int
    coefficients: np.ndarray  # (n_outputs, n_terms), basis order of basis_terms()
    output_names: tuple[str, ...]
    output_units: tuple[str, ...]
    domain: dict[str, float]
    kind: str
    fit_stats: dict[str, dict[str, Any]] = field(default_factory=dict)
    metadata: dict[str, Any] = field(default_factory=dict)
    inputs: tuple[dict[str, str], ...] = INPUTS
    frame: str = FRAME

    def __post_init__(self):
        _check_degree(self.degree)
        coef = np.array(self.coefficients, dtype=float, copy=True)
        n_terms = len(basis_terms(self.degree))
        if coef.ndim != 2 or coef.shape[1] != n_terms:
            raise ValueError(f"coefficients must have shape (n_outputs, {n_terms}) for "
                             f"degree {self.degree}, got {coef.shape}")
        if not np.all(np.isfinite(coef)):
            raise ValueError("coefficients contain NaN or inf")
        names, units = tuple(self.output_names), tuple(self.output_units)
        if len(names) != coef.shape[0] or len(units) != coef.shape[0]:
            raise ValueError(f"{coef.shape[0]} outputs but {len(names)} names and "
                             f"{len(units)} units")
        if len(set(names)) != len(names):
            raise ValueError("output_names must be unique")
        missing = {"x_min", "x_max", "y_min", "y_max"} - set(self.domain)
        if missing:
            raise ValueError(f"domain lacks keys {sorted(missing)}")
        coef.setflags(write=False)
        object.__setattr__(self, "coefficients", coef)
        object.__setattr__(self, "output_names", names)
        object.__setattr__(self, "output_units", units)
        object.__setattr__(self, "domain", {k: float(self.domain[k]) for k in
                                            ("x_min", "x_max", "y_min", "y_max")})
        object.__setattr__(self, "fit_stats", copy.deepcopy(dict(self.fit_stats)))
        object.__setattr__(self, "metadata", copy.deepcopy(dict(self.metadata)))

    def __repr__(self) -> str:
        d = self.domain
        return (f"PolynomialMap({self.kind!r}, degree {self.degree}, {self.n_outputs} outputs, domain x "
                f"[{d['x_min']:.3f}, {d['x_max']:.3f}] m, y [{d['y_min']:.3f}, {d['y_max']:.3f}] m)")

    @property
    def n_outputs(self) -> int:
        return self.coefficients.shape[0]

    @property
    def basis(self) -> list[str]:
        return basis_names(self.degree)

    def evaluate(self, x, y, *, extrapolate: bool = False, clip=None) -> np.ndarray:
        """Outputs at CoM (x, y): shape (n_outputs,) for scalars, else (n_points, n_outputs)."""
        if np.ndim(x) == 0 and np.ndim(y) == 0:
            # one point (a controller's query, 600 per simulated 30 s): the same products in the same order in
            # Python floats, bit-identical to the batched path and ~10x faster; bad points take the path below,
            # which names the problem
            xf, yf = float(x), float(y)
            if math.isfinite(xf) and math.isfinite(yf) and (extrapolate or self._inside(xf, yf)):
                return self._evaluate_point(xf, yf, clip)
        xa, ya = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
        scalar = xa.ndim == 0 and ya.ndim == 0
        try:
            xa, ya = np.broadcast_arrays(xa, ya)
        except ValueError:
            raise ValueError(f"x and y shapes differ: {xa.shape} vs {ya.shape}") from None
        if xa.ndim > 1:
            raise ValueError(f"x and y must be scalars or 1-D, got shape {xa.shape}")
        xa, ya = xa.ravel(), ya.ravel()
        bad = ~(np.isfinite(xa) & np.isfinite(ya))
        if bad.any():
            i = int(np.argmax(bad))
            raise ValueError(f"query contains NaN/inf at index {i}: "
                             f"({float(xa[i])}, {float(ya[i])})")
        if not extrapolate:
            dm = self.domain
            out = ((xa < dm["x_min"] - DOMAIN_TOL) | (xa > dm["x_max"] + DOMAIN_TOL)
                   | (ya < dm["y_min"] - DOMAIN_TOL) | (ya > dm["y_max"] + DOMAIN_TOL))
            if out.any():
                i = int(np.argmax(out))
                raise DomainError(
                    f"CoM query (x={float(xa[i])!r} m, y={float(ya[i])!r} m) is outside the map domain "
                    f"x in [{dm['x_min']!r}, {dm['x_max']!r}] m, "
                    f"y in [{dm['y_min']!r}, {dm['y_max']!r}] m "
                    f"({int(out.sum())} of {xa.size} points outside); "
                    "pass extrapolate=True to evaluate anyway")
        phi = design_matrix(xa, ya, self.degree)
        # Fixed-order elementwise accumulation instead of a BLAS matmul, so results
        # do not depend on batch size and a reloaded map reproduces them bit-for-bit.
        res = np.zeros((xa.size, self.n_outputs))
        for j in range(phi.shape[1]):
            res += phi[:, j:j + 1] * self.coefficients[:, j]
        if clip is not None:
            lo, hi = clip
            if lo > hi:
                raise ValueError(f"clip lower bound {lo} exceeds upper bound {hi}")
            res = np.clip(res, lo, hi)
        return res[0] if scalar else res

    def _inside(self, x: float, y: float) -> bool:
        dm = self.domain
        return (dm["x_min"] - DOMAIN_TOL <= x <= dm["x_max"] + DOMAIN_TOL
                and dm["y_min"] - DOMAIN_TOL <= y <= dm["y_max"] + DOMAIN_TOL)

    def _evaluate_point(self, x: float, y: float, clip) -> np.ndarray:
        xp, yp = [1.0], [1.0]                   # repeated multiplication, as _powers
        for _ in range(self.degree):
            xp.append(xp[-1] * x)
            yp.append(yp[-1] * y)
        res = np.zeros(self.n_outputs)
        for j, (px, py) in enumerate(basis_terms(self.degree)):
            res += (xp[px] * yp[py]) * self.coefficients[:, j]
        if clip is not None:
            lo, hi = clip
            if lo > hi:
                raise ValueError(f"clip lower bound {lo} exceeds upper bound {hi}")
            res = np.clip(res, lo, hi)
        return res

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready payload (schema v1, without checksum); NaN stats become null."""
        def clean(v):
            return None if isinstance(v, float) and not math.isfinite(v) else v
        terms = basis_terms(self.degree)
        return {
            "schema": SCHEMA,
            "schema_version": SCHEMA_VERSION,
            "kind": self.kind,
            "degree": self.degree,
            "basis": {"terms": basis_names(self.degree),
                      "exponents": [list(t) for t in terms]},
            "inputs": [dict(d) for d in self.inputs],
            "frame": self.frame,
            "outputs": [
                {"name": name, "unit": unit,
                 "coefficients": [float(c) for c in self.coefficients[i]],
                 "fit": {k: clean(v) for k, v in self.fit_stats.get(name, {}).items()}}
                for i, (name, unit) in enumerate(zip(self.output_names, self.output_units))
            ],
            "domain": dict(self.domain),
            "metadata": copy.deepcopy(self.metadata),
        }

    @classmethod
    def from_dict(cls, payload: dict[str, Any]) -> "PolynomialMap":
        """Rebuild a map from :meth:`to_dict` output; raises MapFileError if invalid."""
        _check_schema(payload)
        try:
            degree = _check_degree(payload["degree"])
            names = basis_names(degree)
            basis = payload["basis"]
            if (basis["terms"] != names
                    or [tuple(e) for e in basis["exponents"]] != basis_terms(degree)):
                raise MapFileError(f"basis in file does not match the degree-{degree} "
                                   f"basis order {names}")
            outputs = payload["outputs"]
            for o in outputs:
                if len(o["coefficients"]) != len(names):
                    raise MapFileError(
                        f"output {o['name']!r} has {len(o['coefficients'])} coefficients, "
                        f"basis has {len(names)} terms")
            fit = {o["name"]: {k: (math.nan if v is None else v)
                               for k, v in o.get("fit", {}).items()} for o in outputs}
            return cls(
                degree=degree,
                coefficients=np.array([o["coefficients"] for o in outputs],
                                      dtype=float).reshape(len(outputs), len(names)),
                output_names=[o["name"] for o in outputs],
                output_units=[o["unit"] for o in outputs],
                domain=payload["domain"], kind=payload["kind"], fit_stats=fit,
                metadata=payload.get("metadata") or {},
                inputs=tuple(payload.get("inputs", INPUTS)),
                frame=payload.get("frame", FRAME))
        except MapFileError:
            raise
        except (KeyError, TypeError, ValueError) as exc:
            raise MapFileError(f"malformed map payload: {exc!r}") from exc


def fit_polynomial_map(x, y, values, degree: int, output_names, output_units, *,
                       kind: str, metadata: dict[str, Any] | None = None, anchor=None) -> PolynomialMap:
    """Least-squares fit of every output column of ``values`` (n_points, n_outputs).

    ``anchor`` = (x0, y0, values0): the surface passes exactly through ``values0`` at (x0, y0)
    (equality-constrained least squares, solved through its KKT system); None: ordinary least squares."""
    d = _check_degree(degree)
    x = np.asarray(x, dtype=float).ravel()
    y = np.asarray(y, dtype=float).ravel()
    vals = np.asarray(values, dtype=float)
    if vals.ndim == 1:
        vals = vals[:, None]
    if vals.ndim != 2:
        raise ValueError(f"values must be (n_points, n_outputs), got shape {vals.shape}")
    if not (x.size == y.size == vals.shape[0]):
        raise ValueError(f"mismatched lengths: x has {x.size}, y has {y.size}, "
                         f"values has {vals.shape[0]} rows")
    for label, arr in (("x", x), ("y", y), ("values", vals)):
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{label} contains NaN or inf")
    n_terms = len(basis_terms(d))
    if x.size < n_terms:
        raise ValueError(f"degree {d} needs at least {n_terms} points, got {x.size}")
    names = [output_names] if isinstance(output_names, str) else list(output_names)
    if len(names) != vals.shape[1]:
        raise ValueError(f"{len(names)} output_names for {vals.shape[1]} outputs")
    units = ([output_units] * len(names) if isinstance(output_units, str)
             else list(output_units))
    if len(units) != len(names):
        raise ValueError(f"{len(units)} output_units for {len(names)} outputs")
    if not isinstance(kind, str) or not kind:
        raise ValueError("kind must be a non-empty string")

    phi = design_matrix(x, y, d)
    # CoM coordinates are ~0.1 m, so high powers span many decades; scaling columns
    # keeps the SVD well conditioned and is undone exactly afterwards.
    scale = np.max(np.abs(phi), axis=0)
    scale[scale == 0] = 1.0
    # The model is linear in its coefficients, so ordinary least squares is the exact
    # minimiser that MATLAB's lsqcurvefit (used by Audu et al.) approximates iteratively.
    sol, _, rank, _ = np.linalg.lstsq(phi / scale, vals, rcond=None)
    if rank < n_terms:
        raise ValueError(f"CoM points do not determine a degree-{d} surface (design "
                         f"rank {rank} < {n_terms} terms); spread the points in x and y")
    if anchor is not None:
        sol = _anchored_solution(phi / scale, vals, anchor, d, scale, vals.shape[1])
    coef = (sol / scale[:, None]).T
    pm_tmp = PolynomialMap(d, coef, names, units,
                           {"x_min": x.min(), "x_max": x.max(),
                            "y_min": y.min(), "y_max": y.max()}, kind)
    pred = pm_tmp.evaluate(x, y, extrapolate=True)
    stats = {n: _fit_stats(vals[:, i], pred[:, i]) for i, n in enumerate(names)}
    meta = dict(metadata or {})
    meta.setdefault("created_with", "posturemap.polymap")
    return PolynomialMap(d, coef, names, units, pm_tmp.domain, kind, stats, meta)


def _anchored_solution(P, vals, anchor, degree: int, scale, n_out: int) -> np.ndarray:
    """min ||P c - v||^2 subject to phi(x0, y0) c = v0, per output: KKT [[P'P, q'], [q, 0]] [c; mu] = [P'v; v0]."""
    try:
        x0, y0, v0 = anchor
        v0 = np.asarray(v0, dtype=float).ravel()
        x0, y0 = float(x0), float(y0)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"anchor must be (x0, y0, values0), got {anchor!r}") from exc
    if v0.size != n_out or not (np.all(np.isfinite(v0)) and np.isfinite(x0) and np.isfinite(y0)):
        raise ValueError(f"anchor values: need {n_out} finite values at a finite (x0, y0), got {v0.size}")
    q = design_matrix(np.array([x0]), np.array([y0]), degree) / scale
    n = P.shape[1]
    kkt = np.block([[P.T @ P, q.T], [q, np.zeros((1, 1))]])
    rhs = np.vstack([P.T @ vals, v0[None, :]])
    return np.linalg.solve(kkt, rhs)[:n]


def save_map(pmap: PolynomialMap, path) -> None:
    """Write ``pmap`` as checksummed, versioned JSON (atomically)."""
    try:
        write_checksummed_json(path, pmap.to_dict(), indent=2)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"map is not JSON-serialisable (check metadata): {exc}") from exc


def save_map_csv(pmap: PolynomialMap, path) -> None:
    """Write coefficients as CSV: output, unit, one column per basis term, fit stats."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["output", "unit", *pmap.basis, "rmse", "max_abs_error", "r2"])
    for i, name in enumerate(pmap.output_names):
        st = pmap.fit_stats.get(name, {})
        w.writerow([name, pmap.output_units[i], *(repr(float(c)) for c in pmap.coefficients[i]),
                    *(repr(float(st[k])) if k in st else "" for k in
                      ("rmse", "max_abs_error", "r2"))])
    atomic_write_text(path, buf.getvalue())


def load_map(path, *, expected_kind: str | None = None,
             expected_model_hash: str | None = None) -> PolynomialMap:
    """Read a map written by :func:`save_map`, verifying schema, checksum and identity."""
    payload = read_checksummed_json(path, schema=SCHEMA, versions=SUPPORTED_SCHEMA_VERSIONS, error=MapFileError,
                                    what="map")
    try:
        pmap = PolynomialMap.from_dict(payload)
    except MapFileError as exc:
        raise MapFileError(f"{path}: {exc}") from exc
    if expected_kind is not None and pmap.kind != expected_kind:
        raise MapFileError(f"{path}: map kind is {pmap.kind!r}, expected {expected_kind!r}")
    if expected_model_hash is not None:
        got = pmap.metadata.get("model_hash")
        if got != expected_model_hash:
            raise MapFileError(f"{path}: map was fitted for model_hash {got!r}, "
                               f"expected {expected_model_hash!r}")
    return pmap
