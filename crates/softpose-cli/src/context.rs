use std::sync::{Arc, OnceLock};

use anyhow::Context as _;
use softpose_assets::Mesh;
use softpose_core::{RgbaImage, SceneConfig};
use softpose_physics::Physics;
use softpose_render::{Gpu, HardRenderer, SoftRenderer};

use crate::SceneArgs;

/// The scene a command works on: configuration, object mesh, physics, and (on demand) the GPU.
pub struct Context {
    /// The scene configuration: the file given (or the defaults) with the command-line overrides.
    pub config: SceneConfig,
    /// The object: `--mesh` (or the embedded default can), placed by the configured mesh pose.
    pub mesh: Mesh,
    /// Settles poses in this scene.
    pub physics: Physics,
    gpu: OnceLock<Arc<Gpu>>,
}

impl Context {
    /// Reads `--config` (or takes the defaults), applies `--mesh`, `--mesh-pose`, `--camera`,
    /// `--poses` and `--roll`, and loads the mesh; the GPU opens when a renderer is first wanted.
    pub fn new(args: &SceneArgs) -> anyhow::Result<Self> {
        let mut config = match &args.config {
            Some(p) => SceneConfig::load(p)?,
            None => SceneConfig::default(),
        };
        if let Some(m) = &args.mesh {
            config.object.mesh = Some(m.clone());
        }
        if let Some(p) = &args.mesh_pose {
            config.object.mesh_pose = Some(softpose_core::Pose::parse(p).context("--mesh-pose")?);
        }
        if let Some(p) = &args.camera {
            softpose_core::CameraFile::load(p)?.apply(&mut config)?;
        }
        match args.poses.as_deref() {
            None => {}
            Some("lying") => {
                config.spawn.orientation = softpose_core::config::SpawnOrientation::Lying
            }
            Some("full") => {
                config.spawn.orientation = softpose_core::config::SpawnOrientation::Full
            }
            Some(o) => anyhow::bail!("--poses must be lying or full, got {o:?}"),
        }
        match args.roll.as_deref() {
            None => {}
            Some("uniform") => config.spawn.roll = softpose_core::config::SpawnRoll::Uniform,
            Some("fixed") => config.spawn.roll = softpose_core::config::SpawnRoll::Fixed,
            Some(o) => anyhow::bail!("--roll must be uniform or fixed, got {o:?}"),
        }
        let mesh = softpose_assets::object_mesh(&config.object)?;
        let physics = Physics::new(&config)?;
        Ok(Context {
            config,
            mesh,
            physics,
            gpu: OnceLock::new(),
        })
    }

    /// This scene seen by another camera: the same mesh, physics and GPU.
    pub fn with_camera(&self, camera: &softpose_core::CameraFile) -> anyhow::Result<Context> {
        let mut config = self.config.clone();
        camera.apply(&mut config)?;
        let gpu = OnceLock::new();
        if let Some(g) = self.gpu.get() {
            let _ = gpu.set(g.clone());
        }
        Ok(Context {
            config,
            mesh: self.mesh.clone(),
            physics: self.physics.clone(),
            gpu,
        })
    }

    /// The GPU, opened at first use.
    pub fn gpu(&self) -> anyhow::Result<Arc<Gpu>> {
        if let Some(g) = self.gpu.get() {
            return Ok(g.clone());
        }
        let g = Arc::new(Gpu::new()?);
        Ok(self.gpu.get_or_init(|| g).clone())
    }

    /// The camera renderer of the scene.
    pub fn hard_renderer(&self) -> anyhow::Result<HardRenderer> {
        HardRenderer::new(self.gpu()?, &self.config, &self.mesh)
            .context("setting up the camera renderer")
    }

    /// A camera renderer of another look of the scene (domain randomisation).
    pub fn hard_renderer_for(
        &self,
        config: &SceneConfig,
        mesh: &Mesh,
    ) -> anyhow::Result<HardRenderer> {
        Ok(HardRenderer::new(self.gpu()?, config, mesh)?)
    }

    /// The soft renderer of another config (another soft size) over `background`.
    pub fn soft_renderer_for(
        &self,
        config: &SceneConfig,
        background: &RgbaImage,
    ) -> anyhow::Result<SoftRenderer> {
        SoftRenderer::new(self.gpu()?, config, &self.mesh, background)
            .context("setting up the soft renderer")
    }

    /// The soft renderer over `background` (the empty bin, camera or soft size).
    pub fn soft_renderer(&self, background: &RgbaImage) -> anyhow::Result<SoftRenderer> {
        SoftRenderer::new(self.gpu()?, &self.config, &self.mesh, background)
            .context("setting up the soft renderer")
    }
}
