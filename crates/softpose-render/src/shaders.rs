//! The WGSL sources, one file per pipeline, kept in the workspace's `shaders/` folder. The soft
//! renderer's files share `soft_common.wgsl`, prepended here (WGSL has no includes); its raster
//! pass also gets the pixel loss, `soft_loss.wgsl`.

macro_rules! soft {
    ($($file:literal),+) => {
        concat!(
            include_str!("../../../shaders/soft_common.wgsl"),
            $(include_str!(concat!("../../../shaders/", $file))),+
        )
    };
}

/// The camera's textured, lit triangle raster with a depth test (`raster.wgsl`).
pub const RASTER: &str = include_str!("../../../shaders/raster.wgsl");
/// Soft pass 1: projects every vertex of every pose (`soft_vertices.wgsl`).
pub const SOFT_VERTICES: &str = soft!("soft_vertices.wgsl");
/// Soft pass 2: triangles' grown screen boxes and the tiles each pose can touch
/// (`soft_triangles.wgsl`).
pub const SOFT_TRIANGLES: &str = soft!("soft_triangles.wgsl");
/// Soft pass 3: per pose and screen tile, the triangles that reach it (`soft_bins.wgsl`).
pub const SOFT_BINS: &str = soft!("soft_bins.wgsl");
/// Soft pass 4: per pixel, the soft image or meanL1 and its gradient (`soft_raster.wgsl`, with
/// `soft_loss.wgsl`).
pub const SOFT_RASTER: &str = soft!("soft_loss.wgsl", "soft_raster.wgsl");

/// Every pipeline's full source with the files it is made of, for validation tests.
pub const ALL: &[(&str, &[&str], &str)] = &[
    ("raster", &["raster.wgsl"], RASTER),
    (
        "soft_vertices",
        &["soft_common.wgsl", "soft_vertices.wgsl"],
        SOFT_VERTICES,
    ),
    (
        "soft_triangles",
        &["soft_common.wgsl", "soft_triangles.wgsl"],
        SOFT_TRIANGLES,
    ),
    (
        "soft_bins",
        &["soft_common.wgsl", "soft_bins.wgsl"],
        SOFT_BINS,
    ),
    (
        "soft_raster",
        &["soft_common.wgsl", "soft_loss.wgsl", "soft_raster.wgsl"],
        SOFT_RASTER,
    ),
];
