#!/usr/bin/env python3
"""Independent recomputation of the force agreement of a run (Bland-Altman).

From the run's frames.csv alone (console-interface.md): for each compartment,
over the rows under a setting (gt_kind == "setting") with both the spacer's
force (medial_n / lateral_n) and the load cell's (gt_medial_n / gt_lateral_n),
d = spacer - load cell and m = (spacer + load cell) / 2; then
bias = mean(d), sd = sample standard deviation of d (n - 1),
limits of agreement = bias -/+ 1.96 sd, and the proportional bias = the
least-squares slope of d on m, with its intercept.

Usage: bland_altman_check.py RUN_DIR  -- prints one JSON object per compartment,
then compares them with RUN_DIR/certificate.json's "agreement" (relative and
absolute tolerance 1e-9) and exits 1 on any difference.
"""

import csv
import json
import math
import sys


def analysis(pairs):
    n = len(pairs)
    d = [a - b for a, b in pairs]
    m = [(a + b) / 2 for a, b in pairs]
    bias = math.fsum(d) / n
    sd = math.sqrt(math.fsum((x - bias) ** 2 for x in d) / (n - 1)) if n > 1 else None
    m_bar = math.fsum(m) / n
    sxx = math.fsum((x - m_bar) ** 2 for x in m)
    sxy = math.fsum((x - m_bar) * (y - bias) for x, y in zip(m, d))
    slope = sxy / sxx if sxx > 1e-9 * n else None
    out = {
        "n": n,
        "bias": bias,
        "sd": sd,
        "loa_low": None if sd is None else bias - 1.96 * sd,
        "loa_high": None if sd is None else bias + 1.96 * sd,
        "slope": slope,
        "intercept": None if slope is None else bias - slope * m_bar,
    }
    return out


def close(a, b):
    if a is None or b is None:
        return a is None and b is None
    return abs(a - b) <= 1e-9 * max(1.0, abs(a), abs(b))


def main():
    run = sys.argv[1]
    pairs = {"medial": [], "lateral": []}
    with open(f"{run}/frames.csv", newline="") as f:
        for row in csv.DictReader(f):
            if row["gt_kind"] != "setting":
                continue
            for side in pairs:
                spacer, cell = row[f"{side}_n"], row[f"gt_{side}_n"]
                if spacer != "" and cell != "":
                    pairs[side].append((float(spacer), float(cell)))
    mine = {k: analysis(v) for k, v in pairs.items() if v}
    for k, v in mine.items():
        print(json.dumps({"compartment": k, **v}))
    with open(f"{run}/certificate.json") as f:
        theirs = {a["compartment"]: a for a in json.load(f)["agreement"]}
    if sorted(theirs) != sorted(mine):
        print(f"compartments differ: {sorted(theirs)} against {sorted(mine)}")
        return 1
    bad = 0
    for k, v in mine.items():
        for key, want in v.items():
            got = theirs[k][key]
            if not close(got, want):
                print(f"{k} {key}: certificate {got}, recomputed {want}")
                bad += 1
    if bad:
        return 1
    print(f"agree: {len(mine)} compartments, {sum(len(v) for v in pairs.values())} pairs")
    return 0


if __name__ == "__main__":
    sys.exit(main())
