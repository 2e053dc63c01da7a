"""Reading an OpenSim model file (``.osim``, format 4.0: gait2392 and its scaled descendants) without OpenSim.

:func:`read_osim` parses the file's bodies (mass, centre of mass, inertia), joints (``CustomJoint`` and
``WeldJoint``: offset frames and the spatial transform of six axes, each a function of the coordinates),
coordinates (default, range, locked) and muscles (maximum isometric force, optimal fibre length, tendon slack
length, pennation at optimal fibre length and the path points with their kinds) into dataclasses;
:meth:`OsimModel.body_placements` and :meth:`OsimModel.center_of_mass` evaluate the body tree at given
coordinates (OpenSim's ``CustomJoint``: body-fixed rotations about axes 1-3, then translations along
axes 4-6 in the parent offset frame; ``SimmSpline`` functions as OpenSim evaluates them, :func:`simm_spline`).

What cannot be represented is named, never silently changed: :meth:`OsimModel.unsupported` lists every joint
type, transform function, path-point kind and wrap object the reader does not evaluate, and
:func:`read_osim` raises :class:`OsimImportError` naming the first ones unless ``allow_unsupported``.
This is the first step of importing a subject from OpenSim (issue 34, item 1); building the posturemap
standing body from it is not done here.
"""

from __future__ import annotations

import dataclasses
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from ..infra.errors import PosturemapError

SUPPORTED_JOINTS = ("CustomJoint", "WeldJoint")
SUPPORTED_FUNCTIONS = ("Constant", "LinearFunction", "SimmSpline", "NaturalCubicSpline", "MultiplierFunction")
PATH_POINT_KINDS = {"PathPoint": "fixed", "ConditionalPathPoint": "conditional", "MovingPathPoint": "moving"}
MUSCLE_TYPES = ("Thelen2003Muscle", "Millard2012EquilibriumMuscle", "DeGrooteFregly2016Muscle")


class OsimImportError(PosturemapError, ValueError):
    """An OpenSim model posturemap cannot read or represent; the message names the element."""


@dataclasses.dataclass(frozen=True)
class Function:
    """One transform-axis function of its coordinates: ``kind`` and its data (see :meth:`value`)."""
    kind: str
    data: tuple = ()                 # Constant: (value,); Linear: (slope, intercept); SimmSpline: simm_spline's
                                     # coefficients; NaturalCubicSpline: (x, y)
    scale: float = 1.0               # MultiplierFunction's scale (the inner function in ``inner``)
    inner: Function | None = None

    def value(self, x: float) -> float:
        if self.kind == "Constant":
            return float(self.data[0])
        if self.kind == "LinearFunction":
            return float(self.data[0] * x + self.data[1])
        if self.kind == "SimmSpline":
            return simm_spline_value(self.data, x)
        if self.kind == "NaturalCubicSpline":
            return float(natural_cubic_spline(np.asarray(self.data[0]), np.asarray(self.data[1]), x))
        if self.kind == "MultiplierFunction":
            return self.scale * self.inner.value(x)
        raise OsimImportError(f"transform function {self.kind} is not evaluated by posturemap")


def simm_spline(xk, yk) -> tuple:
    """OpenSim's ``SimmSpline`` of the knots (xk, yk): the cubic spline of Forsythe, Malcolm & Moler (1977,
    Computer Methods for Mathematical Computations, routine SPLINE), whose end conditions match the third
    derivatives of the cubics through the first and last four knots (two knots: a line; three: the FMM rule
    as OpenSim applies it).  Returns (x, y, b, c, d): y_i + dx (b_i + dx (c_i + dx d_i)) on [x_i, x_i+1], the
    line of slope b at either end beyond the knots (tested equal to OpenSim's ``calcValue``)."""
    x, y = np.asarray(xk, dtype=float), np.asarray(yk, dtype=float)
    n = len(x)
    if n < 2 or len(y) != n or np.any(np.diff(x) <= 0):
        raise OsimImportError(f"a SimmSpline needs >= 2 knots of increasing x, got x = {list(x)}")
    b, c, d = np.zeros(n), np.zeros(n), np.zeros(n)
    if n == 2:
        b[:] = (y[1] - y[0]) / (x[1] - x[0])
        return x, y, b, c, d
    m = n - 1
    d[0] = x[1] - x[0]
    c[1] = (y[1] - y[0]) / d[0]
    for i in range(1, m):
        d[i] = x[i + 1] - x[i]
        b[i] = 2.0 * (d[i - 1] + d[i])
        c[i + 1] = (y[i + 1] - y[i]) / d[i]
        c[i] = c[i + 1] - c[i]
    b[0], b[m], c[0], c[m] = -d[0], -d[n - 2], 0.0, 0.0
    if n > 3:
        c[0] = (c[2] / (x[3] - x[1]) - c[1] / (x[2] - x[0])) * d[0] ** 2 / (x[3] - x[0])
        c[m] = -(c[n - 2] / (x[m] - x[n - 3]) - c[n - 3] / (x[n - 2] - x[n - 4])) * d[n - 2] ** 2 / (x[m] - x[n - 4])
    for i in range(1, n):                  # forward elimination
        t = d[i - 1] / b[i - 1]
        b[i] -= t * d[i - 1]
        c[i] -= t * c[i - 1]
    c[m] /= b[m]
    for i in range(n - 2, -1, -1):         # back substitution
        c[i] = (c[i] - d[i] * c[i + 1]) / b[i]
    b[m] = (y[m] - y[n - 2]) / d[n - 2] + d[n - 2] * (c[n - 2] + 2.0 * c[m])
    for i in range(m):
        b[i] = (y[i + 1] - y[i]) / d[i] - d[i] * (c[i + 1] + 2.0 * c[i])
        d[i] = (c[i + 1] - c[i]) / d[i]
        c[i] = 3.0 * c[i]
    c[m], d[m] = 3.0 * c[m], d[n - 2]
    return x, y, b, c, d


def simm_spline_value(coefficients: tuple, v: float) -> float:
    """The value at ``v`` of a spline of :func:`simm_spline`."""
    x, y, b, c, d = coefficients
    if v < x[0]:
        return float(y[0] + (v - x[0]) * b[0])
    if v > x[-1]:
        return float(y[-1] + (v - x[-1]) * b[-1])
    i = int(min(max(np.searchsorted(x, v) - 1, 0), len(x) - 2))
    dx = v - x[i]
    return float(y[i] + dx * (b[i] + dx * (c[i] + dx * d[i])))


def natural_cubic_spline(xk: np.ndarray, yk: np.ndarray, x: float) -> float:
    """The natural cubic spline through (xk, yk) at ``x`` (linear beyond the ends, as OpenSim's splines)."""
    n = len(xk)
    if n < 2:
        return float(yk[0])
    if n == 2:
        return float(np.interp(x, xk, yk, left=None, right=None))
    h = np.diff(xk)
    A = np.zeros((n, n))
    r = np.zeros(n)
    A[0, 0] = A[-1, -1] = 1.0
    for i in range(1, n - 1):
        A[i, i - 1], A[i, i], A[i, i + 1] = h[i - 1], 2 * (h[i - 1] + h[i]), h[i]
        r[i] = 3 * ((yk[i + 1] - yk[i]) / h[i] - (yk[i] - yk[i - 1]) / h[i - 1])
    c = np.linalg.solve(A, r)
    b = (yk[1:] - yk[:-1]) / h - h * (2 * c[:-1] + c[1:]) / 3
    d = (c[1:] - c[:-1]) / (3 * h)
    if x <= xk[0]:
        return float(yk[0] + b[0] * (x - xk[0]))
    if x >= xk[-1]:
        slope = b[-1] + 2 * c[-2] * h[-1] + 3 * d[-1] * h[-1] ** 2
        return float(yk[-1] + slope * (x - xk[-1]))
    i = int(np.clip(np.searchsorted(xk, x) - 1, 0, n - 2))
    dx = x - xk[i]
    return float(yk[i] + b[i] * dx + c[i] * dx ** 2 + d[i] * dx ** 3)


@dataclasses.dataclass(frozen=True)
class Body:
    name: str
    mass: float                      # kg
    mass_center: np.ndarray          # (3,) m, body frame
    inertia: np.ndarray              # (6,) kg m^2 about the mass centre: xx yy zz xy xz yz


@dataclasses.dataclass(frozen=True)
class Coordinate:
    name: str
    default: float                   # rad or m
    range: tuple                     # (min, max)
    locked: bool


@dataclasses.dataclass(frozen=True)
class TransformAxis:
    name: str                        # rotation1-3, translation1-3
    coordinates: tuple
    axis: np.ndarray                 # (3,) unit
    function: Function


@dataclasses.dataclass(frozen=True)
class Joint:
    name: str
    kind: str
    parent: str                      # body name ("ground" for the ground)
    child: str
    parent_offset: np.ndarray        # (4, 4) the parent offset frame in the parent body
    child_offset: np.ndarray         # (4, 4) the child offset frame in the child body
    axes: tuple                      # six TransformAxis (CustomJoint), () (WeldJoint)
    coordinates: tuple               # names


@dataclasses.dataclass(frozen=True)
class PathPoint:
    """A path point in ``body``: fixed; conditional (on the path while ``coordinate`` is within ``range``); or
    moving (its x, y, z in the body are ``functions`` of ``coordinates``, one each)."""
    name: str
    kind: str                        # "fixed", "conditional", "moving"
    body: str
    location: np.ndarray             # (3,) m in the body (unused by moving points)
    coordinate: str = ""             # conditional
    range: tuple = ()                # conditional: (min, max)
    coordinates: tuple = ()          # moving: x, y, z coordinate names
    functions: tuple = ()            # moving: x, y, z Functions

    def active(self, values: dict) -> bool:
        if self.kind != "conditional":
            return True
        return self.range[0] <= values[self.coordinate] <= self.range[1]

    def local(self, values: dict) -> np.ndarray:
        """The point in its body's frame (m) at the coordinate ``values``."""
        if self.kind != "moving":
            return self.location
        return np.array([f.value(values[c]) for f, c in zip(self.functions, self.coordinates)])


@dataclasses.dataclass(frozen=True)
class Muscle:
    name: str
    kind: str
    max_isometric_force: float       # N
    optimal_fiber_length: float      # m
    tendon_slack_length: float       # m
    pennation_angle_at_optimal: float  # rad
    points: tuple
    wraps: tuple                     # names of the wrap objects its path uses


@dataclasses.dataclass(frozen=True)
class OsimModel:
    name: str
    source: Path
    bodies: dict
    joints: dict                     # by child body
    coordinates: dict
    muscles: dict
    wrap_objects: dict               # name -> (kind, body)
    other: tuple                     # names of elements of kinds the reader does not know (kind:name)

    @property
    def total_mass(self) -> float:
        return float(sum(b.mass for b in self.bodies.values()))

    def unsupported(self) -> list[str]:
        """Every element posturemap cannot represent as read, each as '<kind> <name>: why'."""
        out = [f"{j.kind} {j.name}: joint type not supported ({', '.join(SUPPORTED_JOINTS)} are)"
               for j in self.joints.values() if j.kind not in SUPPORTED_JOINTS]
        for j in self.joints.values():
            for a in j.axes:
                f = a.function
                if f.kind not in SUPPORTED_FUNCTIONS or (f.kind == "MultiplierFunction" and (
                        f.inner is None or f.inner.kind not in SUPPORTED_FUNCTIONS)):
                    out.append(f"{f.kind} in {j.name}/{a.name}: transform function not supported")
                if len(a.coordinates) > 1:
                    out.append(f"TransformAxis {j.name}/{a.name}: a function of {len(a.coordinates)} coordinates")
        for m in self.muscles.values():
            out += [f"MovingPathPoint {m.name}/{p.name}: location function {f.kind} not supported"
                    for p in m.points if p.kind == "moving" for f in p.functions if f.kind not in SUPPORTED_FUNCTIONS]
            out += [f"wrap object {w} on {m.name}'s path: wrapping is not represented" for w in m.wraps]
        out += [f"{o}: element not read" for o in self.other]
        return out

    # --- kinematics ---------------------------------------------------------------------------
    def body_placements(self, q: dict | None = None) -> dict:
        """Each body's placement in the ground frame (4 x 4) with the coordinates ``q`` (name -> value;
        the others at their defaults)."""
        values = self.values(q)
        out = {"ground": np.eye(4)}
        pending = dict(self.joints)
        while pending:
            ready = [b for b, j in pending.items() if j.parent in out]
            if not ready:
                raise OsimImportError(f"{self.source}: bodies {sorted(pending)} are not connected to the ground")
            for b in ready:
                j = pending.pop(b)
                out[b] = out[j.parent] @ j.parent_offset @ _joint_transform(j, values) @ np.linalg.inv(j.child_offset)
        return out

    def values(self, q: dict | None = None) -> dict:
        """Every coordinate's value: ``q`` where given, else its default."""
        return {n: c.default for n, c in self.coordinates.items()} | dict(q or {})

    def muscle_length(self, name: str, q: dict | None = None, placements: dict | None = None) -> float:
        """Musculotendon path length (m) of muscle ``name``: straight lines between its active points."""
        values = self.values(q)
        X = self.body_placements(values) if placements is None else placements
        pts = [X[p.body][:3, :3] @ p.local(values) + X[p.body][:3, 3] for p in self.muscles[name].points
               if p.active(values)]
        return float(sum(np.linalg.norm(b - a) for a, b in zip(pts, pts[1:])))

    def moment_arms(self, q: dict | None, coordinates, muscles=None, step: float = 1e-6) -> dict:
        """muscle -> coordinate -> -dl/dq (m per rad; OpenSim's sign) by central differences of ``step``, for
        ``muscles`` (default all) about each of ``coordinates``."""
        values = self.values(q)
        names = list(self.muscles) if muscles is None else list(muscles)
        out = {n: {} for n in names}
        for c in coordinates:
            lo, hi = dict(values), dict(values)
            lo[c] -= step
            hi[c] += step
            X_lo, X_hi = self.body_placements(lo), self.body_placements(hi)
            for n in names:
                out[n][c] = -(self.muscle_length(n, hi, X_hi) - self.muscle_length(n, lo, X_lo)) / (2 * step)
        return out

    def center_of_mass(self, q: dict | None = None) -> np.ndarray:
        """Whole-body centre of mass (m, ground frame) with the coordinates ``q``."""
        X = self.body_placements(q)
        s = sum(b.mass * (X[n][:3, :3] @ b.mass_center + X[n][:3, 3]) for n, b in self.bodies.items())
        return s / self.total_mass


def _rotation(axis, angle) -> np.ndarray:
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def _joint_transform(j: Joint, values: dict) -> np.ndarray:
    """The child offset frame in the parent offset frame (SpatialTransform of a CustomJoint)."""
    T = np.eye(4)
    if not j.axes:
        return T
    R, p = np.eye(3), np.zeros(3)
    for a in j.axes:
        x = values[a.coordinates[0]] if a.coordinates else 0.0
        v = a.function.value(x)
        if a.name.startswith("rotation"):
            R = R @ _rotation(a.axis, v)        # body-fixed sequence
        else:
            p = p + v * np.asarray(a.axis) / np.linalg.norm(a.axis)
    T[:3, :3], T[:3, 3] = R, p
    return T


# --- parsing -------------------------------------------------------------------------------------

def _vec(el, tag, n=3) -> np.ndarray:
    node = el.find(tag)
    if node is None or node.text is None:
        return np.zeros(n)
    return np.array([float(s) for s in node.text.split()], dtype=float)


def _offset(frame_el) -> np.ndarray:
    """A PhysicalOffsetFrame's placement in its parent: translation, then x-y-z body-fixed orientation."""
    T = np.eye(4)
    r = _vec(frame_el, "orientation")
    T[:3, :3] = _rotation([1, 0, 0], r[0]) @ _rotation([0, 1, 0], r[1]) @ _rotation([0, 0, 1], r[2])
    T[:3, 3] = _vec(frame_el, "translation")
    return T


def _function(el) -> Function:
    kind = el.tag
    if kind == "Constant":
        return Function(kind, (float(el.findtext("value", "0")),))
    if kind == "LinearFunction":
        c = [float(s) for s in el.findtext("coefficients", "1 0").split()]
        return Function(kind, (c[0], c[1]))
    if kind in ("SimmSpline", "NaturalCubicSpline"):
        x = tuple(float(s) for s in el.findtext("x", "").split())
        y = tuple(float(s) for s in el.findtext("y", "").split())
        return Function(kind, simm_spline(x, y) if kind == "SimmSpline" else (x, y))
    if kind == "MultiplierFunction":
        inner = next((c for c in el.find("function") or [] if isinstance(c.tag, str)), None)
        return Function(kind, (), float(el.findtext("scale", "1")), _function(inner) if inner is not None else None)
    return Function(kind)


def _body_of(socket: str) -> str:
    return socket.rstrip("/").split("/")[-1] if socket else ""


def _joint_side(joint_el, frames: dict, socket: str) -> tuple[str, np.ndarray]:
    """(body, offset frame in it) of a joint's parent or child socket: one of its own offset frames, or a body."""
    name = joint_el.findtext(socket, "")
    f = frames.get(name)
    if f is not None:
        return _body_of(f.findtext("socket_parent", "")), _offset(f)
    return _body_of(name), np.eye(4)


def read_osim(path, *, allow_unsupported: bool = False) -> OsimModel:
    """Parse ``path`` (see the module docstring); refuses (naming them) the elements it cannot represent unless
    ``allow_unsupported`` (then :meth:`OsimModel.unsupported` lists them)."""
    path = Path(path)
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError) as exc:
        raise OsimImportError(f"{path}: not a readable OpenSim model ({exc})") from exc
    model = root.find("Model")
    if model is None or not str(root.get("Version", "")).startswith("4"):
        raise OsimImportError(f"{path}: not an OpenSim 4 model file (OpenSimDocument Version 4xxxx with a Model); "
                              "open and save it in OpenSim 4 first")
    bodies = {}
    for b in model.iterfind("BodySet/objects/Body"):
        inertia = _vec(b, "inertia", 6)
        bodies[b.get("name")] = Body(b.get("name"), float(b.findtext("mass", "0")), _vec(b, "mass_center"), inertia)
    joints, coords, other = {}, {}, []
    for j in model.find("JointSet/objects") if model.find("JointSet/objects") is not None else []:
        frames = {f.get("name"): f for f in j.iterfind("frames/PhysicalOffsetFrame")}

        (parent, p_off), (child, c_off) = (_joint_side(j, frames, s) for s in ("socket_parent_frame",
                                                                                "socket_child_frame"))
        names = []
        for c in j.iterfind("coordinates/Coordinate"):
            rng = tuple(float(s) for s in c.findtext("range", "0 0").split())
            coords[c.get("name")] = Coordinate(c.get("name"), float(c.findtext("default_value", "0")), rng,
                                               c.findtext("locked", "false").strip() == "true")
            names.append(c.get("name"))
        axes = []
        for a in j.iterfind("SpatialTransform/TransformAxis"):
            fn = next((c for c in a if c.tag not in ("coordinates", "axis") and isinstance(c.tag, str)), None)
            axes.append(TransformAxis(a.get("name"), tuple((a.findtext("coordinates") or "").split()),
                                      _vec(a, "axis"), _function(fn) if fn is not None else Function("Constant", (0.0,))))
        joints[child] = Joint(j.get("name"), j.tag, parent, child, p_off, c_off, tuple(axes), tuple(names))
    muscles = {}
    forces = model.find("ForceSet/objects")
    for m in forces if forces is not None else []:
        if m.tag not in MUSCLE_TYPES:
            if "Muscle" in m.tag:
                other.append(f"{m.tag} {m.get('name')}")
            continue
        pts = []
        for p in m.find("GeometryPath/PathPointSet/objects") or []:
            kind = PATH_POINT_KINDS.get(p.tag)
            if kind is None:
                other.append(f"{p.tag} {m.get('name')}/{p.get('name')}")
                continue
            body = _body_of(p.findtext("socket_parent_frame", ""))
            if kind == "conditional":
                rng = tuple(float(v) for v in p.findtext("range", "0 0").split())
                pts.append(PathPoint(p.get("name"), kind, body, _vec(p, "location"),
                                     _body_of(p.findtext("socket_coordinate", "")), rng))
            elif kind == "moving":
                fns = []
                for axis in "xyz":
                    fel = next((c for c in p.find(f"{axis}_location") or [] if isinstance(c.tag, str)), None)
                    fns.append(_function(fel) if fel is not None else Function("Constant", (0.0,)))
                pts.append(PathPoint(p.get("name"), kind, body, np.zeros(3), coordinates=tuple(
                    _body_of(p.findtext(f"socket_{axis}_coordinate", "")) for axis in "xyz"), functions=tuple(fns)))
            else:
                pts.append(PathPoint(p.get("name"), kind, body, _vec(p, "location")))
        wraps = tuple(w.findtext("wrap_object", "") for w in m.iterfind("GeometryPath/PathWrapSet/objects/PathWrap"))
        muscles[m.get("name")] = Muscle(m.get("name"), m.tag, float(m.findtext("max_isometric_force")),
                                        float(m.findtext("optimal_fiber_length")),
                                        float(m.findtext("tendon_slack_length")),
                                        float(m.findtext("pennation_angle_at_optimal", "0")), tuple(pts), wraps)
    wrap_objects = {w.get("name"): (w.tag, b.get("name"))
                    for b in model.iterfind("BodySet/objects/Body") for w in b.iterfind("WrapObjectSet/objects/*")}
    out = OsimModel(model.get("name", path.stem), path, bodies, joints, coords, muscles, wrap_objects, tuple(other))
    problems = out.unsupported()
    if problems and not allow_unsupported:
        more = f" (and {len(problems) - 3} more)" if len(problems) > 3 else ""
        raise OsimImportError(f"{path}: cannot represent " + "; ".join(problems[:3]) + more)
    return out


__all__ = ["Body", "Coordinate", "Function", "Joint", "Muscle", "OsimImportError", "OsimModel", "PathPoint",
           "TransformAxis", "natural_cubic_spline", "read_osim", "simm_spline", "simm_spline_value"]
