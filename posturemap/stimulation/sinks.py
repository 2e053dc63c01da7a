"""Where stimulator frames go: file logs (CSV, JSON lines) and a UDP stream on loopback.

Frames go to sinks: :class:`CsvSink`, :class:`JsonlSink` (file logs, flushed
every frame, read back by :mod:`posturemap.replay`) and :class:`UdpSink`
(loopback by default, its socket bound to loopback; another address only with
``allow_remote=True``); a RehaStim2 stimulator takes them through
:class:`posturemap.stimulation.sciencemode.ScienceModeSink` (``docs/stimulator.md``).  A sink's exception propagates (a log that cannot be written
stops the run loudly), except UDP send errors, which are counted
(``UdpSink.errors``): a missing receiver must not stop the stimulator.

UDP frame format, version 1 (all little-endian, one datagram per frame)::

    offset  size  type      field
    0       4     char[4]   magic b"PMSF"
    4       1     uint8     version = 1
    5       1     uint8     reserved = 0
    6       2     uint16    n_channels (N)
    8       4     uint32    seq (frame counter, wraps at 2^32)
    12      8     float64   t, s
    20      4     uint32    flags (bitmask of :class:`Flag`)
    24      4N    float32   pulse widths, µs, in channel-table order (float32: ~1e-5 µs resolution)
    24+4N   4     uint32    CRC-32 (zlib/IEEE 802.3) of bytes [0, 24+4N)

For the 22 seed-000 channels a datagram is 116 bytes.  :class:`UdpReceiver`
decodes, rejects bad magic/version/length/CRC and counts sequence gaps.
"""

from __future__ import annotations

import abc
import ipaddress
import json
import socket
import struct
import time
import zlib


from ..infra.errors import PosturemapError
from .stimulator import Flag, Frame, flag_names



LOG_SCHEMA = "posturemap.stim_log"


LOG_SCHEMA_VERSION = 1


CSV_FIXED_COLUMNS = ("t_s", "seq", "flags", "flag_names")


UDP_MAGIC = b"PMSF"


UDP_VERSION = 1


_UDP_HEAD = struct.Struct("<4sBBHIdI")   # 24 bytes


class Sink(abc.ABC):
    """Receives every frame: ``start(channel_names)`` once, ``write(frame)``, ``close()``."""

    def start(self, channel_names) -> None:
        self.channel_names = tuple(channel_names)

    @abc.abstractmethod
    def write(self, frame: Frame) -> None:
        """Take one frame (a sink defines where it goes)."""
    def close(self) -> None:
        pass


class _FileSink(Sink):
    """Line-per-frame log, flushed every frame (an interrupted run loses at most a final partial line)."""
    def __init__(self, path):
        self.path = path
        self._fh = None

    def start(self, channel_names):
        super().start(channel_names)
        self._fh = open(self.path, "w", encoding="utf-8", newline="")
        self._fh.write(self._header() + "\n")
        self._fh.flush()

    def write(self, frame):
        self._fh.write(self._line(frame) + "\n")
        self._fh.flush()

    def close(self):
        if self._fh is not None:
            self._fh.close()
            self._fh = None


class CsvSink(_FileSink):
    """CSV log: header ``t_s,seq,flags,flag_names,<channel>_us...``; floats written exactly (repr)."""
    def _header(self):
        return ",".join(CSV_FIXED_COLUMNS + tuple(f"{n}_us" for n in self.channel_names))

    def _line(self, f):
        return ",".join([repr(f.t), str(f.seq), str(int(f.flags)), "|".join(flag_names(f.flags))]
                        + [repr(p) for p in f.pulse_widths_us])


class JsonlSink(_FileSink):
    """JSON-lines log: a header object (schema, channels, units), then one object per frame."""
    def _header(self):
        return json.dumps({"schema": LOG_SCHEMA, "schema_version": LOG_SCHEMA_VERSION,
                           "channels": list(self.channel_names), "units": {"t": "s", "pw_us": "us"}})

    def _line(self, f):
        return json.dumps(f.to_record(), allow_nan=False)


def encode_udp(frame: Frame) -> bytes:
    n = len(frame.pulse_widths_us)
    body = _UDP_HEAD.pack(UDP_MAGIC, UDP_VERSION, 0, n, frame.seq % 2**32, frame.t, int(frame.flags)) \
        + struct.pack(f"<{n}f", *frame.pulse_widths_us)
    return body + struct.pack("<I", zlib.crc32(body))


class FrameFormatError(PosturemapError, ValueError):
    """A datagram that is not a valid version-1 frame."""


def decode_udp(data: bytes) -> Frame:
    if len(data) < _UDP_HEAD.size + 4:
        raise FrameFormatError(f"datagram of {len(data)} bytes is shorter than a frame header")
    magic, version, _, n, seq, t, flags = _UDP_HEAD.unpack_from(data)
    if magic != UDP_MAGIC:
        raise FrameFormatError(f"bad magic {magic!r}")
    if version != UDP_VERSION:
        raise FrameFormatError(f"unsupported frame version {version}")
    if len(data) != _UDP_HEAD.size + 4 * n + 4:
        raise FrameFormatError(f"datagram of {len(data)} bytes does not hold {n} channels")
    (crc,) = struct.unpack_from("<I", data, len(data) - 4)
    if crc != zlib.crc32(data[:-4]):
        raise FrameFormatError("CRC mismatch")
    pw = struct.unpack_from(f"<{n}f", data, _UDP_HEAD.size)
    return Frame(t, seq, tuple(float(p) for p in pw), Flag(flags))


def _address(host: str, allow_remote: bool = False) -> ipaddress._BaseAddress:
    try:
        addr = ipaddress.ip_address(host)
    except ValueError:
        raise ValueError(f"{host!r} is not an IP address") from None
    if not (addr.is_loopback or allow_remote):
        raise ValueError(f"the stimulation stream is loopback-only; {host!r} is not a loopback address "
                         "(allow_remote=True, 'replay --host', to send elsewhere)")
    return addr


def _check_port(port, lo: int) -> int:
    if isinstance(port, bool) or not isinstance(port, int) or not lo <= port <= 65535:
        raise ValueError(f"UDP port must be an integer in {lo}..65535, got {port!r}")
    return port


def _family(addr) -> int:
    return socket.AF_INET6 if addr.version == 6 else socket.AF_INET


class UdpSink(Sink):
    """Sends every frame as one datagram (format in the module docstring) to a port on loopback (by
    default; ``allow_remote=True`` for another address).  The sending socket is bound to the loopback
    interface when the destination is loopback, so it never listens on all interfaces (0.0.0.0)."""
    def __init__(self, port: int, host: str = "127.0.0.1", *, allow_remote: bool = False):
        addr = _address(host, allow_remote)
        self.address = (str(addr), _check_port(port, 1))
        self.sent = self.errors = 0
        self._sock = socket.socket(_family(addr), socket.SOCK_DGRAM)
        if addr.is_loopback:
            self._sock.bind((str(addr), 0))

    def write(self, frame):
        try:
            self._sock.sendto(encode_udp(frame), self.address)
            self.sent += 1
        except OSError:             # a missing receiver must not stop the stimulator
            self.errors += 1

    def close(self):
        self._sock.close()


class UdpReceiver:
    """Loopback receiver of UDP frames (for tests and monitors); ``port=0`` picks a free port.

    Counts ``rejected`` datagrams (bad format), ``lost`` frames (forward gaps in the sequence numbers),
    ``duplicates`` (a sequence number seen again) and ``reordered`` (a step back); the last two are
    delivered but do not move the expected sequence number."""
    def __init__(self, port: int = 0, host: str = "127.0.0.1", *, allow_remote: bool = False):
        addr = _address(host, allow_remote)
        self._sock = socket.socket(_family(addr), socket.SOCK_DGRAM)
        self._sock.bind((str(addr), _check_port(port, 0)))
        self.port = self._sock.getsockname()[1]
        self.rejected = self.lost = self.duplicates = self.reordered = 0
        self._next_seq = None

    def receive(self, timeout: float = 1.0):
        """The next valid frame, or None when none arrives within ``timeout`` s."""
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            self._sock.settimeout(left)
            try:
                data = self._sock.recv(65535)
            except (socket.timeout, BlockingIOError):
                return None
            try:
                frame = decode_udp(data)
            except FrameFormatError:
                self.rejected += 1
                continue
            if self._next_seq is not None and frame.seq != self._next_seq:
                ahead = (frame.seq - self._next_seq) % 2**32
                if ahead == 2**32 - 1:              # the previous number again
                    self.duplicates += 1
                    return frame
                if ahead > 2**31:                   # further back: late or reordered
                    self.reordered += 1
                    return frame
                self.lost += ahead
            self._next_seq = (frame.seq + 1) % 2**32
            return frame
        return None

    def receive_n(self, n: int, timeout: float = 2.0) -> list:
        """Up to ``n`` frames, giving up after ``timeout`` s in all."""
        out, deadline = [], time.monotonic() + timeout
        while len(out) < n and (left := deadline - time.monotonic()) > 0:
            f = self.receive(left)
            if f is None:
                break
            out.append(f)
        return out

    def close(self):
        self._sock.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
