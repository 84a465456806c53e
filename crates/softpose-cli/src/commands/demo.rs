use std::path::Path;

use serde_json::json;
use softpose_core::dataset::CameraRecord;

use crate::{Context, SceneArgs};

pub fn run(args: &SceneArgs, seed: u64, out: &Path, force: bool) -> anyhow::Result<()> {
    let ctx = Context::new(args)?;
    super::prepare_output(out, force)?;
    let mut renderer = ctx.hard_renderer()?;
    let scene = ctx.physics.generate(seed, 0)?;
    let observed = renderer.render(Some(&scene.settled.pose))?;
    let background = renderer.render(None)?;
    observed.save_png(&out.join("observed.png"))?;
    background.save_png(&out.join("background.png"))?;
    let record = json!({
        "seed": seed,
        "pose": scene.settled.pose,
        "spawn": scene.spawn,
        "settle_steps": scene.settled.steps,
        "camera": CameraRecord::new(renderer.camera()),
    });
    let p = out.join("scene.json");
    std::fs::write(&p, serde_json::to_string_pretty(&record)?)
        .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", p.display()))?;
    let pose = scene.settled.pose;
    println!(
        "scene (seed {seed}): can dropped at {} and settled in {} steps",
        scene.spawn, scene.settled.steps
    );
    println!("true pose [x,y,z,qw,qx,qy,qz]: {pose}");
    println!("yaw {:.4} rad", pose.yaw());
    println!(
        "wrote {}/observed.png, background.png, scene.json",
        out.display()
    );
    Ok(())
}
