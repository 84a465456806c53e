//! A dataset written by `softpose generate`, held in memory at the network's input size.

use std::path::{Path, PathBuf};

use burn::tensor::{Device, Tensor, TensorData};
use softpose_core::{Pose, RgbaImage, dataset};

use crate::input::InputSpec;
use crate::model::{TURN_BINS, turn_bin};
use crate::{Error, Result};

/// A dataset folder held in memory: the images at the network input size and their label poses.
pub struct PoseDataset {
    /// The folder it was read from.
    pub dir: PathBuf,
    /// Images at input size.
    pub images: Vec<RgbaImage>,
    /// The label pose of each image, in the same order.
    pub poses: Vec<Pose>,
    /// Size of the images on disk.
    pub source_size: (u32, u32),
    /// The camera of the images, from `dataset.json` when the folder has one.
    pub camera: Option<dataset::CameraRecord>,
}

impl PoseDataset {
    /// Reads `labels.jsonl` and every image, box-filtering each to `width x height`.
    /// `progress` is called with (done, total).
    pub fn load(
        dir: &Path,
        width: u32,
        height: u32,
        mut progress: impl FnMut(usize, usize),
    ) -> Result<Self> {
        let labels = dataset::read_labels(dir).map_err(|e| Error::Data {
            path: dir.to_path_buf(),
            msg: format!("{e} (is this a folder written by `softpose generate`?)"),
        })?;
        if labels.is_empty() {
            return Err(Error::Data {
                path: dir.to_path_buf(),
                msg: "labels.jsonl has no labels".into(),
            });
        }
        let spec = InputSpec::new(width, height);
        let mut images = Vec::with_capacity(labels.len());
        let mut poses = Vec::with_capacity(labels.len());
        let mut source_size = None;
        for (i, label) in labels.iter().enumerate() {
            let img = RgbaImage::load_png(&dir.join(&label.image))?;
            match source_size {
                None => source_size = Some((img.width, img.height)),
                Some(s) if s != (img.width, img.height) => {
                    return Err(Error::Data {
                        path: dir.join(&label.image),
                        msg: format!(
                            "is {}x{}, the first image is {}x{}; one dataset has one camera size",
                            img.width, img.height, s.0, s.1
                        ),
                    });
                }
                _ => {}
            }
            images.push(spec.resize(&img)?);
            poses.push(label.pose);
            progress(i + 1, labels.len());
        }
        let camera = std::fs::read_to_string(dir.join(dataset::META_FILE))
            .ok()
            .and_then(|t| serde_json::from_str::<dataset::Meta>(&t).ok())
            .map(|m| m.camera);
        Ok(PoseDataset {
            dir: dir.to_path_buf(),
            images,
            poses,
            source_size: source_size.unwrap(),
            camera,
        })
    }

    /// Number of images.
    pub fn len(&self) -> usize {
        self.images.len()
    }

    /// Whether it holds no images (never for one from [`PoseDataset::load`]).
    pub fn is_empty(&self) -> bool {
        self.images.is_empty()
    }

    /// Mean and standard deviation of the label positions (std at least 1 mm).
    pub fn position_statistics(&self) -> ([f32; 3], [f32; 3]) {
        let n = self.poses.len() as f64;
        let mut mean = [0f64; 3];
        let mut sq = [0f64; 3];
        for p in &self.poses {
            let t = p.translation();
            for k in 0..3 {
                mean[k] += t[k] / n;
                sq[k] += t[k] * t[k] / n;
            }
        }
        let std =
            std::array::from_fn(|k| ((sq[k] - mean[k] * mean[k]).max(0.0).sqrt().max(1e-3)) as f32);
        (mean.map(|v| v as f32), std)
    }
}

/// Input tensor `[B, 4, H, W]` for images at input size.
pub fn input_tensor(spec: &InputSpec, images: &[&RgbaImage], device: &Device) -> Tensor<4> {
    let mut data = Vec::with_capacity(images.len() * 4 * (spec.width * spec.height) as usize);
    for img in images {
        spec.normalise_into(img, &mut data);
    }
    Tensor::from_data(
        TensorData::new(
            data,
            [images.len(), 4, spec.height as usize, spec.width as usize],
        ),
        device,
    )
}

/// Label tensors: positions `[B, 3]` and quaternions `[B, 4]` (w, x, y, z; w >= 0).
pub fn label_tensors(poses: &[Pose], device: &Device) -> (Tensor<2>, Tensor<2>) {
    let mut p = Vec::with_capacity(poses.len() * 3);
    let mut q = Vec::with_capacity(poses.len() * 4);
    for pose in poses {
        let v = pose.to_vec7();
        p.extend(v[..3].iter().map(|&x| x as f32));
        q.extend(v[3..].iter().map(|&x| x as f32));
    }
    (
        Tensor::from_data(TensorData::new(p, [poses.len(), 3]), device),
        Tensor::from_data(TensorData::new(q, [poses.len(), 4]), device),
    )
}

/// Orientation labels: unit axes `[B, 3]` (the can's local +z in the world) and one-hot turn
/// targets `[B, TURN_BINS]` at the bin nearest each pose's [`Pose::axis_turn`].
pub fn orientation_labels(poses: &[Pose], device: &Device) -> (Tensor<2>, Tensor<2>) {
    let mut axis = Vec::with_capacity(poses.len() * 3);
    let mut turn = vec![0f32; poses.len() * TURN_BINS];
    for (i, pose) in poses.iter().enumerate() {
        let a = pose.axis();
        axis.extend([a.x as f32, a.y as f32, a.z as f32]);
        turn[i * TURN_BINS + turn_bin(pose.axis_turn())] = 1.0;
    }
    (
        Tensor::from_data(TensorData::new(axis, [poses.len(), 3]), device),
        Tensor::from_data(TensorData::new(turn, [poses.len(), TURN_BINS]), device),
    )
}
