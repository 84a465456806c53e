use std::path::PathBuf;

use softpose_core::{Pose, RgbaImage, rng};
use softpose_net::PoseEstimator;

/// The network checkpoint shipped in assets/.
pub fn default_checkpoint() -> PathBuf {
    PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../assets/posenet/posenet.json"
    ))
}

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Camera image (PNG) of the scene.
    #[arg(long)]
    pub observed: PathBuf,
    /// Network checkpoint (NAME.json beside NAME.bpk); default: the one shipped in assets/posenet.
    #[arg(long)]
    pub checkpoint: Option<PathBuf>,
    /// The write-up's variant: the network's position with a uniform random yaw (lying can).
    #[arg(long)]
    pub position_only: bool,
    /// Seed of the random yaw of --position-only.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

pub fn load_estimator(checkpoint: Option<&PathBuf>) -> anyhow::Result<PoseEstimator> {
    let path = checkpoint.cloned().unwrap_or_else(default_checkpoint);
    Ok(PoseEstimator::load(&path)?)
}

/// The network's position, lying on its side at a uniform random yaw in [0, 2 pi).
pub fn with_random_yaw(estimate: &Pose, rng: &mut impl rand::Rng) -> anyhow::Result<Pose> {
    let t = estimate.translation();
    Ok(Pose::lying(
        t.x,
        t.y,
        t.z,
        rng.random_range(0.0..std::f64::consts::TAU),
    )?)
}

pub fn run(args: &Args) -> anyhow::Result<()> {
    let estimator = load_estimator(args.checkpoint.as_ref())?;
    let image = RgbaImage::load_png(&args.observed)?;
    let mut pose = estimator.estimate_one(&image)?;
    if args.position_only {
        pose = with_random_yaw(&pose, &mut rng::seeded(args.seed, 0x6573_7469))?;
    }
    println!("{pose}");
    eprintln!("yaw {:.4} rad", pose.yaw());
    Ok(())
}
