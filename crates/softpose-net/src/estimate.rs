//! The network as a pose estimator for camera images.

use std::path::Path;

use burn::tensor::Device;
use softpose_core::{Pose, RgbaImage};

use crate::checkpoint::Checkpoint;
use crate::eval::{Prediction, predict};
use crate::{Error, Result};

/// A checkpoint ready to estimate poses from camera images on [`crate::inference_device`].
pub struct PoseEstimator {
    /// The network and its description.
    pub checkpoint: Checkpoint,
    device: Device,
}

impl PoseEstimator {
    /// Loads the checkpoint at `path` (`NAME`, `NAME.json`, `NAME.bpk` or a folder holding
    /// `posenet.json`).
    pub fn load(path: &Path) -> Result<Self> {
        let device = crate::inference_device();
        Ok(PoseEstimator {
            checkpoint: Checkpoint::load(path, &device)?,
            device,
        })
    }

    /// Wraps a checkpoint already in memory.
    pub fn from_checkpoint(checkpoint: Checkpoint) -> Self {
        PoseEstimator {
            checkpoint,
            device: crate::inference_device(),
        }
    }

    /// One pose per camera image, the position and quaternion heads'; every image must have
    /// the camera size the network was trained on.
    pub fn estimate(&self, images: &[&RgbaImage]) -> Result<Vec<Pose>> {
        self.predict(images)?.iter().map(Prediction::pose).collect()
    }

    /// Everything the network says about each camera image (with the axis and turn bins when
    /// it has orientation heads); every image must have the camera size it was trained on.
    pub fn predict(&self, images: &[&RgbaImage]) -> Result<Vec<Prediction>> {
        let meta = &self.checkpoint.meta;
        let mut small = Vec::with_capacity(images.len());
        for img in images {
            if (img.width, img.height) != (meta.source_width, meta.source_height) {
                return Err(Error::Input(format!(
                    "the image is {}x{} but the network was trained on {}x{} camera images; \
                     render or resize the observation to {}x{}",
                    img.width,
                    img.height,
                    meta.source_width,
                    meta.source_height,
                    meta.source_width,
                    meta.source_height
                )));
            }
            small.push(meta.input.resize(img)?);
        }
        let refs: Vec<&RgbaImage> = small.iter().collect();
        Ok(predict(
            &self.checkpoint.model,
            &meta.input,
            (&meta.position_mean, &meta.position_std),
            &refs,
            &self.device,
        ))
    }

    /// [`PoseEstimator::predict`] for one image.
    pub fn predict_one(&self, image: &RgbaImage) -> Result<Prediction> {
        Ok(self.predict(&[image])?.remove(0))
    }

    /// The pose for one camera image; see [`PoseEstimator::estimate`].
    pub fn estimate_one(&self, image: &RgbaImage) -> Result<Pose> {
        Ok(self.estimate(&[image])?.remove(0))
    }
}
