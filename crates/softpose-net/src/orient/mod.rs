//! The orientation network: where the pose network sees the whole bin at 80x60 (one pixel
//! 8.6 mm on the floor, too coarse for the label's seam and text that fix the turn), this one
//! sees a crop around the can at the camera's full resolution and predicts the can's axis and
//! its turn about it (the orientation heads' outputs, [`crate::eval::OrientationPrediction`]).
//! [`crate::PoseEstimator`] crops around the pose network's position (or a given one) and
//! puts its answer in place of the pose network's own orientation heads.

pub mod checkpoint;
pub mod crop;
pub mod data;
pub mod model;
pub mod train;

use burn::module::Module;
use burn::tensor::Device;
use softpose_core::dataset::CameraRecord;

use crate::eval::{OrientationPrediction, PREDICT_BATCH, to_rows};
use crate::model::TURN_BINS;
pub use checkpoint::{OrientCheckpoint, OrientMeta};
pub use crop::{Crop, CropSpec};
pub use model::OrientNet;

/// The network's axis and turn bins for each crop (each `spec.size` square, cut from an image
/// of `camera`).
pub fn predict_crops(
    model: &OrientNet,
    spec: &CropSpec,
    camera: &CameraRecord,
    crops: &[Crop],
    device: &Device,
) -> Vec<OrientationPrediction> {
    let model = model.valid();
    let device = device.clone().inner();
    let model = model.to_device(&device);
    let mut out = Vec::with_capacity(crops.len());
    for chunk in crops.chunks(PREDICT_BATCH) {
        let o = model.forward(data::crop_tensor(spec, chunk, camera, &device));
        let axes: Vec<[f32; 3]> = to_rows(o.axis);
        let bins: Vec<[f32; TURN_BINS]> =
            to_rows(burn::tensor::activation::softmax(o.turn_logits, 1));
        out.extend(
            axes.into_iter()
                .zip(bins)
                .map(|(axis, turn_probabilities)| OrientationPrediction {
                    axis,
                    turn_probabilities,
                }),
        );
    }
    out
}
