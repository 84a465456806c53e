//! The `softpose` command line. Argument parsing, progress bars and file output only: the work
//! lives in the library crates.

mod commands;
mod context;

use std::path::PathBuf;

use clap::{Parser, Subcommand};

pub use context::Context;

#[derive(Parser, Debug)]
#[command(
    name = "softpose",
    version,
    about = "Object pose from one image by physics-settled inverse graphics"
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

/// Options every scene-making command shares.
#[derive(clap::Args, Debug, Clone, Default)]
pub struct SceneArgs {
    /// Scene configuration (TOML or JSON); unset fields keep their defaults (the write-up's bin,
    /// camera and can).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Mesh to render instead of the embedded default can (glTF or OBJ with a PNG texture).
    #[arg(long, value_name = "FILE")]
    pub mesh: Option<PathBuf>,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// The main job on the embedded default: make one seeded scene, write its image and pose.
    Demo {
        #[arg(long, default_value_t = 0)]
        seed: u64,
        #[arg(long, default_value = "softpose-demo")]
        out: PathBuf,
        /// Overwrite a non-empty output folder.
        #[arg(long)]
        force: bool,
        #[command(flatten)]
        scene: SceneArgs,
    },
    /// Write a dataset: images, the write-up's 7-vector labels and the BOP layout.
    Generate {
        #[arg(long)]
        count: u64,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        #[arg(long)]
        out: PathBuf,
        /// Write only part I of N of the dataset (I counts from 0), e.g. --shard 0/4.
        #[arg(long, value_name = "I/N")]
        shard: Option<String>,
        /// Overwrite a non-empty output folder.
        #[arg(long)]
        force: bool,
        #[command(flatten)]
        scene: SceneArgs,
    },
    /// Render the scene with the object at a pose (or the empty bin) to a PNG.
    Render {
        /// x,y,z,qw,qx,qy,qz (metres, unit quaternion); omit for the empty bin.
        #[arg(long, allow_hyphen_values = true)]
        pose: Option<String>,
        /// Rasterised camera image (the default).
        #[arg(long, conflicts_with = "soft")]
        hard: bool,
        /// Soft-silhouette differentiable render at the soft size (`[soft]` in the config).
        #[arg(long)]
        soft: bool,
        /// Settle the pose with physics before rendering.
        #[arg(long)]
        settle: bool,
        #[arg(long)]
        out: PathBuf,
        #[command(flatten)]
        scene: SceneArgs,
    },
    /// Refine a pose estimate by physics-settled MCMC against an observed image.
    Refine {
        /// The observed camera image (PNG, the camera's size).
        #[arg(long, value_name = "IMAGE")]
        observed: PathBuf,
        /// Starting pose x,y,z,qw,qx,qy,qz; the chain moves its lying coordinates (x, y, yaw).
        #[arg(long, allow_hyphen_values = true)]
        init: String,
        #[arg(long, value_enum, default_value_t = SamplerKind::Mh)]
        sampler: SamplerKind,
        /// Sampling steps per chain after warm-up (the write-up's chain has 100).
        #[arg(long, default_value_t = 100)]
        steps: usize,
        /// Warm-up steps (step sizes adapt for mala and hmc; recorded, and searched for the answer).
        #[arg(long, default_value_t = 20)]
        warmup: usize,
        #[arg(long, default_value_t = 1)]
        chains: usize,
        /// Likelihood temperature: log p = -meanL1 / tau (1 is the write-up's; 0.1 concentrates
        /// much faster on short chains).
        #[arg(long, default_value_t = 1.0, allow_hyphen_values = true)]
        tau: f64,
        /// What scores a settled pose: the soft renderer (default; gives gradients) or the
        /// camera's raster image (the write-up's exact setting; mh only).
        #[arg(long, value_enum, default_value_t = RenderKind::Soft)]
        render: RenderKind,
        /// Pose coordinates the chains move: lying (x, y, yaw) or full (translation and a
        /// rotation tangent about --init).
        #[arg(long, value_enum, default_value_t = CoordinateKind::Lying)]
        coordinates: CoordinateKind,
        /// HMC leapfrog steps per iteration.
        #[arg(long, default_value_t = 4)]
        leapfrog: usize,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// The empty scene seen by the same camera (default: rendered from the scene config).
        #[arg(long, value_name = "IMAGE")]
        background: Option<PathBuf>,
        #[arg(long, default_value = "softpose-refine")]
        out: PathBuf,
        /// Overwrite a non-empty output folder.
        #[arg(long)]
        force: bool,
        #[command(flatten)]
        scene: SceneArgs,
    },
    /// Settle a pose with physics and print the resting pose.
    Settle {
        /// x,y,z,qw,qx,qy,qz (metres, unit quaternion).
        #[arg(long, allow_hyphen_values = true)]
        pose: String,
        #[command(flatten)]
        scene: SceneArgs,
    },
}

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum SamplerKind {
    /// Random-walk Metropolis-Hastings, the write-up's proposal.
    Mh,
    /// Metropolis-adjusted Langevin.
    Mala,
    /// Hamiltonian Monte Carlo.
    Hmc,
}

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum RenderKind {
    Soft,
    Hard,
}

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum CoordinateKind {
    Lying,
    Full,
}

pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Demo {
            seed,
            out,
            force,
            scene,
        } => commands::demo::run(&scene, seed, &out, force),
        Command::Generate {
            count,
            seed,
            out,
            shard,
            force,
            scene,
        } => commands::generate::run(&scene, count, seed, &out, shard.as_deref(), force),
        Command::Render {
            pose,
            hard: _,
            soft,
            settle,
            out,
            scene,
        } => commands::render::run(&scene, pose.as_deref(), settle, soft, &out),
        Command::Settle { pose, scene } => commands::render::settle(&scene, &pose),
        Command::Refine {
            observed,
            init,
            sampler,
            steps,
            warmup,
            chains,
            tau,
            render,
            coordinates,
            leapfrog,
            seed,
            background,
            out,
            force,
            scene,
        } => commands::refine::run(&commands::refine::Args {
            scene,
            observed,
            init,
            sampler,
            steps,
            warmup,
            chains,
            tau,
            render,
            coordinates,
            leapfrog,
            seed,
            background,
            out,
            force,
        }),
    }
}
