"""The combined controller (:mod:`posturemap.feedback.combined`) exported: versioned JSON, Python reference, C.

:class:`CombinedExport` (kind ``combined``) holds a :class:`~.format.PostureFollowerExport` (the
feed-forward, on the subject's channel table: its limits and baseline are the combined output's) and an
:class:`~.format.AccelFeedbackExport` (the feedback, on the same channels, its W = 0 pulse widths
``pw_min`` the standing minimum it adds above).  Its JSON nests both payloads.

Reference step, inputs CoM x, y (m), sensed CoM acceleration AP, ML and commanded CoM acceleration AP,
ML (m/s^2; the host computes the commanded one, e.g. :class:`posturemap.feedback.combined.ReferenceAcceleration`):
any NaN/inf input -> the baseline pattern and :data:`~.reference.FLAG_NAN_INPUT`; pw_ff = the follower's
step at the CoM; deviation d = sensed - commanded; inside the feedback's deadband in both axes (its
deadbanded demand is zero, as :class:`~posturemap.feedback.controller.AccelerationFeedback` skips the
network) -> pw_ff; otherwise pw_fb = the feedback's step at d and, per channel, the recruitment it adds
above its W = 0 pulse width, dr = r(pw_fb) - r(pw_min_fb) (r(pw) = clip((pw - threshold) / (saturation -
threshold), 0, 1)), is added to what pw_ff recruits: r = clip(r(pw_ff) + dr, 0, 1) -> pw = pw_min at
r <= 0, else clip(threshold + r (saturation - threshold), pw_min, pw_max) (``Channel.pulse_width_for``);
a channel with dr = 0 keeps pw_ff exactly.  Activations are linear in recruitment (``ChannelTable.activations``),
so this is the Python controller's "feedback activation added above the feed-forward" in channel space.

C: ``<prefix>_ff.{h,c}`` and ``<prefix>_fb.{h,c}`` (the two controllers' generated C) and ``<prefix>.{h,c}``
calling them (``<prefix>_step`` with the six inputs), its safety layer ``<prefix>_safety.{h,c}`` and a
harness (``eval IN OUT``: rows of six float64 -> N pulse widths + flags).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..infra.artifacts import canonical_checksum
from ..stimulation import Stimulator
from .build import _compile, _eval, _write_all
from .c_common import c_double, c_names, check_prefix, fast_math_guard
from .c_controller import c_sources
from .c_safety import check_safety_matches, safety_c_sources
from .format import _KINDS, SCHEMA, SCHEMA_VERSION, AccelFeedbackExport, PostureFollowerExport, _Export, from_payload
from .reference import FLAG_NAN_INPUT

INPUTS = ("com_x_m", "com_y_m", "acc_ap", "acc_ml", "cmd_ap", "cmd_ml")


class CombinedExport(_Export):
    kind = "combined"

    def __init__(self, feedforward: PostureFollowerExport, feedback: AccelFeedbackExport, metadata=None):
        if not isinstance(feedforward, PostureFollowerExport) or not isinstance(feedback, AccelFeedbackExport):
            raise TypeError("need a PostureFollowerExport (feed-forward) and an AccelFeedbackExport (feedback)")
        ff, fb = feedforward, feedback
        if (ff.channel_names != fb.channel_names or not np.array_equal(ff.threshold, fb.threshold)
                or not np.array_equal(ff.saturation, fb.saturation) or not np.array_equal(ff.pw_max, fb.pw_max)):
            raise ValueError("feed-forward and feedback must drive the same channels (names, threshold, saturation, "
                             "pw_max)")
        if ff.model_hash and fb.model_hash and ff.model_hash != fb.model_hash:
            raise ValueError(f"feed-forward made for model {ff.model_hash!r} and feedback for model "
                             f"{fb.model_hash!r}: one controller must serve one body")
        self._set_channels(ff.channel_names, ff.pw_min, ff.pw_max, ff.threshold, ff.saturation, ff.baseline)
        self.feedforward, self.feedback = ff, fb
        self._span = self.saturation - self.threshold
        self._r0 = self._recruit(fb.pw_min)
        self.metadata = dict(metadata or {})

    @property
    def model_hash(self) -> str | None:
        """The body model's hash: the combined file's own record, else its parts' (which agree)."""
        return self.metadata.get("model_hash") or self.feedforward.model_hash or self.feedback.model_hash

    def _recruit(self, pw):
        return np.minimum(np.maximum((pw - self.threshold) / self._span, 0.0), 1.0)

    def _controller_payload(self):
        return {"inputs": list(INPUTS), "feedforward": self.feedforward.to_payload(),
                "feedback": self.feedback.to_payload(),
                "combination": "r = clip(r(pw_ff) + r(pw_fb(sensed - commanded)) - r(pw_min_fb), 0, 1) per channel"}

    @classmethod
    def _from_controller(cls, c, channels, metadata):
        if list(c["inputs"]) != list(INPUTS):
            raise ValueError(f"inputs must be {list(INPUTS)}")
        e = cls(from_payload(c["feedforward"]), from_payload(c["feedback"]), metadata)
        if tuple(channels[0]) != e.channel_names or not np.array_equal(np.asarray(channels[5], float), e.baseline):
            raise ValueError("the channels do not match the feed-forward's")
        return e

    def step(self, com_x, com_y, acc_ap, acc_ml, cmd_ap, cmd_ml):
        """Pulse widths (µs) and flags for a CoM (m), a sensed and a commanded CoM acceleration (m/s^2)."""
        v = [float(x) for x in (com_x, com_y, acc_ap, acc_ml, cmd_ap, cmd_ml)]
        if not all(math.isfinite(x) for x in v):
            return np.array(self.baseline), FLAG_NAN_INPUT
        pw_ff, _ = self.feedforward.step(v[0], v[1])
        fb = self.feedback
        d_ap, d_ml = v[2] - v[4], v[3] - v[5]
        if fb._feedback(d_ap, "front", "back") == 0.0 and fb._feedback(d_ml, "left", "right") == 0.0:
            return pw_ff, 0                              # inside the deadband: the feed-forward alone
        pw_fb, _ = fb.step(d_ap, d_ml)
        dr = self._recruit(pw_fb) - self._r0
        mn, mx = np.minimum, np.maximum
        r = mn(mx(self._recruit(pw_ff) + dr, 0.0), 1.0)
        pw = np.where(r <= 0.0, self.pw_min, mn(mx(self.threshold + r * self._span, self.pw_min), self.pw_max))
        return np.where(dr == 0.0, pw_ff, pw), 0


_KINDS[CombinedExport.kind] = CombinedExport


def combined_c_sources(export: CombinedExport, prefix: str) -> dict:
    """``{file name: text}``: the feed-forward's and feedback's C (prefixes ``<prefix>_ff``, ``<prefix>_fb``) and
    ``<prefix>.{h,c}`` combining them."""
    check_prefix(prefix)
    ff, fb = f"{prefix}_ff", f"{prefix}_fb"
    files = {**c_sources(export.feedforward, ff), **c_sources(export.feedback, fb)}
    P, n = prefix.upper(), export.n_channels
    checksum = canonical_checksum(export.to_payload())
    g, t = export.feedback.gains, export.feedback._thr
    files[f"{prefix}.h"] = f"""/* {prefix}.h -- generated by posturemap.export ({SCHEMA} v{SCHEMA_VERSION}); do not edit.
 * Controller: combined (posture follower {ff}.c + acceleration feedback {fb}.c on sensed - commanded
 * CoM acceleration); export checksum (sha256): {checksum}
 * Inputs: CoM AP (anterior +), ML (left +) in m; sensed and commanded CoM acceleration AP, ML in m/s^2.
 * Output: pulse width per channel, microseconds.  Returns 0, or {P}_FLAG_NAN_INPUT when an input is
 * NaN/inf (pw_us then holds the baseline pattern).  Pass every frame through {prefix}_safety. */
#ifndef {P}_H
#define {P}_H
#define {P}_N_CHANNELS {n}
#define {P}_FLAG_NAN_INPUT {FLAG_NAN_INPUT}u
extern const char *const {prefix}_channel_names[{P}_N_CHANNELS];
extern const double {prefix}_baseline_us[{P}_N_CHANNELS];
extern const char {prefix}_checksum[];
unsigned {prefix}_step(double com_x_m, double com_y_m, double acc_ap, double acc_ml, double cmd_ap, double cmd_ml,
                       double pw_us[{P}_N_CHANNELS]);
#endif
"""
    vec = ", ".join
    files[f"{prefix}.c"] = f"""/* {prefix}.c -- generated by posturemap.export; see {prefix}.h.  C99, needs only <math.h>. */
{fast_math_guard(prefix + ".c")}#include <math.h>
#include "{prefix}.h"
#include "{ff}.h"
#include "{fb}.h"

enum {{ N = {n} }};
const char *const {prefix}_channel_names[N] = {{{c_names(export.channel_names)}}};
const double {prefix}_baseline_us[N] = {{{vec(map(c_double, export.baseline))}}};
const char {prefix}_checksum[] = "{checksum}";
static const double PW_MIN[N] = {{{vec(map(c_double, export.pw_min))}}};
static const double PW_MAX[N] = {{{vec(map(c_double, export.pw_max))}}};
static const double THR[N] = {{{vec(map(c_double, export.threshold))}}};
static const double SPAN[N] = {{{vec(map(c_double, export._span))}}};
static const double R0[N] = {{{vec(map(c_double, export._r0))}}};

static double clip(double v, double lo, double hi) {{ return v < lo ? lo : (v > hi ? hi : v); }}
static double recruit(double pw, int i) {{ return clip((pw - THR[i]) / SPAN[i], 0.0, 1.0); }}
/* the feedback's deadband and gain (as {fb}.c): 0 inside the deadband */
static double demand(double a, double g_pos, double t_pos, double g_neg, double t_neg)
{{
    double g = a >= 0.0 ? g_pos : g_neg, t = a >= 0.0 ? t_pos : t_neg;
    return fabs(a) < t ? 0.0 : -g * a;
}}

unsigned {prefix}_step(double com_x_m, double com_y_m, double acc_ap, double acc_ml, double cmd_ap, double cmd_ml,
                       double pw_us[N])
{{
    double pw_fb[N], d_ap, d_ml;
    int i;
    if (!isfinite(com_x_m) || !isfinite(com_y_m) || !isfinite(acc_ap) || !isfinite(acc_ml) || !isfinite(cmd_ap)
        || !isfinite(cmd_ml)) {{
        for (i = 0; i < N; ++i) pw_us[i] = {prefix}_baseline_us[i];
        return {P}_FLAG_NAN_INPUT;
    }}
    {ff}_step(com_x_m, com_y_m, pw_us);
    d_ap = acc_ap - cmd_ap;
    d_ml = acc_ml - cmd_ml;
    if (demand(d_ap, {c_double(g["front"])}, {c_double(t["front"])}, {c_double(g["back"])}, {c_double(t["back"])}) == 0.0
        && demand(d_ml, {c_double(g["left"])}, {c_double(t["left"])}, {c_double(g["right"])}, {c_double(t["right"])}) == 0.0)
        return 0u;                                  /* inside the deadband: the feed-forward alone */
    {fb}_step(d_ap, d_ml, pw_fb);
    for (i = 0; i < N; ++i) {{
        double dr = recruit(pw_fb[i], i) - R0[i], r;
        if (dr == 0.0) continue;                    /* no feedback on this channel: the feed-forward's pulse */
        r = clip(recruit(pw_us[i], i) + dr, 0.0, 1.0);
        pw_us[i] = r <= 0.0 ? PW_MIN[i] : clip(THR[i] + r * SPAN[i], PW_MIN[i], PW_MAX[i]);
    }}
    return 0u;
}}
"""
    return files


def combined_harness_source(prefix: str) -> str:
    """A C program: ``eval IN OUT`` (rows of six float64 inputs -> N pulse widths + flags per row)."""
    P = prefix.upper()
    return f"""/* {prefix}_harness.c -- test harness for {prefix}.c (generated by posturemap.export). */
#include <stdio.h>
#include <string.h>
#include "{prefix}.h"

int main(int argc, char **argv)
{{
    double pw[{P}_N_CHANNELS], in[6];
    FILE *fi, *fo;
    if (argc != 4 || strcmp(argv[1], "eval") != 0) {{
        fprintf(stderr, "usage: %s eval IN OUT\\n", argv[0]);
        return 1;
    }}
    fi = fopen(argv[2], "rb");
    fo = fopen(argv[3], "wb");
    if (!fi || !fo) return 2;
    while (fread(in, sizeof(double), 6, fi) == 6) {{
        double flags = (double){prefix}_step(in[0], in[1], in[2], in[3], in[4], in[5], pw);
        fwrite(pw, sizeof(double), {P}_N_CHANNELS, fo);
        fwrite(&flags, sizeof(double), 1, fo);
    }}
    fclose(fi);
    return fclose(fo) == 0 ? 0 : 3;
}}
"""


def write_combined_c(export: CombinedExport, out_dir, prefix: str = "pm_combined",
                     stimulator: Stimulator | None = None) -> list:
    """Write the combined controller's C (and, with ``stimulator``, its safety layer ``<prefix>_safety``)."""
    files = {**combined_c_sources(export, prefix), f"{prefix}_harness.c": combined_harness_source(prefix)}
    if stimulator is not None:
        check_safety_matches(export, stimulator)
        files.update(safety_c_sources(stimulator, f"{prefix}_safety"))
    return _write_all(out_dir, files)


def build_combined_harness(export: CombinedExport, out_dir, prefix: str = "pm_combined", cc: str = "gcc",
                           flags=("-O2", "-std=c99")) -> Path:
    """Generate and compile the combined controller with its harness; the executable's path."""
    write_combined_c(export, out_dir, prefix)
    out = Path(out_dir)
    exe = out.resolve() / f"{prefix}_harness"
    build_combined_harness.last_warnings = _compile(
        cc, flags, exe, [out / f"{p}.c" for p in (prefix, f"{prefix}_ff", f"{prefix}_fb", f"{prefix}_harness")], prefix)
    return exe


def run_combined_harness(exe, inputs, n_channels: int, workdir) -> tuple:
    """Evaluate the compiled controller on (n, 6) inputs: (pulse widths (n, N), flags (n,))."""
    out = _eval(exe, np.asarray(inputs, float).reshape(-1, 6), Path(workdir) / "inputs.bin",
                Path(workdir) / "outputs.bin", n_channels + 1)
    return out[:, :n_channels], out[:, n_channels].astype(int)
