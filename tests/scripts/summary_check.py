#!/usr/bin/env python3
"""Recompute summary.csv from frames.csv independently (standard library only) and
compare: the acceptance check that a replay's summary is the statistics of its own
frames (reference-device.md §6, console-interface.md).

usage: summary_check.py OUT_DIR [SEATED_HEIGHT_MM]    exit 0 when they agree"""
import csv
import math
import sys

out = sys.argv[1]
seated = float(sys.argv[2]) if len(sys.argv) > 2 else 37.0
rows = list(csv.DictReader(open(out + "/frames.csv")))
summary = {r["quantity"]: r for r in csv.DictReader(open(out + "/summary.csv"))}


def f(x):
    return float(x) if x != "" else None


CONTACT = [f"contact_{side}_{q}" for side in ("medial", "lateral") for q in ("area", "x", "y")]
errors = {q: [] for q in ["pitch", "yaw", "roll", "tx", "ty", "tz", "medial", "lateral", "imbalance"] + CONTACT}
no_pose = 0
for r in rows:
    if r["gt_kind"] != "setting":
        continue
    if r["status"] != "ok":
        no_pose += 1
    else:
        for q, est, gt in [("pitch", "pitch_deg", f(r["gt_pitch_deg"])), ("yaw", "yaw_deg", f(r["gt_yaw_deg"])),
                           ("roll", "roll_deg", 0.0), ("tx", "tx_mm", f(r["gt_tx_mm"])), ("ty", "ty_mm", 0.0),
                           ("tz", "tz_mm", seated)]:
            if gt is not None:
                errors[q].append(f(r[est]) - gt)
        # contact at the pose against contact at the setting's pose (contact.md): the
        # area always, the centroid where both have one
        for side in ("medial", "lateral"):
            area, gt_area = r.get(f"contact_{side}_mm2", ""), r.get(f"gt_contact_{side}_mm2", "")
            if area == "" or gt_area == "":
                continue
            errors[f"contact_{side}_area"].append(f(area) - f(gt_area))
            for q in ("x", "y"):
                est, gt = r[f"contact_{side}_{q}_mm"], r[f"gt_contact_{side}_{q}_mm"]
                if est != "" and gt != "":
                    errors[f"contact_{side}_{q}"].append(f(est) - f(gt))
    if r["medial_n"] != "":
        gm, gl = f(r["gt_medial_n"]), f(r["gt_lateral_n"])
        if gm is not None:
            errors["medial"].append(f(r["medial_n"]) - gm)
        if gl is not None:
            errors["lateral"].append(f(r["lateral_n"]) - gl)
        if gm is not None and gl is not None:
            errors["imbalance"].append(f(r["imbalance_n"]) - (gm - gl))

bad = []
for q, e in errors.items():
    if q not in summary:
        if e and q in ("pitch", "yaw", "tx"):
            bad.append(f"{q}: missing from summary.csv")
        continue
    s = summary[q]
    if int(s["n"]) != len(e):
        bad.append(f"{q}: n {s['n']} != {len(e)}")
        continue
    if not e:
        continue
    n = len(e)
    mean = sum(e) / n
    want = {
        "max_abs": max(abs(x) for x in e),
        "mean_abs": sum(abs(x) for x in e) / n,
        "mean": mean,
        "rms": math.sqrt(sum(x * x for x in e) / n),
        "worst": max(e, key=abs),
    }
    if n > 1:
        want["std"] = math.sqrt(sum((x - mean) ** 2 for x in e) / (n - 1))
    for k, v in want.items():
        got = f(s[k])
        # frames.csv rounds to 1e-6; allow for it
        if got is None or abs(got - v) > 2e-6 + 1e-9 * abs(v):
            bad.append(f"{q}.{k}: summary {s[k]} vs recomputed {v:.9f}")
if int(summary["no_pose"]["n"]) != no_pose:
    bad.append(f"no_pose: {summary['no_pose']['n']} != {no_pose}")
if bad:
    print("\n".join(bad))
    sys.exit(1)
print(f"summary agrees with frames.csv: {len(rows)} frames, {sum(len(e) for e in errors.values())} errors")
