//! A dataset written by `softpose generate`, held in memory as crops around each can.

use std::path::{Path, PathBuf};

use burn::tensor::{Device, Tensor, TensorData};
use softpose_core::dataset::{self, CameraRecord};
use softpose_core::{Pose, RgbaImage};

use super::crop::{CHANNELS, Crop, CropSpec, project};
use crate::{Error, Result};

/// Crops of a dataset: each `size + 2 margin` pixels square around where its can's centre
/// projects, so training can shift the network's crop by up to `margin` pixels.
pub struct CropDataset {
    /// The folder it was read from.
    pub dir: PathBuf,
    /// One crop per image.
    pub crops: Vec<Crop>,
    /// The label pose of each image, in the same order.
    pub poses: Vec<Pose>,
    /// The camera of the images (`dataset.json`).
    pub camera: CameraRecord,
    /// Pixels around the network's crop on each side.
    pub margin: u32,
}

impl CropDataset {
    /// Reads `dataset.json`, `labels.jsonl` and every image. `progress` is called with (done,
    /// total).
    pub fn load(
        dir: &Path,
        size: u32,
        margin: u32,
        mut progress: impl FnMut(usize, usize),
    ) -> Result<Self> {
        let data_err = |msg: String| Error::Data {
            path: dir.to_path_buf(),
            msg,
        };
        let labels = dataset::read_labels(dir).map_err(|e| {
            data_err(format!(
                "{e} (is this a folder written by `softpose generate`?)"
            ))
        })?;
        if labels.is_empty() {
            return Err(data_err("labels.jsonl has no labels".into()));
        }
        let meta_path = dir.join(dataset::META_FILE);
        let camera = std::fs::read_to_string(&meta_path)
            .ok()
            .and_then(|t| serde_json::from_str::<dataset::Meta>(&t).ok())
            .map(|m| m.camera)
            .ok_or_else(|| {
                data_err(format!(
                    "{} is missing or unreadable: the crops need the camera that \
                     `softpose generate` records there",
                    meta_path.display()
                ))
            })?;
        let side = size + 2 * margin;
        let mut crops = Vec::with_capacity(labels.len());
        let mut poses = Vec::with_capacity(labels.len());
        for (i, label) in labels.iter().enumerate() {
            let path = dir.join(&label.image);
            let img = RgbaImage::load_png(&path)?;
            if (img.width, img.height) != (camera.width, camera.height) {
                return Err(Error::Data {
                    path,
                    msg: format!(
                        "is {}x{}, the dataset's camera {}x{}",
                        img.width, img.height, camera.width, camera.height
                    ),
                });
            }
            let (u, v) = project(&camera, &label.pose.translation())
                .ok_or_else(|| data_err(format!("label {} is behind the camera", label.index)))?;
            crops.push(Crop::around(&img, u, v, side)?);
            poses.push(label.pose);
            progress(i + 1, labels.len());
        }
        Ok(CropDataset {
            dir: dir.to_path_buf(),
            crops,
            poses,
            camera,
            margin,
        })
    }

    /// Number of crops.
    pub fn len(&self) -> usize {
        self.crops.len()
    }

    /// Whether it holds none (never for one from [`CropDataset::load`]).
    pub fn is_empty(&self) -> bool {
        self.crops.is_empty()
    }

    /// Crop `i` as the network sees it, shifted `(dx, dy)` pixels from the centre (each within
    /// `-margin..=margin`).
    pub fn shifted(&self, i: usize, dx: i32, dy: i32, size: u32) -> Crop {
        let m = self.margin as i32;
        let (dx, dy) = (dx.clamp(-m, m), dy.clamp(-m, m));
        self.crops[i].sub((m + dx) as u32, (m + dy) as u32, size)
    }
}

/// Input tensor `[B, CHANNELS, size, size]` of crops (each `spec.size` square).
pub fn crop_tensor(
    spec: &CropSpec,
    crops: &[Crop],
    camera: &CameraRecord,
    device: &Device,
) -> Tensor<4> {
    let s = spec.size as usize;
    let mut data = Vec::with_capacity(crops.len() * CHANNELS * s * s);
    for c in crops {
        spec.normalise_into(c, camera, &mut data);
    }
    Tensor::from_data(TensorData::new(data, [crops.len(), CHANNELS, s, s]), device)
}
