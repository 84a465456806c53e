//! What the network sees: the camera image box-filtered down by an integer factor to
//! `width x height`, RGBA scaled to [0, 1], then standardised per channel with the training
//! set's mean and standard deviation. The checkpoint stores all of it.

use serde::{Deserialize, Serialize};
use softpose_core::RgbaImage;

use crate::{Error, Result};

/// Smallest standard deviation used for a channel (the alpha of our renders is constant).
const MIN_STD: f32 = 1e-3;

/// What the network takes: its input size and per-channel normalisation (stored in checkpoints).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InputSpec {
    /// Input width in pixels; the camera width must be an integer multiple of it.
    pub width: u32,
    /// Input height in pixels, by the same factor.
    pub height: u32,
    /// Per-channel mean of the [0, 1]-scaled RGBA input.
    pub mean: [f32; 4],
    /// Per-channel standard deviation (at least 1e-3).
    pub std: [f32; 4],
}

impl InputSpec {
    /// Identity normalisation at the given size; [`InputSpec::with_statistics`] fills it in.
    pub fn new(width: u32, height: u32) -> Self {
        InputSpec {
            width,
            height,
            mean: [0.0; 4],
            std: [1.0; 4],
        }
    }

    /// The image at input size (RGBA u8, row-major), box-filtered by an integer factor.
    pub fn resize(&self, image: &RgbaImage) -> Result<RgbaImage> {
        if image.width == self.width && image.height == self.height {
            return Ok(image.clone());
        }
        let fits = image.width.is_multiple_of(self.width)
            && image.height.is_multiple_of(self.height)
            && image.width / self.width == image.height / self.height;
        if !fits {
            return Err(Error::Input(format!(
                "a {}x{} image cannot be box-filtered to the network's {}x{} input by one integer \
                 factor; give an image whose size is an integer multiple of {}x{} (for example \
                 the camera size the network was trained on)",
                image.width, image.height, self.width, self.height, self.width, self.height
            )));
        }
        Ok(image.downsampled(self.width, self.height)?)
    }

    /// Standardised CHW floats of an image already at input size.
    pub fn normalise_into(&self, image: &RgbaImage, out: &mut Vec<f32>) {
        let n = (self.width * self.height) as usize;
        for c in 0..4 {
            let (m, s) = (self.mean[c], self.std[c]);
            out.extend((0..n).map(|i| (image.data[4 * i + c] as f32 / 255.0 - m) / s));
        }
    }

    /// Per-channel mean and standard deviation over `images` (all at input size).
    pub fn with_statistics<'a>(mut self, images: impl IntoIterator<Item = &'a RgbaImage>) -> Self {
        if let Some((mean, std)) = channel_statistics(images.into_iter().map(|i| i.data.as_slice()))
        {
            (self.mean, self.std) = (mean, std);
        }
        self
    }
}

/// Mean and standard deviation (at least 1e-3) of each of the `C` interleaved u8 channels of
/// `pixels`, scaled to 0..1; `None` where there are none.
pub(crate) fn channel_statistics<'a, const C: usize>(
    pixels: impl IntoIterator<Item = &'a [u8]>,
) -> Option<([f32; C], [f32; C])> {
    let (mut sum, mut sq, mut count) = ([0f64; C], [0f64; C], 0f64);
    for block in pixels {
        for px in block.chunks_exact(C) {
            for c in 0..C {
                let v = px[c] as f64 / 255.0;
                sum[c] += v;
                sq[c] += v * v;
            }
            count += 1.0;
        }
    }
    if count == 0.0 {
        return None;
    }
    let mean = std::array::from_fn(|c| sum[c] / count);
    Some((
        mean.map(|m| m as f32),
        std::array::from_fn(|c| {
            let var = (sq[c] / count - mean[c] * mean[c]).max(0.0);
            (var.sqrt() as f32).max(MIN_STD)
        }),
    ))
}
