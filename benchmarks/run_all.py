"""Run every benchmark script (each in its own process, with ``--json``) and write the benchmark table.

    python benchmarks/run_all.py [--rounds 3] [--quick] [--only bench_grid ...] [--out benchmarks/results.md]
                                 [--readme PAGE.md]

Each script times its contenders in interleaved rounds against the baseline it names (see
``benchmarks/_rounds.py``); this collects their comparisons into one markdown table -- what is
compared, the min and median ratio (baseline / ours: > 1 means ours is faster), rounds, BLAS
threads, date, machine -- written to ``--out`` (default ``benchmarks/results.md``, the table's one copy,
which the README and ``docs/benchmarks.md`` link to; its JSON next to it).  ``--readme PAGE`` also puts it
into a page between the ``<!-- benchmarks:begin -->`` / ``<!-- benchmarks:end -->`` markers.
A comparison a script could not make (a missing peer) is listed with the reason; a script that
fails is listed with its exit status, and the others still run.

The table run uses each script's default sizes except where ``TABLE_ARGS`` trims one to keep the
whole run to minutes on a 2-core machine (stated in the table's "what" column by the scripts
themselves); ``--quick`` runs every script at its CI size instead.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
SCRIPTS = ("bench_accel_map", "bench_controller_step", "bench_grid", "bench_postures", "bench_simulation",
           "bench_statics", "bench_trajopt")
# sizes for the table run (not --quick): what fits ~10 minutes on 2 cores
TABLE_ARGS = {
    "bench_postures": ["--no-grid"],              # the 132 x 40 grid is timed in rounds by bench_grid
    "bench_statics": ["--postures", "20"],        # SLSQP takes up to ~0.6 s per posture
    "bench_trajopt": ["--intervals", "10", "--max-iter", "300", "--mesh-check"],   # 40 intervals: minutes per solve
}
BEGIN, END = "<!-- benchmarks:begin -->", "<!-- benchmarks:end -->"
MIN_TABLE_ROUNDS = 3


def run_script(name: str, json_path: Path, rounds: int, blas_threads: int, quick: bool, timeout: float) -> dict:
    cmd = [sys.executable, str(HERE / f"{name}.py"), "--json", str(json_path), "--rounds", str(rounds),
           "--blas-threads", str(blas_threads)]
    cmd += ["--quick"] if quick else TABLE_ARGS.get(name, [])
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), env.get("PYTHONPATH", "")) if p)
    print(f"== {name}: {' '.join(cmd[1:])}", flush=True)
    t0 = time.perf_counter()
    try:
        proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return {"script": name, "failed": f"timed out after {timeout:.0f} s", "wall_s": time.perf_counter() - t0}
    wall = time.perf_counter() - t0
    for line in proc.stdout.splitlines():
        if line.startswith(("[compare]", "[note]")):
            print("  " + line, flush=True)
    if proc.returncode != 0 or not json_path.exists():
        tail = (proc.stderr.strip().splitlines() or ["(no stderr)"])[-1]
        print(f"  FAILED (exit {proc.returncode}): {tail}", flush=True)
        return {"script": name, "failed": f"exit {proc.returncode}: {tail}", "wall_s": wall}
    out = json.loads(json_path.read_text())
    out["wall_s"] = wall
    print(f"  done in {wall:.0f} s", flush=True)
    return out


def _ratio(x) -> str:
    return "—" if x is None else f"{x:.3g}×"


def _t(timing) -> str:
    if not timing:
        return "—"
    unit = "" if timing["units"] == 1 and timing["unit"] == "call" else f"/{timing['unit']}"
    return f"{_fmt(timing['min_s'])} / {_fmt(timing['median_s'])}{unit}"


def _fmt(s: float) -> str:
    for scale, suffix in ((1.0, " s"), (1e-3, " ms"), (1e-6, " µs")):
        if s >= scale:
            return f"{s / scale:.3g}{suffix}"
    return f"{s * 1e9:.3g} ns"


def _machine(m: dict) -> str:
    load = m.get("load_average")
    return f"{m.get('cores')} cores" + (f", load {load[0]:.1f}" if load else "")


def render(results: list[dict], context: str = "") -> str:
    """The markdown table (with a short header) of every script's comparisons."""
    lines = ["Ratio = baseline time / our time (> 1: ours is faster); min ratio = min(baseline) / min(ours), "
             "median ratio = median(baseline) / median(ours), over interleaved rounds (the order reversed every "
             "other round), OpenBLAS pinned to the stated thread count. Regenerate with "
             "`python benchmarks/run_all.py`."]
    if context:
        lines += ["", context]
    lines += ["", "| script | what is compared (ours vs baseline) | min ratio | median ratio | ours min / median | "
              "baseline min / median | rounds | BLAS threads | date | machine | note |",
              "|---|---|---|---|---|---|---|---|---|---|---|"]
    missing = []
    for r in results:
        if "failed" in r:
            lines.append(f"| `{r['script']}` | (script failed) | — | — | — | — | — | — | — | — | {r['failed']} |")
            missing.append(f"`{r['script']}`: the script failed ({r['failed']})")
            continue
        date = r["date"][:10]
        for c in r["comparisons"]:
            lines.append(f"| `{r['script']}` | {c['what']} | {_ratio(c['ratio_min'])} | {_ratio(c['ratio_median'])} | "
                         f"{_t(c['ours_timing'])} | {_t(c['baseline_timing'])} | {c['rounds']} | {c['blas_threads']} | "
                         f"{date} | {_machine(r['machine'])} | {c['note'].replace('|', '/')} |")
            if not c["available"]:
                missing.append(f"`{r['script']}`: {c['what']} — not compared ({c['note']})")
    if missing:
        lines += ["", "Not compared:", ""] + [f"* {m}" for m in missing]
    return "\n".join(lines) + "\n"


def replace_section(text: str, table: str) -> str:
    """``text`` with everything between the benchmark markers replaced by ``table``."""
    if text.count(BEGIN) != 1 or text.count(END) != 1 or text.index(BEGIN) > text.index(END):
        raise ValueError(f"the README needs exactly one {BEGIN} ... {END} pair")
    head, rest = text.split(BEGIN)
    _, tail = rest.split(END)
    return f"{head}{BEGIN}\n{table}{END}{tail}"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--blas-threads", type=int, default=1)
    ap.add_argument("--quick", action="store_true", help="every script at its CI size")
    ap.add_argument("--only", nargs="+", choices=SCRIPTS, default=None)
    ap.add_argument("--timeout", type=float, default=900.0, help="seconds per script")
    ap.add_argument("--out", type=Path, default=HERE / "results.md")
    ap.add_argument("--readme", type=Path, default=None, help="also replace the table between the markers of this page")
    ap.add_argument("--context", default="", help="a sentence on the conditions (e.g. other load on the machine)")
    a = ap.parse_args(argv)
    if a.rounds < MIN_TABLE_ROUNDS:
        ap.error(f"the table needs --rounds >= {MIN_TABLE_ROUNDS}, got {a.rounds}")
    started = datetime.datetime.now().astimezone()
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        for name in a.only or SCRIPTS:
            results.append(run_script(name, Path(tmp, f"{name}.json"), a.rounds, a.blas_threads, a.quick, a.timeout))
    total = sum(r.get("wall_s", 0.0) for r in results)
    context = a.context or ""
    context = (context + " " if context else "") + (
        f"Run {started.isoformat(timespec='minutes')}, {total / 60:.1f} min in all"
        f"{' (--quick sizes)' if a.quick else ''}.")
    table = render(results, context)
    a.out.write_text(table)
    a.out.with_suffix(".json").write_text(json.dumps(results, indent=1) + "\n")
    print(f"\nwrote {a.out} and {a.out.with_suffix('.json')}")
    if a.readme is not None:
        a.readme.write_text(replace_section(a.readme.read_text(), table))
        print(f"replaced the benchmark table in {a.readme}")
    print("\n" + table)
    return results


if __name__ == "__main__":
    main()
