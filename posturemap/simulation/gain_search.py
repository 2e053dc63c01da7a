"""Upper-limb PD gains by derivative-free optimisation of seed 002's Eq. 14.

Objective of one condition (Eq. 14), summed over the five shifts:

    J_c(K) = sum_shifts [ int |CoM_xy - CoM_cmd_xy|^2 dt + W int sum_{shoulders, axes} F^2 dt ]

(time integrals over the 30-s run; the seed writes sums over samples, which
differ by the constant sample period; the commanded CoM has no vertical
component, so the tracking term is horizontal).  ``W`` is chosen as the seed
says: at nominal standing with baseline stimulation and the seed's gains,
the two terms are equal (:func:`weight_at_nominal_standing`).

Search: the seed used APPSPACK (asynchronous parallel pattern search, Griffin,
Kolda & Lewis 2008).  We use its synchronous core, a generating-set (compass)
search (Kolda, Lewis & Torczon, SIAM Review 45:385-482, 2003): poll the 2n
points x +/- Delta e_i in log-gain space, all in parallel on the grid's
executor (:func:`posturemap.grid.make_executor`); move to the best poll point
if it decreases J by more than ``c Delta^2`` (sufficient decrease), else halve
Delta; stop when Delta < ``min_step`` or the evaluation budget is spent.  By
default the poll is opportunistic, one point at a time (its five shifts run in
parallel), last successful direction first -- what APPSPACK's asynchrony
buys, in a synchronous loop.
Runs that fall (or go non-finite) get a penalty instead of a value.  Gains are
searched as log(K / K_paper), bounded to [1/1000, 1000] x the seed's Table (:data:`BOUND_NOTE`: a
numerical domain; the 5-ms loop's stability, through Eq. 14, keeps the optimum inside).  A search
whose result has a gain within :data:`BOUND_TOLERANCE` (1 %) of a bound is
:attr:`SearchStatus.AT_BOUND`, never converged (with bounds at 10 x the Table, K_P x, K_P y and K_D z
all ended on them).  A poll point counts when it lowers J by more than 1e-3 step^2 J (J at the current
point; ``GainSearchSettings.sufficient_decrease``, relative so it does not depend on J's units).

Procedure (seed 002): optimise per condition (upper limbs alone, baseline,
posture follower) from the seed's Table; average the three gain sets; then
optimise again from the mean with the sum of the three conditions' objectives.

Symmetry: our model and the five-shift set are mirror-symmetric (both feet
constrained alike, shifts left/right in pairs), so J is unchanged when the
right and left gains are swapped; ``symmetric=True`` (default) searches one
gain per axis and type for both shoulders (6 parameters), which halves the
polls.  ``symmetric=False`` searches all 12.  With one gain set for both
shoulders, a right-side shift is the left-side one mirrored, so ``mirror=True``
(default) runs forward, left and left-diagonal and counts the left two twice:
3 runs per condition instead of 5.  Before the search a mirror check runs both
sides at the start gains (the seed's, one set for both shoulders) and keeps the mirror only if every pair's Eq. 14
terms agree within ``MIRROR_TOLERANCE`` (the search then runs all five shifts,
and says so); the same check at the final gains is recorded beside it.
Measured on the seed-002 subject: every pair agrees to ~1e-12 (the body is
built mirror-symmetric, and the activation map is fitted on mirror-averaged
statics, :func:`posturemap.muscles.activation_map.mirror_average`); without
that averaging the follower's pairs differed by 1.5e-3 and the check refused
the mirror.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import enum
import time

import numpy as np

from ..infra.executors import runs_tasks_here
from .protocol import CONDITIONS, MIRROR_IMAGES, ProtocolContext, ProtocolSpec, TARGETS
from .upper_limb import AXES, SIDES, UpperLimbGains


PENALTY = 1e6
MIRROR_TOLERANCE = 1e-3     # largest relative difference of a mirror pair's Eq. 14 terms for the mirror to be used
# A gain within this fraction of a search bound is at that bound: the search could not look beyond it, so the
# optimum there is the bound's, not the objective's (the compass search clips its polls to the bounds)
BOUND_TOLERANCE = 0.01
SCHEMA = "posturemap.gain_search"
# Where the search bounds come from (GainSearchSettings.bound_factor, 1000 by default)
BOUND_NOTE = ("a numerical domain, not a physical limit: the 5-ms PD loop bounds the gains well inside it -- "
              "measured at the seed-002 subject's committed gains (K_D x 245 N s/m), the forward shift's Eq. 14 effort "
              "term grows 2.5-fold from K_P x = 28 to 32 x the Table and 300,000-fold at 40 x (the loop oscillates; a "
              "larger K_D x moves the limit: 54 x ran stably with K_D x = 10 x), so Eq. 14 itself has its optimum "
              "inside; a gain that still reached the domain's edge would be at_bound")


# --- a small generating-set search ------------------------------------------------------------------

class SearchStatus(enum.StrEnum):
    """How a search ended."""
    CONVERGED = "converged"          # step < min_step after a complete poll without decrease; no coordinate at a bound
    AT_BOUND = "at_bound"            # as converged, but a coordinate sits on a bound: the bound, not f, decided it
    BUDGET_SPENT = "budget_spent"    # the evaluation or iteration budget ran out before the step fell below min_step
    NOT_POLLED = "not_polled"        # started below min_step (or nothing to poll): nothing is known about f near x


class BoundSide(enum.StrEnum):
    """Which search bound a coordinate of the result sits on."""
    NONE = "none"
    LOWER = "lower"
    UPPER = "upper"


@dataclasses.dataclass(frozen=True)
class CoordinateBound:
    """One coordinate of a search result against its bounds (the search's own units, e.g. log(K / K_paper))."""
    name: str
    value: float
    lower: float
    upper: float
    at_bound: BoundSide

    def to_dict(self) -> dict:
        return {"name": self.name, "value": self.value, "lower": self.lower, "upper": self.upper,
                "at_bound": str(self.at_bound)}


def bound_sides(x, lower, upper, tolerance: float, names=None) -> tuple[CoordinateBound, ...]:
    """Each coordinate of ``x`` against ``[lower, upper]``: on a bound when within ``tolerance`` of it
    (absolute, in x's units; an infinite bound is never reached)."""
    x = np.asarray(x, dtype=float).ravel()
    lo = np.broadcast_to(np.asarray(lower, dtype=float), x.shape)
    hi = np.broadcast_to(np.asarray(upper, dtype=float), x.shape)
    if not (np.isfinite(tolerance) and tolerance >= 0):
        raise ValueError(f"bound tolerance must be >= 0, got {tolerance}")
    names = list(names) if names is not None else [f"x{i}" for i in range(x.size)]
    if len(names) != x.size:
        raise ValueError(f"{len(names)} names for {x.size} coordinates")
    out = []
    for n, xi, l, h in zip(names, x, lo, hi):
        side = (BoundSide.LOWER if xi - l <= tolerance else BoundSide.UPPER if h - xi <= tolerance
                else BoundSide.NONE)
        out.append(CoordinateBound(str(n), float(xi), float(l), float(h), side))
    return tuple(out)


@dataclasses.dataclass
class SearchResult:
    x: np.ndarray
    f: float
    n_evaluations: int
    n_iterations: int
    step: float
    status: SearchStatus
    history: list          # one row per iteration: (iteration, evaluations so far, f, step)
    bounds: tuple = ()     # a CoordinateBound per coordinate

    @property
    def converged(self) -> bool:
        """The step fell below min_step after a complete poll, and no coordinate is at a bound."""
        return self.status is SearchStatus.CONVERGED

    @property
    def at_bound(self) -> tuple:
        """The coordinates on a bound."""
        return tuple(b for b in self.bounds if b.at_bound is not BoundSide.NONE)

    def to_dict(self) -> dict:
        return {"x": np.asarray(self.x, dtype=float).tolist(), "f": float(self.f), "n_evaluations": self.n_evaluations,
                "n_iterations": self.n_iterations, "step": float(self.step), "status": str(self.status),
                "converged": self.converged, "history": [list(r) for r in self.history],
                "bounds": [b.to_dict() for b in self.bounds], "at_bound": [b.name for b in self.at_bound]}


def pattern_search(f_batch, x0, *, step: float = np.log(2.0), min_step: float = np.log(1.05),
                   lower=None, upper=None, max_evaluations: int = 200, max_iterations: int | None = None,
                   sufficient_decrease: float = 1e-4, f0: float | None = None, batch: int | None = None,
                   bound_tolerance: float = float(np.log1p(BOUND_TOLERANCE)), names=None,
                   relative_decrease: bool = False) -> SearchResult:
    """Minimise with a compass search; ``f_batch(list of points) -> list of values`` (evaluated in parallel).

    ``batch`` = None polls all 2n points at once (complete poll); an integer polls them in chunks of
    that size and moves as soon as a chunk gives a sufficient decrease (opportunistic poll), trying
    the last successful direction first.  A coordinate of the result within ``bound_tolerance`` of a bound
    (x's units; the default is 1 % of a gain searched as its log) is reported at that bound (``names`` label
    the coordinates), and the search is then :attr:`SearchStatus.AT_BOUND`, never converged: its polls were
    clipped there, so f beyond the bound was never seen.  A poll point is accepted when it lowers f by more
    than ``sufficient_decrease * step^2`` (Kolda, Lewis & Torczon 2003's forcing function), times |f| at the
    current point when ``relative_decrease`` (a relative decrease: the criterion does not depend on f's units
    or on how far f has come down).
    """
    x = np.asarray(x0, dtype=float).copy()
    n = x.size
    lo = np.full(n, -np.inf) if lower is None else np.asarray(lower, dtype=float)
    hi = np.full(n, np.inf) if upper is None else np.asarray(upper, dtype=float)
    if np.any(lo > hi) or np.any(x < lo) or np.any(x > hi):
        raise ValueError("need lower <= x0 <= upper")
    if not (step > 0 and min_step > 0):
        raise ValueError("step and min_step must be > 0")
    if max_evaluations < 1:
        raise ValueError("max_evaluations must be >= 1")
    if batch is not None and batch < 1:
        raise ValueError("batch must be >= 1")
    evals = 0
    if f0 is None:
        fx = float(f_batch([x])[0])
        evals += 1
    else:
        fx = float(f0)
    history = [(0, evals, fx, step)]
    directions = [(i, s) for i in range(n) for s in (1.0, -1.0)]
    it, stalled = 0, False
    while step >= min_step and evals < max_evaluations and (max_iterations is None or it < max_iterations):
        polls, dirs = [], []
        for i, s in directions:
            p = x.copy()
            p[i] = np.clip(p[i] + s * step, lo[i], hi[i])
            if abs(p[i] - x[i]) > 1e-12 and not any(np.array_equal(p, o) for o in polls):
                polls.append(p)
                dirs.append((i, s))
        if not polls:
            stalled = True               # every poll clipped away: x sits on bounds in every direction
            break
        size = len(polls) if batch is None else batch
        moved = False
        for start in range(0, len(polls), size):
            chunk = polls[start:start + size][:max(0, max_evaluations - evals)]
            if not chunk:
                break
            values = [float(v) for v in f_batch(chunk)]
            evals += len(chunk)
            best = int(np.argmin(values))
            rho = sufficient_decrease * (abs(fx) if relative_decrease else 1.0)
            if values[best] < fx - rho * step ** 2:
                x, fx = chunk[best], values[best]
                d = dirs[start + best]
                directions.remove(d)
                directions.insert(0, d)
                moved = True
                break
        it += 1
        if not moved:
            if evals >= max_evaluations and start + size < len(polls):
                history.append((it, evals, fx, step))
                break                    # budget spent before the poll was complete: no contraction
            step *= 0.5
        history.append((it, evals, fx, step))
    # converged: the step fell below min_step after at least one complete poll found no decrease -- unless a
    # coordinate is on a bound, beyond which the poll was never made
    bounds = bound_sides(x, lo, hi, bound_tolerance, names)
    if stalled and any(b.at_bound is not BoundSide.NONE for b in bounds):
        status = SearchStatus.AT_BOUND
    elif it == 0:
        status = SearchStatus.NOT_POLLED
    elif step >= min_step:
        status = SearchStatus.BUDGET_SPENT
    elif any(b.at_bound is not BoundSide.NONE for b in bounds):
        status = SearchStatus.AT_BOUND
    else:
        status = SearchStatus.CONVERGED
    return SearchResult(x=x, f=fx, n_evaluations=evals, n_iterations=it, step=step, status=status, history=history,
                        bounds=bounds)


# --- Eq. 14 -------------------------------------------------------------------------------------------

def _run_metrics(spec: ProtocolSpec, condition: str, target: str, gains_vector) -> dict:
    ctx = ProtocolContext.get(spec)
    res = ctx.run(condition, target, UpperLimbGains.from_vector(gains_vector))
    return {k: res.metrics[k] for k in ("failed", "tracking_integral_m2s", "force_squared_integral_N2s",
                                        "mean_effort_N", "failure")}


def eq14_terms(metrics: dict) -> tuple[float, float]:
    return metrics["tracking_integral_m2s"], metrics["force_squared_integral_N2s"]


def weight_at_nominal_standing(spec: ProtocolSpec, gains: UpperLimbGains | None = None) -> dict:
    """W of Eq. 14: tracking term / effort term of 30 s of standing at neutral with baseline stimulation."""
    gains = gains or UpperLimbGains.paper()
    m = _run_metrics(spec, "baseline", "neutral", gains.as_vector())
    if m["failed"]:
        raise RuntimeError(f"standing with baseline stimulation failed: {m['failure']}")
    track, force = eq14_terms(m)
    if force <= 0 or track <= 0:
        raise RuntimeError(f"cannot set W: tracking term {track}, effort term {force}")
    return {"W": track / force, "tracking_term_m2s": track, "effort_term_N2s": force}


class Objective:
    """Eq. 14 for a set of conditions, batch-evaluated on an executor."""
    def __init__(self, spec: ProtocolSpec, W: float, conditions=CONDITIONS, targets=TARGETS, executor=None,
                 symmetric: bool = True, reference: UpperLimbGains | None = None, mirror: bool = False):
        if not (np.isfinite(W) and W > 0):
            raise ValueError(f"W must be > 0, got {W}")
        unknown = set(conditions) - set(CONDITIONS)
        if unknown:
            raise ValueError(f"unknown conditions {sorted(unknown)}")
        if mirror and not symmetric:
            raise ValueError("mirror=True needs symmetric=True: with different gains on the two shoulders a "
                             "right-side shift is not the left-side one mirrored")
        self.spec, self.W = spec, float(W)
        self.conditions, self.targets = tuple(conditions), tuple(targets)
        self.mirror = bool(mirror)
        self.runs = mirror_weights(self.targets) if mirror else {t: 1 for t in self.targets}
        self.executor, self.symmetric = executor, symmetric
        ref = (reference or UpperLimbGains.paper()).as_vector()
        if symmetric:   # one gain per axis and type: the shoulders' mean (the Table's 5020/5030 -> 5025)
            ref = np.concatenate([np.tile(ref[:6].reshape(2, 3).mean(axis=0), 2),
                                  np.tile(ref[6:].reshape(2, 3).mean(axis=0), 2)])
        self.reference = ref
        self.log: list = []

    @property
    def n(self) -> int:
        return 6 if self.symmetric else 12

    @property
    def x_reference(self) -> np.ndarray:
        """The gain each coordinate of x is the log of a factor of (N/m or N s/m), in x's order."""
        return self.reference[[0, 1, 2, 6, 7, 8]] if self.symmetric else self.reference.copy()

    @property
    def names(self) -> list[str]:
        """The searched gains' names, in x's order (our axes: x anterior, y left, z up)."""
        if self.symmetric:
            return [f"K_{t} {a}" for t in "PD" for a in AXES]
        return [f"K_{t} {side} {a}" for t in "PD" for side in SIDES for a in AXES]

    def gains(self, x) -> UpperLimbGains:
        x = np.asarray(x, dtype=float)
        if self.symmetric:
            kp, kd = x[:3], x[3:]
            x = np.concatenate([kp, kp, kd, kd])
        return UpperLimbGains.from_vector(self.reference * np.exp(x))

    def x_of(self, gains: UpperLimbGains) -> np.ndarray:
        full = np.log(gains.as_vector() / self.reference)
        if self.symmetric:
            kp, kd = full[:6].reshape(2, 3).mean(axis=0), full[6:].reshape(2, 3).mean(axis=0)
            return np.concatenate([kp, kd])
        return full

    def __call__(self, points) -> list[float]:
        tasks = [(i, c, t) for i in range(len(points)) for c in self.conditions for t in self.runs]
        vecs = [self.gains(p).as_vector() for p in points]
        if self.executor is None:
            results = [_run_metrics(self.spec, c, t, vecs[i]) for i, c, t in tasks]
        else:
            futures = [self.executor.submit(_run_metrics, self.spec, c, t, vecs[i]) for i, c, t in tasks]
            results = [f.result() for f in futures]
        values = [0.0] * len(points)
        for (i, c, t), m in zip(tasks, results):
            if m["failed"]:
                values[i] += PENALTY * self.runs[t]
            else:
                track, force = eq14_terms(m)
                values[i] += (track + self.W * force) * self.runs[t]
        for p, val in zip(points, values):
            self.log.append({"x": np.asarray(p).tolist(), "f": val, "conditions": list(self.conditions)})
        return values


def mirror_weights(targets) -> dict:
    """{target run: how many of ``targets`` it stands for}: a target whose mirror image is also in ``targets``
    is not run, its image counts twice (:data:`~posturemap.simulation.protocol.MIRROR_IMAGES`)."""
    targets = tuple(targets)
    runs = {t: 1 for t in targets if MIRROR_IMAGES.get(t) not in targets}
    for t in targets:
        if t not in runs:
            runs[MIRROR_IMAGES[t]] += 1
    return runs


def mirror_check(spec: ProtocolSpec, gains: UpperLimbGains, W: float, executor=None, targets=TARGETS,
                 conditions=CONDITIONS) -> dict:
    """Both sides of every mirror pair in ``targets`` at ``gains``, per condition: each pair's Eq. 14 terms and
    their largest relative difference; ``passed`` when every one is within :data:`MIRROR_TOLERANCE` and no
    run fell."""
    pairs = [(t, MIRROR_IMAGES[t]) for t in targets if MIRROR_IMAGES.get(t) in targets]
    tasks = [(c, t) for c in conditions for pair in pairs for t in pair]
    vec = gains.as_vector()
    if executor is None:
        results = [_run_metrics(spec, c, t, vec) for c, t in tasks]
    else:
        futures = [executor.submit(_run_metrics, spec, c, t, vec) for c, t in tasks]
        results = [f.result() for f in futures]
    m = dict(zip(tasks, results))
    rows, worst, fell = [], 0.0, False
    for c in conditions:
        for right, left in pairs:
            a, b = m[(c, left)], m[(c, right)]
            if a["failed"] or b["failed"]:
                fell = True
                rows.append({"condition": c, "pair": [left, right], "failed": True})
                continue
            terms = np.array(eq14_terms(a)), np.array(eq14_terms(b))
            rel = float(np.max(np.abs(terms[1] - terms[0]) / np.maximum(np.abs(terms[0]), 1e-300)))
            worst = max(worst, rel)
            rows.append({"condition": c, "pair": [left, right], "failed": False,
                         "J": [float(terms[0] @ [1.0, W]), float(terms[1] @ [1.0, W])],
                         "tracking_m2s": [float(terms[0][0]), float(terms[1][0])],
                         "force_squared_N2s": [float(terms[0][1]), float(terms[1][1])],
                         "relative_difference": rel})
    return {"pairs": rows, "max_relative_difference": worst, "tolerance": MIRROR_TOLERANCE,
            "passed": bool(pairs) and not fell and worst <= MIRROR_TOLERANCE}


def search_record(obj: Objective, res: SearchResult) -> dict:
    """A search's outcome for ``gains.json``: status, evaluations, history, and each searched gain against its
    bounds (N/m or N s/m, and as a factor of the seed's Table)."""
    rec = res.to_dict()
    gains = []
    for b, ref in zip(res.bounds, obj.x_reference):
        gains.append({"name": b.name, "value": float(ref * np.exp(b.value)), "factor_of_paper": float(np.exp(b.value)),
                      "lower": float(ref * np.exp(b.lower)), "upper": float(ref * np.exp(b.upper)),
                      "at_bound": str(b.at_bound)})
    return {"status": rec["status"], "converged": rec["converged"], "at_bound": rec["at_bound"], "gain_bounds": gains,
            "final_poll": final_poll(obj, res), "n_evaluations": res.n_evaluations, "n_iterations": res.n_iterations,
            "history": rec["history"]}


def final_poll(obj: Objective, res: SearchResult) -> list[dict]:
    """How J changes around the result: per searched gain, the relative change of J at the last poll's points
    x +/- Delta e_i (Delta = the step of the last poll, a factor exp(Delta) on the gain; from the objective's
    log; None where that point was not evaluated, e.g. clipped at a bound or the budget ran out).  Both > 0:
    the result is a minimum at that resolution; values near 0: J hardly depends on that gain there."""
    x = np.asarray(res.x, dtype=float)
    delta = 2.0 * res.step if res.status in (SearchStatus.CONVERGED, SearchStatus.AT_BOUND) else res.step
    seen = {}
    for row in obj.log:
        d = np.asarray(row["x"], dtype=float) - x
        nz = np.flatnonzero(np.abs(d) > 1e-12)
        if nz.size == 1 and abs(abs(d[nz[0]]) - delta) < 1e-9:
            seen[(int(nz[0]), float(np.sign(d[nz[0]])))] = row["f"]
    scale = abs(res.f) if res.f else 1.0
    out = []
    for i, name in enumerate(obj.names):
        down, up = seen.get((i, -1.0)), seen.get((i, 1.0))
        out.append({"name": name, "factor": float(np.exp(delta)),
                    "relative_change_down": None if down is None else float((down - res.f) / scale),
                    "relative_change_up": None if up is None else float((up - res.f) / scale)})
    return out


def overall_status(statuses) -> SearchStatus:
    """One status for several searches: converged only when every one converged; else at a bound if any is,
    else the first other reason."""
    statuses = [SearchStatus(s) for s in statuses]
    if not statuses:
        raise ValueError("no searches")
    if all(s is SearchStatus.CONVERGED for s in statuses):
        return SearchStatus.CONVERGED
    if SearchStatus.AT_BOUND in statuses:
        return SearchStatus.AT_BOUND
    return next(s for s in statuses if s is not SearchStatus.CONVERGED)


@dataclasses.dataclass(frozen=True)
class GainSearchSettings:
    symmetric: bool = True
    mirror: bool = True            # right-side shifts as the left-side ones mirrored (needs symmetric; checked)
    step: float = float(np.log(2.0))
    min_step: float = float(np.log(1.1))
    max_evaluations_per_condition: int = 10
    max_evaluations_joint: int = 5
    # the gains' search domain, 1/bound_factor to bound_factor x the seed's Table (see BOUND_NOTE)
    bound_factor: float = 1000.0
    batch: int | None = 1          # points per poll chunk (opportunistic); None = complete polls
    # a poll point is a success when it lowers Eq. 14 by more than this x step^2 x J at the current point: a
    # move that gains less than 0.016 % of J at a factor-1.5 step (0.048 % at x2) is not worth its runs
    sufficient_decrease: float = 1e-3

    def __post_init__(self):
        if self.bound_factor <= 1:
            raise ValueError("bound_factor must be > 1")
        if not (np.isfinite(self.sufficient_decrease) and self.sufficient_decrease > 0):
            raise ValueError("sufficient_decrease must be > 0")
        if self.max_evaluations_per_condition < 1 or self.max_evaluations_joint < 1:
            raise ValueError("evaluation budgets must be >= 1")
        if self.mirror and not self.symmetric:
            raise ValueError("mirror=True needs symmetric=True (one gain set for both shoulders)")


def run_gain_search(spec: ProtocolSpec, settings: GainSearchSettings = GainSearchSettings(), executor=None,
                    progress=None, targets=TARGETS) -> dict:
    """The seed's procedure: W, per-condition searches, their mean, the joint search."""
    t0 = time.perf_counter()
    paper = UpperLimbGains.paper()
    w = weight_at_nominal_standing(spec, paper)
    bounds = np.log(settings.bound_factor)
    out = {"W": w, "per_condition": {}, "settings": dataclasses.asdict(settings), "targets": list(targets)}
    gains_c = {}
    mirror = False
    if settings.mirror and len(mirror_weights(targets)) == len(targets):
        out["mirror"] = {"used": False, "why": "no mirror pair among the targets"}
    elif settings.mirror:
        # at the searches' start: the seed's gains made one set for both shoulders (its Table's right and left
        # gains differ slightly, 5020/5030, and with them the two sides differ)
        ref = Objective(spec, w["W"], symmetric=True)
        check = mirror_check(spec, ref.gains(ref.x_of(paper)), w["W"], executor, targets)
        mirror = check["passed"] and ProtocolContext.get(spec).model.has_mirror
        out["mirror"] = {"used": mirror, "check_at_start": check,
                         "why": ("every mirror pair agrees within the tolerance at the start gains" if mirror else
                                 "the body has no mirror image" if check["passed"] else
                                 "a mirror pair differs beyond the tolerance (or fell): all five shifts are run")}
        if progress:
            progress(f"gain search: mirror {'used' if mirror else 'NOT used'} (largest pair difference "
                     f"{check['max_relative_difference']:.2g}, tolerance {MIRROR_TOLERANCE:g})")
    runs = mirror_weights(targets) if mirror else {t: 1 for t in targets}
    out["runs_per_condition"] = {t: n for t, n in runs.items()}

    def search(c):
        obj = Objective(spec, w["W"], (c,), targets, executor=executor, symmetric=settings.symmetric, mirror=mirror)
        x0 = obj.x_of(paper)
        return obj, pattern_search(obj, x0, step=settings.step, min_step=settings.min_step, lower=x0 * 0 - bounds,
                                   upper=x0 * 0 + bounds, max_evaluations=settings.max_evaluations_per_condition,
                                   batch=settings.batch, names=obj.names,
                                   sufficient_decrease=settings.sufficient_decrease, relative_decrease=True)

    if runs_tasks_here(executor):
        searches = {c: search(c) for c in CONDITIONS}
    else:
        # the three searches are independent: driven from threads, their runs share the executor's workers (one
        # search's five runs per evaluation leave a worker idle on 2 cores); each search's path, hence the
        # result, does not depend on the interleaving
        with concurrent.futures.ThreadPoolExecutor(len(CONDITIONS)) as pool:
            futures = {c: pool.submit(search, c) for c in CONDITIONS}
            searches = {c: f.result() for c, f in futures.items()}
    for c in CONDITIONS:
        obj, res = searches[c]
        gains_c[c] = obj.gains(res.x)
        out["per_condition"][c] = {"gains": gains_c[c].to_dict(), "objective": res.f,
                                   "objective_at_paper_gains": res.history[0][2], **search_record(obj, res)}
        if progress:
            progress(f"gain search {c}: J {res.history[0][2]:.4g} -> {res.f:.4g} in {res.n_evaluations} evaluations, "
                     f"{res.status}" + (f" ({', '.join(b.name for b in res.at_bound)})" if res.at_bound else ""))
    mean = UpperLimbGains.from_vector(np.mean([g.as_vector() for g in gains_c.values()], axis=0))
    obj = Objective(spec, w["W"], CONDITIONS, targets, executor=executor, symmetric=settings.symmetric,
                    mirror=mirror)
    x0 = obj.x_of(mean)
    # the joint search starts from the mean at half the first step, but never below the convergence step: it
    # must poll at least once (a start below min_step would stop at once and call the mean converged)
    res = pattern_search(obj, x0, step=max(settings.step / 2, settings.min_step), min_step=settings.min_step,
                         lower=np.full(obj.n, -bounds),
                         upper=np.full(obj.n, bounds), max_evaluations=settings.max_evaluations_joint,
                         batch=settings.batch, names=obj.names, sufficient_decrease=settings.sufficient_decrease,
                         relative_decrease=True)
    final = obj.gains(res.x)
    out["mean_of_conditions"] = mean.to_dict()
    out["joint"] = {"gains": final.to_dict(), "objective": res.f, "objective_at_mean": res.history[0][2],
                    **search_record(obj, res)}
    searches_status = [SearchStatus(d["status"]) for d in [*out["per_condition"].values(), out["joint"]]]
    out["status"] = str(overall_status(searches_status))
    out["converged"] = out["status"] == SearchStatus.CONVERGED
    out["at_bound"] = {k: d["at_bound"] for k, d in [*out["per_condition"].items(), ("joint", out["joint"])]
                       if d["at_bound"]}
    out["n_evaluations"] = int(sum(d["n_evaluations"] for d in [*out["per_condition"].values(), out["joint"]]))
    out["final_gains"] = final.to_dict()
    out["paper_gains"] = paper.to_dict()
    if mirror:
        out["mirror"]["check_at_final_gains"] = mirror_check(spec, final, w["W"], executor, targets)
    out["wall_time_s"] = time.perf_counter() - t0
    if progress:
        progress(f"gain search joint: J {res.history[0][2]:.4g} -> {res.f:.4g}; {out['wall_time_s']:.0f} s in all")
    return out


