"""The posture-shift protocol of seed 002 ("Testing Controller Performance", Figures 3 and 6-10).

Each run lasts 30 s: 5 s stabilisation at the neutral posture, a 6-s linear
ramp of the commanded CoM to the target, an 8-s dwell, a 6-s ramp back and
5 s of stabilisation.  Five targets (Figure 3; all movements start from the
neutral posture): 10 cm forward, 10 cm left, 10 cm right, and the left- and
right-forward diagonals.  The seed says the targets were "10 cm at the
left-forward and right-forward diagonal locations"; we read the 10 cm as the
distance from neutral along the diagonal (7.07 cm forward and 7.07 cm to the
side), so all five targets lie on one 10-cm circle; ``diagonal="square"``
puts them at 10 cm in each axis instead.

Conditions: upper limbs alone (:class:`~posturemap.controllers.NoStimulation`),
baseline stimulation (the static activations of the neutral posture, held),
posture follower (the CoM -> activation map).  The upper-limb command follows
the commanded CoM through the CoM -> posture map
(:class:`posturemap.upper_limb.ShoulderPath`).

Metrics (Eq. 15).  Upper-limb effort at time t = the sum over the two
shoulders of the Euclidean norm of the 3-D shoulder force, plus the hand force
|M| / d the walker's torso moment M needs at the shoulder-to-handle lever d
(:mod:`posturemap.simulation.walker`; our addition: the seed's shoulder forces
alone cannot hold the trunk's pitch); the mean effort is
its integral over 0.25 s <= t <= 30 s divided by the interval (the forces are
held between the 5-ms updates, so the integral is exact).  Percent difference
between a reference condition and another: (E_ref - E_co) / E_ref * 100 (> 0:
the other condition needs less effort).  Over the five shifts it is averaged two ways, both reported
and labelled (:func:`eq15_means`): the mean of the per-shift percentages (as seed 002's Figure 10) and
the percentage of the mean efforts.  CoM tracking error: RMS over the same
window of the horizontal distance between the actual and commanded CoM.
"""

from __future__ import annotations

from pathlib import Path
import dataclasses
import enum

import numpy as np

from .simulator import SimulationConfig, SimulationResult, Simulator, effort_series
from .upper_limb import ShoulderPath, UpperLimbGains, UpperLimbPD
from ..control.base import BaselineStimulation, NoStimulation, PostureFollower
from ..infra.memo import ProcessCache
from ..infra.artifacts import read_verified_json, require_model
from ..model.standing import human_model, human_model_hash
from ..muscles.activation_map import seed002_muscles
from ..muscles.hill import SEED002_MUSCLES
from ..posture.joint_map import ChainCloser
from ..posture.polymap import load_map
from ..posture.solver import neutral_posture


CONDITIONS = ("ul_alone", "baseline", "posture_follower")
CONDITION_LABELS = {"ul_alone": "UL effort alone", "baseline": "baseline stimulation",
                    "posture_follower": "posture follower"}
TARGETS = ("forward", "left", "left_diagonal", "right", "right_diagonal")
# target -> the target it is the mirror image of (about the sagittal plane): on a mirror-symmetric body
# (``HumanModel.has_mirror``) with the same gains on both shoulders, its run is that run mirrored
MIRROR_IMAGES = {"right": "left", "right_diagonal": "left_diagonal"}
TARGET_LABELS = {"forward": "FW", "left": "LE", "left_diagonal": "LD", "right": "RI", "right_diagonal": "RD"}
_DIRECTIONS = {"forward": (1.0, 0.0), "left": (0.0, 1.0), "right": (0.0, -1.0),
               "left_diagonal": (1.0, 1.0), "right_diagonal": (1.0, -1.0)}
PAIRS = (("ul_alone", "baseline"), ("ul_alone", "posture_follower"), ("baseline", "posture_follower"))
# Beyond the seed (OUR VARIANT, reported beside the seed's three conditions, not used by the gain search): the
# posture follower with seed 000's standing minima -- its clinically set minimum stimulation of the
# quadriceps, hamstrings, gluteus maximus and erector spinae (seed 000, Methods A), here those muscles'
# baseline activations -- so that the follower never switches the support muscles off (measured: at the
# forward target the map turns vastus lateralis off, 0.00 against baseline's 0.57, and the knee buckles).
VARIANT_CONDITIONS = ("posture_follower_standing_minimum",)
STANDING_MINIMUM_MUSCLES = ("vaslat", "semimem", "glmax", "ercspn")   # seed 000: QU, HS, GM, ES (implanted)
CONDITION_LABELS["posture_follower_standing_minimum"] = "posture follower + standing minima (ours)"
VARIANT_PAIRS = (("ul_alone", "posture_follower_standing_minimum"), ("baseline", "posture_follower_standing_minimum"))
SUMMARY_SCHEMA = "posturemap.protocol"


@dataclasses.dataclass(frozen=True)
class ShiftTiming:
    stabilise: float = 5.0
    ramp: float = 6.0
    dwell: float = 8.0
    ramp_back: float = 6.0
    stabilise_end: float = 5.0

    def __post_init__(self):
        for f in dataclasses.fields(ShiftTiming):      # the durations (a subclass may add other fields)
            v = getattr(self, f.name)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"{f.name} must be >= 0 s, got {v}")
        if self.ramp <= 0 or self.ramp_back <= 0:
            raise ValueError("ramps must last > 0 s")

    @property
    def duration(self) -> float:
        return self.stabilise + self.ramp + self.dwell + self.ramp_back + self.stabilise_end

    def path_parameter(self, t) -> np.ndarray:
        """s(t) in [0, 1]: 0 at neutral, 1 at the target (linear ramps)."""
        t = np.asarray(t, dtype=float)
        t1 = self.stabilise
        t2 = t1 + self.ramp
        t3 = t2 + self.dwell
        t4 = t3 + self.ramp_back
        return np.interp(t, [0.0, t1, t2, t3, t4, max(t4, self.duration) + 1.0], [0, 0, 1, 1, 0, 0])


def target_offset(target: str, amplitude: float = 0.10, diagonal: str = "radius") -> np.ndarray:
    """CoM offset (x anterior, y left; m) of a target from neutral."""
    if target not in _DIRECTIONS:
        raise ValueError(f"unknown target {target!r}; targets: {', '.join(TARGETS)}")
    if diagonal not in ("radius", "square"):
        raise ValueError(f"diagonal must be 'radius' or 'square', got {diagonal!r}")
    d = np.array(_DIRECTIONS[target])
    if diagonal == "radius":
        d = d / np.linalg.norm(d)
    return amplitude * d


class ShiftCommand:
    """Commanded CoM and shoulder positions of one shift (see module docstring)."""
    def __init__(self, com_start, offset, timing: ShiftTiming, shoulder_path: ShoulderPath, name: str = ""):
        self.com_start = np.asarray(com_start, dtype=float)[:2]
        self.offset = np.asarray(offset, dtype=float)
        self.timing = timing
        self.path = shoulder_path
        self.name = name

    def com(self, t) -> np.ndarray:
        return self.com_start + float(self.timing.path_parameter(t)) * self.offset

    def shoulders(self, t) -> np.ndarray:
        return self.path(float(self.timing.path_parameter(t)))

    def batch(self, times):
        s = self.timing.path_parameter(times)
        com = self.com_start[None] + s[:, None] * self.offset[None]
        sh = self.path.batch(s)
        return com, sh

    def torso_pitches(self, times) -> np.ndarray:
        """Commanded torso pitch (rad) at each time: the commanded posture's (:meth:`ShoulderPath.torso_pitch`)."""
        return self.path.torso_pitch(self.timing.path_parameter(times))

    def describe(self) -> dict:
        return {"kind": "shift", "target": self.name, "com_start": self.com_start.tolist(),
                "offset": self.offset.tolist(), "timing": dataclasses.asdict(self.timing)}


# --- metrics (Eq. 15) ---------------------------------------------------------------------------

def mean_effort(t, shoulder_forces, window=(0.25, 30.0), torso_moments=None, lever_arm: float | None = None) -> float:
    """Mean upper-limb effort over ``window`` of sampled shoulder forces (n, 2, 3), held between samples.

    Effort = sum over the shoulders of the Euclidean norm of the 3-D force + the walker's hand force
    |M| / d when ``torso_moments`` (n,) N m and the lever ``lever_arm`` d (m) are given
    (:func:`~posturemap.simulation.simulator.effort_series`).  The value at t_i holds on
    [t_i, t_{i+1}); the last sample holds to the end of the window.
    """
    t = np.asarray(t, dtype=float)
    f = np.asarray(shoulder_forces, dtype=float)
    if t.ndim != 1 or f.shape != (t.size, 2, 3):
        raise ValueError(f"need times (n,) and forces (n, 2, 3), got {t.shape} and {f.shape}")
    if t.size == 0 or np.any(np.diff(t) <= 0):
        raise ValueError("times must be increasing and non-empty")
    w0, w1 = (float(x) for x in window)
    if not w0 < w1:
        raise ValueError(f"window must be (start, end) with start < end, got {window}")
    e = effort_series(f, torso_moments, lever_arm)
    ends = np.append(t[1:], max(t[-1], w1))
    overlap = np.clip(np.minimum(ends, w1) - np.maximum(t, w0), 0.0, None)
    if overlap.sum() <= 0:
        raise ValueError(f"the samples do not cover the window {window}")
    return float(np.sum(e * overlap) / overlap.sum())


def percent_difference(reference_effort: float, other_effort: float) -> float:
    """Eq. 15: (E_ref - E_other) / E_ref * 100."""
    e_ref, e_co = float(reference_effort), float(other_effort)
    if not (np.isfinite(e_ref) and np.isfinite(e_co)):
        raise ValueError(f"efforts must be finite, got {e_ref} and {e_co}")
    if e_ref <= 0:
        raise ValueError(f"the reference effort must be > 0 N, got {e_ref}")
    return (e_ref - e_co) / e_ref * 100.0


class Eq15Mean(enum.StrEnum):
    """The two ways to average Eq. 15 over the shifts; both are reported, each under its own name."""
    OF_PERCENTAGES = "mean_of_shift_percentages"   # mean over the shifts of each shift's Eq. 15 (seed 002, Fig. 10)
    OF_EFFORTS = "percent_of_mean_efforts"         # Eq. 15 of the shifts' mean efforts


EQ15_MEAN_LABELS = {Eq15Mean.OF_PERCENTAGES: "mean of the per-shift percentages (as seed 002's Figure 10)",
                    Eq15Mean.OF_EFFORTS: "percentage of the mean efforts (Eq. 15 of the five shifts' mean efforts)"}


@dataclasses.dataclass(frozen=True)
class Eq15Means:
    """Eq. 15 of one pair of conditions averaged over shifts, both ways (:class:`Eq15Mean`).

    The mean of percentages weighs every shift alike; the percentage of the means weighs each shift by its
    reference effort, so a shift where one controller fails (a large effort) moves the two differently."""
    reference: str
    other: str
    targets: tuple
    reference_mean_effort_N: float
    other_mean_effort_N: float
    mean_of_shift_percentages: float
    percent_of_mean_efforts: float

    def value(self, kind: Eq15Mean) -> float:
        return self.mean_of_shift_percentages if Eq15Mean(kind) is Eq15Mean.OF_PERCENTAGES else self.percent_of_mean_efforts

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["targets"] = list(self.targets)
        d["labels"] = {str(k): v for k, v in EQ15_MEAN_LABELS.items()}
        return d


def eq15_means(efforts: dict, reference: str, other: str, targets=TARGETS) -> Eq15Means:
    """Both means of Eq. 15 (:class:`Eq15Means`) of ``other`` against ``reference`` over the ``targets`` both have
    (``efforts`` {condition: {target: mean effort, N}})."""
    common = tuple(t for t in targets if t in efforts.get(reference, {}) and t in efforts.get(other, {}))
    if not common:
        raise ValueError(f"no shift has efforts for both {reference!r} and {other!r}")
    ref = np.array([efforts[reference][t] for t in common], dtype=float)
    oth = np.array([efforts[other][t] for t in common], dtype=float)
    per_shift = [percent_difference(a, b) for a, b in zip(ref, oth)]
    return Eq15Means(reference, other, common, float(ref.mean()), float(oth.mean()), float(np.mean(per_shift)),
                     percent_difference(ref.mean(), oth.mean()))


def percent_difference_table(efforts: dict) -> list[dict]:
    """Eq. 15 for every (reference, other) pair of conditions and every target present, then the pair's two
    means over the shifts (:func:`eq15_means`), one row each, its ``target`` naming the mean
    (:class:`Eq15Mean`; the efforts of both rows are the shifts' mean efforts)."""
    rows = []
    for ref, other in PAIRS + VARIANT_PAIRS:
        if ref not in efforts or other not in efforts:
            continue
        for target in TARGETS:
            if target in efforts[ref] and target in efforts[other]:
                rows.append({"reference": ref, "other": other, "target": target,
                             "reference_effort_N": efforts[ref][target], "other_effort_N": efforts[other][target],
                             "percent_difference": percent_difference(efforts[ref][target], efforts[other][target])})
        if any(t in efforts[ref] and t in efforts[other] for t in TARGETS):
            m = eq15_means(efforts, ref, other)
            for kind in Eq15Mean:
                rows.append({"reference": ref, "other": other, "target": str(kind),
                             "reference_effort_N": m.reference_mean_effort_N, "other_effort_N": m.other_mean_effort_N,
                             "percent_difference": m.value(kind), "label": EQ15_MEAN_LABELS[kind]})
    return rows


def eq15_means_table(efforts: dict) -> dict:
    """{"<reference>/<other>": both means of Eq. 15 (:meth:`Eq15Means.to_dict`)} for every pair with efforts."""
    out = {}
    for ref, other in PAIRS + VARIANT_PAIRS:
        if any(t in efforts.get(ref, {}) and t in efforts.get(other, {}) for t in TARGETS):
            out[f"{ref}/{other}"] = eq15_means(efforts, ref, other).to_dict()
    return out


def tracking_error(result: SimulationResult, window=(0.25, 30.0)) -> dict:
    """RMS and maximum horizontal CoM tracking error over the window, m."""
    t = result.t
    sel = (t >= window[0]) & (t <= window[1])
    if not np.any(sel):
        raise ValueError("no samples in the window")
    d = np.linalg.norm(result.com[sel, :2] - result.com_command[sel], axis=1)
    return {"rms_m": float(np.sqrt(np.mean(d ** 2))), "max_m": float(d.max())}


def steady_effort(result: SimulationResult, t0: float, t1: float) -> float:
    """Mean effort (with the walker's hand-force term) over [t0, t1] (e.g. the last 3 s of the first stabilisation)."""
    return mean_effort(result.t, result.shoulder_forces, (t0, t1), result.torso_moments, result.walker_lever_arm)


# --- the experiment ---------------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class ProtocolSpec:
    """Everything a worker needs to rebuild the experiment (picklable)."""
    subject: str = "audu2014"
    joint_map_path: str = ""
    activation_map_path: str = ""
    baseline_activations: tuple = ()            # in SEED002_MUSCLES order
    amplitude: float = 0.10
    diagonal: str = "radius"
    timing: ShiftTiming = ShiftTiming()
    # a fall is an outcome of a run (reported in its metrics, penalised by the gain search), not a crash
    config: SimulationConfig = SimulationConfig(record_period=0.02, on_failure="stop")
    n_filter: float = 10.0
    shoulder_knots: int = 9

    def identity(self) -> dict:
        """What a cache key needs: every field but the map files' paths (their contents are hashed instead),
        so a results folder can move or be cloned elsewhere and keep its caches."""
        d = dataclasses.asdict(self)
        for name in ("joint_map_path", "activation_map_path"):
            d.pop(name)
        return d | {"config": self.config.to_dict()}

    def __post_init__(self):
        if abs(self.config.duration - self.timing.duration) > 1e-9:
            raise ValueError(f"simulation duration {self.config.duration} s differs from the protocol's "
                             f"{self.timing.duration} s")
        if not (0 < self.amplitude <= 0.3):
            raise ValueError(f"shift amplitude must be in (0, 0.3] m, got {self.amplitude}")
        target_offset("left_diagonal", self.amplitude, self.diagonal)


_CONTEXT = ProcessCache("posture-shift protocol context", maxsize=1)


class ProtocolContext:
    """Model, muscles, maps, shoulder paths and the simulator for one :class:`ProtocolSpec` (cached per process)."""
    def __init__(self, spec: ProtocolSpec):
        self.spec = spec
        self.model = human_model(spec.subject)
        self.muscles = seed002_muscles(self.model)
        self.neutral = neutral_posture(self.model)
        self.joint_map = load_map(spec.joint_map_path, expected_kind="joint_angle_map",
                                  expected_model_hash=self.model.model_hash)
        self.activation_map = (load_map(spec.activation_map_path, expected_kind="activation_map",
                                        expected_model_hash=self.model.model_hash)
                               if spec.activation_map_path else None)
        self.baseline = np.asarray(spec.baseline_activations, dtype=float)
        self._closer = None
        self._paths: dict = {}
        self._sims: dict = {}

    @classmethod
    def get(cls, spec: ProtocolSpec) -> "ProtocolContext":
        return _CONTEXT.get(spec, lambda: cls(spec))

    def command(self, target: str) -> ShiftCommand:
        if target not in self._paths:
            if self._closer is None:
                self._closer = ChainCloser(self.model)
            c0 = self.neutral.com[:2]
            off = target_offset(target, self.spec.amplitude, self.spec.diagonal)
            self._paths[target] = ShoulderPath(self.model, self.joint_map, c0, c0 + off, self.neutral.z,
                                               self.spec.shoulder_knots, self._closer)
        off = target_offset(target, self.spec.amplitude, self.spec.diagonal)
        return ShiftCommand(self.neutral.com[:2], off, self.spec.timing, self._paths[target], target)

    def controller(self, condition: str):
        names = self.muscles.names
        if condition == "ul_alone":
            return NoStimulation(names)
        if condition == "baseline":
            if self.baseline.shape != (len(names),):
                raise ValueError(f"baseline activations: need {len(names)} values, got {self.baseline.shape}")
            return BaselineStimulation(names, np.clip(self.baseline, 0.0, 1.0))
        if condition in ("posture_follower", "posture_follower_standing_minimum"):
            if self.activation_map is None:
                raise ValueError("the posture follower needs an activation map (activation_map_path)")
            if condition == "posture_follower":
                return PostureFollower(self.activation_map, names)
            if self.baseline.shape != (len(names),):
                raise ValueError(f"baseline activations: need {len(names)} values, got {self.baseline.shape}")
            minimum = np.where([n[:-2] in STANDING_MINIMUM_MUSCLES for n in names], np.clip(self.baseline, 0, 1), 0.0)
            return PostureFollower(self.activation_map, names, minimum=minimum)
        raise ValueError(f"unknown condition {condition!r}; conditions: {', '.join(CONDITIONS + VARIANT_CONDITIONS)}")

    def simulator(self, gains: UpperLimbGains) -> Simulator:
        key = gains
        if key not in self._sims:
            if len(self._sims) > 8:
                self._sims.clear()
            ul = UpperLimbPD(gains, self.spec.n_filter, self.spec.config.upper_limb_period)
            if self._sims:   # reuse the compiled dynamics of another gain set
                sim = next(iter(self._sims.values())).copy(upper_limb=ul)
            else:
                sim = Simulator(self.model, self.muscles, self.neutral.z, self.spec.config, ul)
            self._sims[key] = sim
        return self._sims[key]

    def run(self, condition: str, target: str, gains: UpperLimbGains) -> SimulationResult:
        """One run; ``target`` = "neutral" stands still at the neutral posture for the protocol's duration."""
        sim = self.simulator(gains)
        cmd = None if target == "neutral" else self.command(target)
        return sim.run(self.controller(condition), cmd, label=f"{condition}/{target}")


def posture_stability(result: SimulationResult, joint_map, joint_names, first: float = 5.0) -> dict:
    """Whether a run stands where its controller was designed to stand (issue 29 item 3): the largest knee flexion
    over the run (deg, either knee) and the largest distance of any joint from the joint-angle map's posture at
    the commanded CoM over 0 to ``first`` s (deg; the map's CoM clipped to its domain, as the shoulder command's)."""
    names = list(joint_map.output_names)
    idx = [names.index(n) for n in joint_names]
    nb = result.z.shape[1] - len(joint_names)
    d = joint_map.domain
    sel = result.t <= first + 1e-9
    ref = np.array([np.asarray(joint_map.evaluate(float(np.clip(c[0], d["x_min"], d["x_max"])),
                                                  float(np.clip(c[1], d["y_min"], d["y_max"]))))[idx]
                    for c in result.com_command[sel]])
    dev = np.abs(result.z[sel, nb:] - ref)
    knees = [nb + i for i, n in enumerate(joint_names) if n.startswith("knee_flexion")]
    worst = np.unravel_index(int(np.argmax(dev)), dev.shape) if dev.size else (0, 0)
    return {"max_knee_flexion_deg": float(np.degrees(result.z[:, knees].max())),
            "max_joint_drift_first_5s_deg": float(np.degrees(dev.max())) if dev.size else float("nan"),
            "drift_joint": joint_names[worst[1]] if dev.size else None}


def run_one(spec: ProtocolSpec, condition: str, target: str, gains_vector, out_path: str | None = None) -> dict:
    """Worker entry point: one run; returns its metrics (and writes the result when ``out_path`` is given)."""
    ctx = ProtocolContext.get(spec)
    gains = UpperLimbGains.from_vector(gains_vector)
    res = ctx.run(condition, target, gains)
    if out_path:
        res.save(out_path, dtype=np.float32)      # 15 runs: ~10 MB instead of ~35 MB
    m = dict(res.metrics)
    if not m["failed"]:
        m.update({f"tracking_{k}": v for k, v in tracking_error(res, res.meta["config"]["effort_window"]).items()})
        m["steady_effort_start_N"] = steady_effort(res, 2.0, 5.0)
    m.update({"condition": condition, "target": target, **posture_stability(res, ctx.joint_map, ctx.model.joint_names)})
    return m


def spec_from_artifacts(subject_dir: Path, subject: str | None = None, **overrides) -> ProtocolSpec:
    """A ProtocolSpec reading the joint-angle map, activation map and baseline from a subject's folder.

    ``subject`` defaults to the folder's name (the pipeline writes ``results/<subject>/``).
    """
    subject_dir = Path(subject_dir)
    subject = subject or subject_dir.name
    jm = subject_dir / "joint_angle_map.json"
    am = subject_dir / "activation_map.json"
    st = subject_dir / "statics.json"
    for p in (jm, am, st):
        if not p.exists():
            raise FileNotFoundError(f"{p} is missing: run the posture and statics stages first")
    statics = read_verified_json(st)            # damaged: an error naming it; another model's: refused
    require_model(st, statics.get("model_hash"), human_model_hash(subject), "statics")
    names = statics.get("muscles", list(SEED002_MUSCLES))
    expected = seed002_muscles(human_model(subject)).names
    if tuple(names) != tuple(expected):
        raise ValueError(f"{st} has muscles {list(names)}, but the subject's channels drive {list(expected)}: "
                         "rerun the statics stage")
    base = tuple(float(np.clip(statics["neutral"]["activations"][n], 0.0, 1.0)) for n in names)
    return ProtocolSpec(subject=subject, joint_map_path=str(jm), activation_map_path=str(am),
                        baseline_activations=base, **overrides)


def run_protocol(spec: ProtocolSpec, gains: UpperLimbGains, out_dir: Path | None = None, *, conditions=CONDITIONS,
                 targets=TARGETS, executor=None) -> dict:
    """All (condition, target) runs; returns {condition: {target: metrics}} (+ writes the results)."""
    tasks = []
    for c in conditions:
        for tg in targets:
            path = str(Path(out_dir) / f"{c}_{tg}.npz") if out_dir is not None else None
            tasks.append((c, tg, path))
    if out_dir is not None:
        Path(out_dir).mkdir(parents=True, exist_ok=True)
    gv = gains.as_vector().tolist()
    if executor is None:
        results = [run_one(spec, c, tg, gv, p) for c, tg, p in tasks]
    else:
        futures = [executor.submit(run_one, spec, c, tg, gv, p) for c, tg, p in tasks]
        results = [f.result() for f in futures]
    out: dict = {}
    for (c, tg, _), m in zip(tasks, results):
        out.setdefault(c, {})[tg] = m
    return out


def summarise(metrics: dict) -> dict:
    """Efforts, percent differences (Eq. 15) and tracking per condition and target."""
    efforts = {c: {t: m["mean_effort_N"] for t, m in d.items() if not m["failed"]} for c, d in metrics.items()}
    return {"efforts_N": efforts, "percent_differences": percent_difference_table(efforts),
            "eq15_means": eq15_means_table(efforts),
            "tracking_rms_m": {c: {t: m.get("tracking_rms_m") for t, m in d.items()} for c, d in metrics.items()},
            "steady_effort_start_N": {c: {t: m.get("steady_effort_start_N") for t, m in d.items()}
                                      for c, d in metrics.items()},
            "failed": [f"{c}/{t}: {m['failure']}" for c, d in metrics.items() for t, m in d.items() if m["failed"]],
            "speed": speed_summary([m for d in metrics.values() for m in d.values()])}


def speed_summary(runs) -> dict:
    """Median and range of the runs' real-time factors (simulated / wall time) and the engines they ran on."""
    rtf = [m["real_time_factor"] for m in runs if m.get("real_time_factor")]
    engines: dict = {}
    for m in runs:
        engines[m.get("engine", "pinocchio")] = engines.get(m.get("engine", "pinocchio"), 0) + 1
    return {"runs": len(rtf), "median_real_time_factor": float(np.median(rtf)) if rtf else None,
            "min_real_time_factor": float(np.min(rtf)) if rtf else None,
            "max_real_time_factor": float(np.max(rtf)) if rtf else None, "engines": engines}


__all__ = ["CONDITIONS", "VARIANT_CONDITIONS", "TARGETS", "MIRROR_IMAGES", "ShiftTiming", "ShiftCommand", "target_offset", "mean_effort", "percent_difference",
           "Eq15Mean", "Eq15Means", "EQ15_MEAN_LABELS", "eq15_means", "eq15_means_table", "percent_difference_table", "tracking_error", "ProtocolSpec", "ProtocolContext", "run_one", "run_protocol",
           "spec_from_artifacts", "speed_summary", "summarise"]
