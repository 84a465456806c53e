//! The pose interpreter network of the write-up (after Wu et al. 2018): a point-wise 1x1
//! convolution 4 -> 3 with ReLU, ResNet18 (1000 outputs), a 256-unit layer with ReLU, and two
//! parallel heads: position (3) and a quaternion (4) divided by its L2 norm.
//!
//! Beside them, the orientation heads predict what a nearly symmetric can shows: its axis (3,
//! divided by its norm; sign-aware: the object frame's +z end) and a distribution over [`TURN_BINS`]
//! bins of the turn about that axis ([`softpose_core::Pose::axis_turn`]). Checkpoints from
//! before them load without these heads.

use burn::module::{Module, ModuleVisitor, Param};
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::{Linear, LinearConfig};
use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor, TensorData};

use crate::resnet::ResNet18;

/// Bins of the turn head: 24, bin k centred on a turn of k * 15 degrees.
pub const TURN_BINS: usize = 24;

/// The turn (radians) at the centre of bin `k` of the turn head.
pub fn turn_bin_centre(k: usize) -> f64 {
    std::f64::consts::TAU * k as f64 / TURN_BINS as f64
}

/// The turn head's bin nearest to `turn` (radians, any range).
pub fn turn_bin(turn: f64) -> usize {
    let u = turn.rem_euclid(std::f64::consts::TAU) / std::f64::consts::TAU * TURN_BINS as f64;
    (u.round() as usize) % TURN_BINS
}

/// Network outputs for a batch: positions `[B, 3]` (metres, world frame) and unit quaternions
/// `[B, 4]` as (w, x, y, z); with orientation heads also unit axes and turn logits.
#[derive(Clone, Debug)]
pub struct PoseOutput {
    /// Positions `[B, 3]` in metres.
    pub position: Tensor<2>,
    /// Unit quaternions `[B, 4]`, (w, x, y, z).
    pub quaternion: Tensor<2>,
    /// The orientation heads' outputs, when the network has them.
    pub orientation: Option<OrientationOutput>,
}

/// The orientation heads' outputs for a batch.
#[derive(Clone, Debug)]
pub struct OrientationOutput {
    /// Unit axes `[B, 3]` in the world frame (the can's local +z).
    pub axis: Tensor<2>,
    /// Unnormalised log-probabilities `[B, TURN_BINS]` of the turn bins.
    pub turn_logits: Tensor<2>,
}

/// The axis and turn heads (see the module docs).
#[derive(Module, Debug)]
pub struct OrientationHeads {
    axis: Linear,
    turn: Linear,
}

impl OrientationHeads {
    /// The two heads over `features` inputs.
    pub(crate) fn new(features: usize, device: &Device) -> Self {
        OrientationHeads {
            axis: LinearConfig::new(features, 3).init(device),
            turn: LinearConfig::new(features, TURN_BINS).init(device),
        }
    }

    pub(crate) fn forward(&self, x: Tensor<2>) -> OrientationOutput {
        let a = self.axis.forward(x.clone());
        let norm = (a.clone() * a.clone())
            .sum_dim(1)
            .sqrt()
            .add_scalar(QUATERNION_EPS);
        OrientationOutput {
            axis: a / norm,
            turn_logits: self.turn.forward(x),
        }
    }
}

/// The pose interpreter network (see the module docs): fresh from [`PoseNet::seeded`], or
/// loaded from a [`crate::Checkpoint`].
#[derive(Module, Debug)]
pub struct PoseNet {
    pointwise: Conv2d,
    backbone: ResNet18,
    hidden: Linear,
    position_head: Linear,
    quaternion_head: Linear,
    orientation: Option<OrientationHeads>,
}

/// Keeps the quaternion division finite for an all-zero head output.
const QUATERNION_EPS: f32 = 1e-8;

/// burn draws initial weights from one generator per device, shared by every thread, and only
/// when a parameter is first used: `PoseNet::seeded` seeds, builds and draws under this lock,
/// and so does everything else here that builds a network, so no other draw interleaves.
static SEEDED_INIT: std::sync::Mutex<()> = std::sync::Mutex::new(());

pub(crate) fn init_lock() -> std::sync::MutexGuard<'static, ()> {
    SEEDED_INIT
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// Draws every lazily initialised parameter now (in declaration order, the order of use).
pub(crate) struct DrawAll;

impl ModuleVisitor for DrawAll {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let _ = param.val();
    }
}

impl PoseNet {
    /// A network with fresh random weights that depend on `seed` alone, orientation heads
    /// included.
    pub fn seeded(device: &Device, seed: u64) -> Self {
        let _guard = init_lock();
        device.seed(seed);
        let model = Self::new(device, true);
        model.visit(&mut DrawAll);
        model
    }

    /// The network's layers, with or without the orientation heads; weights are drawn lazily
    /// from the device's generator at first use (nothing is drawn when a checkpoint's record
    /// replaces them).
    pub fn new(device: &Device, orientation_heads: bool) -> Self {
        PoseNet {
            pointwise: Conv2dConfig::new([4, 3], [1, 1]).init(device),
            backbone: ResNet18::new(1000, device),
            hidden: LinearConfig::new(1000, 256).init(device),
            position_head: LinearConfig::new(256, 3).init(device),
            quaternion_head: LinearConfig::new(256, 4).init(device),
            orientation: orientation_heads.then(|| OrientationHeads::new(256, device)),
        }
    }

    /// Whether the network has the orientation heads.
    pub fn has_orientation_heads(&self) -> bool {
        self.orientation.is_some()
    }

    /// The network with fresh orientation heads drawn from `seed` (kept if it has them), for
    /// fine-tuning a checkpoint from before them.
    pub fn with_orientation_heads(mut self, device: &Device, seed: u64) -> Self {
        if self.orientation.is_none() {
            let _guard = init_lock();
            device.seed(seed);
            let heads = OrientationHeads::new(256, device);
            heads.visit(&mut DrawAll);
            self.orientation = Some(heads);
        }
        self
    }

    /// `input`: normalised RGBA `[B, 4, H, W]`. The position head predicts standardised
    /// coordinates; `position_mean` and `position_std` (`[3]`, from the training labels) map them
    /// to metres, so the loss is in the write-up's units while the head works near unit scale.
    pub fn forward(
        &self,
        input: Tensor<4>,
        position_mean: &[f32; 3],
        position_std: &[f32; 3],
    ) -> PoseOutput {
        let device = input.device();
        let x = relu(self.pointwise.forward(input));
        let x = relu(self.hidden.forward(self.backbone.forward(x)));
        let mean = Tensor::<1>::from_data(TensorData::new(position_mean.to_vec(), [3]), &device)
            .unsqueeze_dim::<2>(0);
        let std = Tensor::<1>::from_data(TensorData::new(position_std.to_vec(), [3]), &device)
            .unsqueeze_dim::<2>(0);
        let position = self.position_head.forward(x.clone()) * std + mean;
        let orientation = self.orientation.as_ref().map(|h| h.forward(x.clone()));
        let q = self.quaternion_head.forward(x);
        let norm = (q.clone() * q.clone())
            .sum_dim(1)
            .sqrt()
            .add_scalar(QUATERNION_EPS);
        PoseOutput {
            position,
            quaternion: q / norm,
            orientation,
        }
    }

    /// Number of scalar parameters (weights, biases, batch-norm scales and shifts).
    pub fn parameter_count(&self) -> usize {
        self.num_params()
    }
}
