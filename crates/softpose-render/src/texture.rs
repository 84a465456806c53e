//! Texture helpers shared by the raster and soft renderers.

use softpose_core::RgbaImage;

/// Box-filtered mip levels down to 1x1, so a 4096-pixel label seen 50 pixels wide does not alias.
pub fn mip_chain(base: &RgbaImage) -> Vec<RgbaImage> {
    let mut levels = vec![base.clone()];
    while let Some(prev) = levels.last() {
        if prev.width == 1 && prev.height == 1 {
            break;
        }
        let (w, h) = ((prev.width / 2).max(1), (prev.height / 2).max(1));
        let mut data = vec![0u8; (w * h * 4) as usize];
        for y in 0..h {
            for x in 0..w {
                for c in 0..4 {
                    let mut sum = 0u32;
                    for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                        let sx = (2 * x + dx).min(prev.width - 1);
                        let sy = (2 * y + dy).min(prev.height - 1);
                        sum += prev.data[((sy * prev.width + sx) * 4 + c) as usize] as u32;
                    }
                    data[((y * w + x) * 4 + c) as usize] = ((sum + 2) / 4) as u8;
                }
            }
        }
        levels.push(RgbaImage {
            width: w,
            height: h,
            data,
        });
    }
    levels
}
