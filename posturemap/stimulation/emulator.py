"""An emulated RehaStim2 on a pseudo-terminal, for tests and for trying the CLI without hardware.

Written from the published ScienceMode2 packet format (:mod:`.sciencemode`'s docstring), not
from a device: it opens a ``pty.openpty()`` pair, offers the slave's path as the "serial port",
and a thread on the master side

* sends Init every ``init_period_s`` until the PC answers InitAck (as the device announces itself),
* acknowledges InitChannelListMode / StartChannelListMode / StopChannelListMode with result 0,
  checking their fields against the device's limits (result -2, parameter error, otherwise),
* records every packet it receives (:attr:`received`) and the state of its outputs, and
* models the device's own watchdog (our assumption of its timing, ``watchdog_s``, default 1 s): no
  packet for that long while stimulating turns the outputs off (recorded as ``"device_watchdog"``).

Faults to inject: :meth:`stop_acking` (the device goes silent: a timeout), :meth:`stimulation_error`
(an electrode / emergency-switch error packet), :meth:`unplug` (the master closes: the PC's next
read or write fails with EIO, as an unplugged USB-serial adapter).
"""

from __future__ import annotations

import dataclasses
import os
import pty
import select
import threading
import time
import tty

from .device_limits import REHASTIM2, DeviceLimits
from .sciencemode import Command, PacketReader, encode_packet


@dataclasses.dataclass(frozen=True)
class Received:
    """One packet as the emulated device received it (t: monotonic s)."""
    t: float
    number: int
    command: int
    data: bytes

    @property
    def name(self) -> str:
        try:
            return Command(self.command).name
        except ValueError:
            return f"command {self.command}"


@dataclasses.dataclass(frozen=True)
class ChannelListSetup:
    low_frequency_factor: int
    active: tuple                 # device channels, ascending
    low_frequency: tuple
    main_interval_ms: float


def decode_init_channel_list(data: bytes) -> ChannelListSetup:
    lff, mask, low, _ipi, msb, lsb, _mode = data[:7]
    def bits(m):
        return tuple(k + 1 for k in range(8) if m >> k & 1)
    return ChannelListSetup(lff, bits(mask), bits(low), 1.0 + 0.5 * (msb * 256 + lsb))


def decode_update(data: bytes, active) -> dict:
    """{device channel: (mode, pulse width µs, current mA)} of a StartChannelListMode."""
    if len(data) != 4 * len(active):
        raise ValueError(f"{len(data)} data bytes for {len(active)} active channels")
    return {ch: (data[4 * k], data[4 * k + 1] * 256 + data[4 * k + 2], data[4 * k + 3]) for k, ch in enumerate(active)}


class RehaStim2Emulator:
    """See the module docstring.  Use as a context manager; :attr:`port` is the path to open."""
    def __init__(self, limits: DeviceLimits = REHASTIM2, *, watchdog_s: float = 1.0, init_period_s: float = 0.05):
        self.limits, self.watchdog_s, self.init_period_s = limits, watchdog_s, init_period_s
        self.master, self._slave = pty.openpty()
        tty.setraw(self._slave)
        self.port = os.ttyname(self._slave)
        self.received: list[Received] = []
        self.events: list[tuple] = []                  # (t, what): "connected", "stimulating", "stopped", ...
        self.setup: ChannelListSetup | None = None     # the channel-list setup in force (None: not initialised)
        self.setups: list[ChannelListSetup] = []       # every accepted InitChannelListMode
        self.update_log: list[tuple] = []              # (t, {channel: (mode, pw, mA)}) of every accepted update
        self.output: dict = {}                          # what the outputs do now: {channel: (pw, mA)}
        self.connected = self.stimulating = False
        self._acking, self._unplugged, self._number = True, False, 0
        self._lock, self._quit = threading.Lock(), threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    # the faults
    def stop_acking(self) -> None:
        self._acking = False

    def stimulation_error(self, code: int = -2) -> None:
        self._send(Command.STIMULATION_ERROR, bytes((code & 0xFF,)))

    def unplug(self) -> None:
        with self._lock:
            self._unplugged = True
            os.close(self.master)

    # what was received
    def commands(self) -> list:
        return [r.name for r in self.received]

    def updates(self) -> list:
        """The accepted StartChannelListMode packets, in order: [{channel: (mode, pw µs, current mA)}, ...]."""
        return [u for _, u in self.update_log]

    def wait_for(self, predicate, timeout_s: float = 2.0) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if predicate(self):
                return True
            time.sleep(0.005)
        return predicate(self)

    def _send(self, command, data=b"") -> None:
        with self._lock:
            if self._unplugged:
                return
            os.write(self.master, encode_packet(self._number, command, data))
            self._number = (self._number + 1) % 256

    def _event(self, what) -> None:
        self.events.append((time.monotonic(), what))

    def _off(self, why) -> None:
        if self.stimulating:
            self.stimulating, self.output = False, {}
            self._event(why)

    def _handle(self, p) -> None:
        now = time.monotonic()
        self.received.append(Received(now, p.number, p.command, p.data))
        if p.command == Command.INIT_ACK:
            self.connected = True
            self._event("connected")
            return
        result = 0
        if p.command == Command.INIT_CHANNEL_LIST:
            s = decode_init_channel_list(p.data)
            lim = self.limits
            if not s.active or s.low_frequency_factor > lim.low_frequency_factor_max or \
                    not lim.interval_min_ms <= s.main_interval_ms <= lim.interval_max_ms:
                result = -2
            else:
                self.setup = s
                self.setups.append(s)
        elif p.command == Command.START_CHANNEL_LIST:
            try:
                pulses = decode_update(p.data, self.setup.active if self.setup else ())
            except ValueError:
                pulses = None
            if self.setup is None or pulses is None or any(
                    pw > self.limits.pw_max_us or mA > self.limits.current_max_mA for _, pw, mA in pulses.values()):
                result = -2 if self.setup is not None else -3
            else:
                self.update_log.append((now, pulses))
                self.output = {ch: (pw, mA) for ch, (_, pw, mA) in pulses.items() if mA > 0}
                if not self.stimulating:
                    self.stimulating = True
                    self._event("stimulating")
        elif p.command == Command.STOP_CHANNEL_LIST:
            self._off("stopped")
            self.setup = None
        elif p.command == Command.WATCHDOG:
            return
        else:
            self._send(Command.UNKNOWN_COMMAND)
            return
        if self._acking:
            self._send(p.command + 1, bytes((result & 0xFF,)))

    def _run(self) -> None:
        reader, last_init, last_rx = PacketReader(), 0.0, time.monotonic()
        while not self._quit.is_set():
            now = time.monotonic()
            if not self.connected and now - last_init >= self.init_period_s:
                self._send(Command.INIT, b"\x01")           # protocol version 1
                last_init = now
            if self.stimulating and now - last_rx > self.watchdog_s:
                self._off("device_watchdog")
            if self._unplugged:
                time.sleep(0.005)
                continue
            try:
                ready, _, _ = select.select([self.master], [], [], 0.005)
                data = os.read(self.master, 4096) if ready else b""
            except OSError:                     # unplugged (our fd closed) or the PC side gone
                time.sleep(0.005)
                continue
            for p in reader.feed(data):
                last_rx = time.monotonic()
                self._handle(p)

    def close(self) -> None:
        self._quit.set()
        self._thread.join(timeout=1.0)
        with self._lock:
            if not self._unplugged:
                os.close(self.master)
                self._unplugged = True
        os.close(self._slave)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


__all__ = ["ChannelListSetup", "Received", "RehaStim2Emulator", "decode_init_channel_list", "decode_update"]
