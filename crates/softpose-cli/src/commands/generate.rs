use std::path::Path;

use softpose_core::dataset::{CameraRecord, DatasetWriter, FORMAT, Meta, Shard, VERSION};

use crate::{Context, SceneArgs};

pub fn run(
    args: &SceneArgs,
    count: u64,
    seed: u64,
    out: &Path,
    shard: Option<&str>,
    force: bool,
) -> anyhow::Result<()> {
    if count == 0 {
        anyhow::bail!("--count must be at least 1");
    }
    let shard = match shard {
        Some(s) => Shard::parse(s)?,
        None => Shard::WHOLE,
    };
    let ctx = Context::new(args)?;
    let mut renderer = ctx.hard_renderer()?;
    let camera = *renderer.camera();
    let meta = Meta {
        format: FORMAT.into(),
        version: VERSION,
        seed,
        count,
        shard,
        config: ctx.config.clone(),
        camera: CameraRecord::new(&camera),
        generator: format!("softpose {}", env!("CARGO_PKG_VERSION")),
    };
    let mut writer = DatasetWriter::create(out, &meta, &camera, force)?;
    writer.write_background(&renderer.render(None)?)?;
    let range = shard.range(count);
    let bar = super::progress(range.end - range.start, "generate");
    for index in range.clone() {
        let scene = ctx.physics.generate(seed, index)?;
        let img = renderer.render(Some(&scene.settled.pose))?;
        writer.add(index, &img, scene.settled.pose, scene.spawn)?;
        bar.inc(1);
    }
    bar.finish_and_clear();
    let dir = writer.finish()?;
    println!(
        "wrote scenes {}..{} of {count} (seed {seed}) to {}",
        range.start,
        range.end,
        dir.display()
    );
    Ok(())
}
