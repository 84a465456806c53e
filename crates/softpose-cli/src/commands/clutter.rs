//! `generate --objects`: scenes of several objects dropped together, in the BOP layout with one
//! ground-truth entry per object, each object's visibility (`scene_gt_info.json`) and its masks
//! (`mask/`: the object alone; `mask_visib/`: where it is in front), single-channel PNGs.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::Context as _;
use serde_json::json;
use softpose_assets::catalog::ObjectKind;
use softpose_core::CameraFile;
use softpose_core::dataset::{
    self, BopCamera, BopGt, CAMERA_FILE, LABELS_FILE, META_FILE, SCENE_CAMERA_FILE, SCENE_GT_FILE,
    Shard,
};
use softpose_render::HardRenderer;

use crate::Context;

/// `scene_gt_info.json`: BOP's per-object visibility.
pub const SCENE_GT_INFO_FILE: &str = "scene_gt_info.json";
/// The `format` of a clutter dataset's `dataset.json`.
pub const FORMAT: &str = "softpose-clutter";

/// The scene search's knobs on the command line (`--objects --init auto`); the rest keep
/// `SceneSearchSettings`' defaults.
#[derive(clap::Args, Debug, Clone)]
pub struct SearchArgs {
    /// The scene search's weight of a pixel whose colour misses by the cap or more (1: as much
    /// as a matching pixel; lower: covering other objects' pixels in the wrong colours pays
    /// less; see `SceneSearchSettings::misfit_weight`).
    #[arg(long, default_value_t = softpose_eval::clutter::SceneSearchSettings::default().misfit_weight)]
    pub search_misfit: f32,
    /// Placement passes of the scene search.
    #[arg(long, default_value_t = softpose_eval::clutter::SceneSearchSettings::default().passes)]
    pub search_passes: usize,
}

impl SearchArgs {
    /// The search's settings these flags give, checked.
    pub fn settings(&self) -> anyhow::Result<softpose_eval::clutter::SceneSearchSettings> {
        if !(0.0..=1.0).contains(&self.search_misfit) {
            anyhow::bail!(
                "--search-misfit must be in [0, 1], got {}",
                self.search_misfit
            );
        }
        if self.search_passes == 0 || self.search_passes > 10 {
            anyhow::bail!(
                "--search-passes must be 1 to 10, got {}",
                self.search_passes
            );
        }
        Ok(softpose_eval::clutter::SceneSearchSettings {
            misfit_weight: self.search_misfit,
            passes: self.search_passes,
            ..Default::default()
        })
    }
}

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
    let bodies = softpose_eval::clutter::bodies(kinds, cfg)?;
    let meshes: Vec<_> = kinds.iter().map(|k| k.mesh.clone()).collect();
    let mut renderer = HardRenderer::with_objects(ctx.gpu()?, cfg, &meshes)?;
    let camera = *renderer.camera();
    let _out = dataset::prepare_output_dir(run.out, run.force)?;
    for sub in ["rgb", "mask", "mask_visib"] {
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
            let visible: Vec<bool> = ids.iter().map(|&v| v == id).collect();
            let full = renderer.alone_mask(k, pose)?;
            for (dir, mask) in [("mask", &full), ("mask_visib", &visible)] {
                save_mask(
                    &run.out.join(format!("{dir}/{index:06}_{k:06}.png")),
                    w,
                    h,
                    mask,
                )?;
            }
            let mut g = BopGt::new(&camera, pose);
            g.obj_id = kind.obj_id;
            im_gt.push(g);
            // No depth is rendered, so every visible pixel counts as valid.
            im_info.push(json!({
                "bbox_obj": bbox(&full, w),
                "bbox_visib": bbox(&visible, w),
                "px_count_all": all,
                "px_count_valid": seen,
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

/// A mask as BOP writes it: a single-channel 8-bit PNG, 255 on the object.
fn save_mask(path: &Path, w: u32, h: u32, mask: &[bool]) -> anyhow::Result<()> {
    let data: Vec<u8> = mask.iter().map(|&m| if m { 255 } else { 0 }).collect();
    image::GrayImage::from_raw(w, h, data)
        .context("a mask of the camera's size")?
        .save(path)
        .with_context(|| format!("writing {}", path.display()))
}

/// BOP's bounding box `[x, y, width, height]` of a mask (pixels), `[-1, -1, -1, -1]` when empty.
fn bbox(mask: &[bool], w: u32) -> [i64; 4] {
    let (mut x0, mut y0, mut x1, mut y1) = (i64::MAX, i64::MAX, -1, -1);
    for (i, _) in mask.iter().enumerate().filter(|(_, m)| **m) {
        let (x, y) = ((i as u32 % w) as i64, (i as u32 / w) as i64);
        x0 = x0.min(x);
        y0 = y0.min(y);
        x1 = x1.max(x);
        y1 = y1.max(y);
    }
    if x1 < 0 {
        [-1, -1, -1, -1]
    } else {
        [x0, y0, x1 - x0 + 1, y1 - y0 + 1]
    }
}

/// BOP's file style: one image id per line.
fn bop_json<T: serde::Serialize>(m: &BTreeMap<u64, T>) -> anyhow::Result<String> {
    let body = m
        .iter()
        .map(|(k, v)| Ok(format!("  \"{k}\": {}", serde_json::to_string(v)?)))
        .collect::<anyhow::Result<Vec<String>>>()?;
    Ok(format!("{{\n{}\n}}\n", body.join(",\n")))
}
