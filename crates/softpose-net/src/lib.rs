//! The discriminative half of softpose: the write-up's pose interpreter network in burn, its
//! dataset reader, training loop, checkpoints and estimator.
//!
//! The backend is chosen at build time: burn's `flex` CPU backend by default, its `wgpu` backend
//! with the `wgpu` cargo feature.

pub mod checkpoint;
pub mod data;
pub mod error;
pub mod estimate;
pub mod eval;
pub mod input;
pub mod loss;
pub mod model;
pub mod orient;
pub mod resnet;
pub mod train;

pub use checkpoint::{Checkpoint, CheckpointMeta, Precision};
pub use error::{Error, Result};
pub use estimate::PoseEstimator;
pub use model::{PoseNet, PoseOutput};
pub use train::{TrainConfig, train};

use burn::tensor::Device;

/// The device networks run on (no autodiff).
pub fn inference_device() -> Device {
    #[cfg(feature = "wgpu")]
    {
        Device::wgpu(Default::default())
    }
    #[cfg(not(feature = "wgpu"))]
    {
        Device::flex()
    }
}

/// The device networks train on (autodiff over [`inference_device`]).
pub fn training_device() -> Device {
    inference_device().autodiff()
}

/// Name of the backend compiled in, for logs and reports.
pub const BACKEND: &str = if cfg!(feature = "wgpu") {
    "burn-wgpu"
} else {
    "burn-flex"
};
