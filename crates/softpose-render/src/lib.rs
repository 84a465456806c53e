//! Renderers. `hard` is the camera: a wgpu raster pipeline with depth test, texture sampling and
//! ambient + directional lighting, which makes observations and the write-up's hard likelihood.

mod gpu;
pub mod hard;
pub mod shaders;

pub use gpu::Gpu;
pub use hard::HardRenderer;
