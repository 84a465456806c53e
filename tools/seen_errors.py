#!/usr/bin/env python3
"""Add the rotation error the image can tell to an older `experiment` record.

    python3 tools/seen_errors.py OLD/trials.json TWINS/trials.json OUT.json

Records made before session 27 lack `turn_visibility` and `seen_rotation_error`. The twins of a
scene (the turns about the can's axis whose image is the truth's, pixel for pixel) depend on the
scene alone, so a newer run over the same seed and scenes (`TWINS`, any sampler and budget,
e.g. `--steps 2 --warmup 0 --polish 0`) gives them. This copies each trial's `turn_visibility`
from `TWINS` (matched by scene index; the truths must agree) and computes
`seen_rotation_error` from the old answer as softpose does
(`experiment::TurnVisibility::rotation_error`): the geodesic angle to the nearest of the truth
and the truth turned by each twin about its own z. Where `OLD` already has the field, the
computed value is checked against it. Standard library only.
"""

import json
import math
import sys


def mul(a, b):
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def angle(a, b):
    d = abs(sum(x * y for x, y in zip(a, b)))
    return 2 * math.acos(min(1.0, d))


def seen_error(answer, truth, twins):
    t = tuple(truth[3:7])
    a = tuple(answer[3:7])
    out = angle(a, t)
    for turn in twins:
        z = (math.cos(turn / 2), 0.0, 0.0, math.sin(turn / 2))
        out = min(out, angle(a, mul(t, z)))
    return out


def main():
    old_path, twins_path, out_path = sys.argv[1:4]
    old = json.load(open(old_path))
    twins = {t["trial"]: t for t in json.load(open(twins_path))["trials"]}
    for t in old["trials"]:
        w = twins.get(t["trial"])
        if w is None:
            sys.exit(f"scene {t['trial']} is not in {twins_path}")
        if max(abs(x - y) for x, y in zip(t["truth"], w["truth"])) > 1e-9:
            sys.exit(f"scene {t['trial']}: the truths differ (another seed or scene?)")
        e = seen_error(t["refined"], t["truth"], w["turn_visibility"]["twins"])
        if t.get("seen_rotation_error") is not None:
            if abs(e - t["seen_rotation_error"]) > 1e-6:
                sys.exit(f"scene {t['trial']}: {e} against the record's {t['seen_rotation_error']}")
        t["turn_visibility"] = w["turn_visibility"]
        t["seen_rotation_error"] = e
    json.dump(old, open(out_path, "w"), indent=2)


if __name__ == "__main__":
    main()
