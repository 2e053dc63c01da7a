"""A stimulation session on a device: plan check, arming, the fail-safe frame, and feeding frames to it.

:func:`device_session` is what ``posturemap replay LOG --rehastim PORT`` and ``posturemap live``
run: it checks the channel map against the table and the device (:func:`plan_stimulation`, before
any port is opened), prints the plan, refuses to open the port unless armed, turns SIGTERM into an
exception and yields a :class:`~posturemap.stimulation.Stimulator` whose first sink is the
:class:`ScienceModeSink`.  Leaving the block in any way (end, error, Ctrl-C, SIGTERM) closes the
stimulator, which sends the stop command.  ``port = "emulator"`` runs against an in-process
:class:`~posturemap.stimulation.emulator.RehaStim2Emulator` (a pseudo-terminal; nothing leaves the
machine) and reports what it received.

:func:`drive` ticks the stimulator on its own clock at a fixed period and asks a *command source*
for the controller's pulse widths each frame; the source returning None is a missing update (the
safety layer's watchdog then brings the output to the baseline).
"""

from __future__ import annotations

import contextlib
import dataclasses
import sys
import time

from .channels import ChannelTable
from .device_limits import DeviceMap, StimulationPlan, plan_stimulation
from .sciencemode import (ACK_TIMEOUT_S, EMULATOR_ACK_TIMEOUT_S, NotArmedError, ScienceModeSink,
                          terminate_on_sigterm)
from .stimulator import DEFAULT_FRAME_PERIOD_S, Stimulator

EMULATOR = "emulator"


@dataclasses.dataclass
class SessionReport:
    """What a session sent; with the emulator also what the emulated device received."""
    plan: StimulationPlan
    port: str
    frames: int = 0
    device_updates: int = 0
    stopped: bool = False
    emulator_commands: list | None = None
    emulator_events: list | None = None

    def to_dict(self) -> dict:
        d = {"port": self.port, "frames": self.frames, "device_updates": self.device_updates,
             "stop_sent": self.stopped, "device_channels": {m.device_channel: m.channel for m in self.plan.mapped}}
        if self.emulator_commands is not None:
            counts = {}
            for c in self.emulator_commands:
                counts[c] = counts.get(c, 0) + 1
            d["emulator_received"] = counts
            d["emulator_events"] = self.emulator_events
        return d


@contextlib.contextmanager
def device_session(table: ChannelTable, port: str, device_map: DeviceMap | None = None, *, armed: bool,
                   baseline_pw_us=None, sinks=(), out=None, ack_timeout_s: float | None = None, **stim_kw):
    """See the module docstring.  Yields ``(stimulator, report)``; raises NotArmedError (after printing
    the plan) when not armed, DeviceLimitError before anything is opened when the map conflicts.
    ``ack_timeout_s`` defaults to :data:`ACK_TIMEOUT_S`, or :data:`EMULATOR_ACK_TIMEOUT_S` for ``"emulator"``."""
    plan = plan_stimulation(table, device_map)
    out = sys.stdout if out is None else out
    print(("ARMED: will stimulate on " if armed else "NOT ARMED (nothing will be sent) -- plan for ") + port,
          file=out)
    print(plan.describe(), file=out, flush=True)
    if not armed:
        raise NotArmedError(f"not armed: {port} was not opened and nothing was sent (add --arm to stimulate)")
    report = SessionReport(plan, port)
    with contextlib.ExitStack() as stack:
        emu = None
        if ack_timeout_s is None:
            ack_timeout_s = EMULATOR_ACK_TIMEOUT_S if port == EMULATOR else ACK_TIMEOUT_S
        if port == EMULATOR:
            from .emulator import RehaStim2Emulator
            emu = stack.enter_context(RehaStim2Emulator(plan.limits))
            port = emu.port
        stack.enter_context(terminate_on_sigterm())
        sink = ScienceModeSink(port, plan, armed=True, ack_timeout_s=ack_timeout_s)
        try:
            stim = Stimulator(table, baseline_pw_us, sinks=[sink, *sinks], **stim_kw)
        except BaseException:
            sink.close()
            raise
        try:
            with stim:
                yield stim, report
        finally:
            report.device_updates, report.stopped = sink.sent_updates, sink.stopped
            if emu is not None:
                emu.wait_for(lambda e: "STOP_CHANNEL_LIST" in e.commands(), 0.5)
                report.emulator_commands = emu.commands()
                report.emulator_events = [what for _, what in emu.events]


def drive(stim: Stimulator, source, n_frames: int, period_s: float = DEFAULT_FRAME_PERIOD_S,
          clock=time.monotonic, sleep=time.sleep, report: SessionReport | None = None) -> list:
    """``n_frames`` frames every ``period_s`` s of ``clock``; ``source(t)`` (t: s since the start) gives the
    controller's pulse widths (µs) or None.  The command is stamped with the frame time."""
    frames, t0 = [], clock()
    for k in range(n_frames):
        t = clock() - t0
        command = source(t)
        frames.append(stim.step(t, command, command_t=t if command is not None else None))
        if report is not None:
            report.frames += 1
        sleep(max(0.0, t0 + (k + 1) * period_s - clock()))
    return frames
