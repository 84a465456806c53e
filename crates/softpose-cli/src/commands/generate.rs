use std::path::Path;

use softpose_core::dataset::{CameraRecord, DatasetWriter, FORMAT, Meta, Shard, VERSION};

use softpose_core::{augment, rng};

use crate::{Context, SceneArgs};

/// Stream of the randomised looks: scene i of seed s draws from `seeded(s ^ RANDOMIZE_STREAM, i)`.
const RANDOMIZE_STREAM: u64 = 0x5241_4e44_4f4d_0000;

pub fn run(
    args: &SceneArgs,
    count: u64,
    seed: u64,
    out: &Path,
    shard: Option<&str>,
    force: bool,
    randomize: bool,
) -> anyhow::Result<()> {
    if count == 0 {
        anyhow::bail!("--count must be at least 1");
    }
    let shard = match shard {
        Some(s) => Shard::parse(s)?,
        None => Shard::WHOLE,
    };
    let mut ctx = Context::new(args)?;
    if randomize {
        ctx.config.randomize.enabled = true;
    }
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
    let randomize = &ctx.config.randomize;
    for index in range.clone() {
        let scene = ctx.physics.generate(seed, index)?;
        let img = if randomize.enabled {
            let mut r = rng::seeded(seed ^ RANDOMIZE_STREAM, index);
            let (look, sensor) = randomize.draw(&ctx.config, &mut r);
            let mut mesh = ctx.mesh.clone();
            for (c, g) in mesh.base_color.iter_mut().zip(sensor.object_gain) {
                *c *= g as f32;
            }
            let mut img = ctx
                .hard_renderer_for(&look, &mesh)?
                .render(Some(&scene.settled.pose))?;
            if let Some(sigma) = sensor.blur {
                img = augment::blur(&img, sigma);
            }
            augment::add_noise(&mut img, sensor.noise, &mut r);
            if let Some(q) = sensor.jpeg {
                img = augment::jpeg_round_trip(&img, q)?;
            }
            img
        } else {
            renderer.render(Some(&scene.settled.pose))?
        };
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
