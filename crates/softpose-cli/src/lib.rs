//! The `softpose` command line. Argument parsing, progress bars and file output only: the work
//! lives in the library crates.

/// `println!` that never panics: a closed or full stdout (`softpose refine ... | head -1`) must
/// not stop a command before it has written its files, so write errors are dropped.
macro_rules! say {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stdout(), $($arg)*);
    }};
}

mod commands;
mod context;

/// One image's refinement as a library (what `refine` and `bop` run, and the Python package's
/// door): the flags, the candidate starts, the pipeline.
pub mod pipeline {
    pub use crate::commands::estimate::{Background, Network, candidates_for};
    pub use crate::commands::refine::{RefineFlags, Solved, check, search_settings, solve};
}

use std::path::PathBuf;

use clap::{Parser, Subcommand};

pub use context::Context;

/// The parsed `softpose` command line.
#[derive(Parser, Debug)]
#[command(
    name = "softpose",
    version,
    about = "Object pose from one image by physics-settled inverse graphics"
)]
pub struct Cli {
    /// The subcommand to run.
    #[command(subcommand)]
    pub command: Command,
}

impl Cli {
    /// Parses the process arguments. Every option that takes a value accepts a negative number
    /// (`--tau -1`, `--count -3`), so a bad sign gets the value's own error, not "unexpected
    /// argument".
    pub fn parse_args() -> Cli {
        Cli::try_parse_args(std::env::args_os()).unwrap_or_else(|e| e.exit())
    }

    /// Parses `args` (the program's name first) as [`Cli::parse_args`] does, returning clap's
    /// error instead of exiting.
    pub fn try_parse_args<I, T>(args: I) -> Result<Cli, clap::Error>
    where
        I: IntoIterator<Item = T>,
        T: Into<std::ffi::OsString> + Clone,
    {
        use clap::{CommandFactory, FromArgMatches};
        let cmd = Cli::command().mut_subcommands(|sc| sc.mut_args(allow_negative));
        let mut matches = cmd.try_get_matches_from(args)?;
        Cli::from_arg_matches_mut(&mut matches)
    }
}

/// Lets an option that takes a value accept a negative number.
pub fn allow_negative(a: clap::Arg) -> clap::Arg {
    if a.get_action().takes_values() {
        a.allow_negative_numbers(true)
    } else {
        a
    }
}

/// Options every scene-making command shares.
#[derive(clap::Args, Debug, Clone, Default)]
pub struct SceneArgs {
    /// Scene configuration (TOML or JSON; also spelt --scene); unset fields keep their defaults
    /// (the write-up's bin, camera and can).
    #[arg(long, visible_alias = "scene", value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Mesh to render instead of the embedded default can (glTF or OBJ with a PNG texture).
    #[arg(long, value_name = "FILE")]
    pub mesh: Option<PathBuf>,
    /// Pose of --mesh in the object frame x,y,z,qw,qx,qy,qz, for meshes whose axis is not +z or
    /// whose centre is not the origin (README, "Object frame", gives the YCB can's).
    #[arg(long, value_name = "POSE", allow_hyphen_values = true)]
    pub mesh_pose: Option<String>,
    /// The camera (camera.json: image size, K, camera-to-world pose; README, "camera.json").
    /// Replaces the config's camera; the soft size follows it.
    #[arg(long, value_name = "FILE")]
    pub camera: Option<PathBuf>,
    /// How scenes drop the can: lying (on its side at a random yaw, the write-up's) or full (a
    /// uniform random orientation; it may rest on its side, upright, or leaning on a wall).
    #[arg(long, value_name = "lying|full")]
    pub poses: Option<String>,
    /// Roll of lying scenes about the can's axis: uniform (the default; a can on its side
    /// rests at any roll) or fixed (roll 0: the write-up's scenes).
    #[arg(long, value_name = "uniform|fixed")]
    pub roll: Option<String>,
}

/// The subcommands of `softpose`.
#[derive(Subcommand, Debug)]
pub enum Command {
    /// The main job on the embedded default: one seeded scene, the shipped network's estimate,
    /// refinement, the errors and the observed | start | refined panel.
    Demo(commands::demo::Args),
    /// Write a dataset: images, the write-up's 7-vector labels and the BOP layout.
    Generate(commands::generate::Args),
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
        /// PNG file to write.
        #[arg(long)]
        out: PathBuf,
        /// Replace --out if it exists.
        #[arg(long)]
        force: bool,
        /// The scene to render.
        #[command(flatten)]
        scene: SceneArgs,
    },
    /// Refine a pose estimate by physics-settled MCMC against an observed image.
    Refine(commands::refine::Args),
    /// Train the pose interpreter network on datasets written by `generate`.
    Train(commands::train::Args),
    /// Train the orientation network (a crop around the can at full resolution: its axis and
    /// turn) on datasets written by `generate`.
    TrainOrient(commands::train_orient::Args),
    /// The network's pose estimate for a camera image.
    Estimate(commands::estimate::Args),
    /// The write-up's experiment: fresh scenes, network starts, refinement, errors before and after.
    Experiment(commands::experiment::Args),
    /// Samplers at equal budgets on the same scenes and starts: traces, summary and plots.
    Compare(commands::compare::Args),
    /// Refine every target of a BOP-layout dataset (or one shard of it) into a BOP results CSV;
    /// resumes where an interrupted run stopped.
    Bop(commands::bop::Args),
    /// Join the CSVs of `bop` shards into one, checking that every shard is finished.
    BopMerge(commands::bop::MergeArgs),
    /// Settle a pose with physics and print the resting pose.
    Settle {
        /// x,y,z,qw,qx,qy,qz (metres, unit quaternion).
        #[arg(long, allow_hyphen_values = true)]
        pose: String,
        /// The scene to settle in.
        #[command(flatten)]
        scene: SceneArgs,
    },
}

/// Which renderer scores a settled pose (`refine --render`).
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum RenderKind {
    /// The soft renderer at the soft size (gives gradients).
    Soft,
    /// The camera's raster image (no gradient: mh only).
    Hard,
}

/// Runs the subcommand of a parsed command line.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Demo(args) => commands::demo::run(&args),
        Command::Generate(args) => commands::generate::run(&args),
        Command::Render {
            pose,
            hard: _,
            soft,
            settle,
            out,
            force,
            scene,
        } => commands::render::run(&scene, pose.as_deref(), settle, soft, &out, force),
        Command::Settle { pose, scene } => commands::render::settle(&scene, &pose),
        Command::Refine(args) => commands::refine::run(&args),
        Command::Train(args) => commands::train::run(&args),
        Command::TrainOrient(args) => commands::train_orient::run(&args),
        Command::Experiment(args) => commands::experiment::run(&args),
        Command::Compare(args) => commands::compare::run(&args),
        Command::Estimate(args) => commands::estimate::run(&args),
        Command::Bop(args) => commands::bop::run(&args),
        Command::BopMerge(args) => commands::bop::merge(&args),
    }
}
