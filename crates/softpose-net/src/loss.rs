//! Loss (2) of the write-up: |p_hat - p|_1 + alpha (1 - <q_hat, q>) + max(0, -q_hat_w), averaged
//! over the batch.

use burn::tensor::Tensor;
use burn::tensor::activation::relu;

use crate::model::PoseOutput;

/// Per-sample loss `[B]` for predictions `out` against labels (`position [B, 3]`, `quaternion
/// [B, 4]` as w, x, y, z).
pub fn pose_loss_per_sample(
    out: &PoseOutput,
    position: Tensor<2>,
    quaternion: Tensor<2>,
    alpha: f64,
) -> Tensor<1> {
    let position_l1 = (out.position.clone() - position).abs().sum_dim(1);
    let dot = (out.quaternion.clone() * quaternion).sum_dim(1);
    let qw = out.quaternion.clone().narrow(1, 0, 1);
    let loss = position_l1 + dot.neg().add_scalar(1.0).mul_scalar(alpha) + relu(qw.neg());
    loss.flatten(0, 1)
}

/// Batch mean of [`pose_loss_per_sample`].
pub fn pose_loss(
    out: &PoseOutput,
    position: Tensor<2>,
    quaternion: Tensor<2>,
    alpha: f64,
) -> Tensor<1> {
    pose_loss_per_sample(out, position, quaternion, alpha).mean()
}
