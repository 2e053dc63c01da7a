"""Stimulation channels: what each one stimulates, its limits and its recruitment curve.

A channel is an electrode (implanted or surface) driven by pulse width at a
fixed amplitude and frequency.  Its *recruitment* r(pw) in [0, 1] is the
fraction of the target muscle(s) it activates: piecewise linear between a
threshold and a saturation pulse width, the usual first approximation of
measured recruitment curves (Crago, Peckham & Thrope, IEEE TBME 1980;
Durfee & MacLean, IEEE TBME 1989), invertible in closed form for a
controller that must turn a wanted activation into a pulse width.  A channel
activates each of its muscles by ``share * r(pw)``; shares of several
channels on one muscle add (e.g. implanted + surface erector spinae), and the
muscle's activation is clipped at 1.

Normalised stimulation as in seed 000: W = 0 is the channel's standing
minimum pulse width, W = 1 its maximum.

The table lives in the subject TOML as ``[[subject.channels]]`` entries and is
validated here with clear errors (min <= max <= device limit, known muscles,
no duplicates).
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
from ..infra.errors import PosturemapError

DEVICE_MAX_PULSE_WIDTH_US = 250.0      # the seed-000 stimulators: 0-250 us
DEVICE_MAX_AMPLITUDE_MA = {"implanted": 20.0, "surface": 100.0}
_KEYS = {"name", "muscles", "kind", "amplitude_mA", "pw_min_us", "pw_max_us", "frequency_hz", "threshold_us",
         "saturation_us", "notes", "support"}


class ChannelError(PosturemapError, ValueError):
    """A channel table that a stimulator must not be driven with."""


@dataclasses.dataclass(frozen=True)
class Channel:
    name: str
    muscles: tuple             # ((muscle name, share in (0, 1]), ...)
    kind: str                  # "implanted" or "surface"
    amplitude_mA: float
    pw_min_us: float           # standing minimum: never stimulate below it
    pw_max_us: float
    frequency_hz: float = 20.0
    threshold_us: float = 20.0
    saturation_us: float = 200.0
    notes: str = ""
    support: bool | None = None  # used for basic standing support (seed 000 Table 1 '*'); None: pw_min_us > 0

    @property
    def is_support(self) -> bool:
        """A standing-support channel: under constant stimulation, not under feedback (seed 000, Discussion)."""
        return bool(self.support) if self.support is not None else self.pw_min_us > 0

    def recruitment(self, pw_us):
        """Fraction of the channel's muscles recruited at pulse width ``pw_us``."""
        pw = np.asarray(pw_us, dtype=float)
        return np.clip((pw - self.threshold_us) / (self.saturation_us - self.threshold_us), 0.0, 1.0)

    def pulse_width_for(self, recruitment):
        """Smallest pulse width within [pw_min, pw_max] giving at least ``recruitment`` (clipped).

        ``recruitment`` is first clipped to [0, 1].  r <= 0 needs no stimulation above the standing
        minimum: pw_min (not threshold_us, which would recruit nothing yet stimulate more).  Otherwise
        ``threshold + r (saturation - threshold)`` clipped to [pw_min, pw_max] (pw_max when r is out
        of the channel's reach).  NaN stays NaN (the :class:`~posturemap.stimulator.Stimulator` flags
        it).  A scalar in gives a scalar out.
        """
        r = np.clip(np.asarray(recruitment, dtype=float), 0.0, 1.0)
        pw = np.clip(self.threshold_us + r * (self.saturation_us - self.threshold_us), self.pw_min_us, self.pw_max_us)
        return np.where(r <= 0.0, self.pw_min_us, pw)[()]

    def pulse_width_from_normalised(self, w):
        """Seed 000's normalised stimulation: 0 = standing minimum, 1 = maximum."""
        w = np.clip(np.asarray(w, dtype=float), 0.0, 1.0)
        return self.pw_min_us + w * (self.pw_max_us - self.pw_min_us)

    def normalised_from_pulse_width(self, pw_us):
        span = self.pw_max_us - self.pw_min_us
        if span <= 0:
            return np.zeros_like(np.asarray(pw_us, dtype=float))
        return np.clip((np.asarray(pw_us, dtype=float) - self.pw_min_us) / span, 0.0, 1.0)


_NUMBER_KEYS = ("amplitude_mA", "pw_min_us", "pw_max_us", "frequency_hz", "threshold_us", "saturation_us")


def _number(value, what: str) -> float:
    """A finite int or float (never a string, a bool or NaN: TOML ``"12"`` is text, not 12)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
        raise ChannelError(f"{what} must be a finite number, got {value!r}")
    return float(value)


def _channel_from_dict(d: dict, known_muscles) -> Channel:
    unknown = set(d) - _KEYS
    name = d.get("name", "?")
    if unknown:
        raise ChannelError(f"channel {name!r}: unknown key(s) {sorted(unknown)}; allowed {sorted(_KEYS)}")
    for key in ("name", "muscles", "kind", "amplitude_mA", "pw_min_us", "pw_max_us"):
        if key not in d:
            raise ChannelError(f"channel {name!r} lacks the key '{key}'")
    for key in _NUMBER_KEYS:
        if key in d:
            _number(d[key], f"channel {name!r}: {key}")
    if not isinstance(d["name"], str) or not d["name"]:
        raise ChannelError(f"channel name must be a non-empty string, got {d['name']!r}")
    if not isinstance(d.get("notes", ""), str):
        raise ChannelError(f"channel {name!r}: notes must be a string")
    if "support" in d and not isinstance(d["support"], bool):
        raise ChannelError(f"channel {name!r}: support must be true or false, got {d['support']!r}")
    if d["kind"] not in DEVICE_MAX_AMPLITUDE_MA:
        raise ChannelError(f"channel {name!r}: kind must be 'implanted' or 'surface', got {d['kind']!r}")
    muscles = d["muscles"]
    if isinstance(muscles, str):
        muscles = {muscles: 1.0}
    if not isinstance(muscles, dict) or not muscles:
        raise ChannelError(f"channel {name!r}: 'muscles' must map muscle names to shares in (0, 1]")
    for m, share in muscles.items():
        if known_muscles is not None and m not in known_muscles:
            raise ChannelError(f"channel {name!r} stimulates unknown muscle {m!r}; known: {', '.join(known_muscles)}")
        if not isinstance(m, str) or not (0 < _number(share, f"channel {name!r}: share of {m!r}") <= 1):
            raise ChannelError(f"channel {name!r}: share of {m!r} must be in (0, 1], got {share}")
    ch = Channel(name=d["name"], muscles=tuple(sorted((m, float(s)) for m, s in muscles.items())), kind=d["kind"],
                 amplitude_mA=float(d["amplitude_mA"]), pw_min_us=float(d["pw_min_us"]),
                 pw_max_us=float(d["pw_max_us"]), frequency_hz=float(d.get("frequency_hz", 20.0)),
                 threshold_us=float(d.get("threshold_us", 20.0)), saturation_us=float(d.get("saturation_us", 200.0)),
                 notes=str(d.get("notes", "")), support=d.get("support"))
    if not (0 <= ch.pw_min_us <= ch.pw_max_us <= DEVICE_MAX_PULSE_WIDTH_US):
        raise ChannelError(f"channel {ch.name!r}: need 0 <= pw_min_us ({ch.pw_min_us}) <= pw_max_us ({ch.pw_max_us}) "
                           f"<= device limit {DEVICE_MAX_PULSE_WIDTH_US} us")
    if not (0 < ch.amplitude_mA <= DEVICE_MAX_AMPLITUDE_MA[ch.kind]):
        raise ChannelError(f"channel {ch.name!r}: amplitude {ch.amplitude_mA} mA outside (0, "
                           f"{DEVICE_MAX_AMPLITUDE_MA[ch.kind]}] mA for a {ch.kind} channel")
    if not (0 <= ch.threshold_us < ch.saturation_us):
        raise ChannelError(f"channel {ch.name!r}: need 0 <= threshold_us < saturation_us")
    if not (1.0 <= ch.frequency_hz <= 100.0):
        raise ChannelError(f"channel {ch.name!r}: frequency {ch.frequency_hz} Hz outside [1, 100] Hz")
    return ch


@dataclasses.dataclass(frozen=True)
class ChannelTable:
    channels: tuple

    @functools.cached_property
    def names(self) -> tuple:
        return tuple(c.name for c in self.channels)

    def __getitem__(self, name) -> Channel:
        for c in self.channels:
            if c.name == name:
                return c
        raise KeyError(f"no channel {name!r}; channels: {', '.join(self.names)}")

    def __len__(self):
        return len(self.channels)

    @property
    def pw_min(self) -> np.ndarray:
        return np.array([c.pw_min_us for c in self.channels])

    @property
    def pw_max(self) -> np.ndarray:
        return np.array([c.pw_max_us for c in self.channels])

    def muscle_names(self) -> tuple:
        return tuple(sorted({m for c in self.channels for m, _ in c.muscles}))

    def activation_matrix(self, muscle_names) -> np.ndarray:
        """S (n_muscles x n_channels): muscle activation = clip(S @ recruitment, 0, 1).  Built once per muscle
        list (a controller asks every 50 ms) and returned read-only."""
        key = tuple(muscle_names)
        cache = self.__dict__.setdefault("_matrices", {})      # (a frozen dataclass: its __dict__ holds the cache)
        if key not in cache:
            S = np.zeros((len(key), len(self.channels)))
            for j, c in enumerate(self.channels):
                for m, share in c.muscles:
                    if m in key:
                        S[key.index(m), j] = share
            S.setflags(write=False)
            cache[key] = S
        return cache[key]

    @functools.cached_property
    def _limits(self) -> dict:
        """Per-channel arrays of the fields the vectorised conversions use (the channels are immutable)."""
        return {k: np.array([getattr(c, k) for c in self.channels], dtype=float)
                for k in ("threshold_us", "saturation_us", "pw_min_us", "pw_max_us")}

    def activations(self, pulse_widths_us, muscle_names) -> np.ndarray:
        pw = np.asarray(pulse_widths_us, dtype=float)
        if pw.shape != (len(self.channels),):
            raise ValueError(f"need {len(self.channels)} pulse widths, got shape {pw.shape}")
        lim = self._limits          # Channel.recruitment, elementwise over the channels (the same operations)
        r = np.clip((pw - lim["threshold_us"]) / (lim["saturation_us"] - lim["threshold_us"]), 0.0, 1.0)
        return np.clip(self.activation_matrix(muscle_names) @ r, 0.0, 1.0)

    def pulse_widths_from_normalised(self, w) -> np.ndarray:
        w = np.asarray(w, dtype=float)
        if w.shape != (len(self.channels),):
            raise ValueError(f"need {len(self.channels)} normalised values, got shape {w.shape}")
        lim = self._limits          # Channel.pulse_width_from_normalised, elementwise
        return lim["pw_min_us"] + np.clip(w, 0.0, 1.0) * (lim["pw_max_us"] - lim["pw_min_us"])


def channel_table(entries, known_muscles=None) -> ChannelTable:
    """Validate a list of channel dicts (as in a subject TOML) into a table."""
    if not entries:
        raise ChannelError("the subject has no stimulation channels ([[subject.channels]] entries)")
    chans = [_channel_from_dict(dict(e), known_muscles) for e in entries]
    names = [c.name for c in chans]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ChannelError(f"duplicate channel name(s) {dup}")
    return ChannelTable(tuple(chans))
