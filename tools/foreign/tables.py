#!/usr/bin/env python3
"""The two tables of docs/RESULTS.md's foreign-image section from evaluate.py's rows.json.

    python3 tools/foreign/tables.py results/foreign/rows.json
"""
import json
import math
import statistics
import sys


def summary(name, rows):
    ok = [r for r in rows if not r["failed"]]
    n = len(rows)
    if not ok:
        return f"| {name} | {n} | - | - | - | - | - | 0/{n} | - | - |"
    pos = [1000 * r["position"] for r in ok]
    rot = [r["rotation"] for r in ok]
    within = sum(1 for r in ok if r["position"] < 0.01 and r["rotation"] < 0.5)
    half = sum(1 for r in ok if r["rotation"] > math.pi / 2)
    return (f"| {name} | {n} | {statistics.mean(pos):.2f} | {statistics.mean(rot):.3f} | "
            f"{max(pos):.1f} | {max(rot):.3f} | {half} | {within}/{n} | "
            f"{statistics.median(r['search_s'] for r in ok):.2f} | "
            f"{statistics.median(r['wall'] for r in ok):.1f} |")


def main():
    rows = json.load(open(sys.argv[1]))
    plain = [r for r in rows if not r["shadows"]]
    print("| images | n | mean position (mm) | mean rotation (rad) | worst position (mm) | "
          "worst rotation (rad) | rotation over pi/2 | within 1 cm and 0.5 rad | "
          "median search (s) | median wall (s) |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    print(summary("no cast shadows", plain))
    for cam in ("overhead", "oblique"):
        print(summary(f"&nbsp;&nbsp;{cam} camera", [r for r in plain if r["image"].startswith(cam)]))
    print(summary("cast shadows (sun_shadows)", [r for r in rows if r["shadows"]]))
    print(summary("all", rows))
    print()
    print("| image | camera | light | effects | position (mm) | rotation (rad) | axis (rad) | "
          "ADD-S (mm) | start that won (meanL1) | search (s) | chains (s) | wall (s) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        cam, name = r["image"].split("/")
        eff = "+".join(r["effects"]) or "-"
        if r["failed"]:
            print(f"| {name} | {cam} | {r['lights']} | {eff} | failed | | | | | | | |")
            continue
        print(f"| {name} | {cam} | {r['lights']} | {eff} | {1000 * r['position']:.1f} | "
              f"{r['rotation']:.3f} | {r['axis']:.3f} | {1000 * r['add_s']:.1f} | "
              f"{r['start_source']} ({r['start_l1']:.2f}) | {r['search_s']:.2f} | "
              f"{r['refine_s']:.1f} | {r['wall']:.1f} |")


if __name__ == "__main__":
    main()
