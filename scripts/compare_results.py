"""Compare every results.json / certificate.json / sweep.json under two run folders.

usage: python scripts/compare_results.py BEFORE AFTER  (folders of scripts/behaviour_baseline.sh)
Ignores wall times, output paths and timestamps; everything else must be equal (floats exactly).
Prints each differing leaf with its relative difference; exit 1 if any differ.
"""

import json
import math
import sys
from pathlib import Path

IGNORE = ("sweep_id", "wall_time", "seconds", "time_s", "started", "finished", "date", "timestamp")


def leaves(x, p=""):
    if isinstance(x, dict):
        for k, v in x.items():
            yield from leaves(v, f"{p}/{k}")
    elif isinstance(x, list):
        for i, v in enumerate(x):
            yield from leaves(v, f"{p}[{i}]")
    else:
        yield p, x


def ignored(path, value, before, after):
    last = path.rsplit("/", 1)[-1]
    if any(s in last for s in IGNORE):
        return True
    return isinstance(value, str) and (str(before) in value or str(after) in value)


def main(before, after):
    before, after = Path(before), Path(after)
    files = sorted(
        p.relative_to(before)
        for pat in ("results.json", "certificate.json", "sweep.json")
        for p in before.rglob(pat)
        if "cache" not in p.parts
    )
    bad = 0
    total = 0
    for rel in files:
        a = dict(leaves(json.loads((before / rel).read_text())))
        if not (after / rel).exists():
            print(f"MISSING {rel}")
            bad += 1
            continue
        b = dict(leaves(json.loads((after / rel).read_text())))
        for key in sorted(set(a) | set(b)):
            va, vb = a.get(key, "<absent>"), b.get(key, "<absent>")
            if ignored(key, va, before, after) and ignored(key, vb, before, after):
                continue
            total += 1
            if va != vb and not (
                isinstance(va, float)
                and isinstance(vb, float)
                and math.isnan(va)
                and math.isnan(vb)
            ):
                bad += 1
                rd = ""
                if isinstance(va, (int, float)) and isinstance(vb, (int, float)) and va:
                    rd = f" rel {abs(va - vb) / abs(va):.2e}"
                print(f"DIFF {rel}{key}: {va!r} -> {vb!r}{rd}")
    print(f"{len(files)} files, {total} leaves compared, {bad} differ")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:]))
