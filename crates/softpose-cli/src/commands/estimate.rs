use std::path::{Path, PathBuf};

use anyhow::Context as _;
use softpose_core::metrics::{PoseErrors, add, add_s};
use softpose_core::{Pose, RgbaImage, rng};
use softpose_eval::candidates::{
    Candidate, Found, SearchSettings, Source, coarse_renderer, propose, search,
};
use softpose_eval::start::{Start, StartMethod, estimate_start};
use softpose_net::PoseEstimator;

use crate::{Context, SceneArgs};

/// The network checkpoint shipped in assets/.
pub fn default_checkpoint() -> PathBuf {
    PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../assets/posenet/posenet.json"
    ))
}

/// A user's observation: the camera image and the empty scene behind the can.
#[derive(clap::Args, Debug, Clone)]
pub struct ObservationArgs {
    /// The camera image (PNG, the camera's size; the can need not come from our renderer).
    #[arg(long, value_name = "IMAGE")]
    pub observed: PathBuf,
    /// The empty scene seen by the same camera: a PNG of the camera's size, or a colour
    /// #rrggbb; default: the config's bin rendered by the camera.
    #[arg(long, value_name = "IMAGE|#rrggbb")]
    pub background: Option<String>,
    /// Network checkpoint (NAME.json beside NAME.bpk); default: the one shipped in assets/posenet.
    #[arg(long)]
    pub checkpoint: Option<PathBuf>,
    /// The true pose x,y,z,qw,qx,qy,qz, when known: errors (position, rotation, yaw, ADD,
    /// ADD-S) are reported against it.
    #[arg(long, value_name = "POSE", allow_hyphen_values = true)]
    pub truth: Option<String>,
}

impl ObservationArgs {
    /// The observed image, checked against the camera's size.
    pub fn observed(&self, ctx: &Context) -> anyhow::Result<RgbaImage> {
        let k = ctx.config.camera()?.intrinsics;
        let img = RgbaImage::load_png(&self.observed)?;
        img.check_size(k.width, k.height).with_context(|| {
            format!(
                "--observed {} is {}x{} but the camera is {}x{}: give the camera of this image \
                 with --camera camera.json (or resize the image)",
                self.observed.display(),
                img.width,
                img.height,
                k.width,
                k.height
            )
        })?;
        Ok(img)
    }

    pub fn background(&self, ctx: &Context) -> anyhow::Result<RgbaImage> {
        let k = ctx.config.camera()?.intrinsics;
        match self.background.as_deref() {
            None => Ok(ctx.hard_renderer()?.render(None)?),
            Some(b) => Background::parse(b)?.image(k.width, k.height),
        }
    }

    pub fn truth(&self) -> anyhow::Result<Option<Pose>> {
        self.truth
            .as_deref()
            .map(|t| Pose::parse(t).context("--truth"))
            .transpose()
    }
}

/// `--background`: the empty scene as a PNG, or a colour.
pub enum Background {
    /// A uniform colour.
    Colour([u8; 3]),
    /// An image file and its pixels.
    Image(String, RgbaImage),
}

impl Background {
    /// `#rrggbb`, or a PNG's path (read now).
    pub fn parse(s: &str) -> anyhow::Result<Background> {
        if s.starts_with('#') {
            return Ok(Background::Colour(parse_colour(s)?));
        }
        Ok(Background::Image(
            s.to_owned(),
            RgbaImage::load_png(Path::new(s))?,
        ))
    }

    /// The empty scene at the camera's size: a PNG of another size is an error.
    pub fn image(&self, width: u32, height: u32) -> anyhow::Result<RgbaImage> {
        match self {
            Background::Colour(rgb) => Ok(RgbaImage::filled(
                width,
                height,
                [rgb[0], rgb[1], rgb[2], 255],
            )),
            Background::Image(p, img) => {
                img.check_size(width, height).with_context(|| {
                    format!(
                        "--background {p} is {}x{} but the camera is {width}x{height}; it must be \
                         the empty scene seen by the same camera",
                        img.width, img.height
                    )
                })?;
                Ok(img.clone())
            }
        }
    }
}

/// `#rrggbb` as bytes.
pub fn parse_colour(s: &str) -> anyhow::Result<[u8; 3]> {
    let hex = s.strip_prefix('#').unwrap_or(s);
    let ok = hex.len() == 6 && hex.chars().all(|c| c.is_ascii_hexdigit());
    if !ok {
        anyhow::bail!("background colour {s:?} must be #rrggbb, for example #5a5a5a");
    }
    let b = |i: usize| u8::from_str_radix(&hex[i..i + 2], 16).expect("checked hex");
    Ok([b(0), b(2), b(4)])
}

/// Errors of `pose` against the truth as JSON (metres and radians).
pub fn errors_json(
    pose: &Pose,
    truth: &Pose,
    points: &[nalgebra::Point3<f64>],
) -> serde_json::Value {
    let e = PoseErrors::between(pose, truth);
    serde_json::json!({
        "position": e.position, "rotation": e.rotation, "axis": e.axis, "yaw": e.yaw,
        "yaw_symmetric": e.yaw_symmetric,
        "add": add(pose, truth, points), "add_s": add_s(pose, truth, points),
    })
}

pub fn errors_line(pose: &Pose, truth: &Pose, points: &[nalgebra::Point3<f64>]) -> String {
    let e = PoseErrors::between(pose, truth);
    format!(
        "position {:.4} m, rotation {:.3} rad (axis {:.3}), yaw {:.3} ({:.3} mod pi), ADD {:.4} m, ADD-S {:.4} m",
        e.position,
        e.rotation,
        e.axis,
        e.yaw,
        e.yaw_symmetric,
        add(pose, truth, points),
        add_s(pose, truth, points)
    )
}

/// The model points of ADD and ADD-S.
pub fn model_points(mesh: &softpose_assets::Mesh) -> Vec<nalgebra::Point3<f64>> {
    mesh.sample_points(softpose_eval::workbench::MODEL_POINTS)
}

#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    pub obs: ObservationArgs,
    /// auto (candidates from the silhouette and the network at both ends and 12 rolls, scored
    /// in one batched render; the best is printed, settled), silhouette (its candidates only) or
    /// network (its estimate as it is).
    #[arg(long, default_value = "auto")]
    pub start: String,
    /// The write-up's variant: the network's position with a uniform random yaw (lying can).
    #[arg(long)]
    pub position_only: bool,
    /// Seed of the random yaw of --position-only.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[command(flatten)]
    pub scene: SceneArgs,
}

pub fn load_estimator(checkpoint: Option<&PathBuf>) -> anyhow::Result<PoseEstimator> {
    let Some(path) = checkpoint else {
        let path = default_checkpoint();
        // The shipped network is read from the source tree this binary was built from.
        if !path.exists() {
            anyhow::bail!(
                "the shipped network {} is gone (this binary was built from a source tree that \
                 has moved or been deleted): pass --checkpoint assets/posenet/posenet.json from \
                 a softpose checkout",
                path.display()
            );
        }
        return Ok(PoseEstimator::load(&path)?);
    };
    Ok(PoseEstimator::load(path)?)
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

/// The pose network, loaded at first use and kept (a `bop` run refines many images).
pub struct Network {
    checkpoint: Option<PathBuf>,
    loaded: Option<PoseEstimator>,
}

impl Network {
    /// The network at `checkpoint` (None: the shipped one), not yet loaded.
    pub fn new(checkpoint: Option<PathBuf>) -> Self {
        Network {
            checkpoint,
            loaded: None,
        }
    }

    /// The network, loaded on the first call.
    pub fn get(&mut self) -> anyhow::Result<&PoseEstimator> {
        if self.loaded.is_none() {
            self.loaded = Some(load_estimator(self.checkpoint.as_ref())?);
        }
        Ok(self.loaded.as_ref().expect("loaded above"))
    }
}

/// Candidate starts for `init`: auto (the silhouette's and, when a checkpoint loads, the
/// network's candidates), silhouette (its candidates), network (its estimate alone) or a pose.
/// An observation in which the silhouette finds no object is an error, not an answer.
pub fn candidates_for(
    init: &str,
    settings: &SearchSettings,
    network: &mut Network,
    ctx: &Context,
    observed: &RgbaImage,
    background: &RgbaImage,
) -> anyhow::Result<Vec<Candidate>> {
    let one = |source, pose| Candidate::new(source, false, 0.0, pose);
    match init {
        "auto" | "silhouette" => {
            let estimator = match init {
                "auto" => Some(network.get()?),
                _ => None,
            };
            let camera = ctx.config.camera()?;
            let (matched, _) = softpose_eval::appearance::match_background(observed, background)?;
            let p = propose(
                &matched,
                Some(background),
                &camera,
                &ctx.physics,
                estimator,
                settings,
            );
            if p.silhouette.is_none() {
                anyhow::bail!("{}", p.notes.join("; "));
            }
            for n in &p.notes {
                eprintln!("note: {n}");
            }
            Ok(p.candidates)
        }
        "network" => {
            let e = network.get()?;
            Ok(vec![one(
                Source::Network,
                e.predict_one(observed)?.best_pose()?,
            )])
        }
        pose => Ok(vec![one(
            Source::Given,
            Pose::parse(pose).context("--init must be auto, silhouette, network or a pose")?,
        )]),
    }
}

/// The soft renderer for `background` and the start search over `candidates` (printed on
/// stderr when `verbose`): what `refine` and `estimate` share.
pub fn search_starts(
    ctx: &Context,
    observed: &RgbaImage,
    background: &RgbaImage,
    candidates: Vec<Candidate>,
    chains: usize,
    settings: &SearchSettings,
    verbose: bool,
) -> anyhow::Result<(softpose_render::SoftRenderer, Found)> {
    let mut soft = ctx.soft_renderer(background)?;
    let mut coarse = coarse_renderer(&soft, settings)?;
    let found = search(
        &mut soft,
        coarse.as_mut(),
        &ctx.physics,
        observed,
        background,
        candidates,
        chains,
        settings,
    )?;
    if verbose {
        print_search(&found);
    }
    Ok((soft, found))
}

/// Which candidate won the start search, and what it cost.
pub fn print_search(found: &Found) {
    let best = &found.starts[0];
    eprintln!(
        "start: {} (meanL1 {:.3}), best of {} candidate(s) scored in {:.2} s",
        best.describe(),
        best.mean_l1,
        found.candidates.len(),
        found.seconds
    );
    let t = &found.timings;
    eprintln!(
        "  (exposure {:.3} s, settling {:.3} s, scoring {:.3} s, lights {:.3} s, pool {:.3} s, \
         profile {:.3} s, rescoring {:.3} s)",
        t.exposure, t.settle, t.score, t.light, t.pool, t.profile, t.rescore
    );
    for (c, s) in found.starts.iter().enumerate().skip(1) {
        eprintln!(
            "  chain {c} starts at {} (meanL1 {:.3})",
            s.describe(),
            s.mean_l1
        );
    }
    let (e, a, l) = (&found.exposure, &found.appearance, &found.light);
    eprintln!(
        "  light: ambient {:.2}, directional {:.2} from [{:.2}, {:.2}, {:.2}]",
        l.ambient, l.directional, l.direction[0], l.direction[1], l.direction[2]
    );
    eprintln!(
        "  exposure against the background: gain [{:.2}, {:.2}, {:.2}], offset [{:+.3}, {:+.3}, {:+.3}]",
        e.gain[0], e.gain[1], e.gain[2], e.offset[0], e.offset[1], e.offset[2]
    );
    eprintln!(
        "  object appearance: gain [{:.2}, {:.2}, {:.2}], offset [{:+.3}, {:+.3}, {:+.3}] ({} pixels)",
        a.gain[0], a.gain[1], a.gain[2], a.offset[0], a.offset[1], a.offset[2], a.pixels
    );
}

/// The start for a user's observation by `method` (the network is loaded only when needed).
pub fn start_for(
    method: StartMethod,
    obs: &ObservationArgs,
    ctx: &Context,
    observed: &RgbaImage,
    background: &RgbaImage,
) -> anyhow::Result<Start> {
    let estimator = match method {
        StartMethod::Silhouette => None,
        _ => Some(load_estimator(obs.checkpoint.as_ref())?),
    };
    let camera = ctx.config.camera()?;
    Ok(estimate_start(
        method,
        observed,
        background,
        &camera,
        &ctx.config,
        estimator.as_ref(),
    )?)
}

pub fn run(args: &Args) -> anyhow::Result<()> {
    let method = StartMethod::parse(&args.start)?;
    let ctx = Context::new(&args.scene)?;
    let observed = args.obs.observed(&ctx)?;
    let truth = args.obs.truth()?;
    let mut pose = match method {
        StartMethod::Network => {
            let empty = RgbaImage::filled(1, 1, [0, 0, 0, 255]);
            let start = start_for(method, &args.obs, &ctx, &observed, &empty).map_err(|e| {
                anyhow::anyhow!(
                    "{e:#} (--start silhouette, or --checkpoint with a network trained at this camera)"
                )
            })?;
            eprintln!("by the network; yaw {:.4} rad", start.pose.yaw());
            start.pose
        }
        _ => {
            let background = args.obs.background(&ctx)?;
            let init = match method {
                StartMethod::Auto => "auto",
                _ => "silhouette",
            };
            let settings = SearchSettings::default();
            let mut network = Network::new(args.obs.checkpoint.clone());
            let cands =
                candidates_for(init, &settings, &mut network, &ctx, &observed, &background)?;
            let (_, found) =
                search_starts(&ctx, &observed, &background, cands, 1, &settings, true)?;
            found.starts[0].settled.unwrap_or(found.starts[0].pose)
        }
    };
    if args.position_only {
        pose = with_random_yaw(&pose, &mut rng::seeded(args.seed, 0x6573_7469))?;
    }
    say!("{pose}");
    if let Some(t) = truth {
        eprintln!(
            "error: {}",
            errors_line(&pose, &t, &model_points(&ctx.mesh))
        );
    }
    Ok(())
}
