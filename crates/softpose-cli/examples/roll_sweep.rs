//! Likelihood lab for images softpose did not render: for each image of a foreign set
//! (`tests/data/foreign/index.jsonl`), the truth and the same pose at both ends and 12 rolls,
//! settled, rendered at the soft size under the light and appearance the start search fits at
//! the truth, and each pose's profile score (its own best light and appearance) at the soft
//! size and at half of it. Writes, per image, the corrected observation, the background and every render as
//! PNG (alpha = silhouette) plus `sweep.json` with each pose's meanL1, for trying other pixel
//! losses offline. Not part of the product.
//!
//!     cargo run -p softpose-cli --example roll_sweep -- SET MESH MESH_POSE OUT

use std::path::PathBuf;

use softpose_cli::{Context, SceneArgs};
use softpose_core::{Pose, RgbaImage};
use softpose_eval::candidates::{self, Candidate, SearchSettings, Source};

fn main() -> anyhow::Result<()> {
    let a: Vec<String> = std::env::args().collect();
    if a.len() < 5 {
        anyhow::bail!("usage: roll_sweep SET MESH MESH_POSE OUT [IMAGE,IMAGE,...]");
    }
    let (set, mesh, mesh_pose, out) = (
        PathBuf::from(&a[1]),
        PathBuf::from(&a[2]),
        a[3].clone(),
        PathBuf::from(&a[4]),
    );
    let only = a.get(5).cloned();
    let index = std::fs::read_to_string(set.join("index.jsonl"))?;
    let mut summary = vec![];
    for line in index.lines() {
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
        let mut soft = ctx.soft_renderer(&background)?;
        let s = SearchSettings {
            coarse: 1,
            ..SearchSettings::default()
        };
        let given = vec![Candidate::new(Source::Given, false, 0.0, truth)];
        let found = candidates::search(
            &mut soft,
            None,
            &ctx.physics,
            &observed,
            &background,
            given,
            1,
            &s,
        )?;
        let mut poses = vec![truth];
        let mut labels = vec![("truth".to_string(), false, 0.0)];
        for c in candidates::around(&truth, Source::Given, 12, &ctx.config) {
            // The truth itself is row 0.
            if !c.flipped && c.roll == 0.0 {
                continue;
            }
            if let Ok(settled) = ctx.physics.settle(&c.pose) {
                poses.push(settled.pose);
                labels.push((
                    format!(
                        "{}{:02}",
                        if c.flipped { "f" } else { "r" },
                        (c.roll.to_degrees() / 30.0).round() as i32
                    ),
                    c.flipped,
                    c.roll,
                ));
            }
        }
        let dir = out.join(image.replace('/', "_").replace(".png", ""));
        std::fs::create_dir_all(&dir)?;
        let m = soft.model();
        let obs_soft = m.fit_observation(&found.corrected)?;
        let raw_soft = m.fit_observation(&observed)?;
        obs_soft.save_png(&dir.join("corrected.png"))?;
        raw_soft.save_png(&dir.join("observed.png"))?;
        m.background.save_png(&dir.join("background.png"))?;
        let renders = soft.render(&poses)?;
        let mut rows = vec![];
        for ((r, (name, flipped, roll)), p) in renders.iter().zip(&labels).zip(&poses) {
            r.to_rgba8().save_png(&dir.join(format!("{name}.png")))?;
            let rot = p.rotation().angle_to(&truth.rotation());
            rows.push(
                serde_json::json!({"name": name, "flipped": flipped, "roll": roll,
                "rotation_error": rot, "mean_l1": r.mean_l1(&obs_soft), "pose": p}),
            );
        }
        // Each pose's profile score: its own best light and appearance (min over the light
        // hypotheses of the appearance-fitted meanL1), at the soft size and at half of it.
        let (matched, _) = softpose_eval::appearance::match_background(&observed, &background)?;
        let s2 = SearchSettings::default();
        let mut coarse = candidates::coarse_renderer(&soft, &s2)?.expect("coarse");
        for (size, r) in [&mut soft, &mut coarse].into_iter().enumerate() {
            let (obs, bg) = (
                r.model().fit_observation(&matched)?,
                r.model().background.clone(),
            );
            let lights = candidates::light_hypotheses(&ctx.config);
            let fitted = candidates::fitted_renders(r, &poses, &lights, &obs, &bg)?;
            let mut best = vec![f64::INFINITY; poses.len()];
            for (k, f) in fitted.iter().enumerate() {
                let i = k % poses.len();
                best[i] = best[i].min(f.mean_l1);
            }
            for (row, b) in rows.iter_mut().zip(best) {
                row[if size == 0 {
                    "profile"
                } else {
                    "profile_coarse"
                }] = serde_json::json!(b);
            }
        }
        // Where the truth ranks among the 24 poses under each score (0: best), and the
        // runner-up's margin over it.
        let rank = |key: &str| {
            let v = |r: &serde_json::Value| r[key].as_f64().unwrap();
            let t = v(&rows[0]);
            let better = rows[1..].iter().filter(|r| v(r) < t).count();
            let margin = rows[1..].iter().map(v).fold(f64::INFINITY, f64::min) - t;
            format!("{key} rank {better} margin {margin:+.3}")
        };
        println!(
            "{image}: {}; {}; {}",
            rank("mean_l1"),
            rank("profile"),
            rank("profile_coarse")
        );
        let doc = serde_json::json!({"image": image, "light": found.light,
            "appearance": found.appearance, "rows": rows});
        std::fs::write(dir.join("sweep.json"), serde_json::to_string_pretty(&doc)?)?;
        summary.push(doc);
    }
    std::fs::write(
        out.join("sweep.json"),
        serde_json::to_string_pretty(&summary)?,
    )?;
    Ok(())
}
