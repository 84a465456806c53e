#!/usr/bin/env python3
"""Per-rest-kind rows of an `experiment`'s trials.json (RESULTS, "Any orientation").

    python3 tools/rest_table.py RUN/trials.json LABEL [--header]

Groups the trials by how the true can rests (side: axis within 10 degrees of horizontal;
upright: within 10 degrees of vertical, either end; leaning: between; "not at rest" where the
record says a leaning can is not at rest, `at_rest` false, softpose since session 24: a can on
its side or upright that rolls or turns a little when settled again keeps its kind) and
prints one markdown row per kind and one for all: trials, mean and median geodesic rotation
error (rad), mean axis error (rad), mean position error (mm), mean ADD-S (mm), rotation under 0.5 rad, median seconds
per trial and median start-search seconds. Records with `truth_mean_l1` (softpose since
session 14) add, for the trials over 0.5 rad, how many have a truth that scores lower than the
answer under the answer's likelihood (the search and the chains missed it) against higher (the
likelihood prefers the answer). Records with `seen_rotation_error` (softpose since session 27)
add the mean rotation error the image can tell and how many are under 0.5 rad by it: the error
against the nearest of the truth and its twins, the turns about the can's axis whose image is
the truth's pixel for pixel (`experiment::turn_visibility`). Standard library only.
"""

import json
import math
import sys


def kind(q):
    _, x, y, _ = q
    az = 1 - 2 * (x * x + y * y)
    ten = math.radians(10)
    if abs(az) <= math.sin(ten):
        return "side"
    if abs(az) >= math.cos(ten):
        return "upright"
    return "leaning"


def median(v):
    v = sorted(v)
    n = len(v)
    return v[n // 2] if n % 2 else 0.5 * (v[n // 2 - 1] + v[n // 2])


def misses(trials):
    wrong = [t for t in trials if t["refined_errors"]["rotation"] >= 0.5]
    if any(t.get("truth_mean_l1") is None for t in wrong):
        return "-"
    lower = sum(t["truth_mean_l1"] < t["refined_mean_l1"] for t in wrong)
    return f"{lower} / {len(wrong) - lower}"


def seen(trials):
    if any(t.get("seen_rotation_error") is None for t in trials):
        return "- | -"
    v = [t["seen_rotation_error"] for t in trials]
    return f"{sum(v) / len(v):.3f} | {sum(r < 0.5 for r in v)}/{len(v)}"


def main():
    path, label = sys.argv[1], sys.argv[2]
    if "--header" in sys.argv:
        print("| run | rest | n | mean rotation (rad) | median rotation (rad) | mean axis (rad) "
              "| mean position (mm) | mean ADD-S (mm) | rotation < 0.5 rad | median s/trial "
              "| median search (s) | over 0.5 rad: truth lower / higher "
              "| mean rotation the image tells (rad) | under 0.5 rad by it |")
        print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    trials = json.load(open(path))["trials"]
    groups = {}
    kinds = ("side", "upright", "leaning", "not at rest")
    for t in trials:
        k = kind(t["truth"][3:7])
        if t.get("at_rest") is False and k == "leaning":
            k = "not at rest"
        groups.setdefault(k, []).append(t)
    everything = [t for k in kinds for t in groups.get(k, [])]
    for k in kinds + ("all",):
        v = everything if k == "all" else groups.get(k, [])
        if not v or (k == "all" and len(groups) == 1):
            continue
        n = len(v)
        rot = [t["refined_errors"]["rotation"] for t in v]
        axis = [t["refined_errors"]["axis"] for t in v]
        pos = [t["refined_errors"]["position"] for t in v]
        adds = [t["refined_add_s"] for t in v]
        print(f"| {label} | {k} | {n} | {sum(rot) / n:.3f} | {median(rot):.3f} | "
              f"{sum(axis) / n:.3f} | {1e3 * sum(pos) / n:.1f} | {1e3 * sum(adds) / n:.1f} | "
              f"{sum(r < 0.5 for r in rot)}/{n} | {median([t['seconds'] for t in v]):.1f} | "
              f"{median([t.get('search_seconds') or 0 for t in v]):.2f} | {misses(v)} | "
              f"{seen(v)} |")


if __name__ == "__main__":
    main()
