#!/usr/bin/env python3
"""How much a foreign image tells the can's turn about its own axis, by Drake's own renderer.

For each image of a set made by render_foreign.py, Drake renders the can at its true pose and
turned about its own axis by --turns steps, under the image's light, without sensor effects.
The output is, per image, the meanL1 (0-255, over every pixel and channel, softpose's measure)
between the true render and each turned one at its best image shift (up to --shift pixels: a
turn that only moves the outline is told apart by the place, which softpose fits too), and its
smallest value over turns more than --rival rad away: the best an ideal model of Drake's renderer could separate the truth's turn
from its nearest rival by. Compare it with softpose's turn margin (`refine` warns under 0.005)
and with the sensor effects' noise: an image whose rival turns render within a few thousandths
of the truth does not show its turn.

    python3 tools/foreign/turn_visibility.py --set FOREIGN --ycb ../shared/ycb [--only IMG,...] \\
        [--turns 72] [--out visibility.json]
"""

import argparse
import json
import math
import os
import sys

import numpy as np
from pydrake.all import RigidTransform, RotationMatrix

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import render_foreign as rf  # noqa: E402


def shifted(im, dx, dy):
    """`im` moved by (dx, dy) pixels, bilinear, edge pixels repeated."""
    h, w = im.shape[:2]
    ys, xs = np.mgrid[0:h, 0:w].astype(float)
    sx, sy = np.clip(xs - dx, 0, w - 1), np.clip(ys - dy, 0, h - 1)
    x0, y0 = np.floor(sx).astype(int), np.floor(sy).astype(int)
    x1, y1 = np.minimum(x0 + 1, w - 1), np.minimum(y0 + 1, h - 1)
    fx, fy = (sx - x0)[..., None], (sy - y0)[..., None]
    top = im[y0, x0] * (1 - fx) + im[y0, x1] * fx
    bottom = im[y1, x0] * (1 - fx) + im[y1, x1] * fx
    return top * (1 - fy) + bottom * fy


def best_shift_l1(im, truth, reach):
    """meanL1 of `im` against `truth` at the best shift within `reach` pixels (quarter steps)."""
    if reach <= 0:
        return float(np.abs(im - truth).mean())
    steps = np.arange(-reach, reach + 1e-9, 0.25)
    return min(float(np.abs(shifted(im, dx, dy) - truth).mean()) for dx in steps for dy in steps)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--set", required=True, help="a folder made by render_foreign.py")
    ap.add_argument("--ycb", required=True)
    ap.add_argument("--only", default="", help="comma-separated image names (default: all)")
    ap.add_argument("--turns", type=int, default=72, help="turns scanned (default 72, 5 degrees)")
    ap.add_argument("--rival", type=float, default=0.5,
                    help="a turn is a rival beyond this angle from the truth (rad, default 0.5, "
                         "softpose's RIVAL_TURN)")
    ap.add_argument("--shift", type=float, default=1.5,
                    help="each turned render is also shifted up to this many pixels, and its best "
                         "shift kept (default 1.5; 0: none)")
    ap.add_argument("--out", default="", help="write the per-image rows as JSON here")
    a = ap.parse_args()
    if a.turns < 2:
        sys.exit("--turns must be at least 2")
    ycb = os.path.abspath(a.ycb)
    q_O_B = rf.axis_quat([1, 0, 0], math.pi / 2)
    index = os.path.join(a.set, "index.jsonl")
    if not os.path.exists(index):
        sys.exit(f"{index} not found: --set must be a folder made by render_foreign.py")
    records = [json.loads(line) for line in open(index) if line.strip()]
    wanted = [n for n in a.only.split(",") if n]
    unknown = sorted(set(wanted) - {r["image"] for r in records})
    if unknown:
        sys.exit(f"--only names images that {index} does not list: {', '.join(unknown)} "
                 f"(names look like {records[0]['image'] if records else 'overhead/000'})")
    cameras = {}
    rows = []
    for rec in records:
        if wanted and rec["image"] not in wanted:
            continue
        cam_name = rec["image"].split("/")[0]
        if cam_name not in rf.CAMERAS:
            sys.exit(f"{rec['image']}: no camera named {cam_name!r} in render_foreign.py "
                     f"(it knows {', '.join(sorted(rf.CAMERAS))}): was --set made by it?")
        cam = cameras.setdefault(cam_name, rf.CAMERAS[cam_name])
        light = rec["lights"]
        x, y, z = rec["truth"][:3]
        q_WO = np.array(rec["truth"][3:])
        sg, sgc = None, None
        images = []
        for k in range(a.turns):
            turn = 2 * math.pi * k / a.turns
            q = rf.quat_mul(rf.quat_mul(q_WO, rf.axis_quat([0, 0, 1], turn)), q_O_B)
            X_WB = RigidTransform(RotationMatrix(rf._quat(q)), [x, y, z])
            sg, sgc = rf.build(ycb, rf.LIGHTS[light]["lights"], rf.LIGHTS[light]["shadows"], X_WB)
            images.append(rf.render(sg, sgc, cam).astype(float))
        truth = images[0]
        # Every turn's pixels that differ lie within the can's reach: score there, as a share of
        # the whole image (softpose's meanL1), so the shifts stay cheap.
        differs = np.zeros(truth.shape[:2], bool)
        for im in images[1:]:
            differs |= np.abs(im - truth).max(axis=2) > 0
        ys, xs = np.nonzero(differs)
        pad = int(math.ceil(a.shift)) + 1
        if len(ys) == 0:
            box = (slice(0, 1), slice(0, 1))
        else:
            box = (slice(max(ys.min() - pad, 0), ys.max() + pad + 1),
                   slice(max(xs.min() - pad, 0), xs.max() + pad + 1))
        share = truth[box].shape[0] * truth[box].shape[1] / (truth.shape[0] * truth.shape[1])
        # Each turn at its best image shift: a turn that only moves the outline (a mesh a little
        # off its axis) is told apart by its place, which softpose fits too.
        l1 = [share * best_shift_l1(im[box], truth[box], a.shift) for im in images]
        angles = [min(2 * math.pi * k / a.turns, 2 * math.pi - 2 * math.pi * k / a.turns)
                  for k in range(a.turns)]
        rivals = [v for v, ang in zip(l1, angles) if ang > a.rival]
        row = dict(image=rec["image"], rest=rec.get("rest", "side"), lights=light,
                   effects=rec["effects"], rival_l1=min(rivals) if rivals else None,
                   max_l1=max(l1), l1=l1)
        rows.append(row)
        print(f"{rec['image']} ({row['rest']}, {light}): nearest rival {row['rival_l1']:.4f}, "
              f"farthest {row['max_l1']:.4f} meanL1", flush=True)
    if a.out:
        json.dump(rows, open(a.out, "w"), indent=1)


if __name__ == "__main__":
    main()
