use anyhow::Context as _;
use std::path::PathBuf;

use softpose_core::dataset::{CameraRecord, DatasetWriter, FORMAT, Meta, Shard, VERSION};

use softpose_core::{augment, rng};

use crate::{Context, SceneArgs};

/// Stream of the randomised looks: scene i of seed s draws from `seeded(s ^ RANDOMIZE_STREAM, i)`.
const RANDOMIZE_STREAM: u64 = 0x5241_4e44_4f4d_0000;

#[derive(clap::Args, Debug)]
pub struct Args {
    #[arg(long)]
    pub count: u64,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[arg(long)]
    pub out: PathBuf,
    /// Write only part I of N of the dataset (I counts from 0), e.g. --shard 0/4.
    #[arg(long, value_name = "I/N", allow_hyphen_values = true)]
    pub shard: Option<String>,
    /// Overwrite a non-empty output folder (deleting what an earlier run wrote there).
    #[arg(long, conflicts_with = "resume")]
    pub force: bool,
    /// Continue an interrupted run in --out: the scenes already written are kept, the rest
    /// made (same seed, count, shard and configuration as the first run).
    #[arg(long)]
    pub resume: bool,
    /// Domain randomisation: every scene with its own lights, bin colours, object colour,
    /// camera jitter, noise, blur and JPEG (ranges in the config's `[randomize]`).
    #[arg(long)]
    pub randomize: bool,
    /// A cluttered bin: these objects dropped together in every scene (comma-separated, repeat a
    /// name for several: can for the embedded default, or the YCB objects cracker_box,
    /// sugar_box, soup_can, mustard_bottle, gelatin_box, potted_meat_can from --ycb). Writes
    /// one BOP entry per object, its visible fraction and mask.
    #[arg(long, value_name = "NAMES")]
    pub objects: Option<String>,
    /// Drake's models folder for YCB objects: the folder holding ycb/*.sdf and ycb/meshes/
    /// (e.g. ../shared/ycb).
    #[arg(long, value_name = "DIR")]
    pub ycb: Option<PathBuf>,
    #[command(flatten)]
    pub scene: SceneArgs,
}

pub fn run(a: &Args) -> anyhow::Result<()> {
    let (count, seed, out) = (a.count, a.seed, &a.out);
    if count == 0 {
        anyhow::bail!("--count must be at least 1");
    }
    let shard = match &a.shard {
        Some(s) => Shard::parse(s).context("--shard")?,
        None => Shard::WHOLE,
    };
    let mut ctx = Context::new(&a.scene)?;
    if let Some(names) = &a.objects {
        if a.randomize || a.resume {
            anyhow::bail!(
                "--objects writes plain scenes from scratch: drop --randomize and --resume"
            );
        }
        let kinds = super::clutter::object_kinds(names, a.ycb.as_deref(), &ctx)?;
        let run = super::clutter::ClutterRun {
            count,
            seed,
            shard,
            out,
            force: a.force,
        };
        let dir = super::clutter::generate(&run, &kinds, &ctx)?;
        let range = shard.range(count);
        say!(
            "wrote scenes {}..{} of {count} (seed {seed}, {} objects each) to {}",
            range.start,
            range.end,
            kinds.len(),
            dir.display()
        );
        return Ok(());
    }
    if a.ycb.is_some() {
        anyhow::bail!("--ycb names where YCB objects come from: give --objects too");
    }
    if a.randomize {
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
    let (mut writer, done) = if a.resume {
        DatasetWriter::resume(out, &meta, &camera)
            .context("--resume (run without it to start anew)")?
    } else {
        (DatasetWriter::create(out, &meta, &camera, a.force)?, vec![])
    };
    writer.write_background(&renderer.render(None)?)?;
    let range = shard.range(count);
    for &index in &done {
        let scene = ctx.physics.generate(seed, index)?;
        writer.add_written(index, scene.settled.pose, scene.spawn);
    }
    let todo: Vec<u64> = range
        .clone()
        .filter(|i| done.binary_search(i).is_err())
        .collect();
    if a.resume {
        eprintln!(
            "resuming: {} of {} scenes already written, {} to make",
            done.len(),
            range.end - range.start,
            todo.len()
        );
    }
    let bar = super::progress(todo.len() as u64, "generate");
    let randomize = &ctx.config.randomize;
    for index in todo {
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
    say!(
        "wrote scenes {}..{} of {count} (seed {seed}) to {}",
        range.start,
        range.end,
        dir.display()
    );
    Ok(())
}
