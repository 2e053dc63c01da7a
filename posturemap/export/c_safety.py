"""The stimulator's safety layer in dependency-free C, its harness, and the Python side of the comparison.

:func:`safety_c_sources` (default prefix ``pm_safety``) writes the
:class:`posturemap.stimulation.stimulator.Stimulator` frame step in C99 (only <math.h> and
<stddef.h>, <stdint.h>, <string.h>), with one Stimulator's channel limits, baseline pattern, per-channel rate limit (µs/s),
nominal frame period, largest trusted frame gap, watchdog timeout and missing-update mode embedded as
round-trip-exact literals.  A state struct
(last output, last good frame time, stimulator time since the last valid command, ...) and
``pm_safety_step(&state, t, cmd_or_NULL, out, &flags)`` (``pm_safety_step_stamped`` adds the command's
timestamp) apply the Stimulator's order and flags: the time rule (a frame time not finite, not after the
last good one or a jump beyond the largest trusted gap -> BAD_TIME, one nominal frame; re-sync after two
agreeing frames), validity (NULL -> MISSING_UPDATE, NaN/inf -> NAN_INPUT, stale stamp -> STALE_INPUT; all
target the baseline), watchdog on stimulator time, clip, rate limit (µs/s over min(dt, frame period); a bad-time frame only toward the baseline, by
``Stimulator.bad_time_step_s``), clip.  Every call makes a frame: no time is refused (schema v2; v1 refused a bad frame time with
ERR_TIME and then latched after a forward glitch).  The flag bits are
:class:`posturemap.stimulation.stimulator.Flag`'s (the controller's FLAG_NAN_INPUT = 1 =
Flag.NAN_INPUT).  The harness (:func:`safety_harness_source`) replays a command sequence
(:func:`safety_records`) through the compiled layer; :func:`stimulator_reference` does the same
through the Python Stimulator (tests: identical flags, 0.0 µs difference, on 1e5-frame sequences with
NaN/inf/missing updates, watchdog gaps and bad frame times: glitches, backwards, NaN, repeats, huge gaps).
"""

from __future__ import annotations

import numpy as np

from ..infra.artifacts import canonical_checksum
from ..stimulation.stimulator import _TIME_SLACK_S, Flag, Stimulator
from .c_common import c_double, c_names, check_prefix, fast_math_guard

SAFETY_SCHEMA = "posturemap.safety_layer"
SAFETY_SCHEMA_VERSION = 3   # v3: bad-time frames move toward the baseline by bad_time_step_s only; no fast math
SAFETY_ERR_ARG = -2       # pm_safety_step: NULL state or output (the only error: every other call makes a frame)
REC_MISSING, REC_COMMAND, REC_STAMPED = 0, 1, 2      # record kinds of :func:`safety_records`


def safety_payload(stim: Stimulator) -> dict:
    """Everything the generated safety layer embeds (its checksum is the SHA-256 of this, canonical JSON)."""
    if not isinstance(stim, Stimulator):
        raise TypeError(f"need a posturemap.stimulation.stimulator.Stimulator, got {type(stim).__name__}")
    return {"schema": SAFETY_SCHEMA, "schema_version": SAFETY_SCHEMA_VERSION,
            "channels": list(stim.table.names), "pw_min_us": stim.pw_min.tolist(), "pw_max_us": stim.pw_max.tolist(),
            "baseline_us": stim.baseline.tolist(), "rate_limit_us_per_s": stim.rate_limit_us_per_s.tolist(),
            "frame_period_s": stim.frame_period_s, "max_frame_gap_s": stim.max_frame_gap_s,
            "bad_time_step_s": stim.bad_time_step_s,
            "watchdog_timeout_s": stim.watchdog_timeout_s, "time_slack_s": _TIME_SLACK_S,
            "on_missing": stim.on_missing, "flags": {f.name: int(f.value) for f in Flag if f.value}}


def check_safety_matches(export, stim: Stimulator) -> None:
    """Refuse a safety layer for other channels, limits or baseline than the controller export's."""
    same = (tuple(stim.table.names) == export.channel_names and np.array_equal(stim.pw_min, export.pw_min)
            and np.array_equal(stim.pw_max, export.pw_max) and np.array_equal(stim.baseline, export.baseline))
    if not same:
        raise ValueError(f"the stimulator's channels {stim.table.names} (limits, baseline) differ from the "
                         f"export's {export.channel_names}: the safety layer must guard the same channels")


def safety_c_sources(stim: Stimulator, prefix: str = "pm_safety") -> dict:
    """``{"<prefix>.h": text, "<prefix>.c": text}``: ``stim``'s safety step in dependency-free C99.

    The NaN / inf tests look at the bit pattern (exponent all ones), so no floating-point flag can remove
    them, and the ``.c`` refuses to compile under ``-ffast-math`` / ``-Ofast`` / ``-ffinite-math-only``
    (``#error``): those let the compiler assume no NaN exists and reassociate, so the frames would no longer
    be the Python Stimulator's bit for bit."""
    check_prefix(prefix)
    payload = safety_payload(stim)
    names = c_names(payload["channels"])
    P, n, checksum = prefix.upper(), len(stim.table), canonical_checksum(payload)
    schema = f"{SAFETY_SCHEMA} v{SAFETY_SCHEMA_VERSION}"
    hold = stim.on_missing == "hold"
    missing = "hold the last valid command (until the watchdog)" if hold else "baseline"
    flag_defs = "\n".join(f"#define {P}_FLAG_{f.name} {int(f.value)}u" for f in Flag if f.value)
    header = f"""/* {prefix}.h -- generated by posturemap.export_c ({schema}); do not edit.
 * The stimulator safety layer: posturemap.stimulator.Stimulator.step, frame for frame, in C99.
 * Parameters checksum (sha256): {checksum}
 * Embedded: {n} channels' pulse-width limits, the safe baseline pattern, the rate limit per channel
 * (us per s), nominal frame period P = {c_double(stim.frame_period_s)} s, largest trusted frame gap
 * G = {c_double(stim.max_frame_gap_s)} s, watchdog timeout {c_double(stim.watchdog_timeout_s)} s, missing update -> {missing}.
 * Units: time s, pulse widths us, rates us/s.  Call {prefix}_init once, then {prefix}_step every frame (e.g. 20 Hz)
 * whether or not the controller delivered (cmd = NULL when it did not).  t is the stimulator's own monotonic
 * clock (the contract's time); cmd_t only decides staleness.  Every frame, in this order:
 *  0. time: t is good if finite and 0 < t - T <= G (T: the last good t; with none yet any finite t is good, dt = P):
 *     dt = t - T.  Otherwise (NaN, inf, repeated, backwards, a jump beyond G) -> BAD_TIME: cmd not looked at,
 *     target = baseline, dt = P for the watchdog, T unchanged (a glitch never moves the clock).  Re-sync: a bad finite t = C
 *     followed at once by 0 < t - C <= G is good with dt = t - C, T = t, and the watchdog fires until a valid
 *     command arrives (the time since the last one is unknown).  The watchdog counts the sum of dt.
 *  1. validity: cmd NULL -> MISSING_UPDATE; any NaN/inf -> NAN_INPUT; with a timestamp (_step_stamped)
 *     older than the watchdog timeout, in the future or not finite -> STALE_INPUT.  An invalid command is
 *     not used: the target is the baseline{" (a MISSING update holds the last valid command instead)" if hold else ""}.
 *  2. watchdog: no valid command for more than the timeout of stimulator time (counted from the first frame)
 *     -> WATCHDOG, target = baseline.
 *  3. target clipped to [pw_min, pw_max] per channel (CLIPPED_LOW, CLIPPED_HIGH).
 *  4. rate limit: each channel moves at most rate * h toward the target (RATE_LIMITED), fall-backs to
 *     baseline included; h = min(dt, P) on a good frame; on a BAD_TIME frame (no time known to have passed)
 *     h = B = {c_double(stim.bad_time_step_s)} s = P min(1, P / timeout), toward the baseline only: one nominal
 *     frame's step per watchdog timeout's worth of frames.  The state starts at the baseline.
 *  5. clipped to [pw_min, pw_max] again (safety bounds always win).
 * A controller whose input was NaN/inf (its FLAG_NAN_INPUT) should pass a NaN command: the frame is
 * then flagged NAN_INPUT and the baseline targeted, as in Python.
 * Returns 0 (out = the frame's pulse widths, *flags its flags) for every t, or {P}_ERR_ARG for a NULL state
 * or out (flags may be NULL).
 * NaN / inf are recognised by their bit pattern; {prefix}.c refuses to compile under -ffast-math, -Ofast or
 * -ffinite-math-only (#error). */
#ifndef {P}_H
#define {P}_H
#define {P}_N_CHANNELS {n}
{flag_defs}
#define {P}_ERR_ARG ({SAFETY_ERR_ARG})
typedef struct {{
    double pw_us[{P}_N_CHANNELS];     /* the last output, us (the baseline before the first frame) */
    double held_us[{P}_N_CHANNELS];   /* the last valid command, us (as sent, before clipping) */
    double last_t;                  /* the last good frame time T, s (have_last) */
    double cand_t;                  /* the previous frame's time if finite and refused, s (have_cand) */
    double since_valid_s;           /* stimulator time since the last valid command or the first frame, s */
    int since_unknown;              /* after a re-sync: that time is unknown (the watchdog fires) */
    unsigned long seq;              /* sequence number of the next frame (wraps at 2^32) */
    int started;                    /* 0 before the first frame */
    int have_last;                  /* a good frame time has been seen */
    int have_cand;                  /* cand_t holds the previous frame's refused finite time */
    int have_valid;                 /* a valid command has arrived */
}} {prefix}_state;
extern const char *const {prefix}_channel_names[{P}_N_CHANNELS];
extern const double {prefix}_pw_min_us[{P}_N_CHANNELS];
extern const double {prefix}_pw_max_us[{P}_N_CHANNELS];
extern const double {prefix}_baseline_us[{P}_N_CHANNELS];
extern const double {prefix}_rate_limit_us_per_s[{P}_N_CHANNELS];
extern const double {prefix}_watchdog_timeout_s;
extern const double {prefix}_frame_period_s;
extern const double {prefix}_max_frame_gap_s;
extern const double {prefix}_bad_time_step_s;
extern const char {prefix}_checksum[];
void {prefix}_init({prefix}_state *s);
int {prefix}_step({prefix}_state *s, double t, const double *cmd, double out[{P}_N_CHANNELS], unsigned *flags);
int {prefix}_step_stamped({prefix}_state *s, double t, const double *cmd, double cmd_t,
                          double out[{P}_N_CHANNELS], unsigned *flags);
#endif
"""
    hold_branch = (f"    if (f == {P}_FLAG_MISSING_UPDATE && s->have_valid) target = s->held_us;   /* hold */\n"
                   if hold else "")
    src = f"""/* {prefix}.c -- generated by posturemap.export_c; see {prefix}.h.
 * C99, needs only <math.h>, <stddef.h>, <stdint.h> and <string.h>. */
{fast_math_guard(prefix + ".c")}#include <math.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>
#include "{prefix}.h"

enum {{ N = {P}_N_CHANNELS }};
const char *const {prefix}_channel_names[N] = {{{names}}};
const double {prefix}_pw_min_us[N] = {{{', '.join(map(c_double, stim.pw_min))}}};
const double {prefix}_pw_max_us[N] = {{{', '.join(map(c_double, stim.pw_max))}}};
const double {prefix}_baseline_us[N] = {{{', '.join(map(c_double, stim.baseline))}}};
const double {prefix}_rate_limit_us_per_s[N] = {{{', '.join(map(c_double, stim.rate_limit_us_per_s))}}};
const double {prefix}_watchdog_timeout_s = {c_double(stim.watchdog_timeout_s)};
const double {prefix}_frame_period_s = {c_double(stim.frame_period_s)};
const double {prefix}_max_frame_gap_s = {c_double(stim.max_frame_gap_s)};
const double {prefix}_bad_time_step_s = {c_double(stim.bad_time_step_s)};
const char {prefix}_checksum[] = "{checksum}";
static const double WATCHDOG_LIMIT = {c_double(stim.watchdog_timeout_s + _TIME_SLACK_S)};   /* timeout + slack, s */
static const double SLACK = {c_double(_TIME_SLACK_S)};   /* s: so that 3 x 0.05 s counts as not more than 0.15 s */

static double clip(double v, double lo, double hi) {{ return v < lo ? lo : (v > hi ? hi : v); }}

/* finite_bits: the exponent bits are not all ones (NaN, inf).  A bit test, not isfinite(): no floating-point
 * flag lets the compiler assume it away.  (IEEE 754 binary64 doubles, the integers' byte order.) */
typedef char double_is_64_bits[sizeof(double) == sizeof(uint64_t) ? 1 : -1];
static int finite_bits(double x)
{{
    uint64_t u;
    memcpy(&u, &x, sizeof u);
    return (u & UINT64_C(0x7FF0000000000000)) != UINT64_C(0x7FF0000000000000);
}}

void {prefix}_init({prefix}_state *s)
{{
    int i;
    if (!s) return;
    for (i = 0; i < N; ++i) {{ s->pw_us[i] = {prefix}_baseline_us[i]; s->held_us[i] = {prefix}_baseline_us[i]; }}
    s->last_t = 0.0;
    s->cand_t = 0.0;
    s->since_valid_s = 0.0;
    s->since_unknown = 0;
    s->seq = 0ul;
    s->started = 0;
    s->have_last = 0;
    s->have_cand = 0;
    s->have_valid = 0;
}}

/* 0. the time rule: the frame's elapsed time dt (s); *f = BAD_TIME for a bad frame time */
static double tick({prefix}_state *s, double t, unsigned *f)
{{
    const double period = {prefix}_frame_period_s, gap = {prefix}_max_frame_gap_s;
    const int had_cand = s->have_cand;
    double dt;
    s->have_cand = 0;
    if (!finite_bits(t)) {{ *f = {P}_FLAG_BAD_TIME; return period; }}
    if (!s->have_last) {{ s->have_last = 1; s->last_t = t; return period; }}
    dt = t - s->last_t;
    if (!(dt > 0.0 && dt <= gap)) {{
        dt = t - s->cand_t;
        if (!(had_cand && dt > 0.0 && dt <= gap)) {{
            s->have_cand = 1;
            s->cand_t = t;
            *f = {P}_FLAG_BAD_TIME;
            return period;
        }}
        s->since_unknown = 1;           /* re-synced: the time since the last valid command is unknown */
    }}
    s->last_t = t;
    return dt;
}}

static int safety_step({prefix}_state *s, double t, const double *cmd, int stamped, double cmd_t, double out[N],
                       unsigned *flags)
{{
    const double *target = {prefix}_baseline_us;
    unsigned f = 0u;
    double dt, h;
    int i;
    if (flags) *flags = 0u;
    if (!s || !out) return {P}_ERR_ARG;
    dt = tick(s, t, &f);
    if (s->started) s->since_valid_s += dt;
    s->started = 1;                                   /* the watchdog counts from the first frame */
    /* 1. validity (not looked at on a BAD_TIME frame) */
    if (f == 0u) {{
        if (cmd == NULL) f = {P}_FLAG_MISSING_UPDATE;
        else {{
            for (i = 0; i < N; ++i) if (!finite_bits(cmd[i])) {{ f = {P}_FLAG_NAN_INPUT; break; }}
            if (f == 0u && stamped && (!finite_bits(cmd_t) || t - cmd_t > WATCHDOG_LIMIT || cmd_t > t + SLACK))
                f = {P}_FLAG_STALE_INPUT;
        }}
        if (f == 0u) {{
            for (i = 0; i < N; ++i) s->held_us[i] = cmd[i];      /* a copy: cmd may alias out */
            s->since_valid_s = 0.0;
            s->since_unknown = 0;
            s->have_valid = 1;
            target = s->held_us;
        }}
    }}
{hold_branch}    /* 2. watchdog */
    if (s->since_unknown || s->since_valid_s > WATCHDOG_LIMIT) {{ f |= {P}_FLAG_WATCHDOG; target = {prefix}_baseline_us; }}
    /* 3.-5. clip, rate limit over h, clip (a BAD_TIME frame targets the baseline: it moves only toward it) */
    h = (f & {P}_FLAG_BAD_TIME) ? {prefix}_bad_time_step_s : (dt < {prefix}_frame_period_s ? dt : {prefix}_frame_period_s);
    for (i = 0; i < N; ++i) {{
        double lo = {prefix}_pw_min_us[i], hi = {prefix}_pw_max_us[i], lim = {prefix}_rate_limit_us_per_s[i] * h;
        double v = target[i], d;
        if (v < lo) f |= {P}_FLAG_CLIPPED_LOW;
        if (v > hi) f |= {P}_FLAG_CLIPPED_HIGH;
        d = clip(v, lo, hi) - s->pw_us[i];
        if (fabs(d) > lim) f |= {P}_FLAG_RATE_LIMITED;
        s->pw_us[i] = clip(s->pw_us[i] + clip(d, -lim, lim), lo, hi);
    }}
    for (i = 0; i < N; ++i) out[i] = s->pw_us[i];
    s->seq = (s->seq + 1ul) & 0xFFFFFFFFul;
    if (flags) *flags = f;
    return 0;
}}

int {prefix}_step({prefix}_state *s, double t, const double *cmd, double out[N], unsigned *flags)
{{
    return safety_step(s, t, cmd, 0, 0.0, out, flags);
}}

int {prefix}_step_stamped({prefix}_state *s, double t, const double *cmd, double cmd_t, double out[N],
                          unsigned *flags)
{{
    return safety_step(s, t, cmd, 1, cmd_t, out, flags);
}}
"""
    return {f"{prefix}.h": header, f"{prefix}.c": src}


def safety_harness_source(prefix: str = "pm_safety") -> str:
    """A C program: ``eval IN OUT`` (records of :func:`safety_records` -> frames), ``bench K`` (ns per step)."""
    P = prefix.upper()
    return f"""/* {prefix}_harness.c -- test and benchmark harness for {prefix}.c (generated by posturemap.export_c).
 * eval IN OUT: IN holds float64 records (t, kind 0 missing / 1 command / 2 stamped command, cmd_t, N pulse
 * widths); OUT gets per record float64 (seq, return code, flags, N output pulse widths). */
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include "{prefix}.h"

enum {{ NC = {P}_N_CHANNELS, REC = 3 + {P}_N_CHANNELS }};

int main(int argc, char **argv)
{{
    static {prefix}_state st;
    static double rec[REC], out[NC], head[3], cmds[256][NC];
    unsigned flags = 0u;
    {prefix}_init(&st);
    if (argc == 4 && strcmp(argv[1], "eval") == 0) {{
        FILE *fi = fopen(argv[2], "rb"), *fo = fopen(argv[3], "wb");
        if (!fi || !fo) return 2;
        while (fread(rec, sizeof(double), (size_t)REC, fi) == (size_t)REC) {{
            const double *cmd = rec[1] == 0.0 ? NULL : rec + 3;
            int rc;
            head[0] = (double)st.seq;
            rc = rec[1] == 2.0 ? {prefix}_step_stamped(&st, rec[0], cmd, rec[2], out, &flags)
                               : {prefix}_step(&st, rec[0], cmd, out, &flags);
            head[1] = (double)rc;
            head[2] = (double)flags;
            fwrite(head, sizeof(double), 3, fo);
            fwrite(out, sizeof(double), (size_t)NC, fo);
        }}
        fclose(fi);
        return fclose(fo) == 0 ? 0 : 3;
    }}
    if (argc == 3 && strcmp(argv[1], "bench") == 0) {{
        /* random commands in [-50, 300] us (some clipped), one frame in 16 a missing update, 20 Hz */
        long k, n = atol(argv[2]);
        int i;
        double sink = 0.0;
        unsigned long long s = 12345u;
        struct timespec t0, t1;
        for (k = 0; k < 256; ++k)
            for (i = 0; i < NC; ++i) {{
                s = s * 6364136223846793005ull + 1442695040888963407ull;
                cmds[k][i] = -50.0 + 350.0 * (double)(s >> 11) / 9007199254740992.0;
            }}
        clock_gettime(CLOCK_MONOTONIC, &t0);
        for (k = 0; k < n; ++k) {{
            {prefix}_step(&st, 0.05 * (double)k, (k & 15) == 15 ? NULL : cmds[k & 255], out, &flags);
            sink += out[k % NC] + (double)flags;
        }}
        clock_gettime(CLOCK_MONOTONIC, &t1);
        printf("ns_per_step %.3f\\nsink %.6g\\n",
               ((t1.tv_sec - t0.tv_sec) * 1e9 + (t1.tv_nsec - t0.tv_nsec)) / n, sink);
        return 0;
    }}
    fprintf(stderr, "usage: %s eval IN OUT | bench N\\n", argv[0]);
    return 1;
}}
"""


def safety_records(t, kind, cmd_t, commands) -> np.ndarray:
    """The (n, 3 + N) float64 records the safety harness reads: t (s), kind (REC_MISSING = 0, REC_COMMAND = 1,
    REC_STAMPED = 2: with the command timestamp cmd_t, s), cmd_t, N commanded pulse widths (µs; ignored when
    missing)."""
    t, kind, cmd_t = (np.asarray(v, dtype=float).reshape(-1) for v in (t, kind, cmd_t))
    cmds = np.asarray(commands, dtype=float)
    if cmds.ndim != 2 or not (len(t) == len(kind) == len(cmd_t) == len(cmds)):
        raise ValueError("t, kind, cmd_t need one entry and commands one row per frame")
    if not np.all(np.isin(kind, (REC_MISSING, REC_COMMAND, REC_STAMPED))):
        raise ValueError("kind must be 0 (missing), 1 (command) or 2 (stamped command)")
    return np.ascontiguousarray(np.column_stack([t, kind, cmd_t, cmds]), dtype="<f8")


def stimulator_reference(stim: Stimulator, records) -> tuple:
    """The Python :class:`Stimulator` on :func:`safety_records`, from a reset (as the harness starts from
    ``pm_safety_init``): (seq, return code, flags, pulse widths (n, N)), laid out as the compiled harness's
    output (the return code is always 0: every frame time makes a frame)."""
    stim.reset()
    rec = np.asarray(records, dtype=float)
    n = len(stim.table)
    seq, rc, flags = (np.zeros(len(rec), dtype=np.int64) for _ in range(3))
    pw = np.empty((len(rec), n))
    for k, row in enumerate(rec):
        kind = row[1]
        f = stim.step(float(row[0]), None if kind == REC_MISSING else row[3:],
                      command_t=float(row[2]) if kind == REC_STAMPED else None)
        seq[k], flags[k], pw[k] = f.seq, int(f.flags), f.pulse_widths_us
    return seq, rc, flags, pw
