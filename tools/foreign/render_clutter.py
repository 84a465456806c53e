#!/usr/bin/env python3
"""Foreign cluttered images: the piles of a `softpose generate --objects` dataset (softpose's
physics placed them), rendered by Drake's VTK engine from Drake's own SDF models, with Drake's
lights and sensor effects, not by softpose. The overhead camera only; piles reaching Drake's
sloped front wall (+x, which softpose's bin lacks) are skipped.

    python3 -m venv .venv && .venv/bin/pip install -r tools/foreign/requirements.txt
    softpose generate --count 60 --seed 60 --objects soup_can,cracker_box,sugar_box,gelatin_box \\
        --ycb ../shared/ycb --out piles
    .venv/bin/python tools/foreign/render_clutter.py --ycb ../shared/ycb --data piles --count 10 \\
        --out foreign_clutter

Writes `camera.json`, one `empty_<light>.png` per light set-up, and per image `NNN.png` plus one
line of `index.jsonl`: {"image", "background", "camera", "scene" (the dataset's index),
"objects": [{"name", "truth" [x,y,z,qw,qx,qy,qz] in softpose's object frame, "visib_fract"}],
"lights", "effects"}.
"""

import argparse
import json
import math
import os

import numpy as np
from pydrake.all import (
    AddMultibodyPlantSceneGraph,
    DiagramBuilder,
    MakeRenderEngineVtk,
    Parser,
    RenderEngineVtkParams,
    RigidTransform,
    RotationMatrix,
)

from render_foreign import (
    CAMERAS,
    LIGHTS,
    _quat,
    axis_quat,
    camera_json,
    degrade,
    quat_mul,
    render,
    save_rgba,
)

# softpose's object names: Drake's SDF file and link, and the object-from-link rotation
# (softpose's can frame has the axis along +z, the soup can's link along +y).
MODELS = {
    "cracker_box": ("003_cracker_box.sdf", "base_link_cracker", None),
    "sugar_box": ("004_sugar_box.sdf", "base_link_sugar", None),
    "soup_can": ("005_tomato_soup_can.sdf", "base_link_soup", axis_quat([1, 0, 0], math.pi / 2)),
    "mustard_bottle": ("006_mustard_bottle.sdf", "base_link_mustard", None),
    "gelatin_box": ("009_gelatin_box.sdf", "base_link_gelatin", None),
    "potted_meat_can": ("010_potted_meat_can.sdf", "base_link_meat", None),
}
# Object centres beyond this x (m) may meet Drake's sloped front wall.
MAX_X = 0.04


def build(ycb, lights, shadows, objects):
    """The bin, each (name, X_WB) of `objects` (distinct names) and a VTK renderer."""
    b = DiagramBuilder()
    plant, sg = AddMultibodyPlantSceneGraph(b, 0.0)
    parser = Parser(plant)
    pm = parser.package_map()
    if pm.Contains("drake_models"):
        pm.Remove("drake_models")
    pm.Add("drake_models", ycb)
    parser.AddModels(os.path.join(ycb, "manipulation_station", "bin.sdf"))
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("bin_base"))
    for name, _ in objects:
        parser.AddModels(os.path.join(ycb, "ycb", MODELS[name][0]))
    plant.Finalize()
    params = RenderEngineVtkParams(lights=lights, cast_shadows=shadows, shadow_map_size=512,
                                   force_to_pbr=True)
    params.default_clear_color = [0.0, 0.0, 0.0]
    sg.AddRenderer("vtk", MakeRenderEngineVtk(params))
    d = b.Build()
    ctx = d.CreateDefaultContext()
    pc = plant.GetMyContextFromRoot(ctx)
    for name, X_WB in objects:
        plant.SetFreeBodyPose(pc, plant.GetBodyByName(MODELS[name][1]), X_WB)
    return sg, sg.GetMyContextFromRoot(ctx)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--ycb", required=True, help="the shared YCB folder (drake_models package root)")
    ap.add_argument("--data", required=True, help="a `softpose generate --objects` folder")
    ap.add_argument("--count", type=int, default=10, help="images to write")
    ap.add_argument("--out", required=True)
    ap.add_argument("--seed", type=int, default=0, help="seeds the sensor effects")
    a = ap.parse_args()
    ycb = os.path.abspath(a.ycb)
    os.makedirs(a.out, exist_ok=True)
    rng = np.random.default_rng(a.seed)
    cam = CAMERAS["overhead"]
    json.dump(camera_json(cam), open(os.path.join(a.out, "camera.json"), "w"), indent=1)
    light_names = [n for n in LIGHTS if not LIGHTS[n]["shadows"]]
    for light in light_names:
        sg, sgc = build(ycb, LIGHTS[light]["lights"], LIGHTS[light]["shadows"], [])
        save_rgba(os.path.join(a.out, f"empty_{light}.png"), render(sg, sgc, cam))
    effect_sets = [[], ["noise3"], ["jpeg70"], ["blur0.8", "noise2"], ["gain0.85", "jpeg80"]]
    index = open(os.path.join(a.out, "index.jsonl"), "w")
    k = 0
    for line in open(os.path.join(a.data, "labels.jsonl")):
        if k >= a.count:
            break
        scene = json.loads(line)
        objs = scene["objects"]
        names = [o["name"] for o in objs]
        if len(set(names)) != len(names) or any(n not in MODELS for n in names):
            raise SystemExit(f"scene {scene['index']}: render_clutter draws distinct YCB objects "
                             f"only, got {names}")
        if any(o["pose"][0] > MAX_X for o in objs):
            continue
        placed = []
        for o in objs:
            x, y, z, *q_WO = o["pose"]
            q_OB = MODELS[o["name"]][2]
            q_WB = quat_mul(np.array(q_WO), q_OB) if q_OB is not None else np.array(q_WO)
            placed.append((o["name"], RigidTransform(RotationMatrix(_quat(q_WB)), [x, y, z])))
        light = light_names[k % len(light_names)]
        effects = effect_sets[k % len(effect_sets)]
        sg, sgc = build(ycb, LIGHTS[light]["lights"], LIGHTS[light]["shadows"], placed)
        rgb = degrade(render(sg, sgc, cam), effects, rng)
        name = f"{k:03d}.png"
        save_rgba(os.path.join(a.out, name), rgb)
        index.write(json.dumps({
            "image": name, "background": f"empty_{light}.png", "camera": "camera.json",
            "scene": scene["index"],
            "objects": [{"name": o["name"], "truth": o["pose"], "visib_fract": o["visib_fract"]}
                        for o in objs],
            "lights": light, "effects": effects,
        }) + "\n")
        print(f"{name}: scene {scene['index']}, {light} {effects}", flush=True)
        k += 1
    index.close()
    if k < a.count:
        raise SystemExit(f"only {k} of the dataset's piles stay clear of the front wall")


if __name__ == "__main__":
    main()
