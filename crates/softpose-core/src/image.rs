//! 8-bit RGBA images, row-major, top row first: the format of observations, renders and PNGs.

use std::path::Path;

use crate::{Error, Result};

/// An 8-bit RGBA image, row-major, top row first, 4 bytes (0-255) per pixel.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RgbaImage {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// `width * height * 4` bytes.
    pub data: Vec<u8>,
}

impl RgbaImage {
    /// Wraps `data`; an [`Error::ImageBuffer`] unless it holds exactly `width * height * 4` bytes.
    pub fn new(width: u32, height: u32, data: Vec<u8>) -> Result<Self> {
        let expected = width as usize * height as usize * 4;
        if data.len() != expected {
            return Err(Error::ImageBuffer(format!(
                "RGBA buffer of {} bytes does not match {width}x{height} (expected {expected})",
                data.len()
            )));
        }
        Ok(RgbaImage {
            width,
            height,
            data,
        })
    }

    /// An image of one colour, `rgba` on the 0-255 scale.
    pub fn filled(width: u32, height: u32, rgba: [u8; 4]) -> Self {
        let data = rgba
            .iter()
            .copied()
            .cycle()
            .take(width as usize * height as usize * 4)
            .collect();
        RgbaImage {
            width,
            height,
            data,
        }
    }

    /// The RGBA of pixel (x right, y down); panics outside the image.
    pub fn pixel(&self, x: u32, y: u32) -> [u8; 4] {
        let i = 4 * (y as usize * self.width as usize + x as usize);
        [
            self.data[i],
            self.data[i + 1],
            self.data[i + 2],
            self.data[i + 3],
        ]
    }

    /// An [`Error::ImageSize`] unless this image is `width` x `height`.
    pub fn check_size(&self, width: u32, height: u32) -> Result<()> {
        if self.width == width && self.height == height {
            Ok(())
        } else {
            Err(Error::ImageSize {
                expected_w: width,
                expected_h: height,
                got_w: self.width,
                got_h: self.height,
            })
        }
    }

    /// Mean absolute difference over pixels and the R, G, B channels, on the 0-255 scale: the
    /// write-up's meanL1 (its similarity is exp(-meanL1)).
    pub fn mean_l1(&self, other: &RgbaImage) -> Result<f64> {
        other.check_size(self.width, self.height)?;
        let sum: u64 = self
            .data
            .chunks_exact(4)
            .zip(other.data.chunks_exact(4))
            .map(|(a, b)| (0..3).map(|c| a[c].abs_diff(b[c]) as u64).sum::<u64>())
            .sum();
        Ok(sum as f64 / (3.0 * self.width as f64 * self.height as f64))
    }

    /// Pixels whose RGB differs from `other` by more than `threshold` in any channel.
    pub fn diff_mask(&self, other: &RgbaImage, threshold: u8) -> Result<Vec<bool>> {
        other.check_size(self.width, self.height)?;
        Ok(self
            .data
            .chunks_exact(4)
            .zip(other.data.chunks_exact(4))
            .map(|(a, b)| (0..3).any(|c| a[c].abs_diff(b[c]) > threshold))
            .collect())
    }

    /// Reads an image file (a PNG, or any format [`RgbaImage::decode`] reads) of at most
    /// [`crate::files::MAX_IMAGE_BYTES`], as RGBA.
    pub fn load_png(path: &Path) -> Result<Self> {
        let bytes = crate::files::read_capped(path, crate::files::MAX_IMAGE_BYTES)?;
        Self::decode(&bytes).map_err(|msg| Error::Image {
            path: path.to_owned(),
            msg,
        })
    }

    /// Decodes PNG (or any format the `image` crate was built with) bytes.
    pub fn decode(bytes: &[u8]) -> std::result::Result<Self, String> {
        let img = image::load_from_memory(bytes)
            .map_err(|e| format!("not a readable image ({e}); expected a PNG file"))?
            .to_rgba8();
        let (width, height) = img.dimensions();
        Ok(RgbaImage {
            width,
            height,
            data: img.into_raw(),
        })
    }

    /// Writes a PNG atomically: encoded in memory, written to a temporary file beside `path`,
    /// flushed and synced, then renamed over it, so a failed write (a full disk) leaves no
    /// truncated file and reports the error.
    pub fn save_png(&self, path: &Path) -> Result<()> {
        let buf = image::RgbaImage::from_raw(self.width, self.height, self.data.clone())
            .ok_or_else(|| {
                Error::ImageBuffer("image buffer size does not match its dimensions".into())
            })?;
        let mut bytes = std::io::Cursor::new(Vec::new());
        buf.write_to(&mut bytes, image::ImageFormat::Png)
            .map_err(|e| Error::Encode(format!("PNG encoding failed: {e}")))?;
        crate::dataset::write_atomic(path, bytes.get_ref())
    }

    /// Box-filtered down by integer factors to `width` x `height` (each must divide the size).
    pub fn downsampled(&self, width: u32, height: u32) -> Result<RgbaImage> {
        if width == self.width && height == self.height {
            return Ok(self.clone());
        }
        if width == 0
            || height == 0
            || !self.width.is_multiple_of(width)
            || !self.height.is_multiple_of(height)
        {
            return Err(Error::ImageBuffer(format!(
                "cannot box-filter a {}x{} image to {width}x{height}: the sizes must divide evenly",
                self.width, self.height
            )));
        }
        let (fx, fy) = (self.width / width, self.height / height);
        let n = fx * fy;
        let mut data = vec![0u8; (width * height * 4) as usize];
        for y in 0..height {
            for x in 0..width {
                for c in 0..4 {
                    let mut sum = 0u32;
                    for dy in 0..fy {
                        for dx in 0..fx {
                            sum += self.pixel(x * fx + dx, y * fy + dy)[c as usize] as u32;
                        }
                    }
                    data[((y * width + x) * 4 + c) as usize] = ((sum + n / 2) / n) as u8;
                }
            }
        }
        RgbaImage::new(width, height, data)
    }

    /// Images side by side, left to right, on a common height (shorter ones padded with black).
    pub fn hstack(images: &[&RgbaImage]) -> RgbaImage {
        let width: u32 = images.iter().map(|i| i.width).sum();
        let height = images.iter().map(|i| i.height).max().unwrap_or(0);
        let mut out = RgbaImage::filled(width, height, [0, 0, 0, 255]);
        let mut x0 = 0usize;
        for img in images {
            for y in 0..img.height as usize {
                let src = &img.data[y * img.width as usize * 4..(y + 1) * img.width as usize * 4];
                let d = (y * width as usize + x0) * 4;
                out.data[d..d + src.len()].copy_from_slice(src);
            }
            x0 += img.width as usize;
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mean_l1_is_on_the_255_scale_and_ignores_alpha() {
        let a = RgbaImage::filled(4, 2, [10, 20, 30, 255]);
        let b = RgbaImage::filled(4, 2, [13, 20, 24, 0]);
        assert!((a.mean_l1(&b).unwrap() - 3.0).abs() < 1e-12);
        assert_eq!(a.mean_l1(&a).unwrap(), 0.0);
        assert!(a.mean_l1(&RgbaImage::filled(2, 2, [0; 4])).is_err());
    }

    #[test]
    fn png_round_trip_and_garbage() {
        let dir = std::env::temp_dir().join(format!("softpose-img-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut a = RgbaImage::filled(5, 3, [1, 2, 3, 255]);
        a.data[7] = 9;
        let p = dir.join("a.png");
        a.save_png(&p).unwrap();
        assert_eq!(RgbaImage::load_png(&p).unwrap(), a);
        std::fs::write(dir.join("bad.png"), b"not a png").unwrap();
        let e = RgbaImage::load_png(&dir.join("bad.png"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("bad.png") && e.contains("PNG"), "{e}");
        std::fs::remove_dir_all(dir).ok();
    }

    #[test]
    fn downsampling_averages_blocks() {
        let mut a = RgbaImage::filled(4, 2, [0, 0, 0, 255]);
        a.data[0] = 100; // (0, 0) red
        a.data[4] = 200; // (1, 0) red
        let b = a.downsampled(2, 1).unwrap();
        assert_eq!(b.pixel(0, 0), [75, 0, 0, 255]);
        assert_eq!(b.pixel(1, 0), [0, 0, 0, 255]);
        assert!(a.downsampled(3, 1).is_err());
    }

    #[test]
    fn hstack_places_images_side_by_side() {
        let a = RgbaImage::filled(2, 2, [255, 0, 0, 255]);
        let b = RgbaImage::filled(3, 1, [0, 255, 0, 255]);
        let s = RgbaImage::hstack(&[&a, &b]);
        assert_eq!((s.width, s.height), (5, 2));
        assert_eq!(s.pixel(1, 1), [255, 0, 0, 255]);
        assert_eq!(s.pixel(2, 0), [0, 255, 0, 255]);
        assert_eq!(s.pixel(2, 1), [0, 0, 0, 255]);
    }
}
