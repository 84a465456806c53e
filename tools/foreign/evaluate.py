#!/usr/bin/env python3
"""Runs README's user-image command on every image of a foreign set (index.jsonl from
render_foreign.py) and tabulates the errors against the truth. Standard library only.

    python3 tools/foreign/evaluate.py --set tests/data/foreign --ycb ../shared/ycb \
        --softpose $CARGO_TARGET_DIR/debug/softpose --out results/foreign [-- extra refine flags]
"""

import argparse
import json
import math
import os
import subprocess
import sys
import time

YCB_MESH_POSE = "-0.0018,0.084,0.051,0.705333,-0.705894,-0.045948,0.045911"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--set", required=True)
    ap.add_argument("--ycb", required=True)
    ap.add_argument("--softpose", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--only", default="", help="comma-separated image names to run")
    ap.add_argument("extra", nargs="*", help="further refine flags (after --)")
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    mesh = os.path.join(a.ycb, "ycb", "meshes", "005_tomato_soup_can_textured.gltf")
    rows = []
    for line in open(os.path.join(a.set, "index.jsonl")):
        rec = json.loads(line)
        if a.only and rec["image"] not in a.only.split(","):
            continue
        name = rec["image"].replace("/", "_").removesuffix(".png")
        out = os.path.join(a.out, name)
        cmd = [a.softpose, "refine",
               "--observed", os.path.join(a.set, rec["image"]),
               "--camera", os.path.join(a.set, rec["camera"]),
               "--background", os.path.join(a.set, rec["background"]),
               "--mesh", mesh, "--mesh-pose", YCB_MESH_POSE,
               "--sampler", "mala",
               "--truth", ",".join(str(v) for v in rec["truth"]),
               "--out", out, "--force"] + a.extra
        t0 = time.time()
        p = subprocess.run(cmd, capture_output=True, text=True)
        wall = time.time() - t0
        if p.returncode != 0:
            print(f"{rec['image']}: failed ({p.returncode}): {p.stderr.strip()[-400:]}", file=sys.stderr)
            rows.append(dict(rec, failed=True, wall=wall))
            continue
        rep = json.load(open(os.path.join(out, "report.json")))
        e = rep["errors"]["answer"]
        s = rep["search"]["starts"][0]
        row = dict(rec, failed=False, wall=wall,
                   position=e["position"], rotation=e["rotation"], axis=e["axis"],
                   yaw=e["yaw"], add=e["add"], add_s=e["add_s"],
                   half_turn=e["rotation"] > math.pi / 2,
                   start_source=s["source"] + (" flipped" if s["flipped"] else ""),
                   start_l1=s["mean_l1"], search_s=rep["search"]["seconds"],
                   refine_s=rep["stats"]["seconds"],
                   start_errors=rep["errors"]["start"],
                   gain=rep["search"]["appearance"]["gain"],
                   offset=rep["search"]["appearance"]["offset"],
                   turn_margin=rep["answer"].get("turn_margin"))
        rows.append(row)
        print(f"{rec['image']} {rec['lights']:<11} {'+'.join(rec['effects']) or '-':<16} "
              f"pos {1e3 * row['position']:5.1f} mm rot {row['rotation']:.3f} rad "
              f"start {row['start_source']} ({row['start_l1']:.2f}) {wall:.1f} s", flush=True)
    json.dump(rows, open(os.path.join(a.out, "rows.json"), "w"), indent=1)
    ok = [r for r in rows if not r["failed"]]
    for label, sel in [("no cast shadows", [r for r in ok if not r.get("shadows")]),
                       ("cast shadows", [r for r in ok if r.get("shadows")]),
                       ("all", ok)]:
        if not sel:
            continue
        n = len(sel)
        print(f"{label}: {n} images, mean position {1e3 * sum(r['position'] for r in sel) / n:.2f} mm, "
              f"mean rotation {sum(r['rotation'] for r in sel) / n:.3f} rad, "
              f"half turns {sum(r['half_turn'] for r in sel)}, "
              f"within 1 cm and 0.5 rad {sum(r['position'] < 0.01 and r['rotation'] < 0.5 for r in sel)}, "
              f"median time {sorted(r['wall'] for r in sel)[n // 2]:.1f} s")
    failed = [r for r in rows if r["failed"]]
    if failed:
        print(f"failed: {len(failed)}")


if __name__ == "__main__":
    main()
