//! The soft-silhouette differentiable renderer (after SoftRas, Liu et al. 2019).
//!
//! Per pixel p (centre at (i + 0.5, j + 0.5)) and triangle j of the projected mesh:
//! - d_j: distance from p to the triangle in pixels; s = +1 inside, -1 outside;
//!   D_j = sigmoid(s * d_j^2 / sigma). Outside triangles with D_j below the cut-off probability
//!   are ignored (this is what lets triangles be binned per screen tile).
//! - The silhouette A = 1 - prod_j (1 - D_j).
//! - Each triangle's colour C_j = min(1, texture(uv) * shade) at the barycentric point (the pixel
//!   inside, the nearest boundary point outside), uv and the per-vertex Lambert shade
//!   (ambient + directional * max(n.l, 0)) interpolated linearly in screen space.
//! - Depth softmax: F = (sum_j e_j C_j + e_b B) / (sum_j e_j + e_b), e_j = D_j^k exp(z_j / gamma),
//!   e_b = exp(background_depth / gamma), z the normalised depth (far - z) / (far - near), k the
//!   coverage exponent (SoftRas has k = 1; see `SoftConfig::coverage_exponent` for why ours is
//!   larger).
//! - The pixel: C = A F + (1 - A) B, composited over the background image B (the empty bin).
//! - The loss is the write-up's meanL1 on the 0-255 scale over RGB.
//!
//! The pose gradient is taken with respect to theta = (dt, omega), the pose moved to
//! (t + dt, exp(omega) R); in lying mode (x, y, yaw) it is (theta_0, theta_1, theta_5).
//!
//! A model of several objects ([`SoftModel::with_objects`]) renders scenes, one pose per object:
//! the products and sums above run over the triangles of every object, so one object hides
//! another through the same depth softmax, and the loss has a gradient by each object's theta.

mod dual;
mod gpu;
pub mod loss;
mod model;
pub mod reference;
pub mod visibility;

pub use gpu::{MAX_OBJECTS, SoftRenderer};
pub use model::{Light, SoftModel, SoftObject, WEIGHT_CUTOFF};
pub use visibility::{SoftVisibility, parked};

use softpose_core::RgbaImage;

/// A soft render: RGB colour and alpha = silhouette A, all in [0, 1], row-major, top row first.
#[derive(Clone, Debug, PartialEq)]
pub struct SoftImage {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// RGBA, four floats per pixel (`width * height * 4`).
    pub data: Vec<f32>,
}

impl SoftImage {
    /// Quantised to 8 bits, opaque (the colour already includes the background).
    pub fn to_rgba8(&self) -> RgbaImage {
        let data = self
            .data
            .chunks_exact(4)
            .flat_map(|p| {
                let q = |x: f32| (x.clamp(0.0, 1.0) * 255.0).round() as u8;
                [q(p[0]), q(p[1]), q(p[2]), 255]
            })
            .collect();
        RgbaImage {
            width: self.width,
            height: self.height,
            data,
        }
    }

    /// The write-up's meanL1 against an 8-bit image of the same size, on the 0-255 scale: the
    /// forward-only loss ([`crate::SoftRenderer::loss`]) and the start search's rankings.
    pub fn mean_l1(&self, observed: &RgbaImage) -> f64 {
        let sum: f64 = self
            .data
            .chunks_exact(4)
            .zip(observed.data.chunks_exact(4))
            .map(|(c, o)| loss::pixel_l1(c, o))
            .sum();
        sum * loss::scale(self.width, self.height)
    }

    /// The largest absolute difference over all channels.
    pub fn max_abs_diff(&self, other: &SoftImage) -> f32 {
        self.data
            .iter()
            .zip(&other.data)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f32::max)
    }
}

/// meanL1 (0-255 scale) and its gradient with respect to theta = (dt_x, dt_y, dt_z, omega_x,
/// omega_y, omega_z).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LossGrad {
    /// meanL1 on the 0-255 scale.
    pub loss: f64,
    /// d loss / d theta, world axes: per metre for dt, per radian for omega.
    pub grad: [f64; 6],
}

impl LossGrad {
    /// The gradient in lying coordinates (x, y, yaw).
    pub fn lying(&self) -> [f64; 3] {
        [self.grad[0], self.grad[1], self.grad[5]]
    }
}

/// meanL1 of a scene of several objects and its gradient by each object's theta.
#[derive(Clone, Debug, PartialEq)]
pub struct SceneLossGrad {
    /// meanL1 on the 0-255 scale.
    pub loss: f64,
    /// d loss / d theta of each object, in the model's object order (world axes, per metre and
    /// per radian).
    pub grads: Vec<[f64; 6]>,
}

impl SceneLossGrad {
    /// The loss and object `o`'s gradient.
    pub fn object(&self, o: usize) -> LossGrad {
        LossGrad {
            loss: self.loss,
            grad: self.grads[o],
        }
    }
}
