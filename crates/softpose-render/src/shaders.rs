//! The WGSL sources, one file per pipeline, kept in the workspace's `shaders/` folder.

pub const RASTER: &str = include_str!("../../../shaders/raster.wgsl");

/// Every shader with its file name, for validation tests.
pub const ALL: &[(&str, &str)] = &[("raster.wgsl", RASTER)];
