#!/usr/bin/env python3
"""Compare two fluidrec output trees byte for byte, apart from timings.

    python3 workflow/compare_results.py A B [--skip-dir NAME ...]

Every file under A must be under B and the other way round, with the same bytes,
except for what holds wall-clock times or process ids, which is compared with
those removed:

* `run.json`: the top-level `timings` object and every `*_seconds` field (the
  per-frame `simulate_seconds`) are dropped; everything else must be equal
  after JSON parsing (so key order and number spelling are compared as values);
* `preview/index.html`: the table of stage times (`<th>stage</th><th>seconds</th>`)
  is cut out, the rest compared as bytes;
* `preview/time.png`: the plot of the guided simulation's time per frame is a
  timing and is not compared (only its presence);
* `.fluidrec-result` markers: JSON compared without their `pid`.

Folders named by --skip-dir (e.g. logs, benchmarks) are left out on both sides.
Exit status 0 when the trees agree, 1 otherwise; a summary goes to stdout.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
from pathlib import Path

TIMING_TABLE = re.compile(
    rb"<table><tr><th>stage</th><th>seconds</th></tr>.*?</table>", re.DOTALL
)


def drop_timings(value):
    """run.json without its timing fields."""
    if isinstance(value, dict):
        return {
            k: drop_timings(v)
            for k, v in value.items()
            if k != "timings" and not k.endswith("_seconds")
        }
    if isinstance(value, list):
        return [drop_timings(v) for v in value]
    return value


def first_difference(a, b, path="$"):
    """Where two JSON values first differ, for the report."""
    if type(a) is not type(b):
        return f"{path}: {a!r} != {b!r}"
    if isinstance(a, dict):
        for k in sorted(set(a) | set(b)):
            if k not in a or k not in b:
                return f"{path}.{k}: only on one side"
            d = first_difference(a[k], b[k], f"{path}.{k}")
            if d:
                return d
        return None
    if isinstance(a, list):
        if len(a) != len(b):
            return f"{path}: {len(a)} items != {len(b)}"
        for i, (x, y) in enumerate(zip(a, b)):
            d = first_difference(x, y, f"{path}[{i}]")
            if d:
                return d
        return None
    return None if a == b else f"{path}: {a!r} != {b!r}"


def files_under(root: Path, skip_dirs: set[str]) -> set[str]:
    out = set()
    for dirpath, dirnames, filenames in os.walk(root):
        dirnames[:] = sorted(d for d in dirnames if d not in skip_dirs)
        for name in filenames:
            out.add(os.path.relpath(os.path.join(dirpath, name), root))
    return out


def compare_file(rel: str, a: Path, b: Path) -> tuple[str, str | None]:
    """(kind of comparison, difference or None)."""
    name = os.path.basename(rel)
    if os.path.islink(a) or os.path.islink(b):
        ta = os.readlink(a) if os.path.islink(a) else None
        tb = os.readlink(b) if os.path.islink(b) else None
        return "link", None if ta == tb else f"symlink {ta!r} != {tb!r}"
    if name == "run.json":
        ja, jb = (drop_timings(json.loads(p.read_bytes())) for p in (a, b))
        return "run.json", first_difference(ja, jb)
    if name == ".fluidrec-result":
        ja, jb = (json.loads(p.read_bytes()) for p in (a, b))
        for j in (ja, jb):
            if isinstance(j, dict):
                j.pop("pid", None)
        return "marker", first_difference(ja, jb)
    if rel.endswith(os.path.join("preview", "time.png")):
        return "timing plot", None
    da, db = a.read_bytes(), b.read_bytes()
    if rel.endswith(os.path.join("preview", "index.html")):
        da, db = TIMING_TABLE.sub(b"", da), TIMING_TABLE.sub(b"", db)
        kind = "html"
    else:
        kind = "bytes"
    if da == db:
        return kind, None
    at = next((i for i, (x, y) in enumerate(zip(da, db)) if x != y), min(len(da), len(db)))
    return kind, f"bytes differ at offset {at} (sizes {len(da)} and {len(db)})"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("a", type=Path)
    ap.add_argument("b", type=Path)
    ap.add_argument("--skip-dir", action="append", default=[], help="folder name to leave out (repeatable)")
    args = ap.parse_args(argv)
    for root in (args.a, args.b):
        if not root.is_dir():
            print(f"not a folder: {root}", file=sys.stderr)
            return 2
    skip = set(args.skip_dir)
    fa, fb = files_under(args.a, skip), files_under(args.b, skip)
    problems = [f"only in {args.a}: {r}" for r in sorted(fa - fb)]
    problems += [f"only in {args.b}: {r}" for r in sorted(fb - fa)]
    counts: dict[str, int] = {}
    for rel in sorted(fa & fb):
        kind, diff = compare_file(rel, args.a / rel, args.b / rel)
        counts[kind] = counts.get(kind, 0) + 1
        if diff:
            problems.append(f"{rel}: {diff}")
    summary = ", ".join(f"{n} {k}" for k, n in sorted(counts.items()))
    if problems:
        print(f"DIFFERENT: {args.a} vs {args.b}: {len(problems)} difference(s) among {len(fa | fb)} files")
        for p in problems[:50]:
            print(f"  {p}")
        if len(problems) > 50:
            print(f"  ... and {len(problems) - 50} more")
        return 1
    print(f"identical apart from timings: {args.a} vs {args.b}: {len(fa)} files ({summary})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
