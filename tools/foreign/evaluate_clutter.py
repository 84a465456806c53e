#!/usr/bin/env python3
"""Joint refinement (`softpose refine --objects`) on the foreign cluttered images of
render_clutter.py: every object starts from its truth moved 10 mm and turned 20 degrees in
seeded random directions (the protocol of `experiment --objects --init perturbed`) or, with
--auto, from softpose's scene search (no start given), and the per-object errors are
tabulated for objects at least 50 % visible.

    python3 tools/foreign/evaluate_clutter.py --set foreign_clutter --ycb ../shared/ycb \\
        --softpose target/release/softpose --out clutter_eval [--auto] -- --sampler mh

Arguments after `--` go to every `softpose refine` call. Writes OUT/rows.json (one record per
object) and prints the table. Standard library only.
"""

import argparse
import json
import math
import os
import random
import subprocess
import sys

SYMMETRIC = {"soup_can", "can"}


def quat_mul(a, b):
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return [
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
    ]


def unit(r):
    while True:
        v = [r.uniform(-1, 1) for _ in range(3)]
        n = math.sqrt(sum(c * c for c in v))
        if 1e-3 < n <= 1:
            return [c / n for c in v]


def offset(truth, r, distance=0.01, angle=0.349066):
    d, axis = unit(r), unit(r)
    s = math.sin(angle / 2)
    q = quat_mul([math.cos(angle / 2)] + [c * s for c in axis], truth[3:])
    return [truth[i] + distance * d[i] for i in range(3)] + q


def fmt(p):
    return ",".join(f"{v:.7f}" for v in p)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--set", required=True)
    ap.add_argument("--ycb", required=True)
    ap.add_argument("--softpose", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--auto", action="store_true",
                    help="no starts: softpose's scene search finds every object")
    ap.add_argument("rest", nargs="*")
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    r = random.Random(a.seed)
    rows = []
    for line in open(os.path.join(a.set, "index.jsonl")):
        img = json.loads(line)
        objs = img["objects"]
        starts = [offset(o["truth"], r) for o in objs]
        out = os.path.join(a.out, img["image"].replace(".png", ""))
        cmd = [a.softpose, "refine", "--objects", ",".join(o["name"] for o in objs),
               "--ycb", a.ycb, "--observed", os.path.join(a.set, img["image"]),
               "--background", os.path.join(a.set, img["background"]),
               "--camera", os.path.join(a.set, img["camera"]),
               "--truth", ";".join(fmt(o["truth"]) for o in objs),
               "--seed", str(a.seed), "--out", out, "--force"] + a.rest
        if not a.auto:
            cmd += ["--init", ";".join(fmt(s) for s in starts)]
        p = subprocess.run(cmd, capture_output=True, text=True)
        if p.returncode != 0:
            print(f"{img['image']}: softpose failed: {p.stderr.strip()}", file=sys.stderr)
            continue
        rep = json.load(open(os.path.join(out, "report.json")))
        for o, res in zip(objs, rep["objects"]):
            e = res["errors"]["pose"]
            start = res["start"]
            rows.append({
                "image": img["image"], "name": o["name"], "visible": o["visib_fract"],
                "found": res["detection"]["found"],
                "start_position": math.dist(start[:3], o["truth"][:3]),
                "position": e["position"],
                "rotation": e["axis"] if o["name"] in SYMMETRIC else e["rotation"],
                "add": res["errors"]["add"], "seconds": rep["seconds"],
                "loss_start": rep["loss_start"], "loss": rep["loss"],
            })
        print(f"{img['image']}: meanL1 {rep['loss_start']:.2f} -> {rep['loss']:.2f} in "
              f"{rep['seconds']:.1f} s", flush=True)
    json.dump(rows, open(os.path.join(a.out, "rows.json"), "w"), indent=1)
    names = sorted({x["name"] for x in rows}) + ["all"]
    print("| object | scored (hidden) | start position mm | position mm | median position mm | rotation rad | ADD(-S) mm | found |")
    print("|---|---|---|---|---|---|---|---|")
    for n in names:
        sel = [x for x in rows if n in ("all", x["name"])]
        seen = [x for x in sel if x["visible"] >= 0.5]
        if not seen:
            continue
        m = lambda k: sum(x[k] for x in seen) / len(seen)
        med = sorted(x["position"] for x in seen)[len(seen) // 2]
        found = sum(1 for x in seen if x["found"])
        print(f"| {n} | {len(seen)} ({len(sel) - len(seen)}) | {1000 * m('start_position'):.1f} | "
              f"{1000 * m('position'):.1f} | {1000 * med:.1f} | {m('rotation'):.3f} | "
              f"{1000 * m('add'):.1f} | {found}/{len(seen)} |")


if __name__ == "__main__":
    main()
