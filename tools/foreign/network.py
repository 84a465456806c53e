#!/usr/bin/env python3
"""The networks alone on a foreign set's overhead images (the camera they were trained at):
`softpose estimate --start network` per image, its axis against the truth's (the end that
softpose's object frame calls +z), and its turn about the axis where the axis is within
0.5 rad. Standard library only.

    python3 tools/foreign/network.py --set tests/data/foreign --ycb ../shared/ycb \
        --softpose $CARGO_TARGET_DIR/debug/softpose --out rows.json [-- --checkpoint DIR]

Drake's YCB can is not softpose's default can: their labels need not sit at the same turn,
so a constant turn offset between the two is expected; the tool prints the circular mean and
spread of (estimate - truth) so that offset can be seen apart from the scatter.
"""

import argparse
import json
import math
import os
import subprocess
import sys

from evaluate import YCB_MESH_POSE


def qmul(a, b):
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return (w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2)


def rotate(q, v):
    w, x, y, z = qmul(qmul(q, (0.0,) + tuple(v)), (q[0], -q[1], -q[2], -q[3]))
    return (x, y, z)


def axis_frame(a):
    """softpose_core::Pose::axis_frame as a quaternion (w, x, y, z)."""
    ax, ay, az = a
    if abs(az) > 1.0 - 1e-9:
        raise ValueError("polar axis")
    yaw = math.atan2(ax, -ay)
    tilt = math.pi / 2 - math.asin(max(-1.0, min(1.0, az)))
    rz = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
    rx = (math.cos(tilt / 2), math.sin(tilt / 2), 0.0, 0.0)
    return qmul(rz, rx)


def angle(u, v):
    d = sum(a * b for a, b in zip(u, v))
    n = math.sqrt(sum(a * a for a in u) * sum(b * b for b in v))
    return math.acos(max(-1.0, min(1.0, d / n)))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--set", required=True)
    ap.add_argument("--ycb", required=True)
    ap.add_argument("--softpose", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("extra", nargs="*", help="further estimate flags (after --)")
    a = ap.parse_args()
    mesh = os.path.join(a.ycb, "ycb", "meshes", "005_tomato_soup_can_textured.gltf")
    rows = []
    for line in open(os.path.join(a.set, "index.jsonl")):
        rec = json.loads(line)
        if not rec["image"].startswith("overhead/"):
            continue
        cmd = [a.softpose, "estimate", "--start", "network",
               "--observed", os.path.join(a.set, rec["image"]),
               "--camera", os.path.join(a.set, rec["camera"]),
               "--background", os.path.join(a.set, rec["background"]),
               "--mesh", mesh, "--mesh-pose", YCB_MESH_POSE] + a.extra
        p = subprocess.run(cmd, capture_output=True, text=True)
        if p.returncode != 0:
            sys.exit(f"{rec['image']}: {p.stderr.strip()[-400:]}")
        est = [float(v) for v in p.stdout.strip().splitlines()[-1].split(",")]
        truth = rec["truth"]
        qe, qt = tuple(est[3:]), tuple(truth[3:])
        ae, at = rotate(qe, (0, 0, 1)), rotate(qt, (0, 0, 1))
        axis_err = angle(ae, at)
        turn_err = None
        if axis_err < 0.5:
            # Both turns in the estimate's axis chart: the truth aligned onto that axis first.
            def turn_in(q, frame):
                f_inv = (frame[0], -frame[1], -frame[2], -frame[3])
                r = qmul(f_inv, q)
                x = rotate(r, (1, 0, 0))
                return math.atan2(x[1], x[0])
            try:
                frame = axis_frame(ae)
            except ValueError:
                frame = axis_frame((1e-6, 0.0, 1.0))
            c = [ae[1] * at[2] - ae[2] * at[1], ae[2] * at[0] - ae[0] * at[2], ae[0] * at[1] - ae[1] * at[0]]
            s, th = math.sqrt(sum(v * v for v in c)), axis_err
            if s > 1e-12:
                c = [v / s for v in c]
                align = (math.cos(-th / 2),) + tuple(math.sin(-th / 2) * v for v in c)
            else:
                align = (1.0, 0.0, 0.0, 0.0)
            turn_err = math.remainder(turn_in(qe, frame) - turn_in(qmul(align, qt), frame), math.tau)
        rows.append(dict(image=rec["image"], rest=rec.get("rest", "side"), lights=rec["lights"],
                         estimate=est, truth=truth, axis_error=axis_err, turn_difference=turn_err))
        print(f"{rec['image']} {rows[-1]['rest']:<8} axis {axis_err:.3f} rad  turn "
              + ("-" if turn_err is None else f"{turn_err:+.3f}"), flush=True)
    json.dump(rows, open(a.out, "w"), indent=1)
    for kind in sorted({r["rest"] for r in rows}):
        sel = [r for r in rows if r["rest"] == kind]
        n = len(sel)
        turns = [r["turn_difference"] for r in sel if r["turn_difference"] is not None]
        line = (f"{kind}: {n} images, mean axis error {sum(r['axis_error'] for r in sel) / n:.3f} rad, "
                f"{sum(r['axis_error'] < 0.5 for r in sel)}/{n} within 0.5 rad")
        if turns:
            cm = math.atan2(sum(math.sin(t) for t in turns), sum(math.cos(t) for t in turns))
            spread = sum(abs(math.remainder(t - cm, math.tau)) for t in turns) / len(turns)
            line += (f"; turn difference over those: circular mean {cm:+.3f} rad, mean distance "
                     f"from it {spread:.3f} rad, mean |difference| "
                     f"{sum(abs(t) for t in turns) / len(turns):.3f} rad")
        print(line)


if __name__ == "__main__":
    main()
