"""Compare two results folders: every JSON and CSV file must be identical apart from timings and provenance.

Used to show that a refactor leaves results unchanged::

    posturemap reproduce --quick --results /tmp/before     # on the old commit
    posturemap reproduce --quick --results /tmp/after      # on the new one
    python scripts/compare_results.py /tmp/before /tmp/after

Ignored: JSON keys that hold wall-clock timings or provenance (``IGNORED_KEYS``, ``*_time*``, ``*wall*``,
``timings_s``), the checksums of files that embed those (a ``sha256`` beside a differing timing), the run
log, and the manifest's package/platform block. The two folders' own paths are replaced by ``<results>``
in every string, and durations written into free text ("6.5 s") by ``<t> s``. Numbers are compared
exactly (``==``), not to a tolerance.

Stage keys that hash a file holding a timing (a network's training time, a summary's wall time) differ
between two from-scratch runs of the *same* code; that a rerun of new code finds the old code's caches
is shown by running the new code on a copy of the old results (every stage must be reused, every file
identical, keys included).
Exit status 0 when identical, 1 otherwise (the differences are printed, one per line).
"""
from __future__ import annotations

import csv
import json
import re
import sys
from pathlib import Path

# keys whose values are timings or provenance, not results
IGNORED_KEYS = {"git_commit", "created", "created_at", "date", "timestamp", "platform", "packages", "python",
                "total_s", "timings", "timings_s", "build_time_s", "sha256", "checksum", "config_hash",
                # the compute ledger and the trajectory optimisation's solve costs, in wall seconds
                "stage_compute_s", "stage_compute_total_s", "compute_s", "guess_solves_s", "solved_now_s",
                "reused_s", "reused_wall_estimate_s",
                # how a run was executed, not what it computed: the worker count, and whether the trajectory
                # optimisation's derivatives were compiled yet (CasADi's interpreter gives the same bits)
                "workers", "derivatives",
                # what this run did rather than what it found: solved now or reused from a cache, and its log
                "log", "reused", "n_reused", "n_solved_now", "reused_inside_s", "run_s"}
_TIMING = re.compile(r"(^|_)(time|times|wall|elapsed|seconds|duration_wall)(_|$)|_time_s$|^t_solve|solve_time|"
                     r"_this_run$")
IGNORED_FILES = {"posturemap.log"}


def _ignored(key: str) -> bool:
    return key in IGNORED_KEYS or bool(_TIMING.search(key))


_DURATION = re.compile(r"\b\d+(\.\d+)? s\b")
ROOTS: list[str] = []           # the two folders' paths, replaced by <results> before comparing strings


def _norm(v):
    if isinstance(v, str):
        if ROOTS:     # one pass, longest first, so a short root never rewrites inside a longer one
            v = re.sub("|".join(re.escape(r) for r in ROOTS), "<results>", v)
        return _DURATION.sub("<t> s", v)
    return v


def diff_json(a, b, where: str, out: list) -> None:
    a, b = _norm(a), _norm(b)
    if isinstance(a, dict) and isinstance(b, dict):
        a, b = {_norm(k): v for k, v in a.items()}, {_norm(k): v for k, v in b.items()}
        for k in sorted(set(a) | set(b)):
            if _ignored(str(k)):
                continue
            if k not in a or k not in b:
                out.append(f"{where}.{k}: only in {'after' if k not in a else 'before'}")
                continue
            diff_json(a[k], b[k], f"{where}.{k}", out)
    elif isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            out.append(f"{where}: length {len(a)} != {len(b)}")
            return
        for i, (x, y) in enumerate(zip(a, b)):
            diff_json(x, y, f"{where}[{i}]", out)
    elif a != b and not (a != a and b != b):        # NaN == NaN here
        out.append(f"{where}: {a!r} != {b!r}"[:300])


def _csv(path: Path):
    with open(path, newline="") as f:
        return list(csv.reader(f))


def diff_csv(a: Path, b: Path, where: str, out: list) -> None:
    ra, rb = _csv(a), _csv(b)
    if len(ra) != len(rb):
        out.append(f"{where}: {len(ra)} rows != {len(rb)} rows")
        return
    header = ra[0] if ra else []
    skip = {i for i, h in enumerate(header) if _ignored(h.strip())}
    for i, (x, y) in enumerate(zip(ra, rb)):
        xs = [_norm(v) for j, v in enumerate(x) if j not in skip]
        ys = [_norm(v) for j, v in enumerate(y) if j not in skip]
        if xs != ys:
            out.append(f"{where}: row {i} differs: {x[:6]} != {y[:6]}"[:300])


def compare(before: Path, after: Path) -> list[str]:
    out: list[str] = []
    ROOTS[:] = sorted({str(before), str(before.resolve()), str(after), str(after.resolve())}, key=len, reverse=True)
    files_a = {p.relative_to(before) for p in before.rglob("*") if p.suffix in (".json", ".csv")}
    files_b = {p.relative_to(after) for p in after.rglob("*") if p.suffix in (".json", ".csv")}
    for rel in sorted(files_a ^ files_b):
        out.append(f"{rel}: only in {'before' if rel in files_a else 'after'}")
    for rel in sorted(files_a & files_b):
        if rel.name in IGNORED_FILES:
            continue
        a, b = before / rel, after / rel
        if rel.suffix == ".json":
            diff_json(json.loads(a.read_text()), json.loads(b.read_text()), str(rel), out)
        else:
            diff_csv(a, b, str(rel), out)
    return out


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 2:
        print("usage: compare_results.py BEFORE AFTER", file=sys.stderr)
        return 2
    before, after = Path(argv[0]), Path(argv[1])
    for p in (before, after):
        if not p.is_dir():
            print(f"not a folder: {p}", file=sys.stderr)
            return 2
    diffs = compare(before, after)
    n = len({p for p in before.rglob("*") if p.suffix in (".json", ".csv")})
    for d in diffs:
        print(d)
    print(f"compared {n} JSON/CSV files: {'identical' if not diffs else f'{len(diffs)} differences'}")
    return 0 if not diffs else 1


if __name__ == "__main__":
    raise SystemExit(main())
