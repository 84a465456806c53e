//! `generate --objects`: scenes of several objects dropped together, in the BOP layout with one
//! ground-truth entry per object, each object's visible fraction (`scene_gt_info.json`) and its
//! visible mask (`mask_visib/`).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::Context as _;
use serde_json::json;
use softpose_assets::catalog::ObjectKind;
use softpose_core::dataset::{
    self, BopCamera, BopGt, CAMERA_FILE, LABELS_FILE, META_FILE, SCENE_CAMERA_FILE, SCENE_GT_FILE,
    Shard,
};
use softpose_core::{CameraFile, RgbaImage};
use softpose_physics::Body;
use softpose_render::HardRenderer;

use crate::Context;

/// `scene_gt_info.json`: BOP's per-object visibility.
pub const SCENE_GT_INFO_FILE: &str = "scene_gt_info.json";
/// The `format` of a clutter dataset's `dataset.json`.
pub const FORMAT: &str = "softpose-clutter";

/// The object kinds of `--objects` (comma-separated names, repeats for several of a kind).
pub fn object_kinds(
    names: &str,
    ycb: Option<&Path>,
    ctx: &Context,
) -> anyhow::Result<Vec<ObjectKind>> {
    let o = &ctx.config.object;
    names
        .split(',')
        .map(|n| n.trim())
        .filter(|n| !n.is_empty())
        .map(|name| {
            if name == "can" {
                return Ok(ObjectKind::default_can(o.radius, o.height, o.mass));
            }
            let root = ycb.ok_or_else(|| {
                anyhow::anyhow!(
                    "--objects {name}: YCB objects are read from Drake's models; give --ycb DIR, \
                     the folder holding ycb/{name}.sdf's family (e.g. ../shared/ycb)"
                )
            })?;
            Ok(ObjectKind::ycb(name, root)?)
        })
        .collect::<anyhow::Result<Vec<_>>>()
        .and_then(|v| {
            if v.is_empty() {
                anyhow::bail!("--objects lists no object (e.g. --objects can,cracker_box,can)");
            }
            Ok(v)
        })
}

/// What `generate --objects` needs besides the objects.
pub struct ClutterRun<'a> {
    /// Scenes in the dataset.
    pub count: u64,
    /// Seeds every scene.
    pub seed: u64,
    /// Which part of the dataset this run writes.
    pub shard: Shard,
    /// The output folder.
    pub out: &'a Path,
    /// Overwrite a non-empty folder.
    pub force: bool,
}

/// Writes the scenes: the images, `labels.jsonl` (one line per image, every object's pose and
/// visibility), `scene_gt.json`, `scene_gt_info.json`, `scene_camera.json` and the masks.
pub fn generate(run: &ClutterRun, kinds: &[ObjectKind], ctx: &Context) -> anyhow::Result<PathBuf> {
    let cfg = &ctx.config;
    let bodies: Vec<Body> = kinds
        .iter()
        .map(|k| {
            Body::new(
                k.shapes.clone(),
                k.mass,
                cfg.object.friction,
                cfg.object.restitution,
            )
        })
        .collect::<softpose_core::Result<_>>()?;
    let meshes: Vec<_> = kinds.iter().map(|k| k.mesh.clone()).collect();
    let mut renderer = HardRenderer::with_objects(ctx.gpu()?, cfg, &meshes)?;
    let camera = *renderer.camera();
    let _out = dataset::prepare_output_dir(run.out, run.force)?;
    for sub in ["rgb", "mask_visib"] {
        std::fs::create_dir_all(run.out.join(sub))
            .with_context(|| format!("creating {}", run.out.join(sub).display()))?;
    }
    let meta = json!({
        "format": FORMAT,
        "version": 1,
        "seed": run.seed,
        "count": run.count,
        "shard": run.shard,
        "objects": kinds.iter().map(|k| json!({"name": k.name, "obj_id": k.obj_id})).collect::<Vec<_>>(),
        "config": cfg,
        "camera": dataset::CameraRecord::new(&camera),
        "generator": format!("softpose {}", env!("CARGO_PKG_VERSION")),
    });
    dataset::write_atomic(
        &run.out.join(META_FILE),
        serde_json::to_string_pretty(&meta)?.as_bytes(),
    )?;
    CameraFile::from_camera(&camera, cfg.camera.near, cfg.camera.far)
        .save(&run.out.join(CAMERA_FILE))?;
    renderer
        .render(None)?
        .save_png(&run.out.join("background.png"))?;
    let (mut gt, mut info, mut cams) = (BTreeMap::new(), BTreeMap::new(), BTreeMap::new());
    let mut labels = String::new();
    let range = run.shard.range(run.count);
    let bar = super::progress(range.end - range.start, "generate");
    for index in range {
        let scene = ctx
            .physics
            .generate_together(&bodies, run.seed, index)
            .with_context(|| format!("scene {index}"))?;
        let poses: Vec<_> = scene.settled.iter().map(|s| s.pose).collect();
        let image = dataset::DatasetWriter::image_name(index);
        renderer
            .render_objects(&poses)?
            .save_png(&run.out.join(&image))?;
        let ids = renderer.object_ids(&poses)?;
        let visibility = renderer.visibility(&poses)?;
        let (w, h) = (camera.intrinsics.width, camera.intrinsics.height);
        let mut objects = vec![];
        let (mut im_gt, mut im_info) = (vec![], vec![]);
        for (k, ((kind, pose), (seen, all))) in
            kinds.iter().zip(&poses).zip(&visibility).enumerate()
        {
            let fraction = if *all > 0 {
                *seen as f64 / *all as f64
            } else {
                0.0
            };
            let id = (k + 1) as u8;
            let mask: Vec<u8> = ids
                .iter()
                .flat_map(|&v| {
                    let m = if v == id { 255 } else { 0 };
                    [m, m, m, 255]
                })
                .collect();
            RgbaImage::new(w, h, mask)?
                .save_png(&run.out.join(format!("mask_visib/{index:06}_{k:06}.png")))?;
            let mut g = BopGt::new(&camera, pose);
            g.obj_id = kind.obj_id;
            im_gt.push(g);
            im_info.push(json!({
                "px_count_all": all,
                "px_count_visib": seen,
                "visib_fract": fraction,
            }));
            objects.push(json!({
                "name": kind.name,
                "obj_id": kind.obj_id,
                "pose": pose,
                "spawn": scene.spawns[k],
                "visib_fract": fraction,
            }));
        }
        labels += &serde_json::to_string(&json!({
            "index": index,
            "image": image,
            "objects": objects,
        }))?;
        labels.push('\n');
        gt.insert(index, im_gt);
        info.insert(index, im_info);
        cams.insert(index, BopCamera::new(&camera));
        bar.inc(1);
    }
    bar.finish_and_clear();
    dataset::write_atomic(&run.out.join(LABELS_FILE), labels.as_bytes())?;
    for (file, text) in [
        (SCENE_GT_FILE, bop_json(&gt)?),
        (SCENE_GT_INFO_FILE, bop_json(&info)?),
        (SCENE_CAMERA_FILE, bop_json(&cams)?),
    ] {
        dataset::write_atomic(&run.out.join(file), text.as_bytes())?;
    }
    Ok(run.out.to_path_buf())
}

/// BOP's file style: one image id per line.
fn bop_json<T: serde::Serialize>(m: &BTreeMap<u64, T>) -> anyhow::Result<String> {
    let body = m
        .iter()
        .map(|(k, v)| Ok(format!("  \"{k}\": {}", serde_json::to_string(v)?)))
        .collect::<anyhow::Result<Vec<String>>>()?;
    Ok(format!("{{\n{}\n}}\n", body.join(",\n")))
}
