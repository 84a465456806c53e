//! Sensor effects on camera images (domain randomisation of training data, and robustness
//! tests): Gaussian noise, Gaussian blur and JPEG compression, all seeded.

use rand::Rng;
use rand_distr::{Distribution, Normal};

use crate::{Error, Result, RgbaImage};

/// Adds zero-mean Gaussian noise of standard deviation `std` (0-255 scale) to RGB.
pub fn add_noise(img: &mut RgbaImage, std: f64, rng: &mut impl Rng) {
    if std <= 0.0 {
        return;
    }
    let n = Normal::new(0.0, std).expect("positive std");
    for px in img.data.chunks_exact_mut(4) {
        for c in px.iter_mut().take(3) {
            *c = (*c as f64 + n.sample(rng)).round().clamp(0.0, 255.0) as u8;
        }
    }
}

/// Separable Gaussian blur of RGB with standard deviation `sigma` pixels (edges clamped).
pub fn blur(img: &RgbaImage, sigma: f64) -> RgbaImage {
    if sigma <= 0.0 {
        return img.clone();
    }
    let r = (3.0 * sigma).ceil() as i64;
    let k: Vec<f64> = (-r..=r)
        .map(|i| (-(i * i) as f64 / (2.0 * sigma * sigma)).exp())
        .collect();
    let s: f64 = k.iter().sum();
    let k: Vec<f64> = k.iter().map(|v| v / s).collect();
    let (w, h) = (img.width as i64, img.height as i64);
    let pass = |src: &[f64], horizontal: bool| -> Vec<f64> {
        let mut out = vec![0.0; src.len()];
        for y in 0..h {
            for x in 0..w {
                for c in 0..3 {
                    let mut acc = 0.0;
                    for (j, kv) in k.iter().enumerate() {
                        let d = j as i64 - r;
                        let (xx, yy) = if horizontal {
                            ((x + d).clamp(0, w - 1), y)
                        } else {
                            (x, (y + d).clamp(0, h - 1))
                        };
                        acc += kv * src[(4 * (yy * w + xx) + c) as usize];
                    }
                    out[(4 * (y * w + x) + c) as usize] = acc;
                }
            }
        }
        out
    };
    let src: Vec<f64> = img.data.iter().map(|&v| v as f64).collect();
    let once = pass(&pass(&src, true), false);
    let mut out = img.clone();
    for (i, v) in out.data.iter_mut().enumerate() {
        if i % 4 != 3 {
            *v = once[i].round().clamp(0.0, 255.0) as u8;
        }
    }
    out
}

/// The image after a round trip through JPEG at `quality` (1-100); alpha becomes opaque.
pub fn jpeg_round_trip(img: &RgbaImage, quality: u8) -> Result<RgbaImage> {
    let rgb: Vec<u8> = img
        .data
        .chunks_exact(4)
        .flat_map(|p| [p[0], p[1], p[2]])
        .collect();
    let mut bytes = vec![];
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut bytes, quality.clamp(1, 100))
        .encode(&rgb, img.width, img.height, image::ExtendedColorType::Rgb8)
        .map_err(|e| Error::Encode(format!("JPEG encoding failed: {e}")))?;
    RgbaImage::decode(&bytes).map_err(Error::Encode)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pattern() -> RgbaImage {
        let mut img = RgbaImage::filled(32, 24, [100, 100, 100, 255]);
        for y in 8..16 {
            for x in 10..22 {
                let o = 4 * (y * 32 + x);
                img.data[o..o + 3].copy_from_slice(&[220, 40, 40]);
            }
        }
        img
    }

    #[test]
    fn effects_change_the_image_by_what_they_should() {
        let img = pattern();
        let mut noisy = img.clone();
        add_noise(&mut noisy, 4.0, &mut crate::rng::seeded(1, 0));
        let d: Vec<f64> = noisy
            .data
            .iter()
            .zip(&img.data)
            .enumerate()
            .filter(|(i, _)| i % 4 != 3)
            .map(|(_, (a, b))| *a as f64 - *b as f64)
            .collect();
        let std = (d.iter().map(|v| v * v).sum::<f64>() / d.len() as f64).sqrt();
        assert!((std - 4.0).abs() < 0.5, "noise std {std}");
        // Blur keeps flat regions and the mean, and softens the edge.
        let b = blur(&img, 1.0);
        assert_eq!(b.pixel(0, 0), img.pixel(0, 0));
        assert_eq!(b.pixel(16, 12), img.pixel(16, 12));
        let edge = b.pixel(10, 12)[0];
        assert!(edge > 110 && edge < 210, "edge {edge}");
        // JPEG keeps the picture close but not exact.
        let j = jpeg_round_trip(&img, 70).unwrap();
        let l1 = j.mean_l1(&img).unwrap();
        assert!(l1 > 0.0 && l1 < 6.0, "jpeg meanL1 {l1}");
        // Seeded: the same seed gives the same noise.
        let mut again = img.clone();
        add_noise(&mut again, 4.0, &mut crate::rng::seeded(1, 0));
        assert_eq!(again, noisy);
    }
}
