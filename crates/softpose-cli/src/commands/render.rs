use std::path::Path;

use softpose_core::Pose;

use crate::{Context, SceneArgs};

pub fn run(
    args: &SceneArgs,
    pose: Option<&str>,
    settle: bool,
    soft: bool,
    out: &Path,
    force: bool,
) -> anyhow::Result<()> {
    if out.exists() && !force {
        anyhow::bail!(
            "{} exists; pass --force to replace it or choose another file",
            out.display()
        );
    }
    let ctx = Context::new(args)?;
    let mut pose = pose.map(Pose::parse).transpose()?;
    if let (Some(p), true) = (pose, settle) {
        pose = Some(ctx.physics.settle(&p)?.pose);
    }
    let mut renderer = ctx.hard_renderer()?;
    let img = if soft {
        let background = renderer.render(None)?;
        let mut soft = ctx.soft_renderer(&background)?;
        match pose {
            Some(p) => soft.render(&[p])?.remove(0).to_rgba8(),
            None => soft.model().background.clone(),
        }
    } else {
        renderer.render(pose.as_ref())?
    };
    img.save_png(out)?;
    match pose {
        Some(p) => say!("rendered pose {p} to {}", out.display()),
        None => say!("rendered the empty bin to {}", out.display()),
    }
    Ok(())
}

pub fn settle(args: &SceneArgs, pose: &str) -> anyhow::Result<()> {
    let ctx = Context::new(args)?;
    let s = ctx.physics.settle(&Pose::parse(pose)?)?;
    say!("{}", s.pose);
    eprintln!(
        "settled in {} steps ({})",
        s.steps,
        if s.asleep { "at rest" } else { "still moving" }
    );
    Ok(())
}
