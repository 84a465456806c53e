#!/usr/bin/env python3
"""How the polish scan's turn margin sorts an `experiment`'s answers (RESULTS, "Any orientation").

    python3 tools/turn_margin_table.py RUN/trials.json LABEL [--header] [--below 0.005]

One markdown row per rest kind (as tools/rest_table.py groups them) and one for all: trials,
answers whose `turn_margin` is below the threshold (`refine` says the image barely tells the
turn about the can's axis there), and how the answers under 0.5 rad of rotation error (hits)
and over it (misses) split between flagged and not. Needs records with `turn_margin` (softpose
since session 16). Standard library only.
"""

import json
import sys

from rest_table import kind


def row(label, rest, trials, below):
    def flagged(t):
        return t["turn_margin"] is not None and t["turn_margin"] < below

    hits = [t for t in trials if t["refined_errors"]["rotation"] < 0.5]
    miss = [t for t in trials if t["refined_errors"]["rotation"] >= 0.5]
    sure = [t for t in trials if not flagged(t)]
    sure_hits = sum(t["refined_errors"]["rotation"] < 0.5 for t in sure)
    print(
        f"| {label} | {rest} | {len(trials)} | {sum(map(flagged, trials))} "
        f"| {sum(map(flagged, miss))}/{len(miss)} | {sum(map(flagged, hits))}/{len(hits)} "
        f"| {sure_hits}/{len(sure)} |"
    )


def main(argv):
    args = [a for a in argv[1:] if not a.startswith("--")]
    below = 0.005
    if "--below" in argv:
        below = float(argv[argv.index("--below") + 1])
        args.remove(argv[argv.index("--below") + 1])
    path, label = args[0], args[1]
    trials = json.load(open(path))["trials"]
    if any("turn_margin" not in t for t in trials):
        sys.exit(f"{path}: records without turn_margin (made before session 16)")
    if "--header" in argv:
        print(
            f"| run | rest | n | turn margin < {below} | misses flagged | hits flagged "
            "| not flagged: rotation < 0.5 rad |"
        )
        print("|---|---|---|---|---|---|---|")
    groups = {}
    for t in trials:
        groups.setdefault(kind(t["truth"][3:]), []).append(t)
    for rest in ["side", "upright", "leaning"]:
        if rest in groups:
            row(label, rest, groups[rest], below)
    row(label, "all", trials, below)


if __name__ == "__main__":
    main(sys.argv)
