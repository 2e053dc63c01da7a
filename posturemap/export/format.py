"""The export data model and its versioned JSON file.

:class:`PostureFollowerExport` (kind ``posture_follower``) and :class:`AccelFeedbackExport` (kind
``acceleration_feedback``) hold one controller's coefficients and the channels it drives (names,
pulse-width limits, recruitment threshold and saturation, baseline pattern), validated on
construction; their ``step`` is the Python reference of :mod:`.reference`.

JSON file: schema ``posturemap.controller_export`` version 1 with a ``checksum`` (SHA-256 of the
canonical JSON of everything else, as in polymap's files), written atomically and read by
:mod:`posturemap.infra.artifacts`' checksummed writer and reader; :func:`load_export` refuses
another schema/version, a corrupt or edited file, inconsistent shapes, (with ``expected_table``) a
file made for other channels, and (with ``expected_model_hash``, which every caller must give: None
only to inspect a file) a file made for another body model -- the follower of another subject with
the same channels would otherwise drive this one; the message names both hashes.  Each export
records the hash of the model it was made for (``metadata["model_hash"]``, :attr:`_Export.model_hash`).

The checksum detects damage (a truncated or garbled file) and careless edits; it does not detect a
deliberate edit, since anyone can recompute it.  It is not a signature.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ..feedback.controller import SEED_INTERNAL_GAINS
from ..infra.artifacts import read_checksummed_json, write_checksummed_json
from ..posture.polymap import PolynomialMap, basis_terms
from ..stimulation.channels import ChannelTable
from ..stimulation import ActivationAdapter
from .reference import AccelFeedbackReference, PostureFollowerReference

SCHEMA = "posturemap.controller_export"
SCHEMA_VERSION = 1
SEED000_GAINS = dataclasses.asdict(SEED_INTERNAL_GAINS)   # seed 000's internal-perturbation gains, defined once
DIRECTIONS = ("front", "back", "left", "right")


class ExportFileError(ValueError):
    """An export file that is unreadable, corrupt, of another schema or for other channels."""


def _arr(v, shape, what):
    a = np.array(v, dtype=float, order="C")      # one memory layout: the same BLAS path after a reload
    if a.shape != shape or not np.all(np.isfinite(a)):
        raise ValueError(f"{what} must be finite with shape {shape}, got shape {a.shape}")
    a.setflags(write=False)
    return a


class _Export:
    kind = ""

    def _set_channels(self, names, pw_min, pw_max, threshold, saturation, baseline):
        n = len(names)
        self.channel_names = tuple(names)
        self.pw_min, self.pw_max = _arr(pw_min, (n,), "pw_min"), _arr(pw_max, (n,), "pw_max")
        self.threshold, self.saturation = _arr(threshold, (n,), "threshold"), _arr(saturation, (n,), "saturation")
        self.baseline = _arr(self.pw_min if baseline is None else baseline, (n,), "baseline")
        if len(set(names)) != n or np.any(self.pw_min > self.pw_max) or np.any(self.threshold >= self.saturation):
            raise ValueError("channels must be unique with pw_min <= pw_max and threshold < saturation")
        if np.any(self.baseline < self.pw_min) or np.any(self.baseline > self.pw_max):
            raise ValueError("baseline pulse widths must lie within [pw_min, pw_max]")

    @staticmethod
    def _table_channels(table: ChannelTable, baseline):
        c = table.channels
        return (table.names, table.pw_min, table.pw_max, [x.threshold_us for x in c], [x.saturation_us for x in c],
                baseline)

    @property
    def n_channels(self):
        return len(self.channel_names)

    @property
    def model_hash(self) -> str | None:
        """The hash of the body model the controller was made for (its map's or network's), None if unrecorded."""
        m = self.metadata
        for source in (m, m.get("map_metadata"), m.get("ann_metadata")):
            if isinstance(source, dict) and source.get("model_hash"):
                return str(source["model_hash"])
        return None

    def _channels_payload(self):
        return [{"name": n, "pw_min_us": float(a), "pw_max_us": float(b), "threshold_us": float(c),
                 "saturation_us": float(d), "baseline_us": float(e)}
                for n, a, b, c, d, e in zip(self.channel_names, self.pw_min, self.pw_max, self.threshold,
                                            self.saturation, self.baseline)]

    def to_payload(self) -> dict:
        return {"schema": SCHEMA, "schema_version": SCHEMA_VERSION, "kind": self.kind,
                "units": {"pulse_width": "us", "com": "m", "acceleration": "m/s^2"},
                "channels": self._channels_payload(), "controller": self._controller_payload(),
                "metadata": dict(self.metadata)}

    def matches_table(self, table: ChannelTable) -> bool:
        names, lo, hi, thr, sat, _ = self._table_channels(table, None)
        return (tuple(names) == self.channel_names and np.array_equal(lo, self.pw_min)
                and np.array_equal(hi, self.pw_max) and np.array_equal(thr, self.threshold)
                and np.array_equal(sat, self.saturation))


class PostureFollowerExport(PostureFollowerReference, _Export):
    kind = "posture_follower"

    def __init__(self, degree, coefficients, output_names, domain, gain, channels, metadata=None):
        self.degree = int(degree)
        self.terms = basis_terms(self.degree)
        self.output_names = tuple(output_names)
        o = len(self.output_names)
        self.coefficients = _arr(coefficients, (o, len(self.terms)), "coefficients")
        self.domain = {k: float(domain[k]) for k in ("x_min", "x_max", "y_min", "y_max")}
        if not (self.domain["x_min"] <= self.domain["x_max"] and self.domain["y_min"] <= self.domain["y_max"]):
            raise ValueError(f"empty map domain {self.domain}")
        self._set_channels(*channels)
        self.gain = _arr(gain, (self.n_channels, o), "gain")
        self._span = self.saturation - self.threshold
        self.metadata = dict(metadata or {})

    @classmethod
    def from_map(cls, activation_map: PolynomialMap, table: ChannelTable, baseline_pw_us=None, metadata=None):
        adapter = ActivationAdapter(table, activation_map.output_names)
        meta = {"map_kind": activation_map.kind, "map_metadata": activation_map.metadata, **(metadata or {})}
        if activation_map.metadata.get("model_hash") and "model_hash" not in meta:
            meta["model_hash"] = activation_map.metadata["model_hash"]
        return cls(activation_map.degree, activation_map.coefficients, activation_map.output_names,
                   activation_map.domain, adapter.gain, cls._table_channels(table, baseline_pw_us), meta)

    def _controller_payload(self):
        return {"degree": self.degree, "basis_exponents": [list(t) for t in self.terms],
                "outputs": list(self.output_names), "coefficients": self.coefficients.tolist(),
                "domain": dict(self.domain), "channel_gain": self.gain.tolist()}

    @classmethod
    def _from_controller(cls, c, channels, metadata):
        if [tuple(e) for e in c["basis_exponents"]] != basis_terms(int(c["degree"])):
            raise ValueError("basis exponents do not match the documented degree-d basis order")
        return cls(c["degree"], c["coefficients"], c["outputs"], c["domain"], c["channel_gain"], channels, metadata)


class AccelFeedbackExport(AccelFeedbackReference, _Export):
    kind = "acceleration_feedback"

    def __init__(self, W1, b1, W2, b2, x_min, x_max, y_min, y_max, channels, output_channels=None,
                 gains=None, dmax=None, deadband_fraction=0.15, polygon=None, metadata=None):
        self.W1 = _arr(W1, np.shape(W1), "W1")
        if self.W1.ndim != 2 or self.W1.shape[1] != 2:
            raise ValueError(f"W1 must be H x 2, got {self.W1.shape}")
        h = self.W1.shape[0]
        self.b1 = _arr(b1, (h,), "b1")
        self.W2 = _arr(W2, np.shape(W2), "W2")
        if self.W2.ndim != 2 or self.W2.shape[1] != h:
            raise ValueError(f"W2 must be O x {h}, got {self.W2.shape}")
        o = self.W2.shape[0]
        self.b2 = _arr(b2, (o,), "b2")
        self.x_min, self.x_max = _arr(x_min, (2,), "x_min"), _arr(x_max, (2,), "x_max")
        self.y_min, self.y_max = _arr(y_min, (o,), "y_min"), _arr(y_max, (o,), "y_max")
        if np.any(self.x_max < self.x_min) or np.any(self.y_max < self.y_min):
            raise ValueError("mapminmax ranges need x_max >= x_min and y_max >= y_min")
        # mapminmax gains as MATLAB (and posturemap.feedback.ann): 2 / range, or 1 for a constant row
        self._xg, self._yg = (np.where(hi > lo, 2.0 / np.where(hi > lo, hi - lo, 1.0), 1.0)
                              for lo, hi in ((self.x_min, self.x_max), (self.y_min, self.y_max)))
        self.polygon = None if polygon is None else _arr(polygon, np.shape(polygon), "polygon")
        if self.polygon is not None:
            if self.polygon.ndim != 2 or self.polygon.shape[1] != 2 or len(self.polygon) < 3:
                raise ValueError(f"polygon must be (M >= 3, 2) m/s^2, got shape {self.polygon.shape}")
            edges = np.roll(self.polygon, -1, axis=0) - self.polygon
            self._normals = np.ascontiguousarray(np.stack([edges[:, 1], -edges[:, 0]], axis=1))  # outward (CCW)
            self._offsets = np.einsum("ij,ij->i", self._normals, self.polygon)
            if not np.all(self._offsets > 0):
                raise ValueError("polygon must be counter-clockwise with the origin strictly inside")
        self._set_channels(*channels)
        outs = tuple(self.channel_names if output_channels is None else output_channels)
        if len(outs) != o or len(set(outs)) != o or not set(outs) <= set(self.channel_names):
            raise ValueError(f"output_channels must name {o} distinct channels of the table, got {outs}")
        self.output_channels = outs
        self.out_index = np.array([self.channel_names.index(n) for n in outs], dtype=int)
        self.gains = {k: float((gains or SEED000_GAINS)[k]) for k in DIRECTIONS}
        self.dmax = {k: float(dmax[k]) for k in DIRECTIONS} if dmax else {k: 0.0 for k in DIRECTIONS}
        self.deadband_fraction = float(deadband_fraction)
        if not all(math.isfinite(v) and v >= 0 for v in (*self.gains.values(), *self.dmax.values(),
                                                        self.deadband_fraction)):
            raise ValueError("gains, dmax and deadband_fraction must be finite and >= 0")
        self._thr = {k: self.deadband_fraction * self.dmax[k] for k in DIRECTIONS}
        self.metadata = dict(metadata or {})

    @classmethod
    def from_arrays(cls, table: ChannelTable, *, baseline_pw_us=None, **arrays):
        """Build from plain arrays (W1, b1, W2, b2, x_min, x_max, y_min, y_max, ...) and a channel table."""
        return cls(channels=cls._table_channels(table, baseline_pw_us), **arrays)

    @classmethod
    def from_ann(cls, ann, table: ChannelTable, *, gains=None, dmax=None, deadband_fraction=0.15,
                 baseline_pw_us=None, metadata=None):
        """Export a trained :class:`posturemap.feedback.ann.AnnMap` (its outputs name the channels it drives)."""
        meta = {"ann_metadata": ann.to_dict()["metadata"] if hasattr(ann, "to_dict") else {}, **(metadata or {})}
        if meta["ann_metadata"].get("model_hash") and "model_hash" not in meta:
            meta["model_hash"] = meta["ann_metadata"]["model_hash"]
        return cls(ann.W1, ann.b1, ann.W2, ann.b2, ann.x_min, ann.x_max, ann.y_min, ann.y_max,
                   cls._table_channels(table, baseline_pw_us), output_channels=ann.output_names, gains=gains,
                   dmax=dmax, deadband_fraction=deadband_fraction, polygon=getattr(ann, "polygon", None),
                   metadata=meta)

    def _controller_payload(self):
        return {"inputs": ["acc_ap", "acc_ml"], "hidden": int(self.W1.shape[0]),
                "W1": self.W1.tolist(), "b1": self.b1.tolist(), "W2": self.W2.tolist(), "b2": self.b2.tolist(),
                "x_min": self.x_min.tolist(), "x_max": self.x_max.tolist(), "y_min": self.y_min.tolist(),
                "y_max": self.y_max.tolist(), "output_channels": list(self.output_channels),
                "gains": dict(self.gains), "dmax": dict(self.dmax), "deadband_fraction": self.deadband_fraction,
                "polygon": None if self.polygon is None else self.polygon.tolist()}

    @classmethod
    def _from_controller(cls, c, channels, metadata):
        keys = ("W1", "b1", "W2", "b2", "x_min", "x_max", "y_min", "y_max", "output_channels", "gains", "dmax",
                "deadband_fraction", "polygon")
        return cls(channels=channels, metadata=metadata, **{k: c[k] for k in keys})


_KINDS = {k.kind: k for k in (PostureFollowerExport, AccelFeedbackExport)}


def from_payload(payload: dict):
    """The export of a payload (:meth:`_Export.to_payload`'s dict), refusing another schema, version or kind."""
    if not isinstance(payload, dict) or payload.get("schema") != SCHEMA:
        raise ExportFileError(f"schema is {payload.get('schema') if isinstance(payload, dict) else None!r}, "
                              f"expected {SCHEMA!r}")
    if type(payload.get("schema_version")) is not int or payload["schema_version"] != SCHEMA_VERSION:
        raise ExportFileError(f"unsupported schema_version {payload.get('schema_version')!r}; "
                              f"supported: [{SCHEMA_VERSION}]")
    if payload.get("kind") not in _KINDS:
        raise ExportFileError(f"unknown controller kind {payload.get('kind')!r}; known: {sorted(_KINDS)}")
    try:
        ch = payload["channels"]
        channels = tuple([c[k] for c in ch] for k in ("name", "pw_min_us", "pw_max_us", "threshold_us",
                                                      "saturation_us", "baseline_us"))
        return _KINDS[payload["kind"]]._from_controller(payload["controller"], channels, payload.get("metadata"))
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        raise ExportFileError(f"malformed {payload['kind']} export: {exc!r}") from exc


def save_export(export, path) -> str:
    """Write the export as checksummed JSON (atomically); returns the checksum."""
    return write_checksummed_json(path, export.to_payload())


def load_export(path, *, expected_model_hash: str | None, expected_kind=None,
                expected_table: ChannelTable | None = None):
    """Read :func:`save_export`'s file, verifying schema, checksum, shapes, the body model it was made for
    (``expected_model_hash``: the hash of the model it is used with; None only to inspect a file) and
    (optionally) kind and channels."""
    payload = read_checksummed_json(path, schema=SCHEMA, versions=(SCHEMA_VERSION,), error=ExportFileError,
                                    what="export")
    try:
        export = from_payload(payload)
    except ExportFileError as exc:
        raise ExportFileError(f"{path}: {exc}") from None
    if expected_model_hash is not None and export.model_hash != expected_model_hash:
        raise ExportFileError(f"{path}: this {export.kind} export was made for model {export.model_hash!r}, not for "
                              f"model {expected_model_hash!r} it is used with (export it again for this model)")
    if expected_kind is not None and export.kind != expected_kind:
        raise ExportFileError(f"{path}: controller kind is {export.kind!r}, expected {expected_kind!r}")
    if expected_table is not None and not export.matches_table(expected_table):
        raise ExportFileError(f"{path}: exported for channels {export.channel_names} with other limits than the "
                              f"expected table {expected_table.names}")
    return export


