"""The sensitivity stage: the seed-002 body's elements that no source fixes, varied one at a time (issue 14).

The project's rule: a physiological value no source gives is labelled our assumption and gets a
sensitivity run.  The elements of the seed-002 body (:data:`ELEMENTS`):

* the uniform strength scale of paralysed muscle (``strength_scale`` of the subject file, the rule in
  :mod:`posturemap.muscles.hill`): 0.3, 0.5, 1.0;
* the scale of the published passive joint moments (:class:`~posturemap.muscles.passive.PassiveJoints`
  ``scale``; 1 = Riener & Edrich 1999 / Anderson & Pandy 1999 as published): 0.5, 1.0, 1.5;
* the walker's torso-pitch stiffness K = n_arms k_hand d^2 (:class:`~posturemap.simulation.walker.WalkerSupport`),
  varied by factors 0.5, 1, 2 through the hand stiffness k_hand = 250, 500, 1000 N/m (the published range;
  the lever arm d is our assumption and stays);
* the contact rows of the statics (the soles' wrench cone, or posturemap <= 0.2's unsourced free-moment bound);
* the stability requirement of the force sharing (:mod:`posturemap.muscles.stable_statics`, our design
  requirement): its tolerance delta = 1, 2, 5 deg and its disturbance d = 0, 3.98 (seed 000's reach), 10 N m;
* the share of a co-activated muscle in its channel (lateral gastrocnemius and peroneus longus with the medial
  gastrocnemius channel, peroneus tertius with tibialis anterior; Gartman et al. 2008 give no share): 0.5, 1.0,
  through a variant subject file (:func:`variant_channels`).  A subject without co-activated muscles skips it.

Every variant changes one value and keeps the others at the subject's (the default body, whose artifacts
the earlier stages wrote).  Per variant: the statics over the grid stage's postures (holdable postures,
strict and by the lower limbs; the statics are designed with the nominal walker, so its variants reuse the
default's), the standing body at neutral (:func:`~posturemap.simulation.stability.stance_stability`
with the muscles' stiffness under the baseline pattern and under the posture follower, with the walker
and the gains' shoulder springs; and the steady upper-limb effort over the last 3 s of a 30-s stand at
neutral in the three conditions) and the mean upper-limb effort of the five posture shifts under
baseline stimulation and the posture follower, with the given gains.  A strength or passive variant
uses its own statics, baseline and activation map (fitted as the default's), written to
``<subject_dir>/sensitivity/<element>_<value>/`` with the variant subject file of a strength or share variant;
a fall is an outcome (``failed``), not an error.  The default body's five shifts are the protocol
stage's when its ``protocol_summary.json`` is current (same spec, maps and gains), else run here.

The right-side shifts of a variant are its left-side ones mirrored (every element is bilateral and the body
mirror-symmetric) once its check pair -- baseline to the right and to the left -- agrees within the gain
search's mirror tolerance; otherwise they run (``mirror`` in each variant's row says which).

Writes ``<subject_dir>/sensitivity.json`` (checksummed, cached by the hash of its inputs).
"""
from __future__ import annotations

import dataclasses
import json
import re
import shutil
import time
from pathlib import Path

import numpy as np

from ..config.subject import load_subject
from ..infra.artifacts import input_hash, read_verified_json, shipped_file, to_json
from ..infra.executors import make_executor
from ..infra.stage_cache import reusable, write_summary
from ..model.standing import human_model, human_model_hash
from ..muscles.stable_statics import REACH_DISTURBANCE_NM
from ..muscles.statics import StaticsSettings
from ..posture.grid import load_grid
from ..posture.polymap import load_map
from ..simulation.gain_search import MIRROR_TOLERANCE
from ..simulation.protocol import (CONDITIONS, MIRROR_IMAGES, TARGETS, ProtocolContext, ProtocolSpec, run_one,
                                   spec_from_artifacts, steady_effort)
from ..simulation.stability import follower_stiffness, stance_stability
from ..simulation.upper_limb import UpperLimbGains
from .folders import locked, subject_source
from .seed002 import protocol_companions, protocol_key
from .stages import run_activation_stage

SCHEMA = "posturemap.sensitivity"
SHIFT_CONDITIONS = ("baseline", "posture_follower")
STEADY_S = 3.0            # the steady effort at neutral: the mean over the run's last 3 s
VARIANTS_FOLDER = "sensitivity"
WALKER_STATICS = ("the statics are designed with the nominal walker's stiffness (in the body's stiffness only): "
                  "the default body's statics")
DAMPING_STATICS = "joint damping does not act in the statics: the default body's statics"
DYNAMICS_ONLY = {"walker_hand_stiffness": WALKER_STATICS, "joint_damping": DAMPING_STATICS}


@dataclasses.dataclass(frozen=True)
class Element:
    """One varied element of the body: its values (the default's among them) and where it comes from."""
    name: str
    label: str
    unit: str
    values: tuple
    source_status: str
    note: str


ELEMENTS = (
    Element("strength_scale", "strength scale of paralysed muscle (F0 / able-bodied F0)", "-", (0.3, 0.5, 1.0),
            "our assumption", "seed 002 gives no fraction; 0.5 is the rule SCI FNS models commonly state "
                              "(posturemap.muscles.hill)"),
    Element("passive_scale", "passive joint moments' scale", "-", (0.5, 1.0, 1.5), "our assumption",
            "1 = the published able-bodied models (Riener & Edrich 1999, Anderson & Pandy 1999); SCI passive "
            "moments differ (Amankwah et al. 2004), their coefficients are not in the code"),
    Element("ankle_ligaments", "ankle-complex ligament moments (posturemap.muscles.passive)", "-",
            ("demers2017", "none"), "none: the body before them (posturemap <= 0.5)",
            "demers2017: DeMers, Hicks & Delp 2017's tibia-calcaneus bushing, inversion-eversion and internal-external "
            "rotation (the default); none: the subtalar joint's Anderson & Pandy limit moments only (posturemap <= 0.5)"),
    Element("joint_damping", "joint damping at every joint (dynamics only)", "N m s/rad", (2.5, 5.0, 10.0),
            "our assumption", "no source gives it; the passive fits are elastic"),
    Element("walker_hand_stiffness", "walker hand endpoint stiffness k_hand (K = n_arms k_hand d^2)", "N/m",
            (250.0, 500.0, 1000.0), "published range",
            "several hundred to ~1000 N/m (Mussa-Ivaldi et al. 1985, Perreault et al. 2001); the lever arm "
            "d = 0.55 m is our assumption"),
    Element("contact", "the soles' contact wrench cone (posturemap.model.contact)", "-", ("surface", "legacy"),
            "legacy: our old assumption",
            "surface: Caron, Pham & Nakamura 2015 (the default); legacy: posturemap <= 0.2's free moment within "
            "mu (half_width / 3) f_z, a radius no source gave"),
    Element("stability_tolerance_deg", "the stability requirement's tolerance delta (margin m = (r + d) / delta)", "deg",
            (1.0, 2.0, 5.0), "our design requirement",
            "posturemap.muscles.stable_statics: the moments left to the arms (r = 1 N m) and the disturbance d move "
            "the posture by at most delta; 2 deg is issue 29's expectation of the stimulated body"),
    Element("stability_disturbance_Nm", "the stability requirement's disturbance d", "N m",
            (0.0, REACH_DISTURBANCE_NM, 10.0), "seed 000's reaching load (3.98 N m) and a range about it",
            "0: the arms' reserve alone; 3.98 N m: seed 000's 1-kg jar at the 16-in reach (Methods B); 10 N m: a "
            "heavier or farther load"),
    Element("coactivation_share", "share of a co-activated muscle in its channel (LG, PL with MG; PT with TA)", "-",
            (0.0, 0.5, 1.0), "our assumption",
            "Gartman et al. 2008 name the co-activations, not how fully the channel recruits the second muscle; "
            "1 = as fully as the channel's own; 0 = no co-activation, seed 002's 16 muscles and soleus (Gartman: "
            "42 % of the postures without, 71 % with, on their model: a held-out check)"),
)


def value_text(value) -> str:
    """A variant's value as its row id and folder name write it (numbers by ``:g``)."""
    return f"{value:g}" if isinstance(value, (int, float)) else str(value)


def variant_folder(element: str, value) -> str:
    """The folder (under ``<subject_dir>/sensitivity/``) of a variant's own statics and maps."""
    return f"{element}_{value_text(value)}"


def coactivation_share(source: str) -> float | None:
    """The share of every co-activated muscle (each channel's muscles after its first) in ``source``'s channel
    table; None without co-activation; refused when they differ (one number to vary)."""
    shares = {float(v) for c in load_subject(source).channels for v in list(dict(c["muscles"]).values())[1:]}
    if len(shares) > 1:
        raise ValueError(f"{source}: the co-activated muscles have different shares {sorted(shares)}; one to vary")
    return shares.pop() if shares else None


def variant_channels(source: str, share: float, folder: Path) -> str:
    """A subject file in ``folder`` that is ``source`` with every co-activated muscle's share (each
    ``muscles = { ... }`` entry after the first) set to ``share``, or dropped for ``share`` 0 (no co-activation:
    only the channels' own muscles are driven): the same skeleton, another channel table."""
    path = shipped_file(source, "subject_") or Path(source)

    def one(m):
        entries = [e.split("=") for e in m.group(1).split(",")]
        kept = [f"{k.strip()} = {v.strip()}" if i == 0 else f"{k.strip()} = {float(share)!r}"
                for i, (k, v) in enumerate(entries) if i == 0 or share > 0]
        return "muscles = { " + ", ".join(kept) + " }"

    text, n = re.subn(r"(?m)^muscles\s*=\s*\{([^}]*)\}", one, Path(path).read_text())
    if n == 0:
        raise ValueError(f"{path}: no 'muscles = {{ ... }}' channel lines to vary")
    folder.mkdir(parents=True, exist_ok=True)
    out = folder / "subject.toml"
    out.write_text(text)
    if coactivation_share(str(out)) != (float(share) if share > 0 else None) or \
            human_model_hash(out) != human_model_hash(source):
        raise ValueError(f"{out}: the variant subject is not {source}'s body with co-activation share {share}")
    return str(out)


def variant_subject(source: str, strength: float, folder: Path) -> str:
    """A subject file in ``folder`` that is ``source`` (shipped name or TOML file) with ``strength_scale``
    replaced: the same body (the model hash is checked), another muscle strength."""
    path = shipped_file(source, "subject_") or Path(source)
    text, n = re.subn(r"(?m)^strength_scale\s*=\s*[0-9.eE+-]+", f"strength_scale = {float(strength)!r}",
                      Path(path).read_text())
    if n != 1:
        raise ValueError(f"{path}: need exactly one 'strength_scale = <number>' line to vary, found {n}")
    folder.mkdir(parents=True, exist_ok=True)
    out = folder / "subject.toml"
    out.write_text(text)
    if load_subject(out).strength_scale != float(strength) or human_model_hash(out) != human_model_hash(source):
        raise ValueError(f"{out}: the variant subject is not {source}'s body with strength {strength}")
    return str(out)


def _variant(subject_dir: str, spec: ProtocolSpec, element: str, value) -> tuple[ProtocolSpec, dict | None]:
    """Worker entry point: :meth:`_Inputs.variant` of the subject folder's default body."""
    return _Inputs(Path(subject_dir), spec).variant(element, value)


def neutral_run(spec: ProtocolSpec, condition: str, gains_vector) -> dict:
    """Worker entry point: standing at neutral for the protocol's duration; the steady effort of its last 3 s."""
    res = ProtocolContext.get(spec).run(condition, "neutral", UpperLimbGains.from_vector(gains_vector))
    failed = bool(res.metrics["failed"])
    t1 = spec.timing.duration
    return {"condition": condition, "failed": failed, "failure": res.metrics.get("failure"),
            "steady_effort_N": None if failed else steady_effort(res, t1 - STEADY_S, t1)}


def _stability(spec: ProtocolSpec, gains: UpperLimbGains) -> dict:
    """Stance stability at neutral with the muscles' stiffness under baseline stimulation and the posture follower."""
    ctx = ProtocolContext(spec)
    z = ctx.neutral.z
    index = [ctx.activation_map.output_names.index(n) for n in ctx.muscles.names]
    c0 = ctx.model.com(z)
    followed = ctx.activation_map.evaluate(float(c0[0]), float(c0[1]), extrapolate=True, clip=(0.0, 1.0))[index]
    # (activations, the controller's feedback stiffness): the muscles' forces enter the chain's equilibrium too
    under = {"baseline": (np.clip(ctx.baseline, 0.0, 1.0), None),
             "posture_follower": (followed, follower_stiffness(ctx.model, ctx.muscles, ctx.activation_map, z,
                                                               feedback_only=True))}
    out = {}
    for c, (a, K) in under.items():
        s = stance_stability(ctx.model, z, gains, spec.config.passive, extra_stiffness=K, walker=spec.config.walker,
                             muscles=ctx.muscles, activations=a)
        out[c] = {"n_unstable": s["n_unstable"], "min_eigenvalue": s["min_eigenvalue"],
                  "max_eigenvalue": max(s["eigenvalues"]), "worst_mode_joints": s["worst_mode_joints"]}
    return out


def _statics_counts(statics: dict) -> dict:
    r = statics["summary"]["reserves"]
    return {"n_postures": statics["summary"]["n_postures"], "n_holdable_strict": r["n_holdable_strict"],
            "n_holdable_lower_limb": r["n_holdable_lower_limb"], "strength_scale": statics["strength_scale"],
            "passive_scale": statics["passive"]["settings"]["scale"],
            "contact": statics["settings"].get("contact", "legacy"),
            # the stiffness of the statics (posturemap.muscles.stable_statics): the requirement's margin and how
            # many postures meet it (stable), also held with every reserve <= the threshold (holdable and stable)
            **{k: statics["summary"].get(k) for k in ("force_sharing", "stability_requirement", "n_stable",
                                                      "n_positive_stiffness", "n_holdable_stable",
                                                      "neutral_min_eigenvalue_Nm_per_rad")}}


class _Inputs:
    """The default body: its spec, statics, map fit and grid, checked to agree with each other."""

    def __init__(self, subject_dir: Path, spec: ProtocolSpec | None):
        self.dir = subject_dir
        self.source = subject_source(subject_dir)
        self.spec = spec or spec_from_artifacts(subject_dir, self.source)
        self.statics = read_verified_json(subject_dir / "statics.json")
        self.grid = load_grid(subject_dir / "postures.json")
        amap = load_map(self.spec.activation_map_path, expected_kind="activation_map")
        self.degree, self.fit = amap.degree, amap.metadata.get("fit", "least_squares")
        self.settings = StaticsSettings(**self.statics["settings"])
        self.strength = load_subject(self.source).strength_scale
        if self.grid["key"] != self.statics["grid_key"]:
            raise ValueError(f"{subject_dir}: statics.json was made on another grid: rerun the statics stage")
        if self.statics["strength_scale"] != self.strength:
            raise ValueError(f"{subject_dir}: statics.json has strength {self.statics['strength_scale']}, the subject "
                             f"{self.strength}: rerun the statics stage")
        if json.loads(to_json(dataclasses.asdict(self.spec.config.passive))) != self.statics["passive"]["settings"]:
            raise ValueError(f"{subject_dir}: statics.json's passive moments are not the simulator's")
        if self.spec.config.walker is None:
            raise ValueError("the walker sensitivity needs a walker in the protocol's SimulationConfig")
        self.defaults = {"strength_scale": self.strength, "passive_scale": self.spec.config.passive.scale,
                         "ankle_ligaments": self.spec.config.passive.ankle_ligaments,
                         "joint_damping": self.spec.config.passive.damping,
                         "walker_hand_stiffness": self.spec.config.walker.hand_stiffness,
                         "contact": self.settings.contact, "coactivation_share": coactivation_share(self.source),
                         "stability_tolerance_deg": self.settings.stability_tolerance_deg,
                         "stability_disturbance_Nm": self.settings.stability_disturbance_Nm}

    def key(self, gains: UpperLimbGains, elements) -> str:
        files = [self.spec.joint_map_path, self.spec.activation_map_path, self.dir / "statics.json"]
        return input_hash(SCHEMA, 3, self.spec.identity(), [Path(f).read_text() for f in files], self.grid["key"],
                          gains.to_dict(), [dataclasses.asdict(e) for e in elements], STEADY_S, MIRROR_CHECK)

    def variant(self, element: str, value: float) -> tuple[ProtocolSpec, dict | None]:
        """The variant's protocol spec and (strength and passive variants) its own statics."""
        base, config = self.spec, self.spec.config
        if element == "walker_hand_stiffness":
            walker = dataclasses.replace(config.walker, hand_stiffness=float(value))
            return dataclasses.replace(base, config=dataclasses.replace(config, walker=walker)), None
        if element == "joint_damping":
            passive = dataclasses.replace(config.passive, damping=float(value))
            return dataclasses.replace(base, config=dataclasses.replace(config, passive=passive)), None
        folder = self.dir / VARIANTS_FOLDER / variant_folder(element, value)
        folder.mkdir(parents=True, exist_ok=True)
        subject, passive, settings = self.source, config.passive, self.settings
        if element == "strength_scale":
            subject = variant_subject(self.source, value, folder)
        elif element == "coactivation_share":
            subject = variant_channels(self.source, value, folder)
        elif element == "passive_scale":
            passive = dataclasses.replace(passive, scale=float(value))
        elif element == "ankle_ligaments":
            passive = dataclasses.replace(passive, ankle_ligaments=str(value))
        elif element == "contact":
            settings = dataclasses.replace(settings, contact=str(value))
        elif element in ("stability_tolerance_deg", "stability_disturbance_Nm"):
            settings = dataclasses.replace(settings, **{element: float(value)})
        else:
            raise ValueError(f"unknown sensitivity element {element!r}")
        statics = run_activation_stage(self.grid, human_model(subject), folder, self.degree, settings, passive,
                                       fit=self.fit)
        shutil.copyfile(base.joint_map_path, folder / "joint_angle_map.json")
        own = spec_from_artifacts(folder, subject)
        spec = dataclasses.replace(base, subject=subject, joint_map_path=own.joint_map_path,
                                   activation_map_path=own.activation_map_path,
                                   baseline_activations=own.baseline_activations,
                                   config=dataclasses.replace(config, passive=passive))
        return spec, statics


MIRROR_CHECK = ("baseline", "right")       # the run whose left-side image checks a variant's mirror symmetry


def mirror_plan(targets) -> dict:
    """{right-side target: its left-side image} for the mirror pairs in ``targets``."""
    return {t: MIRROR_IMAGES[t] for t in targets if MIRROR_IMAGES.get(t) in targets}


def shift_runs(mirror: dict | None) -> list[tuple[str, str]]:
    """The (condition, target) runs a variant's shifts start with: all of them without a mirror plan; else
    the left side and the check pair's right side (:data:`MIRROR_CHECK`)."""
    return [(c, t) for c in SHIFT_CONDITIONS for t in TARGETS
            if mirror is None or t not in mirror or (c, t) == MIRROR_CHECK]


def mirror_shifts(mirror: dict | None, done: dict) -> dict:
    """What a variant's right-side shifts are, from its first runs ``done`` {(condition, target): metrics}:
    ``mirrored`` {(condition, right target): left image} when the check pair's mean efforts agree within
    :data:`~posturemap.simulation.gain_search.MIRROR_TOLERANCE` (relative) and neither fell, else the
    right-side runs still to ``run``."""
    if mirror is None:
        return {"check": None, "passed": False, "mirrored": {}, "run": []}
    c, right = MIRROR_CHECK
    a, b = done[c, mirror[right]], done[c, right]
    ok = not (a["failed"] or b["failed"])
    rel = abs(a["mean_effort_N"] - b["mean_effort_N"]) / max(abs(a["mean_effort_N"]), 1e-12) if ok else None
    passed = bool(ok and rel <= MIRROR_TOLERANCE)
    missing = [(cc, t) for cc in SHIFT_CONDITIONS for t in mirror if (cc, t) not in done]
    return {"check": f"{c} {right} vs {mirror[right]}", "relative_difference": rel, "tolerance": MIRROR_TOLERANCE,
            "passed": passed, "mirrored": {k: mirror[k[1]] for k in missing} if passed else {},
            "run": [] if passed else missing}


def _default_shifts(inputs: _Inputs, gains: UpperLimbGains) -> dict | None:
    """The protocol stage's metrics for the default body, if its summary is current; else None."""
    old = reusable(inputs.dir / "protocol_summary.json", protocol_key(inputs.spec, gains),
                   protocol_companions(inputs.dir))
    return None if old is None else {c: old["metrics"][c] for c in SHIFT_CONDITIONS}


def _shift_row(metrics: dict) -> dict:
    ok = {t: m["mean_effort_N"] for t, m in metrics.items() if not m["failed"]}
    return {"mean_effort_N": float(np.mean(list(ok.values()))) if ok else None, "efforts_N": ok,
            "failed_targets": [t for t in TARGETS if metrics[t]["failed"]]}


def _row(rid: str, r: dict, inputs: _Inputs, shifts: dict, stability: dict, neutral: dict, shifts_from: str) -> dict:
    """One variant's entry of ``sensitivity.json``."""
    walker, statics = r["spec"].config.walker, r["statics"] if r["statics"] is not None else inputs.statics
    origin = (DYNAMICS_ONLY[r["element"]] if r["element"] in DYNAMICS_ONLY else "statics.json" if rid == "default"
              else f"{VARIANTS_FOLDER}/{variant_folder(r['element'], r['value'])}/statics.json")
    return {"id": rid, "element": r["element"], "value": r["value"], "changes": r["changes"],
            "source_status": r["source_status"],
            "body": {"strength_scale": r["changes"].get("strength_scale", inputs.strength),
                     "passive_scale": r["spec"].config.passive.scale,
                     "ankle_ligaments": r["spec"].config.passive.ankle_ligaments,
                     "joint_damping_Nms_per_rad": r["spec"].config.passive.damping,
                     "walker_hand_stiffness_N_per_m": walker.hand_stiffness,
                     "walker_stiffness_Nm_per_rad": walker.stiffness,
                     "contact": r["changes"].get("contact", inputs.settings.contact),
                     "coactivation_share": r["changes"].get("coactivation_share",
                                                            inputs.defaults["coactivation_share"])},
            "statics": {**_statics_counts(statics), "from": origin}, "stability": stability, "neutral": neutral,
            "shifts": {c: _shift_row(shifts[c]) for c in SHIFT_CONDITIONS}, "shifts_from": shifts_from}


def run_sensitivity_stage(subject_dir: Path, gains: UpperLimbGains | None = None, *, spec: ProtocolSpec | None = None,
                          elements=ELEMENTS, scheduler=None, workers=None) -> dict:
    """The variants of :data:`ELEMENTS` into ``<subject_dir>/sensitivity.json`` (cached by its inputs' hash).

    ``gains``: the upper-limb gains of every run (default: ``gains.json``'s final gains); ``spec``: the
    default body's protocol (default: :func:`~posturemap.simulation.protocol.spec_from_artifacts`; a shorter
    ``timing`` for tests).  Holds the subject folder's lock."""
    subject_dir = Path(subject_dir)
    with locked(subject_dir):
        return _sensitivity(subject_dir, gains, spec, tuple(elements), scheduler, workers)


def _sensitivity(subject_dir, gains, spec, elements, scheduler, workers) -> dict:
    gains_source = "given"
    if gains is None:
        gains = UpperLimbGains.from_dict(read_verified_json(subject_dir / "gains.json")["final_gains"])
        gains_source = "gains.json (final gains of the Eq. 14 search)"
    inputs = _Inputs(subject_dir, spec)
    # an element the subject does not have (no co-activated muscle) is not varied
    elements = tuple(e for e in elements if inputs.defaults.get(e.name) is not None)
    if inputs.spec.timing.duration <= STEADY_S:
        raise ValueError(f"the steady effort needs runs longer than {STEADY_S} s")
    key = inputs.key(gains, elements)
    path = subject_dir / "sensitivity.json"
    old = reusable(path, key)
    if old is not None:
        return old
    t0 = time.perf_counter()
    for e in elements:
        if inputs.defaults[e.name] not in e.values:
            raise ValueError(f"{e.name}: the values {e.values} do not hold the default {inputs.defaults[e.name]}")
    rows = {"default": {"id": "default", "element": "default", "value": None, "changes": {},
                        "source_status": "the subject's body (every element at its default)",
                        "spec": inputs.spec, "statics": inputs.statics}}
    default_shifts = _default_shifts(inputs, gains)
    gv = gains.as_vector().tolist()
    # the right-side shifts are the left-side ones mirrored (every element is bilateral, the body mirror-
    # symmetric) once one pair agrees: per variant the check pair runs both sides, the other right-side runs
    # only if it disagrees (mirror_shifts)
    mirror = mirror_plan(TARGETS) if ProtocolContext.get(inputs.spec).model.has_mirror else None
    with make_executor(scheduler, workers, label="sensitivity runs") as ex:
        # the variants' statics and maps on the workers too (each writes its own folder)
        made = {f"{e.name}={value_text(v)}": (e, v, ex.submit(_variant, str(subject_dir), inputs.spec, e.name, v))
                for e in elements for v in e.values if v != inputs.defaults[e.name]}
        for rid, (e, v, f) in made.items():
            s, st = f.result()
            rows[rid] = {"id": rid, "element": e.name, "value": v, "changes": {e.name: v},
                         "source_status": e.source_status, "spec": s, "statics": st}
        futures = {}
        for rid, r in rows.items():
            for c in CONDITIONS:
                futures[rid, "neutral", c] = ex.submit(neutral_run, r["spec"], c, gv)
            if rid == "default" and default_shifts is not None:
                continue
            for c, t in shift_runs(mirror):
                futures[rid, c, t] = ex.submit(run_one, r["spec"], c, t, gv, None)
        stability = {rid: _stability(r["spec"], gains) for rid, r in rows.items()}
        done = {k: f.result() for k, f in futures.items()}
        mirrors = {}
        for rid, r in rows.items():
            if rid == "default" and default_shifts is not None:
                continue
            mirrors[rid] = mirror_shifts(mirror, {k[1:]: v for k, v in done.items() if k[0] == rid and k[1] != "neutral"})
            for c, t in mirrors[rid].pop("run"):          # the check disagreed: the right side runs as well
                futures[rid, c, t] = ex.submit(run_one, r["spec"], c, t, gv, None)
        done.update({k: f.result() for k, f in futures.items() if k not in done})
        for rid, m in mirrors.items():
            for (c, t), src in m["mirrored"].items():
                done[rid, c, t] = dict(done[rid, c, src], mirror_of=src)
    reused = default_shifts is not None
    out_rows = [{**_row(rid, r, inputs, default_shifts if rid == "default" and reused else
                        {c: {t: done[rid, c, t] for t in TARGETS} for c in SHIFT_CONDITIONS},
                        stability[rid], {c: done[rid, "neutral", c] for c in CONDITIONS},
                        "protocol_summary.json" if rid == "default" and reused else "this stage"),
                 "mirror": {k: v for k, v in mirrors[rid].items() if k != "mirrored"} | {
                     "mirrored_runs": sorted(f"{c} {t}" for c, t in mirrors[rid]["mirrored"])}
                 if rid in mirrors else None}
                for rid, r in rows.items()]
    summary = {"schema": SCHEMA, "schema_version": 2, "key": key, "gains": gains.to_dict(),
               "gains_source": gains_source,
               "timing": dataclasses.asdict(inputs.spec.timing), "steady_window_s": STEADY_S,
               "shift_conditions": list(SHIFT_CONDITIONS), "targets": list(TARGETS),
               "defaults": inputs.defaults,
               "elements": [{**dataclasses.asdict(e), "default": inputs.defaults[e.name],
                             "rows": ["default" if v == inputs.defaults[e.name] else f"{e.name}={value_text(v)}"
                                      for v in e.values]} for e in elements],
               "variants": out_rows, "n_runs": len(futures), "wall_time_s": time.perf_counter() - t0,
               "stability_definition": "stance_stability at neutral: gravity, the gains' shoulder springs, the passive "
                                       "moments, the walker's torso spring and the muscles' stiffness (baseline: fixed "
                                       "activations; follower: with the map's CoM feedback, symmetric part)"}
    write_summary(path, summary)
    return read_verified_json(path)          # as a rerun reads it (lists, not tuples)


__all__ = ["ELEMENTS", "Element", "neutral_run", "run_sensitivity_stage", "value_text", "variant_subject"]
