//! The orientation network: a 3x3 stem (5 -> 24 channels, batch norm), four residual blocks
//! that halve the resolution (32, 48, 64, 96 channels; 64 px -> 4 px), a 1x1 convolution to 32
//! channels, flattened (keeping where in the crop each feature is), a 128-unit layer with ReLU,
//! and the axis and turn heads of [`crate::model::OrientationOutput`].

use burn::module::Module;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::{BatchNorm, BatchNormConfig, Linear, LinearConfig};
use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor};

use super::crop::CHANNELS;
use crate::model::{DrawAll, OrientationHeads, OrientationOutput, init_lock};
use crate::resnet::{BasicBlock, conv};

/// Channels of the four blocks.
const WIDTHS: [usize; 4] = [32, 48, 64, 96];
/// Channels of the stem.
const STEM: usize = 24;
/// Channels kept per position before flattening.
const SQUEEZE: usize = 32;
/// Units of the hidden layer.
const HIDDEN: usize = 128;

/// The crop network (see the module docs); `side` is the crop's side in pixels, a multiple of 16.
#[derive(Module, Debug)]
pub struct OrientNet {
    stem: Conv2d,
    stem_bn: BatchNorm,
    blocks: Vec<BasicBlock>,
    squeeze: Conv2d,
    hidden: Linear,
    heads: OrientationHeads,
}

impl OrientNet {
    /// The layers for crops of `side` pixels; weights are drawn lazily at first use.
    pub fn new(side: usize, device: &Device) -> Self {
        let mut blocks = Vec::with_capacity(WIDTHS.len());
        let mut cin = STEM;
        for w in WIDTHS {
            blocks.push(BasicBlock::new(cin, w, 2, device));
            cin = w;
        }
        let cells = (side / 16) * (side / 16);
        OrientNet {
            stem: conv(CHANNELS, STEM, 3, 1, 1, device),
            stem_bn: BatchNormConfig::new(STEM).init(device),
            blocks,
            squeeze: Conv2dConfig::new([cin, SQUEEZE], [1, 1]).init(device),
            hidden: LinearConfig::new(SQUEEZE * cells, HIDDEN).init(device),
            heads: OrientationHeads::new(HIDDEN, device),
        }
    }

    /// A network with fresh random weights that depend on `seed` alone.
    pub fn seeded(side: usize, device: &Device, seed: u64) -> Self {
        let _guard = init_lock();
        device.seed(seed);
        let model = Self::new(side, device);
        model.visit(&mut DrawAll);
        model
    }

    /// `input`: normalised crops `[B, CHANNELS, side, side]`.
    pub fn forward(&self, input: Tensor<4>) -> OrientationOutput {
        let mut x = relu(self.stem_bn.forward(self.stem.forward(input)));
        for block in &self.blocks {
            x = block.forward(x);
        }
        let x: Tensor<2> = relu(self.squeeze.forward(x)).flatten(1, 3);
        self.heads.forward(relu(self.hidden.forward(x)))
    }

    /// Number of scalar parameters.
    pub fn parameter_count(&self) -> usize {
        self.num_params()
    }
}
