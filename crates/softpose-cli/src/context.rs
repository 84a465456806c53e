use std::sync::Arc;

use anyhow::Context as _;
use softpose_assets::Mesh;
use softpose_core::SceneConfig;
use softpose_physics::Physics;
use softpose_render::{Gpu, HardRenderer};

use crate::SceneArgs;

/// The scene a command works on: configuration, object mesh, physics, and (on demand) the GPU.
pub struct Context {
    pub config: SceneConfig,
    pub mesh: Mesh,
    pub physics: Physics,
}

impl Context {
    pub fn new(args: &SceneArgs) -> anyhow::Result<Self> {
        let mut config = match &args.config {
            Some(p) => SceneConfig::load(p)?,
            None => SceneConfig::default(),
        };
        if let Some(m) = &args.mesh {
            config.object.mesh = Some(m.clone());
        }
        let mesh = softpose_assets::object_mesh(&config.object)?;
        let physics = Physics::new(&config)?;
        Ok(Context {
            config,
            mesh,
            physics,
        })
    }

    pub fn hard_renderer(&self) -> anyhow::Result<HardRenderer> {
        let gpu = Arc::new(Gpu::new()?);
        HardRenderer::new(gpu, &self.config, &self.mesh).context("setting up the camera renderer")
    }
}
