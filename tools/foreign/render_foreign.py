#!/usr/bin/env python3
"""Foreign validation images: the YCB soup can in the write-up's bin, rendered by Drake's VTK
engine (not by softpose), with Drake's own lights, cameras and sensor effects.

    python3 -m venv .venv && .venv/bin/pip install -r tools/foreign/requirements.txt
    .venv/bin/python tools/foreign/render_foreign.py --ycb ../shared/ycb --out tests/data/foreign

Writes, per camera, `camera.json` (softpose's camera file) and one `empty_<light>.png` per
light set-up, and per image `NNN.png` plus one line of `index.jsonl`:
{"image", "background", "camera", "truth" [x,y,z,qw,qx,qy,qz] in softpose's object frame
(axis +z, centre at the origin), "lights", "effects", "yaw", "roll"}.

Poses are drawn from a seeded generator: the can lies on its side at a uniform yaw and a uniform
roll about its own axis, placed so that the lowest point of its visual mesh touches the floor.
With --upright N, N more images per camera stand it on an end (alternating) at a uniform turn
about the vertical; with --leaning N, N more overhead images lean it on a long wall (+-y) at a
tilt of 0.65-1.0 rad from the vertical (beyond the balance tilt of 0.59 rad, where a leaning
can is at rest), its visual mesh touching the floor and the wall.
"""

import argparse
import io
import json
import math
import os

import numpy as np
from PIL import Image, ImageFilter
from pydrake.all import (
    AddMultibodyPlantSceneGraph,
    CameraInfo,
    ClippingRange,
    ColorRenderCamera,
    DiagramBuilder,
    LightParameter,
    MakeRenderEngineVtk,
    Parser,
    RenderCameraCore,
    RenderEngineVtkParams,
    Rgba,
    RigidTransform,
    RollPitchYaw,
    RotationMatrix,
)

FLOOR_TOP = 0.015
# The bin's inner long walls are at y = +-BIN_HALF_Y (softpose's `bin.inner_half_y`).
BIN_HALF_Y = 0.265
W, H = 320, 240

# Light set-ups: Drake's VTK light parameters. "headlight" is Drake's default (no lights given).
LIGHTS = {
    "headlight": dict(lights=[], shadows=False),
    "sun": dict(
        lights=[
            LightParameter(type="directional", frame="world", direction=[0.45, -0.35, -0.82],
                           intensity=1.1, color=Rgba(1.0, 0.97, 0.9)),
            LightParameter(type="directional", frame="camera", direction=[0, 0, 1],
                           intensity=0.35),
        ],
        shadows=False,
    ),
    "warm_point": dict(
        lights=[
            LightParameter(type="point", frame="world", position=[-0.25, 0.3, 0.55],
                           intensity=1.3, color=Rgba(1.0, 0.82, 0.62),
                           attenuation_values=[1.0, 0.0, 0.0]),
            LightParameter(type="directional", frame="camera", direction=[0, 0, 1],
                           intensity=0.3, color=Rgba(0.8, 0.85, 1.0)),
        ],
        shadows=False,
    ),
    "sun_shadows": dict(
        lights=[
            LightParameter(type="directional", frame="world", direction=[0.45, -0.35, -0.82],
                           intensity=1.1, color=Rgba(1.0, 0.97, 0.9)),
            LightParameter(type="directional", frame="camera", direction=[0, 0, 1],
                           intensity=0.35),
        ],
        shadows=True,
    ),
    "dim": dict(
        lights=[LightParameter(type="directional", frame="camera", direction=[0, 0, 1],
                               intensity=0.6)],
        shadows=False,
    ),
}


def look_at(eye, target, up_hint):
    """world_from_camera for an OpenCV camera (x right, y down, z forward) at `eye`."""
    eye, target = np.asarray(eye, float), np.asarray(target, float)
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, np.asarray(up_hint, float))
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return RigidTransform(RotationMatrix(np.column_stack([x, y, z])), eye)


# Cameras: the write-up's overhead camera (softpose's default) and an oblique one.
CAMERAS = {
    "overhead": dict(
        fx=H / 2 / math.tan(math.pi / 8), fy=H / 2 / math.tan(math.pi / 8), cx=W / 2, cy=H / 2,
        X_WC=RigidTransform(RotationMatrix(np.array([[0, 1, 0], [1, 0, 0], [0, 0, -1.0]])),
                            [0, 0, 0.65]),
        # Can centres: clear of Drake's sloped front wall (+x), which softpose's bin lacks.
        x_range=(-0.11, 0.06),
    ),
    "oblique": dict(
        fx=300.0, fy=300.0, cx=163.0, cy=118.0,
        # Above the bin's back wall (-x), looking down and forward; image right is world -y.
        X_WC=look_at([-0.30, 0.02, 0.62], [0.0, 0.0, 0.03], [0, 0, -1]),
        # ... and in full view over the near wall (-x).
        x_range=(-0.06, 0.06),
    ),
}


def quat_mul(a, b):
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array([
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
    ])


def axis_quat(axis, angle):
    axis = np.asarray(axis, float)
    return np.concatenate([[math.cos(angle / 2)], math.sin(angle / 2) * axis])


def lying_rotation(yaw, roll):
    """softpose's lying rotation Rz(yaw) Rx(pi/2) turned by `roll` about the can's axis."""
    q = quat_mul(axis_quat([0, 0, 1], yaw), axis_quat([1, 0, 0], math.pi / 2))
    return quat_mul(q, axis_quat([0, 0, 1], roll))


def gltf_positions(path):
    """Vertex positions of the glTF's first mesh (accessor of POSITION), in the glTF frame."""
    g = json.load(open(path))
    prim = g["meshes"][0]["primitives"][0]
    acc = g["accessors"][prim["attributes"]["POSITION"]]
    view = g["bufferViews"][acc["bufferView"]]
    buf = open(os.path.join(os.path.dirname(path), g["buffers"][view["buffer"]]["uri"]), "rb").read()
    off = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
    stride = view.get("byteStride", 12)
    n = acc["count"]
    raw = np.frombuffer(buf, dtype=np.uint8, count=stride * (n - 1) + 12, offset=off)
    rows = np.lib.stride_tricks.as_strided(raw, shape=(n, 12), strides=(stride, 1))
    return np.frombuffer(rows.copy().tobytes(), dtype="<f4").reshape(n, 3).astype(float)


def build(ycb, lights, shadows, pose_body=None):
    """A scene graph with the bin (and the can at body pose X_WB, if given) and a VTK renderer."""
    b = DiagramBuilder()
    plant, sg = AddMultibodyPlantSceneGraph(b, 0.0)
    parser = Parser(plant)
    pm = parser.package_map()
    if pm.Contains("drake_models"):
        pm.Remove("drake_models")
    pm.Add("drake_models", ycb)
    parser.AddModels(os.path.join(ycb, "manipulation_station", "bin.sdf"))
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("bin_base"))
    if pose_body is not None:
        parser.AddModels(os.path.join(ycb, "ycb", "005_tomato_soup_can.sdf"))
    plant.Finalize()
    # force_to_pbr: a glTF (PBR) object switches the whole scene to PBR lighting, so the empty
    # scene must be rendered with PBR too, or its floor comes out brighter than behind the can.
    params = RenderEngineVtkParams(lights=lights, cast_shadows=shadows, shadow_map_size=512,
                                   force_to_pbr=True)
    params.default_clear_color = [0.0, 0.0, 0.0]
    sg.AddRenderer("vtk", MakeRenderEngineVtk(params))
    d = b.Build()
    ctx = d.CreateDefaultContext()
    if pose_body is not None:
        plant.SetFreeBodyPose(plant.GetMyContextFromRoot(ctx),
                              plant.GetBodyByName("base_link_soup"), pose_body)
    return sg, sg.GetMyContextFromRoot(ctx)


def render(sg, sgc, cam):
    # Drake measures pixel coordinates as softpose does (checked with a label image: passing
    # cx - 0.5 shifted the can half a pixel against softpose's render of the same pose).
    info = CameraInfo(W, H, cam["fx"], cam["fy"], cam["cx"], cam["cy"])
    core = RenderCameraCore("vtk", info, ClippingRange(0.05, 2.0), RigidTransform())
    q = sg.get_query_output_port().Eval(sgc)
    img = q.RenderColorImage(ColorRenderCamera(core, False), sg.world_frame_id(), cam["X_WC"])
    return np.array(img.data)[:, :, :3].copy()


def degrade(rgb, effects, rng):
    """Sensor effects on an 8-bit RGB image, in the order listed."""
    out = rgb.astype(float)
    for e in effects:
        if e.startswith("gain"):
            out = out * float(e[4:])
        elif e.startswith("noise"):
            out = out + rng.normal(0.0, float(e[5:]), out.shape)
        elif e.startswith("blur"):
            im = Image.fromarray(np.clip(out, 0, 255).round().astype(np.uint8))
            out = np.array(im.filter(ImageFilter.GaussianBlur(float(e[4:])))).astype(float)
        elif e.startswith("jpeg"):
            im = Image.fromarray(np.clip(out, 0, 255).round().astype(np.uint8))
            buf = io.BytesIO()
            im.save(buf, format="JPEG", quality=int(e[4:]))
            out = np.array(Image.open(io.BytesIO(buf.getvalue())).convert("RGB")).astype(float)
        else:
            raise ValueError(f"unknown effect {e}")
    return np.clip(out, 0, 255).round().astype(np.uint8)


def save_rgba(path, rgb):
    a = np.full(rgb.shape[:2] + (1,), 255, np.uint8)
    Image.fromarray(np.concatenate([rgb, a], axis=2), "RGBA").save(path, optimize=True)


def camera_json(cam):
    X = cam["X_WC"].GetAsMatrix4()
    return {
        "width": W, "height": H,
        "K": [[cam["fx"], 0, cam["cx"]], [0, cam["fy"], cam["cy"]], [0, 0, 1]],
        "world_from_camera": [[float(v) for v in row] for row in X],
        "near": 0.05, "far": 2.0,
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--ycb", required=True, help="the shared YCB folder (drake_models package root)")
    ap.add_argument("--out", required=True)
    ap.add_argument("--per-camera", type=int, default=12,
                    help="images per camera without cast shadows (lights cycle)")
    ap.add_argument("--shadowed", type=int, default=4,
                    help="further images per camera lit by 'sun_shadows' (cast shadows)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--upright", type=int, default=0,
                    help="further images per camera of the can standing on an end")
    ap.add_argument("--leaning", type=int, default=0,
                    help="further overhead images of the can leaning on a long wall")
    ap.add_argument("--lying", type=int, default=None,
                    help="images per camera lying on its side (default: --per-camera + --shadowed)")
    a = ap.parse_args()
    ycb = os.path.abspath(a.ycb)
    os.makedirs(a.out, exist_ok=True)
    rng = np.random.default_rng(a.seed)
    # Object (softpose: axis +z) from the SDF's link (axis +y): a quarter turn about x.
    q_O_B = axis_quat([1, 0, 0], math.pi / 2)
    gltf = os.path.join(ycb, "ycb", "meshes", "005_tomato_soup_can_textured.gltf")
    sdf_visual = RigidTransform(RollPitchYaw(1.57, 0.13, 0.0), [-0.0018, 0.051, -0.084])
    drake_from_gltf = RigidTransform(RotationMatrix.MakeXRotation(math.pi / 2), [0, 0, 0])
    verts_B = (sdf_visual @ drake_from_gltf).multiply(gltf_positions(gltf).T).T
    light_names = [n for n in LIGHTS if not LIGHTS[n]["shadows"]]
    effect_sets = [[], ["noise3"], ["jpeg70"], ["blur0.8", "noise2"], ["gain0.85", "jpeg80"], []]
    index = open(os.path.join(a.out, "index.jsonl"), "w")
    k = 0
    for cam_name, cam in CAMERAS.items():
        cam_dir = os.path.join(a.out, cam_name)
        os.makedirs(cam_dir, exist_ok=True)
        json.dump(camera_json(cam), open(os.path.join(cam_dir, "camera.json"), "w"), indent=1)
        for light in LIGHTS:
            sg, sgc = build(ycb, LIGHTS[light]["lights"], LIGHTS[light]["shadows"])
            save_rgba(os.path.join(cam_dir, f"empty_{light}.png"), render(sg, sgc, cam))
        n_lying = a.per_camera + a.shadowed if a.lying is None else a.lying
        n_upright = a.upright
        n_leaning = a.leaning if cam_name == "overhead" else 0
        for i in range(n_lying + n_upright + n_leaning):
            yaw = rng.uniform(-math.pi, math.pi)
            roll = rng.uniform(-math.pi, math.pi)
            x, y = rng.uniform(*cam["x_range"]), rng.uniform(-0.19, 0.19)
            rest = "side" if i < n_lying else "upright" if i < n_lying + n_upright else "leaning"
            wall = None
            if rest == "side":
                q_WO = lying_rotation(yaw, roll)
            elif rest == "upright":
                end = axis_quat([1, 0, 0], math.pi) if i % 2 else np.array([1.0, 0, 0, 0])
                q_WO = quat_mul(axis_quat([0, 0, 1], yaw), end)
            else:
                side = 1.0 if i % 2 == 0 else -1.0
                # At rest only beyond the balance tilt, atan(radius / half height) = 0.59 rad for
                # the YCB can: below it the centre is over the base and the can stands back up.
                tilt = rng.uniform(0.65, 1.0)
                # Tilted about x towards the wall at y = side * BIN_HALF_Y, turned about its axis.
                lean = axis_quat([1, 0, 0], -side * tilt)
                end = axis_quat([1, 0, 0], math.pi) if i % 4 >= 2 else np.array([1.0, 0, 0, 0])
                q_WO = quat_mul(quat_mul(lean, end), axis_quat([0, 0, 1], roll))
                wall = side
            q_WB = quat_mul(q_WO, q_O_B)
            R_WB = RotationMatrix(_quat(q_WB))
            v_W = (R_WB.matrix() @ verts_B.T)
            z = FLOOR_TOP - v_W[2].min()
            if wall is not None:
                # The mesh touches the wall (0.5 mm gap).
                y = wall * (BIN_HALF_Y - 0.0005) - (v_W[1].max() if wall > 0 else v_W[1].min())
            X_WB = RigidTransform(R_WB, [x, y, z])
            shadowed = rest == "side" and a.lying is None and i >= a.per_camera
            light = "sun_shadows" if shadowed else light_names[i % len(light_names)]
            effects = effect_sets[i % len(effect_sets)]
            sg, sgc = build(ycb, LIGHTS[light]["lights"], LIGHTS[light]["shadows"], X_WB)
            rgb = degrade(render(sg, sgc, cam), effects, rng)
            name = f"{k:03d}.png"
            save_rgba(os.path.join(cam_dir, name), rgb)
            truth = [x, y, z] + list(q_WO * (1 if q_WO[0] >= 0 else -1))
            index.write(json.dumps({
                "image": f"{cam_name}/{name}", "background": f"{cam_name}/empty_{light}.png",
                "camera": f"{cam_name}/camera.json", "truth": [round(float(v), 7) for v in truth],
                "lights": light, "shadows": LIGHTS[light]["shadows"], "effects": effects, "yaw": yaw, "roll": roll,
                "rest": rest,
            }) + "\n")
            k += 1
            print(f"{cam_name}/{name}: {light} {effects}", flush=True)
    index.close()


def _quat(q):
    from pydrake.all import Quaternion
    return Quaternion(q / np.linalg.norm(q))


if __name__ == "__main__":
    main()
