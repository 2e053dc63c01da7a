"""ScienceMode2 on the wire: packets, a POSIX serial port and :class:`ScienceModeSink` for a Hasomed RehaStim2.

Why our own packet layer and not the ``pysciencemode`` client (which is on the package index): its
RehaStim2 class waits for every acknowledgement in an unbounded busy loop (``_get_last_ack`` /
``_read_packet`` poll the port until a packet arrives), and its constructor waits the same way for the
device's Init.  An unplugged cable or a silent device then hangs the process with stimulation on
-- the opposite of the fail-safe this sink must give.  So the packets are written here from the
published format ("ScienceMode2 - Description and Protocol", Hasomed, section 2.2 packet structure
and 4.3 stimulation commands), checked against how pysciencemode 1.1.5 (s2mLab) builds them, with a
deadline on every read.  No new dependency: the port is opened with ``termios`` (POSIX only).

Packet (all bytes; ``^`` is XOR)::

    0xF0 | 0x81 | checksum ^ 0x55 | 0x81 | length ^ 0x55 | payload (stuffed) | 0x0F

payload = packet number (0..255), command, data.  *Stuffing*: a payload byte that is one of
0xF0, 0x0F, 0x81, 0x55, 0x0A is sent as 0x81 followed by the byte ^ 0x55, so start and stop
bytes never occur inside.  *length* counts the stuffed payload bytes; *checksum* is CRC-8
(polynomial 0x07, initial value 0, as pysciencemode's ``crccheck.crc.Crc8``) of the stuffed payload.

Session (the PC side): the device sends Init (1, data = protocol version); we answer InitAck (2,
the device's packet number, data = 0).  InitChannelListMode (30) sets the active channels, the
main stimulation interval and the low-frequency factor; StartChannelListMode (32) starts or updates
the pulse (mode, pulse width MSB/LSB in µs, current in mA) of every active channel, in ascending
channel order; StopChannelListMode (34) stops.  Each is acknowledged by command + 1 with a result
byte (0 = ok, negative = error); StimulationError (38) reports an emergency switch, electrode or
module error at any time.  The device stops by itself when the PC falls silent (Watchdog, 4, keeps
an idle link up; we send a frame every 50 ms instead).

Fail-safe (``docs/stimulator.md``): nothing opens the port unless the sink is *armed*; any error,
timeout, device error or closed port while running sends StopChannelListMode (best effort) before
the port closes and the error propagates; :meth:`ScienceModeSink.close` sends it on every normal or
exceptional end (Ctrl-C, SIGTERM through :func:`terminate_on_sigterm`), and an ``atexit`` hook sends it
if the process exits with the sink still open.
"""

from __future__ import annotations

import atexit
import collections
import contextlib
import dataclasses
import enum
import math
import os
import select
import signal
import termios
import threading
import time

from ..infra.errors import PosturemapError
from .device_limits import StimulationPlan
from .sinks import Sink
from .stimulator import Frame

START, STOP, STUFF, KEY = 0xF0, 0x0F, 0x81, 0x55
_STUFFED = frozenset((0xF0, 0x0F, 0x81, 0x55, 0x0A))
BAUD = termios.B460800            # RehaStim2: 460800 baud, 8 data bits, even parity, 1 stop bit
INTER_PULSE_CODE = 1              # (inter-pulse interval 2 ms - 1.5 ms) * 2: only used by doublets/triplets
MODE_SINGLE = 0                   # one biphasic pulse per period on a channel
ACK_TIMEOUT_S = 0.1               # our choice: two 50-ms frames for an acknowledgement, then stop
EMULATOR_ACK_TIMEOUT_S = 1.0      # the emulated device is a Python thread: a loaded machine must not time it out


class Command(enum.IntEnum):
    """ScienceMode2 command numbers (section 4)."""
    INIT = 1
    INIT_ACK = 2
    UNKNOWN_COMMAND = 3
    WATCHDOG = 4
    INIT_CHANNEL_LIST = 30
    INIT_CHANNEL_LIST_ACK = 31
    START_CHANNEL_LIST = 32
    START_CHANNEL_LIST_ACK = 33
    STOP_CHANNEL_LIST = 34
    STOP_CHANNEL_LIST_ACK = 35
    STIMULATION_ERROR = 38


STIMULATION_ERRORS = {-1: "emergency switch activated or not connected", -2: "electrode error",
                      -3: "stimulation module error"}
ACK_ERRORS = {-1: "transfer error", -2: "parameter error", -3: "wrong mode error", -8: "busy error"}


class ScienceModeError(PosturemapError, RuntimeError):
    """The device link failed (stimulation was stopped as far as the link allowed)."""


class DeviceTimeout(ScienceModeError):
    """No acknowledgement within the deadline."""


class DeviceDisconnected(ScienceModeError):
    """The port closed or failed (EIO: an unplugged USB-serial adapter, a closed pseudo-terminal)."""


class DeviceRefused(ScienceModeError):
    """The device answered with an error (a negative result or a StimulationError)."""


class NotArmedError(PosturemapError, RuntimeError):
    """A stimulation start without the explicit arming flag: the port was not opened."""


class PacketError(PosturemapError, ValueError):
    """Bytes between a start and a stop byte that are not a valid packet."""


def crc8(data: bytes) -> int:
    """CRC-8, polynomial x^8 + x^2 + x + 1 (0x07), initial value 0, not reflected (check value 0xF4)."""
    crc = 0
    for b in data:
        crc ^= b
        for _ in range(8):
            crc = ((crc << 1) ^ 0x07) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc


def _stuff(raw) -> bytes:
    out = bytearray()
    for b in raw:
        out += bytes((STUFF, b ^ KEY)) if b in _STUFFED else bytes((b,))
    return bytes(out)


def _unstuff(data: bytes) -> bytes:
    out, it = bytearray(), iter(data)
    for b in it:
        if b == STUFF:
            nxt = next(it, None)
            if nxt is None:
                raise PacketError("stuffing byte at the end of the payload")
            b = nxt ^ KEY
        out.append(b)
    return bytes(out)


@dataclasses.dataclass(frozen=True)
class Packet:
    number: int
    command: int
    data: bytes = b""


def encode_packet(number: int, command: int, data=()) -> bytes:
    payload = _stuff(bytes((number % 256, int(command))) + bytes(data))
    if len(payload) > 255:
        raise PacketError(f"payload of {len(payload)} bytes is longer than a packet holds")
    return bytes((START, STUFF, crc8(payload) ^ KEY, STUFF, len(payload) ^ KEY)) + payload + bytes((STOP,))


def decode_packet(body: bytes) -> Packet:
    """One packet from its bytes, start and stop byte included."""
    if len(body) < 8 or body[0] != START or body[-1] != STOP or body[1] != STUFF or body[3] != STUFF:
        raise PacketError(f"malformed packet {body.hex()}")
    payload = body[5:-1]
    if body[4] ^ KEY != len(payload):
        raise PacketError(f"length byte {body[4] ^ KEY} for a payload of {len(payload)} bytes")
    if body[2] ^ KEY != crc8(payload):
        raise PacketError(f"checksum mismatch in {body.hex()}")
    raw = _unstuff(payload)
    if len(raw) < 2:
        raise PacketError("payload without packet number and command")
    return Packet(raw[0], raw[1], raw[2:])


class PacketReader:
    """Splits a byte stream into packets by their structure (bytes before a start byte are dropped; bad
    packets counted).  Not by searching the stop byte: the stuffed checksum is 0x0F (or 0xF0) whenever the
    CRC is 0x5A (0xA5), so the header's two bytes after the 0x81 markers are taken whatever they are."""
    def __init__(self):
        self._buf, self.bad = bytearray(), 0

    def feed(self, data: bytes) -> list:
        self._buf += data
        out, buf = [], self._buf
        while True:
            i = buf.find(START)
            if i < 0:
                buf.clear()
                return out
            del buf[:i]
            if len(buf) < 5:
                return out
            if buf[1] != STUFF or buf[3] != STUFF:
                self.bad += 1
                del buf[:1]                    # not a packet start: look for the next one
                continue
            end = 5 + (buf[4] ^ KEY) + 1
            if len(buf) < end:
                return out
            body = bytes(buf[:end])
            try:
                out.append(decode_packet(body))
                del buf[:end]
            except PacketError:
                self.bad += 1
                del buf[:1]


def signed(b: int) -> int:
    return b - 256 if b > 127 else b


# --- the data of the stimulation commands -------------------------------------------------------

def init_channel_list_data(plan: StimulationPlan) -> bytes:
    """InitChannelListMode: low-frequency factor, active-channel mask, low-frequency mask, inter-pulse
    interval code, main interval (coded (ms - 1) / 0.5 as MSB, LSB), mode flag 0."""
    mask = sum(1 << (m.device_channel - 1) for m in plan.mapped)
    low = sum(1 << (m.device_channel - 1) for m in plan.mapped if m.low_frequency)
    code = round((plan.main_interval_ms - 1.0) / plan.limits.interval_step_ms)
    return bytes((plan.low_frequency_factor, mask, low, INTER_PULSE_CODE, code >> 8, code & 0xFF, 0))


@dataclasses.dataclass(frozen=True)
class WirePulse:
    """One device channel's pulse as sent: pulse width (whole µs) and current (whole mA; 0 = off)."""
    device_channel: int
    pw_us: int
    current_mA: int


def wire_pulses(plan: StimulationPlan, frame: Frame) -> tuple:
    """The mapped channels of a safety-layer frame as device pulses.

    The pulse width is rounded *down* to the protocol's whole µs (never above what the safety layer
    allowed).  A pulse below the firmware's floor (20 µs on a RehaStim2, which would raise it to 20)
    is sent as off: current 0 mA, pulse width 0 (our choice: a ramp from 0 then starts at the floor,
    a step smaller than one frame's rate limit).  Raises ScienceModeError for a frame outside the plan's
    channel limits (only frames that left the safety layer may reach the device)."""
    pw = frame.pulse_widths_us
    if len(pw) != len(plan.channel_names):
        raise ScienceModeError(f"frame {frame.seq} has {len(pw)} pulse widths for {len(plan.channel_names)} channels")
    out = []
    for m in plan.mapped:
        p = pw[m.index]
        if not (isinstance(p, float) and math.isfinite(p) and m.pw_min_us <= p <= m.pw_max_us):
            raise ScienceModeError(f"frame {frame.seq}: {m.channel} pulse width {p!r} us is outside the channel's "
                                   f"[{m.pw_min_us:g}, {m.pw_max_us:g}] us: not a safety-layer frame")
        w = math.floor(p + 1e-9)
        out.append(WirePulse(m.device_channel, 0, 0) if w < plan.limits.pw_floor_us
                   else WirePulse(m.device_channel, w, round(m.current_mA)))
    return tuple(out)


def update_data(pulses) -> bytes:
    """StartChannelListMode: per active channel, ascending: mode, pulse width MSB, LSB (µs), current (mA)."""
    out = bytearray()
    for p in sorted(pulses, key=lambda p: p.device_channel):
        out += bytes((MODE_SINGLE, p.pw_us >> 8, p.pw_us & 0xFF, p.current_mA))
    return bytes(out)


# --- the port -----------------------------------------------------------------------------------

class SerialPort:
    """A raw POSIX serial port (or pseudo-terminal) at 460800 baud 8E1, with deadlines on every read."""
    def __init__(self, path: str):
        self.path = path
        try:
            self.fd = os.open(path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        except OSError as exc:
            raise DeviceDisconnected(f"cannot open stimulator port {path}: {exc}") from exc
        try:
            attrs = termios.tcgetattr(self.fd)
            attrs[0] = termios.INPCK                                   # iflag: parity check, nothing else
            attrs[1] = 0                                               # oflag: raw
            attrs[2] = termios.CS8 | termios.PARENB | termios.CREAD | termios.CLOCAL
            attrs[3] = 0                                               # lflag: no echo, not canonical
            attrs[4] = attrs[5] = BAUD
            termios.tcsetattr(self.fd, termios.TCSANOW, attrs)
        except (termios.error, OSError) as exc:
            os.close(self.fd)
            raise DeviceDisconnected(f"{path} is not a serial port: {exc}") from exc

    def write(self, data: bytes, timeout_s: float = 0.5) -> None:
        deadline = time.monotonic() + timeout_s
        view = memoryview(data)
        while view:
            try:
                n = os.write(self.fd, view)
                view = view[n:]
            except BlockingIOError:
                if time.monotonic() > deadline:
                    raise DeviceTimeout(f"{self.path}: write blocked for {timeout_s:g} s") from None
                select.select([], [self.fd], [], 0.01)
            except OSError as exc:
                raise DeviceDisconnected(f"{self.path}: write failed: {exc}") from exc

    def read(self, timeout_s: float) -> bytes:
        """Bytes available within ``timeout_s`` (b"" when none); DeviceDisconnected on EIO/hang-up."""
        try:
            ready, _, _ = select.select([self.fd], [], [], max(0.0, timeout_s))
            if not ready:
                return b""
            data = os.read(self.fd, 4096)
        except BlockingIOError:
            return b""
        except OSError as exc:
            raise DeviceDisconnected(f"{self.path}: read failed: {exc}") from exc
        if not data:
            raise DeviceDisconnected(f"{self.path}: the port hung up")
        return data

    def close(self) -> None:
        if self.fd is not None:
            with contextlib.suppress(OSError):
                os.close(self.fd)
            self.fd = None


# --- the sink -----------------------------------------------------------------------------------

class ScienceModeSink(Sink):
    """Sends every safety-layer frame to a RehaStim2 (ScienceMode2) on ``port``; see the module docstring.

    ``armed`` must be True or :meth:`start` refuses before opening the port.  ``ack_timeout_s``
    (default :data:`ACK_TIMEOUT_S`) bounds the wait for each acknowledgement,
    ``connect_timeout_s`` (default 5 s) the wait for the device's Init.  Give it to a
    :class:`~posturemap.stimulation.Stimulator` first among its sinks."""
    def __init__(self, port: str, plan: StimulationPlan, *, armed: bool = False, ack_timeout_s: float = ACK_TIMEOUT_S,
                 connect_timeout_s: float = 5.0, open_port=SerialPort):
        self.port_path, self.plan, self.armed = port, plan, armed
        self.ack_timeout_s, self.connect_timeout_s, self._open = ack_timeout_s, connect_timeout_s, open_port
        self._port, self._reader, self._number, self.sent_updates = None, PacketReader(), 0, 0
        self._pending = collections.deque()            # packets read but not yet looked at
        self.stopped = False

    @property
    def connected(self) -> bool:
        return self._port is not None

    def start(self, channel_names) -> None:
        super().start(channel_names)
        if tuple(channel_names) != self.plan.channel_names:
            raise ScienceModeError(f"the stimulator's channels {tuple(channel_names)} are not the plan's "
                                   f"{self.plan.channel_names}")
        if not self.armed:
            raise NotArmedError(f"not armed: {self.port_path} was not opened and nothing was sent "
                                "(pass --arm / armed=True to stimulate)")
        self._port = self._open(self.port_path)
        atexit.register(self._stop_at_exit)
        try:
            self._handshake()
            self._command(Command.INIT_CHANNEL_LIST, init_channel_list_data(self.plan))
        except BaseException:
            self._fail_stop()
            raise

    def _send(self, command, data=b"") -> None:
        self._port.write(encode_packet(self._number, command, data))
        self._number = (self._number + 1) % 256

    def _packets(self, deadline: float):
        """Packets in arrival order until ``deadline`` (monotonic s), those read earlier but not yet looked
        at first (one read can bring an acknowledgement and an error after it); a StimulationError raises."""
        while True:
            while self._pending:
                p = self._pending.popleft()
                if p.command == Command.STIMULATION_ERROR:
                    code = signed(p.data[0]) if p.data else 0
                    raise DeviceRefused(f"{self.port_path}: stimulation error {code} "
                                        f"({STIMULATION_ERRORS.get(code, 'unknown')})")
                yield p
            if time.monotonic() >= deadline:
                return
            self._pending.extend(self._reader.feed(self._port.read(deadline - time.monotonic())))

    def _handshake(self) -> None:
        for p in self._packets(time.monotonic() + self.connect_timeout_s):
            if p.command == Command.INIT:
                self._port.write(encode_packet(p.number, Command.INIT_ACK, b"\x00"))
                return
        raise DeviceTimeout(f"{self.port_path}: no Init from the device within {self.connect_timeout_s:g} s")

    def _command(self, command: Command, data=b"", timeout_s=None) -> None:
        for _ in self._packets(time.monotonic()):     # an error that came after the last acknowledgement
            pass                                       # raises before anything more is sent
        self._send(command, data)
        for p in self._packets(time.monotonic() + (timeout_s or self.ack_timeout_s)):
            if p.command == command + 1:
                result = signed(p.data[0]) if p.data else 0
                if result:
                    raise DeviceRefused(f"{self.port_path}: {command.name} refused: {result} "
                                        f"({ACK_ERRORS.get(result, 'unknown')})")
                return
            # an Init before the channel-list setup is acknowledged is a repeat of the announcement our
            # InitAck crossed; later it means the device restarted
            if p.command == Command.INIT and command != Command.INIT_CHANNEL_LIST:
                raise DeviceRefused(f"{self.port_path}: the device restarted (Init during {command.name})")
        raise DeviceTimeout(f"{self.port_path}: no acknowledgement of {command.name} within "
                            f"{timeout_s or self.ack_timeout_s:g} s")

    def write(self, frame: Frame) -> None:
        if self._port is None:
            raise ScienceModeError(f"{self.port_path}: the link is closed (after an error or close)")
        try:
            self._command(Command.START_CHANNEL_LIST, update_data(wire_pulses(self.plan, frame)))
            self.sent_updates += 1
        except BaseException:
            self._fail_stop()
            raise

    def _fail_stop(self) -> None:
        """Best-effort stop after a failure: StopChannelListMode without waiting long, then close."""
        if self._port is None:
            return
        with contextlib.suppress(Exception):
            self._send(Command.STOP_CHANNEL_LIST)
            self.stopped = True
        self._release()

    def _release(self) -> None:
        atexit.unregister(self._stop_at_exit)
        self._port.close()
        self._port = None

    def _stop_at_exit(self) -> None:
        self._fail_stop()

    def close(self) -> None:
        """Stop stimulation (waiting for the acknowledgement up to the ack timeout) and close the port."""
        if self._port is None:
            return
        try:
            self._command(Command.STOP_CHANNEL_LIST)
            self.stopped = True
        except BaseException:          # a timeout, a closed port, or a second Ctrl-C while waiting
            self._fail_stop()
            raise
        self._release()


class Terminated(SystemExit):
    """SIGTERM as an exception, so ``finally`` blocks (and the sink's stop) run."""


@contextlib.contextmanager
def terminate_on_sigterm():
    """Within the block SIGTERM raises :class:`Terminated` (exit status 143) in the main thread.  Elsewhere
    (Python sets signal handlers only from the main thread) the block runs unchanged and the ``atexit``
    hook and the device's own watchdog remain."""
    def handler(signum, frame):
        raise Terminated(128 + signum)
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)

