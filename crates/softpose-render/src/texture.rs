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

/// `tex` sampled bilinearly at (u, v), clamped to its edge, texel centres at (i + 0.5) / width:
/// the soft renderer's sampling, in 8 bits.
pub fn bilinear(tex: &RgbaImage, u: f64, v: f64) -> [u8; 4] {
    let (w, h) = (tex.width as i64, tex.height as i64);
    let (x, y) = (u * w as f64 - 0.5, v * h as f64 - 0.5);
    let (x0, y0) = (x.floor(), y.floor());
    let (fx, fy) = (x - x0, y - y0);
    let texel = |i: f64, j: f64| {
        tex.pixel(
            (i as i64).clamp(0, w - 1) as u32,
            (j as i64).clamp(0, h - 1) as u32,
        )
    };
    let (t00, t10, t01, t11) = (
        texel(x0, y0),
        texel(x0 + 1.0, y0),
        texel(x0, y0 + 1.0),
        texel(x0 + 1.0, y0 + 1.0),
    );
    std::array::from_fn(|c| {
        let top = (1.0 - fx) * t00[c] as f64 + fx * t10[c] as f64;
        let bottom = (1.0 - fx) * t01[c] as f64 + fx * t11[c] as f64;
        ((1.0 - fy) * top + fy * bottom).round().clamp(0.0, 255.0) as u8
    })
}
