//! What the orientation network sees: a square crop of the camera image at full resolution,
//! centred on where the can's centre projects, as five channels: RGB standardised with the
//! training crops' statistics, then the crop's pixel rays (x / z and y / z in the camera
//! frame, scaled by [`RAY_SCALE`]), so the network knows from which side it sees the can.

use nalgebra::{Point3, Vector3};
use serde::{Deserialize, Serialize};
use softpose_core::RgbaImage;
use softpose_core::dataset::CameraRecord;

use crate::input::channel_statistics;
use crate::{Error, Result};

/// Input channels: R, G, B and the two ray coordinates.
pub const CHANNELS: usize = 5;

/// The ray channels hold `(u - cx) / fx / RAY_SCALE` and `(v - cy) / fy / RAY_SCALE`: about
/// unit size over the overhead camera's image (its half width is 0.55).
pub const RAY_SCALE: f32 = 0.3;

/// The crop's size and colour normalisation (stored in checkpoints).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CropSpec {
    /// Side of the square crop in camera pixels.
    pub size: u32,
    /// Per-channel mean of the [0, 1]-scaled RGB of the training crops.
    pub mean: [f32; 3],
    /// Per-channel standard deviation (at least 1e-3).
    pub std: [f32; 3],
}

/// A crop's colours: `side x side` RGB bytes, row-major, and the camera pixel of its top-left
/// corner. Pixels outside the image repeat its nearest edge pixel.
#[derive(Clone, Debug, PartialEq)]
pub struct Crop {
    /// Side in pixels.
    pub side: u32,
    /// Camera column of the crop's left edge (may be negative).
    pub x0: i32,
    /// Camera row of the crop's top edge (may be negative).
    pub y0: i32,
    /// RGB bytes, `3 * side * side`.
    pub rgb: Vec<u8>,
}

impl Crop {
    /// The `side x side` crop of `image` whose centre is nearest camera pixel `(u, v)`.
    pub fn around(image: &RgbaImage, u: f64, v: f64, side: u32) -> Result<Crop> {
        if !(u.is_finite() && v.is_finite()) || u.abs() > 1e6 || v.abs() > 1e6 || side == 0 {
            return Err(Error::Input(format!(
                "cannot crop {side} px around pixel ({u}, {v}): the centre must be finite and \
                 the side positive"
            )));
        }
        let x0 = (u - side as f64 / 2.0).round() as i32;
        let y0 = (v - side as f64 / 2.0).round() as i32;
        Ok(Self::at(image, x0, y0, side))
    }

    /// The `side x side` crop of `image` with its top-left corner at camera pixel `(x0, y0)`.
    pub fn at(image: &RgbaImage, x0: i32, y0: i32, side: u32) -> Crop {
        let (w, h) = (image.width as i32, image.height as i32);
        let mut rgb = Vec::with_capacity(3 * (side * side) as usize);
        for r in 0..side as i32 {
            let y = (y0 + r).clamp(0, h - 1) as usize;
            for c in 0..side as i32 {
                let x = (x0 + c).clamp(0, w - 1) as usize;
                let i = 4 * (y * w as usize + x);
                rgb.extend_from_slice(&image.data[i..i + 3]);
            }
        }
        Crop { side, x0, y0, rgb }
    }

    /// The `side x side` part of this crop starting `(dx, dy)` pixels in (both within it).
    pub fn sub(&self, dx: u32, dy: u32, side: u32) -> Crop {
        assert!(
            dx + side <= self.side && dy + side <= self.side,
            "sub-crop outside the crop"
        );
        let mut rgb = Vec::with_capacity(3 * (side * side) as usize);
        for r in 0..side {
            let start = 3 * ((dy + r) * self.side + dx) as usize;
            rgb.extend_from_slice(&self.rgb[start..start + 3 * side as usize]);
        }
        Crop {
            side,
            x0: self.x0 + dx as i32,
            y0: self.y0 + dy as i32,
            rgb,
        }
    }
}

/// The camera pixel `(u, v)` where world point `p` projects, if it is in front of the camera.
pub fn project(camera: &CameraRecord, p: &Vector3<f64>) -> Option<(f64, f64)> {
    let q = camera.world_from_camera.0.inverse() * Point3::from(*p);
    if q.z <= 1e-9 {
        return None;
    }
    let k = &camera.k;
    Some((k[0] * q.x / q.z + k[2], k[4] * q.y / q.z + k[5]))
}

impl CropSpec {
    /// Identity normalisation for crops of `size` pixels; [`CropSpec::with_statistics`] fills
    /// it in.
    pub fn new(size: u32) -> Self {
        CropSpec {
            size,
            mean: [0.0; 3],
            std: [1.0; 3],
        }
    }

    /// Per-channel mean and standard deviation of the colours of `crops`.
    pub fn with_statistics<'a>(mut self, crops: impl IntoIterator<Item = &'a Crop>) -> Self {
        if let Some((mean, std)) = channel_statistics(crops.into_iter().map(|c| c.rgb.as_slice())) {
            (self.mean, self.std) = (mean, std);
        }
        self
    }

    /// Appends the crop's [`CHANNELS`] x size x size floats (CHW) to `out`; `camera` gives the
    /// pixel rays. The crop must be `size` pixels square.
    pub fn normalise_into(&self, crop: &Crop, camera: &CameraRecord, out: &mut Vec<f32>) {
        debug_assert_eq!(crop.side, self.size);
        let n = (crop.side * crop.side) as usize;
        for c in 0..3 {
            let (m, s) = (self.mean[c], self.std[c]);
            out.extend((0..n).map(|i| (crop.rgb[3 * i + c] as f32 / 255.0 - m) / s));
        }
        let k = &camera.k;
        let side = crop.side as usize;
        out.extend((0..n).map(|i| {
            let u = crop.x0 as f64 + (i % side) as f64 + 0.5;
            ((u - k[2]) / k[0]) as f32 / RAY_SCALE
        }));
        out.extend((0..n).map(|i| {
            let v = crop.y0 as f64 + (i / side) as f64 + 0.5;
            ((v - k[5]) / k[4]) as f32 / RAY_SCALE
        }));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use softpose_core::Pose;

    fn camera() -> CameraRecord {
        CameraRecord {
            width: 8,
            height: 6,
            k: [10.0, 0.0, 4.0, 0.0, 10.0, 3.0, 0.0, 0.0, 1.0],
            world_from_camera: Pose::from_vec7(&[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]).unwrap(),
        }
    }

    fn numbered(w: u32, h: u32) -> RgbaImage {
        let data = (0..w * h)
            .flat_map(|i| [i as u8, (i * 2) as u8, 7, 255])
            .collect();
        RgbaImage::new(w, h, data).unwrap()
    }

    #[test]
    fn a_crop_repeats_the_edge_outside_the_image_and_sub_crops_keep_their_place() {
        let img = numbered(8, 6);
        let c = Crop::at(&img, -1, 4, 3);
        // Row 4 then rows 5, 5 (clamped); columns 0 (clamped), 0, 1.
        let reds: Vec<u8> = c.rgb.chunks(3).map(|p| p[0]).collect();
        assert_eq!(reds, vec![32, 32, 33, 40, 40, 41, 40, 40, 41]);
        let whole = Crop::at(&img, 1, 1, 4);
        let part = whole.sub(1, 2, 2);
        assert_eq!(part, Crop::at(&img, 2, 3, 2));
        let centred = Crop::around(&img, 4.0, 3.0, 2).unwrap();
        assert_eq!((centred.x0, centred.y0), (3, 2));
        assert!(Crop::around(&img, f64::NAN, 3.0, 2).is_err());
    }

    #[test]
    fn projection_and_ray_channels_follow_the_intrinsics() {
        let cam = camera();
        let (u, v) = project(&cam, &Vector3::new(0.1, -0.2, 1.0)).unwrap();
        assert!((u - 5.0).abs() < 1e-12 && (v - 1.0).abs() < 1e-12);
        assert!(project(&cam, &Vector3::new(0.0, 0.0, -1.0)).is_none());
        let img = numbered(8, 6);
        let crop = Crop::at(&img, 3, 2, 2);
        let spec = CropSpec::new(2).with_statistics([&crop]);
        let mut out = Vec::new();
        spec.normalise_into(&crop, &cam, &mut out);
        assert_eq!(out.len(), CHANNELS * 4);
        // Standardised colours have mean 0 over the crop (blue is constant: all 0).
        for c in 0..3 {
            let mean: f32 = out[4 * c..4 * c + 4].iter().sum::<f32>() / 4.0;
            assert!(mean.abs() < 1e-4, "channel {c} mean {mean}");
        }
        // Pixel (3, 2) has its centre at u = 3.5: (3.5 - 4) / 10 / RAY_SCALE.
        assert!((out[12] - (-0.05 / RAY_SCALE)).abs() < 1e-6);
        assert!((out[13] - (0.05 / RAY_SCALE)).abs() < 1e-6);
        assert!((out[16] - (-0.05 / RAY_SCALE)).abs() < 1e-6);
        assert!((out[18] - (0.05 / RAY_SCALE)).abs() < 1e-6);
    }
}
