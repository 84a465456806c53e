//! The networks as a pose estimator for camera images: the pose network, and the
//! orientation network when its checkpoint sits beside the pose network's.

use std::path::Path;

use burn::tensor::Device;
use nalgebra::Vector3;
use softpose_core::{Pose, RgbaImage};

use crate::checkpoint::{Checkpoint, checkpoint_paths};
use crate::eval::{Prediction, predict};
use crate::orient::checkpoint::{OrientCheckpoint, STEM};
use crate::orient::crop::{Crop, project};
use crate::orient::predict_crops;
use crate::{Error, Result};

/// A checkpoint ready to estimate poses from camera images on [`crate::inference_device`].
pub struct PoseEstimator {
    /// The pose network and its description.
    pub checkpoint: Checkpoint,
    /// The orientation network, whose axis and turn replace the pose network's orientation
    /// heads' when it is there.
    pub orientation: Option<OrientCheckpoint>,
    device: Device,
}

impl PoseEstimator {
    /// Loads the checkpoint at `path` (`NAME`, `NAME.json`, `NAME.bpk` or a folder holding
    /// `posenet.json`) and, when its folder holds `orientnet.json`, the orientation network.
    pub fn load(path: &Path) -> Result<Self> {
        let device = crate::inference_device();
        let checkpoint = Checkpoint::load(path, &device)?;
        let (json, _) = checkpoint_paths(path);
        let beside = json
            .parent()
            .unwrap_or(Path::new("."))
            .join(STEM)
            .with_extension("json");
        let orientation = if beside.exists() {
            Some(OrientCheckpoint::load(&beside, &device)?)
        } else {
            None
        };
        Ok(PoseEstimator {
            checkpoint,
            orientation,
            device,
        })
    }

    /// Wraps a checkpoint already in memory (no orientation network).
    pub fn from_checkpoint(checkpoint: Checkpoint) -> Self {
        PoseEstimator {
            checkpoint,
            orientation: None,
            device: crate::inference_device(),
        }
    }

    /// The estimator with `orientation` as its orientation network.
    pub fn with_orientation(mut self, orientation: Option<OrientCheckpoint>) -> Self {
        self.orientation = orientation;
        self
    }

    /// One pose per camera image, the position and quaternion heads'; every image must have
    /// the camera size the network was trained on.
    pub fn estimate(&self, images: &[&RgbaImage]) -> Result<Vec<Pose>> {
        self.predict_pose(images)?
            .iter()
            .map(Prediction::pose)
            .collect()
    }

    /// Everything the networks say about each camera image: the pose network's row, and the
    /// axis and turn bins of the orientation network (its crop around the pose network's
    /// position) or else of the pose network's own orientation heads, when it has them. Every
    /// image must have the camera size the networks were trained on.
    pub fn predict(&self, images: &[&RgbaImage]) -> Result<Vec<Prediction>> {
        let mut out = self.predict_pose(images)?;
        let centres: Vec<Vector3<f64>> = out
            .iter()
            .map(|p| Vector3::new(p.row[0] as f64, p.row[1] as f64, p.row[2] as f64))
            .collect();
        self.orient(images, &centres, &mut out)?;
        Ok(out)
    }

    /// The pose network's predictions alone.
    fn predict_pose(&self, images: &[&RgbaImage]) -> Result<Vec<Prediction>> {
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

    /// [`PoseEstimator::predict_one`] with the orientation network's crop centred on camera
    /// pixel `(u, v)` (where the silhouette's can is, say) instead of where the pose network's
    /// position projects.
    pub fn predict_one_at(&self, image: &RgbaImage, u: f64, v: f64) -> Result<Prediction> {
        let mut out = self.predict_pose(&[image])?;
        self.orient_at(&[image], &[(u, v)], &mut out)?;
        Ok(out.remove(0))
    }

    /// Puts the orientation network's axis and turn bins, from crops around where `centres`
    /// (world, metres) project in its camera, in place of `predictions`' own (nothing without
    /// an orientation network).
    fn orient(
        &self,
        images: &[&RgbaImage],
        centres: &[Vector3<f64>],
        predictions: &mut [Prediction],
    ) -> Result<()> {
        let Some(o) = &self.orientation else {
            return Ok(());
        };
        let pixels = centres
            .iter()
            .map(|c| {
                project(&o.meta.camera, c).ok_or_else(|| {
                    Error::Input(format!(
                        "the position {c:?} is behind the orientation network's camera"
                    ))
                })
            })
            .collect::<Result<Vec<_>>>()?;
        self.orient_at(images, &pixels, predictions)
    }

    /// [`PoseEstimator::orient`] with the crops centred on camera pixels.
    fn orient_at(
        &self,
        images: &[&RgbaImage],
        pixels: &[(f64, f64)],
        predictions: &mut [Prediction],
    ) -> Result<()> {
        let Some(o) = &self.orientation else {
            return Ok(());
        };
        let cam = &o.meta.camera;
        let mut crops = Vec::with_capacity(images.len());
        for (img, &(u, v)) in images.iter().zip(pixels) {
            if (img.width, img.height) != (cam.width, cam.height) {
                return Err(Error::Input(format!(
                    "the image is {}x{} but the orientation network was trained on {}x{} \
                     camera images; render or resize the observation to {}x{}",
                    img.width, img.height, cam.width, cam.height, cam.width, cam.height
                )));
            }
            crops.push(Crop::around(img, u, v, o.meta.crop.size)?);
        }
        let found = predict_crops(&o.model, &o.meta.crop, cam, &crops, &self.device);
        for (p, f) in predictions.iter_mut().zip(found) {
            p.orientation = Some(f);
        }
        Ok(())
    }

    /// The pose for one camera image; see [`PoseEstimator::estimate`].
    pub fn estimate_one(&self, image: &RgbaImage) -> Result<Pose> {
        Ok(self.estimate(&[image])?.remove(0))
    }
}
