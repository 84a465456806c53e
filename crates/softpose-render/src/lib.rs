//! Renderers.
//!
//! - `hard`: the camera, a wgpu raster pipeline with depth test, texture sampling and ambient +
//!   directional lighting, which makes observations (and the write-up's hard likelihood).
//! - `soft`: the soft-silhouette differentiable renderer (SoftRas-style) in WGSL compute
//!   shaders, batched over poses, returning images or the pixel-L1 loss and its exact pose
//!   gradient; with a slow f64 CPU reference of the same model for tests.

mod gpu;
pub mod hard;
mod layout;
pub mod shaders;
pub mod soft;
mod texture;

pub use gpu::Gpu;
pub use hard::HardRenderer;
pub use soft::{Light, LossGrad, SceneLossGrad, SoftImage, SoftModel, SoftRenderer};
