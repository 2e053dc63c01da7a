"""A stimulator device's own limits and the channel map that wires our channels to it.

The map lives in a ``[stimulator]`` table of the subject TOML (or of a separate TOML file)::

    [stimulator]
    device = "rehastim2"
    [[stimulator.channels]]
    channel = "LVL"          # our channel (the subject's [[subject.channels]] name)
    device_channel = 1       # the device's output, 1..8 on a RehaStim2
    current_mA = 20          # optional; default the channel's amplitude_mA, never above it
    frequency_hz = 20.0      # optional; default the channel's frequency_hz

:func:`plan_stimulation` checks the map against the channel table and the device's limits (channel
count, pulse-width and current ranges, current resolution, the stimulation interval and which
frequencies channel-list mode can give at once) *before* any port is opened, and raises
:class:`DeviceLimitError` naming the conflict.  A subject with more channels than the device has is
refused unless the map says which ones go; unmapped channels are then never sent.

RehaStim2 limits (ScienceMode2, Hasomed, "ScienceMode2 - Description and Protocol", sections 2.2
and 4.3, as restated in the docstrings of pysciencemode 1.1.5, s2mLab/pyomeca, which has driven the
device): 8 channels; pulse width 0..500 µs in 1 µs steps, the current firmware raising anything
below 20 µs to 20 µs; current 0..130 mA in whole mA (one byte per channel); one main stimulation
interval for all channels, 8..1025 ms in 0.5-ms steps (≈ 0.98..125 Hz), and a low-frequency factor
0..7 by which flagged channels skip main periods (they pulse every (factor + 1)-th period).
"""

from __future__ import annotations

import dataclasses
import enum
import math

from ..infra.artifacts import read_toml
from ..infra.errors import PosturemapError
from .channels import ChannelTable


class DeviceLimitError(PosturemapError, ValueError):
    """A channel map or channel table that the device cannot (or must not) be driven with."""


class DeviceModel(enum.StrEnum):
    """Stimulators a sink can drive (ScienceMode 4 for the P24 is not implemented)."""
    REHASTIM2 = "rehastim2"


@dataclasses.dataclass(frozen=True)
class DeviceLimits:
    """A device's limits (units in the field names); the sources are in the module docstring."""
    model: DeviceModel
    n_channels: int
    pw_max_us: float
    pw_floor_us: float          # the firmware raises a shorter pulse to this: we send such a channel off
    current_max_mA: float
    current_step_mA: float
    interval_min_ms: float
    interval_max_ms: float
    interval_step_ms: float
    low_frequency_factor_max: int


REHASTIM2 = DeviceLimits(DeviceModel.REHASTIM2, n_channels=8, pw_max_us=500.0, pw_floor_us=20.0,
                         current_max_mA=130.0, current_step_mA=1.0, interval_min_ms=8.0, interval_max_ms=1025.0,
                         interval_step_ms=0.5, low_frequency_factor_max=7)
LIMITS = {DeviceModel.REHASTIM2: REHASTIM2}


@dataclasses.dataclass(frozen=True)
class MappedChannel:
    """One of our channels on one device output: current (mA) and frequency (Hz) it is driven with."""
    channel: str                 # our channel name
    index: int                   # its position in the channel table (= in a Frame's pulse widths)
    device_channel: int          # 1-based device output
    current_mA: float
    frequency_hz: float
    low_frequency: bool          # pulses every (low_frequency_factor + 1)-th main period
    kind: str                    # the channel's electrode kind (implanted / surface), for the printout
    pw_min_us: float             # the channel table's limits: a frame outside them is not a safety-layer frame
    pw_max_us: float


@dataclasses.dataclass(frozen=True)
class StimulationPlan:
    """What a device will be driven with: checked against the table and the device (:func:`plan_stimulation`)."""
    limits: DeviceLimits
    channel_names: tuple         # the whole table, in frame order
    mapped: tuple                # MappedChannel, ascending device_channel
    main_interval_ms: float
    low_frequency_factor: int

    @property
    def unmapped(self) -> tuple:
        used = {m.channel for m in self.mapped}
        return tuple(n for n in self.channel_names if n not in used)

    @property
    def main_frequency_hz(self) -> float:
        return 1000.0 / self.main_interval_ms

    def describe(self) -> str:
        """The printout an armed start shows: what will be stimulated, where, how strongly."""
        lines = [(f"{self.limits.model.value}: main stimulation interval {self.main_interval_ms:g} ms "
                  f"({self.main_frequency_hz:g} Hz), low-frequency factor {self.low_frequency_factor}")]
        for m in self.mapped:
            lines.append(f"  device channel {m.device_channel}: {m.channel} ({m.kind}) {m.current_mA:g} mA, "
                         f"{m.frequency_hz:g} Hz, pulse width from the safety layer's frames "
                         f"(< {self.limits.pw_floor_us:g} us sent as off)")
        if self.unmapped:
            lines.append(f"  not connected (never sent): {', '.join(self.unmapped)}")
        return "\n".join(lines)


def _int_key(entry, key, where):
    v = entry.get(key)
    if isinstance(v, bool) or not isinstance(v, int):
        raise DeviceLimitError(f"{where}: {key} must be an integer, got {v!r}")
    return v


def _num_key(entry, key, where, default):
    v = entry.get(key, default)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise DeviceLimitError(f"{where}: {key} must be a finite number, got {v!r}")
    return float(v)


@dataclasses.dataclass(frozen=True)
class DeviceMap:
    """The ``[stimulator]`` table: the device model and the channel entries (None: no map given)."""
    device: DeviceModel
    entries: tuple | None        # ({"channel":..., "device_channel":..., ...}, ...)
    source: str = ""

    @classmethod
    def from_table(cls, table: dict, source: str = "") -> DeviceMap:
        where = f"[stimulator] of {source}" if source else "[stimulator]"
        unknown = set(table) - {"device", "channels"}
        if unknown:
            raise DeviceLimitError(f"{where}: unknown key(s) {sorted(unknown)}; allowed: channels, device")
        try:
            device = DeviceModel(table.get("device", DeviceModel.REHASTIM2.value))
        except ValueError:
            raise DeviceLimitError(f"{where}: device must be one of {[d.value for d in DeviceModel]}, got "
                                   f"{table.get('device')!r}") from None
        entries = table.get("channels")
        if entries is not None:
            if not isinstance(entries, list) or not all(isinstance(e, dict) for e in entries):
                raise DeviceLimitError(f"{where}: channels must be [[stimulator.channels]] tables")
            for e in entries:
                bad = set(e) - {"channel", "device_channel", "current_mA", "frequency_hz"}
                if bad:
                    raise DeviceLimitError(f"{where}: unknown key(s) {sorted(bad)} in a channel entry; allowed: "
                                           "channel, current_mA, device_channel, frequency_hz")
            entries = tuple(dict(e) for e in entries)
        return cls(device, entries, source)


def load_device_map(path) -> DeviceMap:
    """The ``[stimulator]`` table of a TOML file (a subject file or a separate one); no table: no map."""
    data = read_toml(path, shipped_prefix="subject_", error=DeviceLimitError, what="device map",
                     unknown_name=f"no shipped subject or file named {str(path)!r}")
    table = data.get("stimulator")
    if table is None:
        return DeviceMap(DeviceModel.REHASTIM2, None, str(path))
    if not isinstance(table, dict):
        raise DeviceLimitError(f"{path}: 'stimulator' must be a table")
    return DeviceMap.from_table(table, str(path))


def _main_interval(freqs, lim: DeviceLimits, where: str):
    """The main interval (ms) and low-frequency factor that give every frequency in ``freqs`` (Hz) at once."""
    f_main = max(freqs)
    interval = 1000.0 / f_main
    coded = round((interval - 1.0) / lim.interval_step_ms)   # the protocol codes (interval - 1 ms) / 0.5 ms
    if not (lim.interval_min_ms <= interval <= lim.interval_max_ms) or \
            not math.isclose(1.0 + coded * lim.interval_step_ms, interval, rel_tol=0, abs_tol=1e-9):
        raise DeviceLimitError(
            f"{where}: frequency {f_main:g} Hz needs a stimulation interval of {interval:g} ms; the "
            f"{lim.model.value} takes {lim.interval_min_ms:g}..{lim.interval_max_ms:g} ms in "
            f"{lim.interval_step_ms:g}-ms steps ({1000 / lim.interval_max_ms:.3g}..{1000 / lim.interval_min_ms:g} Hz)")
    slow = sorted({f for f in freqs if not math.isclose(f, f_main)})
    factor = 0
    if slow:
        ratio = f_main / slow[0]
        factor = round(ratio) - 1
        if len(slow) > 1 or not math.isclose(ratio, factor + 1, abs_tol=1e-9) or \
                not 1 <= factor <= lim.low_frequency_factor_max:
            raise DeviceLimitError(
                f"{where}: frequencies {sorted(set(freqs))} Hz cannot be given at once: channel-list mode has "
                f"one main frequency ({f_main:g} Hz) and one lower frequency main / (k + 1), k = 1.."
                f"{lim.low_frequency_factor_max}")
    return 1.0 + coded * lim.interval_step_ms, factor


def plan_stimulation(table: ChannelTable, device_map: DeviceMap | None = None) -> StimulationPlan:
    """Check the map against the channel table and the device's limits; the plan, or a DeviceLimitError."""
    device_map = device_map or DeviceMap(DeviceModel.REHASTIM2, None)
    lim = LIMITS[device_map.device]
    where = f"channel map{' of ' + device_map.source if device_map.source else ''} ({lim.model.value})"
    entries = device_map.entries
    if entries is None:
        if len(table) > lim.n_channels:
            raise DeviceLimitError(
                f"{where}: the subject has {len(table)} channels ({', '.join(table.names)}) and the "
                f"{lim.model.value} has {lim.n_channels}: choose the ones to drive in [[stimulator.channels]]")
        entries = tuple({"channel": n, "device_channel": k + 1} for k, n in enumerate(table.names))
    if not entries:
        raise DeviceLimitError(f"{where}: no channels mapped")
    seen_ours, seen_dev, rows = set(), set(), []
    for e in entries:
        name = e.get("channel")
        if name not in table.names:
            raise DeviceLimitError(f"{where}: channel {name!r} is not in the subject's table "
                                   f"({', '.join(table.names)})")
        dev = _int_key(e, "device_channel", f"{where}, {name}")
        if not 1 <= dev <= lim.n_channels:
            raise DeviceLimitError(f"{where}, {name}: device_channel {dev} outside 1..{lim.n_channels}")
        if name in seen_ours or dev in seen_dev:
            raise DeviceLimitError(f"{where}: {name} or device channel {dev} mapped twice")
        seen_ours.add(name)
        seen_dev.add(dev)
        ch = table[name]
        current = _num_key(e, "current_mA", f"{where}, {name}", ch.amplitude_mA)
        if not 0 < current <= min(lim.current_max_mA, ch.amplitude_mA):
            raise DeviceLimitError(f"{where}, {name}: current {current:g} mA outside (0, {min(lim.current_max_mA, ch.amplitude_mA):g}] mA "
                                   f"(the device's {lim.current_max_mA:g} mA and the channel table's "
                                   f"amplitude_mA {ch.amplitude_mA:g})")
        if not math.isclose(current / lim.current_step_mA, round(current / lim.current_step_mA), abs_tol=1e-9):
            raise DeviceLimitError(f"{where}, {name}: current {current:g} mA is not a multiple of the device's "
                                   f"{lim.current_step_mA:g}-mA step")
        if ch.pw_max_us > lim.pw_max_us:
            raise DeviceLimitError(f"{where}, {name}: pw_max_us {ch.pw_max_us:g} above the device's "
                                   f"{lim.pw_max_us:g} us")
        freq = _num_key(e, "frequency_hz", f"{where}, {name}", ch.frequency_hz)
        if freq <= 0:
            raise DeviceLimitError(f"{where}, {name}: frequency_hz must be positive, got {freq:g}")
        rows.append((dev, name, table.names.index(name), current, freq, ch.kind, ch.pw_min_us, ch.pw_max_us))
    interval, factor = _main_interval([r[4] for r in rows], lim, where)
    f_main = max(r[4] for r in rows)
    mapped = tuple(MappedChannel(name, idx, dev, cur, freq, not math.isclose(freq, f_main), kind, lo, hi)
                   for dev, name, idx, cur, freq, kind, lo, hi in sorted(rows))
    return StimulationPlan(lim, tuple(table.names), mapped, interval, factor)
