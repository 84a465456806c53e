//! Loss (2) of the write-up: |p_hat - p|_1 + alpha (1 - <q_hat, q>) + max(0, -q_hat_w), averaged
//! over the batch, and the orientation heads' terms added to it when the network has them.

use burn::tensor::Tensor;
use burn::tensor::activation::{log_softmax, relu};

use softpose_core::Pose;

use crate::eval::OrientationPrediction;
use crate::model::{OrientationOutput, PoseOutput, turn_bin};

/// The weights of the loss's terms.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct LossWeights {
    /// The quaternion term of loss (2).
    pub alpha: f64,
    /// The axis term of the orientation heads.
    pub beta: f64,
    /// The turn bins' cross-entropy.
    pub gamma: f64,
}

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

/// Per-sample loss `[B]` of the orientation heads: `beta (1 - <a_hat, a>)` for the axis plus
/// `gamma` times the cross-entropy of the turn bins against `turn_target` (`[B, TURN_BINS]`, one
/// row per sample summing to 1; see [`crate::data::orientation_labels`]). A proper scoring rule,
/// so the bins' probabilities are calibrated in expectation.
pub fn orientation_loss_per_sample(
    out: &OrientationOutput,
    axis: Tensor<2>,
    turn_target: Tensor<2>,
    beta: f64,
    gamma: f64,
) -> Tensor<1> {
    let axis_term = (out.axis.clone() * axis)
        .sum_dim(1)
        .neg()
        .add_scalar(1.0)
        .mul_scalar(beta);
    let cross_entropy = (log_softmax(out.turn_logits.clone(), 1) * turn_target)
        .sum_dim(1)
        .neg();
    (axis_term + cross_entropy.mul_scalar(gamma)).flatten(0, 1)
}

/// [`orientation_loss_per_sample`] of one prediction already on the host, against the one-hot
/// target of [`crate::data::orientation_labels`] at `truth`'s turn bin.
pub fn orientation_loss_of(o: &OrientationPrediction, truth: &Pose, beta: f64, gamma: f64) -> f64 {
    let a = truth.axis();
    let dot = o.axis[0] as f64 * a.x + o.axis[1] as f64 * a.y + o.axis[2] as f64 * a.z;
    let p_true = (o.turn_probabilities[turn_bin(truth.axis_turn())] as f64).max(1e-30);
    beta * (1.0 - dot) - gamma * p_true.ln()
}
