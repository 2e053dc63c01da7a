"""Subject configuration: who is standing, read from a TOML file.

A subject is what the model generator needs (height, mass, stance) plus the
settings later stages read (strength scaling of paralysed muscle, stimulation
channels).  Every value is SI (m, kg) unless its key says otherwise.

Validation is strict: an unknown key, a missing key or a value outside its
sensible range raises :class:`SubjectError` naming the key and the allowed
range, so a typo never silently falls back to a default.
"""

from __future__ import annotations

import dataclasses
import math
from importlib import resources
from pathlib import Path

from ..infra.artifacts import read_toml
from ..infra.errors import PosturemapError

GRAVITY = 9.80665  # m/s^2, standard gravity (used to turn a weight in N into a mass)

# key: (minimum, maximum, unit, description).  The ranges are wide on purpose:
# anything a human adult could be gives a valid model, nonsense is refused.
_RANGES = {
    "height": (1.2, 2.3, "m", "standing height"),
    "mass": (30.0, 200.0, "kg", "body mass"),
    "stance_width_fraction": (0.10, 0.40, "1/height", "lateral distance between the ankle joint centres, as a fraction of height"),
    "ankle_from_heel_fraction": (0.10, 0.40, "1/foot length", "ankle joint centre position behind which the heel lies"),
    "strength_scale": (0.05, 1.5, "-", "max isometric force scaling of paralysed muscle"),
}


class SubjectError(PosturemapError, ValueError):
    """A subject configuration that cannot describe a person."""


@dataclasses.dataclass(frozen=True)
class Subject:
    """Anthropometric description of one standing subject.

    ``stance_width_fraction`` default 0.204 puts the outer edges of the feet
    at shoulder width (Winter's biacromial width 0.259 H minus one foot width
    0.055 H), the seed-002 neutral stance "feet shoulder-width apart".
    """

    name: str
    height: float
    mass: float
    sex: str = "unspecified"
    stance_width_fraction: float = 0.204
    ankle_from_heel_fraction: float = 0.25
    strength_scale: float = 0.3
    source: str = ""
    notes: str = ""
    channels: tuple = ()

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name.strip():
            raise SubjectError("subject 'name' must be a non-empty string")
        if not self.name.replace("_", "").replace("-", "").isalnum():
            raise SubjectError(f"subject 'name' {self.name!r} may only hold letters, digits, '_' and '-' (it names files)")
        for key, (lo, hi, unit, what) in _RANGES.items():
            value = getattr(self, key)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise SubjectError(f"subject key '{key}' ({what}) must be a finite number in {unit}, got {value!r}")
            if not (lo <= float(value) <= hi):
                raise SubjectError(
                    f"subject key '{key}' ({what}) = {value} {unit} is outside the allowed range [{lo}, {hi}] {unit}"
                )
        if self.sex not in ("male", "female", "unspecified"):
            raise SubjectError(f"subject key 'sex' must be 'male', 'female' or 'unspecified', got {self.sex!r}")
        bmi = self.mass / self.height**2
        if not (12.0 <= bmi <= 60.0):
            raise SubjectError(
                f"height {self.height} m with mass {self.mass} kg gives a body-mass index of {bmi:.1f} kg/m^2, "
                "outside the range [12, 60] a standing model can represent"
            )

    @property
    def weight(self) -> float:
        """Body weight in N."""
        return self.mass * GRAVITY


_TOP_KEYS = {"name", "height", "mass", "weight", "sex", "stance_width_fraction", "ankle_from_heel_fraction",
             "strength_scale", "source", "notes", "channels"}


def subject_from_dict(data: dict) -> Subject:
    """Build a subject from a parsed TOML table; ``weight`` (N) may replace ``mass``."""
    unknown = set(data) - _TOP_KEYS
    if unknown:
        raise SubjectError(f"unknown subject key(s) {sorted(unknown)}; allowed keys are {sorted(_TOP_KEYS)}")
    data = dict(data)
    if "weight" in data:
        if "mass" in data:
            raise SubjectError("give either 'mass' (kg) or 'weight' (N), not both")
        weight = data.pop("weight")
        if isinstance(weight, bool) or not isinstance(weight, (int, float)) or not math.isfinite(weight) or weight <= 0:
            raise SubjectError(f"subject key 'weight' (body weight) must be a positive finite number in N, got {weight!r}")
        data["mass"] = float(weight) / GRAVITY
    for key in ("name", "height", "mass"):
        if key not in data:
            raise SubjectError(f"subject is missing the required key '{key}'")
    data["channels"] = tuple(dict(c) for c in data.get("channels", ()))
    return Subject(**data)


def load_subject(path_or_name: str | Path) -> Subject:
    """Load a subject TOML file, or a shipped subject by name (``audu2014``, ``nataraj2012``)."""
    data = read_toml(path_or_name, shipped_prefix="subject_", error=SubjectError, what="subject",
                     unknown_name=f"no shipped subject named {str(path_or_name)!r}; "
                                  f"shipped: {', '.join(shipped_subjects())}")
    if "subject" not in data:
        raise SubjectError(f"subject file {path_or_name} has no [subject] table")
    if not isinstance(data["subject"], dict):
        raise SubjectError(f"subject file {path_or_name}: 'subject' must be a table, got {data['subject']!r}")
    # [stimulator] (the device channel map) is read by posturemap.stimulation.device_limits, not here
    unknown = sorted(set(data) - {"subject", "stimulator"})
    if unknown:
        raise SubjectError(f"subject file {path_or_name}: unknown top-level table(s) or key(s) {unknown}; a subject "
                           "file holds one [subject] table (channels as [[subject.channels]]) and optionally a "
                           "[stimulator] device channel map")
    return subject_from_dict(data["subject"])


def shipped_subjects() -> list[str]:
    folder = resources.files("posturemap") / "data"
    return sorted(p.name[len("subject_"):-len(".toml")] for p in folder.iterdir() if p.name.startswith("subject_"))
