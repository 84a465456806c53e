//! The shared vocabulary of softpose: poses, cameras, images, scene configuration, errors and
//! seeded randomness. Every other crate speaks in these types.

pub mod augment;
pub mod camera;
pub mod camera_file;
pub mod config;
pub mod dataset;
pub mod error;
pub mod files;
pub mod image;
pub mod metrics;
pub mod pose;
pub mod rng;
pub mod shape;

pub use camera::{Camera, Intrinsics};
pub use camera_file::CameraFile;
pub use config::SceneConfig;
pub use error::{Error, Result};
pub use image::RgbaImage;
pub use pose::Pose;
