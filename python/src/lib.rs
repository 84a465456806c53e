//! `softpose._softpose`, the native half of the Python package: thin bindings over the Rust
//! crates. Options arrive as the command line's own flags (`["--sampler", "mala", ...]`, built
//! by `softpose/__init__.py` from keyword arguments), so Python and the CLI parse, default and
//! refuse them with the same code and the same messages. Images cross as RGBA bytes; the GIL is
//! released while Rust works.

use std::sync::{Arc, Mutex};

use pyo3::prelude::*;

pyo3::create_exception!(
    softpose,
    SoftposeError,
    pyo3::exceptions::PyException,
    "An error of softpose: the message names the problem and the fix, as the CLI's does."
);

/// The error as the CLI prints it (`error: ...` without the prefix).
fn py_err(e: anyhow::Error) -> PyErr {
    SoftposeError::new_err(format!("{e:#}"))
}

/// clap's message without its `error: ` prefix (the exception is the error).
fn clap_err(e: clap::Error) -> anyhow::Error {
    let text = e.render().to_string();
    let text = text.trim_end();
    anyhow::anyhow!("{}", text.strip_prefix("error: ").unwrap_or(text))
}

/// Parses `args` (without a program name) as the flags of `T`, negative numbers allowed as
/// on the command line.
fn parse<T: clap::Args>(what: &str, args: &[String]) -> anyhow::Result<T> {
    #[derive(clap::Parser)]
    struct Wrap<A: clap::Args> {
        #[command(flatten)]
        inner: A,
    }
    use clap::{CommandFactory as _, FromArgMatches as _};
    let argv = std::iter::once(what.to_owned()).chain(args.iter().cloned());
    let cmd = Wrap::<T>::command().mut_args(softpose_cli::allow_negative);
    let mut m = cmd.try_get_matches_from(argv).map_err(clap_err)?;
    Ok(Wrap::<T>::from_arg_matches_mut(&mut m)
        .map_err(clap_err)?
        .inner)
}

fn rgba(bytes: &[u8], width: u32, height: u32) -> anyhow::Result<softpose_core::RgbaImage> {
    Ok(softpose_core::RgbaImage::new(
        width,
        height,
        bytes.to_vec(),
    )?)
}

/// What `refine` takes besides the image (the flags of `softpose refine` that apply).
#[derive(clap::Args, Debug)]
struct RefineArgs {
    #[command(flatten)]
    flags: softpose_cli::pipeline::RefineFlags,
    /// auto, silhouette, network or a pose.
    #[arg(long, default_value = "auto", allow_hyphen_values = true)]
    init: String,
    /// A PNG or #rrggbb (a background given as pixels comes separately).
    #[arg(long)]
    background: Option<String>,
    #[arg(long)]
    checkpoint: Option<std::path::PathBuf>,
    #[command(flatten)]
    scene: softpose_cli::SceneArgs,
}

/// The scene arguments alone (`--config`, `--mesh`, `--mesh-pose`, `--camera`, `--poses`,
/// `--roll`), plus the soft size.
#[derive(clap::Args, Debug)]
struct SceneOnly {
    #[command(flatten)]
    scene: softpose_cli::SceneArgs,
    /// WIDTHxHEIGHT of the soft renderer (default: the config's, which follows the camera).
    #[arg(long)]
    size: Option<String>,
}

fn background_for(
    ctx: &softpose_cli::Context,
    colour_or_path: Option<&str>,
    pixels: Option<(&[u8], u32, u32)>,
) -> anyhow::Result<softpose_core::RgbaImage> {
    let k = ctx.config.camera()?.intrinsics;
    match (pixels, colour_or_path) {
        (Some((b, w, h)), _) => {
            softpose_cli::pipeline::Background::Image("(the array given)".into(), rgba(b, w, h)?)
                .image(k.width, k.height)
        }
        (None, Some(b)) => softpose_cli::pipeline::Background::parse(b)?.image(k.width, k.height),
        (None, None) => Ok(ctx.hard_renderer()?.render(None)?),
    }
}

fn refine_impl(
    observed: &[u8],
    width: u32,
    height: u32,
    args: &[String],
    background: Option<(&[u8], u32, u32)>,
    truth: Option<[f64; 7]>,
) -> anyhow::Result<String> {
    use softpose_cli::pipeline as p;
    let a: RefineArgs = parse("refine", args)?;
    p::check(&a.flags)?;
    let truth = truth
        .map(|t| softpose_core::Pose::from_vec7(&t))
        .transpose()?;
    let ctx = softpose_cli::Context::new(&a.scene)?;
    let k = ctx.config.camera()?.intrinsics;
    let observed = rgba(observed, width, height)?;
    if (width, height) != (k.width, k.height) {
        anyhow::bail!(
            "the observed image is {width}x{height} but the camera is {}x{}: give this image's \
             camera (camera= a camera.json path or K and world_from_camera)",
            k.width,
            k.height
        );
    }
    let background = background_for(&ctx, a.background.as_deref(), background)?;
    let mut network = p::Network::new(a.checkpoint.clone());
    let candidates = p::candidates_for(
        &a.init,
        &p::search_settings(&a.flags),
        &mut network,
        &ctx,
        &observed,
        &background,
    )?;
    let solved = p::solve(
        &a.flags,
        &ctx,
        &observed,
        &background,
        candidates,
        truth.as_ref(),
        false,
    )?;
    let mut report = solved.report;
    report["found"] = serde_json::json!(solved.detection.found);
    report["seconds"] = serde_json::json!(solved.refined.seconds);
    Ok(serde_json::to_string(&report)?)
}

/// A soft renderer and, for checks, the f64 CPU reference of the same model.
struct Renderer {
    gpu: softpose_render::SoftRenderer,
    observed: Option<softpose_core::RgbaImage>,
}

impl Renderer {
    fn new(args: &[String], background: Option<(&[u8], u32, u32)>) -> anyhow::Result<Renderer> {
        let a: SceneOnly = parse("SoftRenderer", args)?;
        let mut ctx = softpose_cli::Context::new(&a.scene)?;
        if let Some(size) = &a.size {
            let bad = || anyhow::anyhow!("size must be WIDTHxHEIGHT, e.g. 80x60, got {size:?}");
            let (w, h) = size.split_once('x').ok_or_else(bad)?;
            ctx.config.soft.width = w.trim().parse().map_err(|_| bad())?;
            ctx.config.soft.height = h.trim().parse().map_err(|_| bad())?;
            ctx.config.validate()?;
        }
        let bg = background_for(&ctx, None, background)?;
        Ok(Renderer {
            gpu: ctx.soft_renderer(&bg)?,
            observed: None,
        })
    }

    fn poses(poses: &[[f64; 7]]) -> anyhow::Result<Vec<softpose_core::Pose>> {
        poses
            .iter()
            .map(|p| Ok(softpose_core::Pose::from_vec7(p)?))
            .collect()
    }

    fn observed(&self) -> anyhow::Result<&softpose_core::RgbaImage> {
        self.observed
            .as_ref()
            .ok_or_else(|| anyhow::anyhow!("no observation: call set_observation(image) first"))
    }
}

#[pymodule(name = "_softpose", module = "softpose")]
mod softpose_native {
    use super::*;
    use pyo3::types::PyBytes;

    #[pymodule_export]
    use super::SoftposeError;

    /// Runs a `softpose` command in this process: `cli(["generate", "--count", "3", ...])`.
    #[pyfunction]
    fn cli(py: Python<'_>, args: Vec<String>) -> PyResult<()> {
        py.detach(|| {
            let argv = std::iter::once("softpose".to_owned()).chain(args);
            softpose_cli::run(softpose_cli::Cli::try_parse_args(argv).map_err(clap_err)?)
        })
        .map_err(py_err)
    }

    /// Refines one object in an RGBA image; returns the report as JSON.
    #[pyfunction]
    #[pyo3(signature = (observed, width, height, args, background=None, truth=None))]
    fn refine(
        py: Python<'_>,
        observed: &[u8],
        width: u32,
        height: u32,
        args: Vec<String>,
        background: Option<(Vec<u8>, u32, u32)>,
        truth: Option<[f64; 7]>,
    ) -> PyResult<String> {
        py.detach(|| {
            let bg = background.as_ref().map(|(b, w, h)| (b.as_slice(), *w, *h));
            refine_impl(observed, width, height, &args, bg, truth)
        })
        .map_err(py_err)
    }

    /// Settles a pose x,y,z,qw,qx,qy,qz in the scene of `args`: (pose, asleep).
    #[pyfunction]
    fn settle(py: Python<'_>, pose: [f64; 7], args: Vec<String>) -> PyResult<([f64; 7], bool)> {
        py.detach(|| {
            let a: SceneOnly = parse("settle", &args)?;
            let ctx = softpose_cli::Context::new(&a.scene)?;
            let s = ctx
                .physics
                .settle(&softpose_core::Pose::from_vec7(&pose)?)?;
            Ok((s.pose.to_vec7(), s.asleep))
        })
        .map_err(py_err)
    }

    /// Reads an image file as (RGBA bytes, width, height).
    #[pyfunction]
    fn read_image(py: Python<'_>, path: std::path::PathBuf) -> PyResult<(Py<PyBytes>, u32, u32)> {
        let img = py
            .detach(|| softpose_core::RgbaImage::load_png(&path).map_err(anyhow::Error::from))
            .map_err(py_err)?;
        Ok((PyBytes::new(py, &img.data).unbind(), img.width, img.height))
    }

    /// The soft differentiable renderer of one object in a scene.
    #[pyclass(name = "NativeSoftRenderer")]
    struct NativeSoftRenderer {
        inner: Arc<Mutex<Renderer>>,
    }

    #[pymethods]
    impl NativeSoftRenderer {
        #[new]
        #[pyo3(signature = (args, background=None))]
        fn new(
            py: Python<'_>,
            args: Vec<String>,
            background: Option<(Vec<u8>, u32, u32)>,
        ) -> PyResult<Self> {
            let r = py
                .detach(|| {
                    let bg = background.as_ref().map(|(b, w, h)| (b.as_slice(), *w, *h));
                    Renderer::new(&args, bg)
                })
                .map_err(py_err)?;
            Ok(NativeSoftRenderer {
                inner: Arc::new(Mutex::new(r)),
            })
        }

        /// (width, height) of the renders.
        fn size(&self) -> (u32, u32) {
            let r = self.inner.lock().expect("renderer lock");
            let m = r.gpu.model();
            (m.width, m.height)
        }

        /// The observation the loss compares against (camera or soft size; RGBA bytes).
        fn set_observation(
            &self,
            py: Python<'_>,
            image: Vec<u8>,
            width: u32,
            height: u32,
        ) -> PyResult<()> {
            let inner = self.inner.clone();
            py.detach(move || {
                let img = rgba(&image, width, height)?;
                let mut r = inner.lock().expect("renderer lock");
                r.gpu.set_observation(&img)?;
                r.observed = Some(r.gpu.model().fit_observation(&img)?);
                Ok(())
            })
            .map_err(py_err)
        }

        /// Renders poses: float32 RGBA bytes of every image, one after another.
        fn render(&self, py: Python<'_>, poses: Vec<[f64; 7]>) -> PyResult<Py<PyBytes>> {
            let inner = self.inner.clone();
            let data: Vec<u8> = py
                .detach(move || {
                    let poses = Renderer::poses(&poses)?;
                    let mut r = inner.lock().expect("renderer lock");
                    let images = r.gpu.render(&poses)?;
                    Ok::<_, anyhow::Error>(
                        images
                            .iter()
                            .flat_map(|i| i.data.iter().flat_map(|x| x.to_le_bytes()))
                            .collect(),
                    )
                })
                .map_err(py_err)?;
            Ok(PyBytes::new(py, &data).unbind())
        }

        /// meanL1 and its gradient by theta = (dt, omega) for every pose.
        #[pyo3(signature = (poses, reference=false))]
        fn loss_grad(
            &self,
            py: Python<'_>,
            poses: Vec<[f64; 7]>,
            reference: bool,
        ) -> PyResult<Vec<(f64, [f64; 6])>> {
            let inner = self.inner.clone();
            py.detach(move || {
                let poses = Renderer::poses(&poses)?;
                let mut r = inner.lock().expect("renderer lock");
                let out = if reference {
                    let obs = r.observed()?.clone();
                    let m = r.gpu.model();
                    poses
                        .iter()
                        .map(|p| softpose_render::soft::reference::loss_grad(m, p, &obs))
                        .collect()
                } else {
                    r.observed()?;
                    r.gpu.loss_grad(&poses)?
                };
                Ok(out.into_iter().map(|g| (g.loss, g.grad)).collect())
            })
            .map_err(py_err)
        }

        /// meanL1 of every pose, forward only (`reference`: the f64 CPU reference).
        #[pyo3(signature = (poses, reference=false))]
        fn loss(
            &self,
            py: Python<'_>,
            poses: Vec<[f64; 7]>,
            reference: bool,
        ) -> PyResult<Vec<f64>> {
            let inner = self.inner.clone();
            py.detach(move || {
                let poses = Renderer::poses(&poses)?;
                let mut r = inner.lock().expect("renderer lock");
                if reference {
                    let obs = r.observed()?.clone();
                    let m = r.gpu.model();
                    return Ok(poses
                        .iter()
                        .map(|p| softpose_render::soft::reference::loss(m, p, &obs))
                        .collect());
                }
                r.observed()?;
                Ok(r.gpu.loss(&poses)?)
            })
            .map_err(py_err)
        }
    }
}
