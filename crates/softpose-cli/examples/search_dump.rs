//! Start-search lab for foreign images: for each image of a set (`index.jsonl` as
//! `tools/foreign/render_foreign.py` writes it), the start search as `refine --coordinates full`
//! runs it (silhouette candidates for every rest state, no network), then every candidate with
//! its rest state, meanL1 and errors against the truth, best first, and where the best candidate
//! near the truth (0.5 rad, 1 cm) ranks. Not part of the product.
//!
//!     cargo run -p softpose-cli --example search_dump -- SET MESH MESH_POSE [IMAGE,IMAGE,...]

use std::path::PathBuf;

use softpose_cli::{Context, SceneArgs};
use softpose_core::{Pose, RgbaImage};
use softpose_eval::candidates::{self, SearchSettings};

fn main() -> anyhow::Result<()> {
    let a: Vec<String> = std::env::args().collect();
    if a.len() < 4 {
        anyhow::bail!("usage: search_dump SET MESH MESH_POSE [IMAGE,IMAGE,...]");
    }
    let (set, mesh, mesh_pose) = (PathBuf::from(&a[1]), PathBuf::from(&a[2]), a[3].clone());
    let only = a.get(4).cloned();
    for line in std::fs::read_to_string(set.join("index.jsonl"))?.lines() {
        let rec: serde_json::Value = serde_json::from_str(line)?;
        let image = rec["image"].as_str().unwrap();
        if only
            .as_deref()
            .is_some_and(|o| !o.split(',').any(|n| n == image))
        {
            continue;
        }
        let v: Vec<String> = rec["truth"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.to_string())
            .collect();
        let truth = Pose::parse(&v.join(","))?;
        let scene = SceneArgs {
            config: None,
            mesh: Some(mesh.clone()),
            mesh_pose: Some(mesh_pose.clone()),
            camera: Some(set.join(rec["camera"].as_str().unwrap())),
            poses: None,
            roll: None,
        };
        let ctx = Context::new(&scene)?;
        let observed = RgbaImage::load_png(&set.join(image))?;
        let background = RgbaImage::load_png(&set.join(rec["background"].as_str().unwrap()))?;
        let s = SearchSettings::default();
        let (matched, _) = softpose_eval::appearance::match_background(&observed, &background)?;
        let p = candidates::propose(
            &matched,
            Some(&background),
            &ctx.config.camera()?,
            &ctx.physics,
            None,
            &s,
        );
        for n in &p.notes {
            println!("{image}: note: {n}");
        }
        let mut soft = ctx.soft_renderer(&background)?;
        let mut coarse = candidates::coarse_renderer(&soft, &s)?;
        let found = candidates::search(
            &mut soft,
            coarse.as_mut(),
            &ctx.physics,
            &observed,
            &background,
            p.candidates,
            2,
            &s,
        )?;
        let settled_truth = ctx.physics.settle(&truth)?.pose;
        println!(
            "{image}: truth {truth}, settled moves it {:.1} mm / {:.3} rad",
            1e3 * (settled_truth.translation() - truth.translation()).norm(),
            settled_truth.rotation().angle_to(&truth.rotation())
        );
        let mut first_near = None;
        for (i, c) in found.candidates.iter().enumerate() {
            let Some(sp) = c.settled else { continue };
            let (dp, dr) = (
                (sp.translation() - truth.translation()).norm(),
                sp.rotation().angle_to(&truth.rotation()),
            );
            let axis = sp.axis().angle(&truth.axis());
            if first_near.is_none() && dp < 0.01 && dr < 0.5 {
                first_near = Some(i);
            }
            if i < 12 || (dr < 0.5 && dp < 0.01) || axis < 0.3 && i < 40 {
                println!(
                    "  {i:>3} {:<40} meanL1 {:.3}  pos {:>5.1} mm  rot {:.3}  axis {:.3}",
                    c.describe(),
                    c.mean_l1,
                    1e3 * dp,
                    dr,
                    axis
                );
            }
        }
        println!(
            "  {} candidates; the first within 1 cm and 0.5 rad ranks {:?}",
            found.candidates.len(),
            first_near
        );
    }
    Ok(())
}
