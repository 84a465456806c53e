//! What the integration tests that render a scene by hand share.

// Each test crate compiles this module on its own; one that leaves a field unused must not warn.
#![allow(dead_code)]

use std::sync::Arc;

use softpose_assets::default_can;
use softpose_core::SceneConfig;
use softpose_physics::Physics;
use softpose_render::{Gpu, HardRenderer};

/// A config's physics, the default can, the camera's renderer of it and the empty bin.
pub struct Bin {
    pub gpu: Arc<Gpu>,
    pub cfg: SceneConfig,
    pub physics: Physics,
    pub mesh: softpose_assets::Mesh,
    pub hard: HardRenderer,
    pub bg: softpose_core::RgbaImage,
}

impl Bin {
    /// The default config with cans dropped at any orientation.
    pub fn full() -> Bin {
        let mut cfg = SceneConfig::default();
        cfg.spawn.orientation = softpose_core::config::SpawnOrientation::Full;
        Bin::new(cfg)
    }

    pub fn new(cfg: SceneConfig) -> Bin {
        let gpu = Arc::new(Gpu::new().expect("a wgpu adapter"));
        let physics = Physics::new(&cfg).unwrap();
        let mesh = default_can::mesh();
        let mut hard = HardRenderer::new(gpu.clone(), &cfg, &mesh).unwrap();
        let bg = hard.render(None).unwrap();
        Bin {
            gpu,
            cfg,
            physics,
            mesh,
            hard,
            bg,
        }
    }
}
