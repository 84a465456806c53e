//! Running a network over images and scoring it against labels.

use burn::module::Module;
use burn::tensor::Device;
pub use softpose_core::metrics::PoseErrors;
use softpose_core::{Pose, RgbaImage};

use crate::checkpoint::CheckpointMeta;
use crate::data::input_tensor;
use crate::input::InputSpec;
use crate::loss::pose_loss_per_sample;
use crate::model::PoseNet;
use crate::{Error, Result};

/// Images per forward pass when predicting many.
pub const PREDICT_BATCH: usize = 50;

/// Predicted poses (7-vectors as f32 rows) for images already at input size.
pub fn predict_rows(
    model: &PoseNet,
    meta_input: &InputSpec,
    position: (&[f32; 3], &[f32; 3]),
    images: &[&RgbaImage],
    device: &Device,
) -> Vec<[f32; 7]> {
    let model = model.valid();
    let device = device.clone().inner();
    let model = model.to_device(&device);
    let mut rows = Vec::with_capacity(images.len());
    for chunk in images.chunks(PREDICT_BATCH) {
        let out = model.forward(
            input_tensor(meta_input, chunk, &device),
            position.0,
            position.1,
        );
        let p = out
            .position
            .into_data()
            .try_to_vec::<f32>()
            .expect("f32 output");
        let q = out
            .quaternion
            .into_data()
            .try_to_vec::<f32>()
            .expect("f32 output");
        for i in 0..chunk.len() {
            rows.push([
                p[3 * i],
                p[3 * i + 1],
                p[3 * i + 2],
                q[4 * i],
                q[4 * i + 1],
                q[4 * i + 2],
                q[4 * i + 3],
            ]);
        }
    }
    rows
}

/// A network output row as a pose (quaternion renormalised in f64, w >= 0).
pub fn row_to_pose(row: &[f32; 7]) -> Result<Pose> {
    let v: Vec<f64> = row.iter().map(|&x| x as f64).collect();
    let n = (v[3] * v[3] + v[4] * v[4] + v[5] * v[5] + v[6] * v[6]).sqrt();
    if !(n.is_finite() && n > 1e-6) || v.iter().any(|x| !x.is_finite()) {
        return Err(Error::Input(format!(
            "the network produced a non-finite pose {row:?}; the checkpoint may be damaged"
        )));
    }
    let mut q = [v[3] / n, v[4] / n, v[5] / n, v[6] / n];
    if q[0] < 0.0 {
        q = q.map(|x| -x);
    }
    Ok(Pose::from_vec7(&[
        v[0], v[1], v[2], q[0], q[1], q[2], q[3],
    ])?)
}

/// Means over a labelled set.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct EvalSummary {
    /// Images scored.
    pub count: usize,
    /// Mean per-image loss (2) at the given alpha.
    pub loss: f64,
    /// Mean pose errors against the labels (metres, radians).
    pub mean: PoseErrors,
}

/// Scores `model` on images at input size with their true poses.
pub fn evaluate(
    model: &PoseNet,
    meta: &CheckpointMeta,
    images: &[&RgbaImage],
    truth: &[Pose],
    alpha: f64,
    device: &Device,
) -> Result<EvalSummary> {
    let rows = predict_rows(
        model,
        &meta.input,
        (&meta.position_mean, &meta.position_std),
        images,
        device,
    );
    let mut loss = 0.0;
    let plain = device.clone().inner();
    for (chunk_rows, chunk_truth) in rows.chunks(PREDICT_BATCH).zip(truth.chunks(PREDICT_BATCH)) {
        let (p, q) = crate::data::label_tensors(chunk_truth, &plain);
        let (pp, pq): (Vec<f32>, Vec<f32>) = (
            chunk_rows.iter().flat_map(|r| r[..3].to_vec()).collect(),
            chunk_rows.iter().flat_map(|r| r[3..].to_vec()).collect(),
        );
        let n = chunk_rows.len();
        let out = crate::model::PoseOutput {
            position: burn::tensor::Tensor::from_data(
                burn::tensor::TensorData::new(pp, [n, 3]),
                &plain,
            ),
            quaternion: burn::tensor::Tensor::from_data(
                burn::tensor::TensorData::new(pq, [n, 4]),
                &plain,
            ),
        };
        loss += pose_loss_per_sample(&out, p, q, alpha)
            .sum()
            .into_scalar::<f32>() as f64;
    }
    let errors = rows
        .iter()
        .zip(truth)
        .map(|(row, t)| Ok(PoseErrors::between(&row_to_pose(row)?, t)))
        .collect::<Result<Vec<_>>>()?;
    let n = rows.len().max(1) as f64;
    Ok(EvalSummary {
        count: rows.len(),
        loss: loss / n,
        mean: PoseErrors::mean(&errors),
    })
}
